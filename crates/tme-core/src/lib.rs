//! Inference core of tme (tensor-variate mixture of experts): loads and validates model
//! files (format v1), folds their CP factors into dense weights, and predicts one sample
//! in about a microsecond without allocating, or a batch with one GEMM per chunk.
//!
//! # Example
//!
//! Build the bytes of a small tme model file (a gate and two experts on 2 x 3 inputs),
//! load it, and predict one sample:
//!
//! ```
//! use std::collections::HashMap;
//! use safetensors::{serialize, tensor::TensorView, Dtype};
//! use tme_core::{Model, ModelKind, Predictor};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let le = |v: &[f64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
//! // name, shape, values (C order)
//! let tensors: Vec<(&str, Vec<usize>, Vec<u8>)> = vec![
//!     // A gate with zero weights: g = softmax([0, 0]) = [0.5, 0.5].
//!     ("gate.bias", vec![2], le(&[0.0, 0.0])),
//!     ("gate.factor.0", vec![2, 1, 2], le(&[0.0; 4])),
//!     ("gate.factor.1", vec![2, 1, 3], le(&[0.0; 6])),
//!     // Expert 0: mu = 1 + sum of the first row of x (rank 1: [1, 0] o [1, 1, 1]).
//!     ("expert.0.bias", vec![1], le(&[1.0])),
//!     ("expert.0.factor.0", vec![1, 1, 2], le(&[1.0, 0.0])),
//!     ("expert.0.factor.1", vec![1, 1, 3], le(&[1.0, 1.0, 1.0])),
//!     ("expert.0.covariance", vec![1, 1], le(&[0.1])),
//!     // Expert 1: mu = -1 (zero weights).
//!     ("expert.1.bias", vec![1], le(&[-1.0])),
//!     ("expert.1.factor.0", vec![1, 1, 2], le(&[0.0, 0.0])),
//!     ("expert.1.factor.1", vec![1, 1, 3], le(&[0.0, 0.0, 0.0])),
//!     ("expert.1.covariance", vec![1, 1], le(&[0.1])),
//! ];
//! let views = tensors
//!     .iter()
//!     .map(|(name, shape, bytes)| Ok((*name, TensorView::new(Dtype::F64, shape.clone(), bytes)?)))
//!     .collect::<Result<Vec<_>, safetensors::SafeTensorError>>()?;
//! let metadata: HashMap<String, String> = [
//!     ("format", "tme"),
//!     ("format_version", "1"),
//!     ("model", "tme"),
//!     ("input_shape", "[2, 3]"),
//!     ("n_experts", "2"),
//!     ("n_outputs", "1"),
//! ]
//! .into_iter()
//! .map(|(k, v)| (k.to_string(), v.to_string()))
//! .collect();
//! let file: Vec<u8> = serialize(views, Some(metadata))?;
//!
//! let model = Model::from_bytes(&file)?;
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
mod model;
pub mod naive;
mod predict;

pub use error::{Error, FormatError, FormatErrorKind, Length};
pub use format::{check_model_size, limits, ModelFile};
pub use kernel::Kernel;
pub use model::{CpFactors, Expert, Gate, Model, ModelKind};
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
