//! Inference core of tme (tensor-variate mixture of experts): loads and validates model
//! files (format v1), folds their CP factors into dense weights, and predicts one sample
//! in about a microsecond without allocating, or a batch with one GEMM per chunk.
//!
//! # Example
//!
//! Build the bytes of a small tme model file (a gate and two experts on 2 x 3 inputs)
//! with the workspace's test-support crate `tme_testkit`, load it, and predict one
//! sample:
//!
//! ```
//! use tme_core::{Model, ModelKind, Predictor};
//! use tme_testkit::FileSpec;
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! // The required metadata: kind, input shape, K = 2 experts, D_out = 1 output.
//! let mut file = FileSpec::new("tme", &[2, 3], 2, 1);
//! // name, shape, values (C order)
//! file
//!     // A gate with zero weights: g = softmax([0, 0]) = [0.5, 0.5].
//!     .push_f64("gate.bias", &[2], &[0.0, 0.0])
//!     .push_f64("gate.factor.0", &[2, 1, 2], &[0.0; 4])
//!     .push_f64("gate.factor.1", &[2, 1, 3], &[0.0; 6])
//!     // Expert 0: mu = 1 + sum of the first row of x (rank 1: [1, 0] o [1, 1, 1]).
//!     .push_f64("expert.0.bias", &[1], &[1.0])
//!     .push_f64("expert.0.factor.0", &[1, 1, 2], &[1.0, 0.0])
//!     .push_f64("expert.0.factor.1", &[1, 1, 3], &[1.0, 1.0, 1.0])
//!     .push_f64("expert.0.covariance", &[1, 1], &[0.1])
//!     // Expert 1: mu = -1 (zero weights).
//!     .push_f64("expert.1.bias", &[1], &[-1.0])
//!     .push_f64("expert.1.factor.0", &[1, 1, 2], &[0.0, 0.0])
//!     .push_f64("expert.1.factor.1", &[1, 1, 3], &[0.0, 0.0, 0.0])
//!     .push_f64("expert.1.covariance", &[1, 1], &[0.1]);
//! // Written by the safetensors serializer, as the Python writer writes it.
//! let bytes: Vec<u8> = file.to_bytes();
//!
//! let model = Model::from_bytes(&bytes)?;
//! assert_eq!(model.kind(), ModelKind::Tme);
//! assert_eq!((model.n_inputs(), model.n_experts(), model.n_outputs()), (6, 2, 1));
//!
//! let mut predictor = Predictor::new(model);
//! let x = [1.0, 2.0, 3.0, 10.0, 20.0, 30.0]; // one 2 x 3 sample, flattened in C order
//! let mut y = [0.0];
//! predictor.predict(&x, &mut y)?;
//! // 0.5 * (1 + 1 + 2 + 3) + 0.5 * (-1)
//! assert!((y[0] - 3.0).abs() < 1e-12);
//! # Ok(())
//! # }
//! ```
//!
//! # Crate features
//!
//! - `parallel` (off by default): lets the batch methods use several threads when
//!   given [`Parallelism::Threads`], through faer's rayon backend. Without it every
//!   batch call runs on the caller's thread. Per-sample calls are always
//!   single-threaded.
//!
//! No feature is needed for the AVX2+FMA kernel: it is compiled in on x86-64 and
//! chosen at run time when the CPU has both instructions ([`Kernel::detect`]); the
//! portable kernel is the fallback.
//!
//! # What a file may contain
//!
//! Format v1 is one safetensors file of F64 tensors (`input.mean`, `gate.bias`,
//! `gate.factor.{d}`, `expert.{k}.bias`, `expert.{k}.factor.{d}`,
//! `expert.{k}.covariance`) with string metadata `format`, `format_version`, `model`,
//! `input_shape`, `n_experts` and `n_outputs`. A file is untrusted input: anything
//! else is an [`Error::Format`] whose [`FormatErrorKind`] says which check failed and
//! whose message names the tensor or key, the expected and the found value. Sizes are
//! bounded by the caps in [`limits`].
//!
//! # Modules
//!
//! The [`control`] module runs the predictor inside a control loop: an online input
//! filter, the mapping of activations to robot commands with holding assistance, and
//! one allocation-free step that never stops on bad input.
//!
//! The [`naive`] module evaluates a model straight from its CP factors; it is the
//! oracle the fast paths are tested against.

#![deny(missing_docs)]
#![deny(unsafe_op_in_unsafe_fn)]

pub mod control;
mod error;
mod files;
mod finite;
mod format;
mod kernel;
pub mod limits;
mod model;
pub mod naive;
mod parts;
mod predict;

pub use error::{Error, FormatError, FormatErrorKind, Length};
pub use format::{check_model_size, content_digest, read_file as read_model_file, seal, ModelFile};
pub use kernel::Kernel;
pub use model::Model;
pub use parts::{CpFactors, Expert, Gate, ModelKind, Novelty, Reference};
pub use predict::{Parallelism, Predictor};

/// The version of this crate, as written in its Cargo.toml.
pub fn version() -> &'static str {
    env!("CARGO_PKG_VERSION")
}

#[cfg(test)]
mod tests {
    #[test]
    fn version_matches_manifest() {
        assert_eq!(super::version(), env!("CARGO_PKG_VERSION"));
    }

    #[test]
    fn model_is_send_and_sync() {
        fn assert_send_sync<T: Send + Sync>() {}
        assert_send_sync::<super::Model>();
        assert_send_sync::<super::Predictor>();
        assert_send_sync::<super::Error>();
        assert_send_sync::<super::control::Controller>();
    }
}
