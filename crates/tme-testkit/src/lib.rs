//! Test support for tme-core: the one writer of model files (format v1) outside the
//! Python package, used by tme-core's tests and doc examples, the benchmark
//! (`tme-bench`) and the fuzz corpus builder (`fuzz/examples/make_corpus.rs`).
//!
//! - [`FileSpec`]: the metadata and tensors of a file, edited one defect at a time,
//!   encoded by the safetensors serializer with the header keys sorted (the same
//!   bytes on every run);
//! - [`Rng`]: the deterministic random numbers;
//! - [`random_spd`]: a random symmetric positive definite matrix (a covariance);
//! - [`Spec`] and [`model_file`]: a valid random model of any kind and size;
//! - [`Counting`]: a counting global allocator for the allocation tests;
//! - [`control_config`]: a control configuration with the channels tests share;
//! - [`malformed_corpus`]: the malformed-file corpus and its expected errors.
//!
//! ```
//! use tme_testkit::FileSpec;
//!
//! // A trr model on 2 inputs: y = 0.5 + x0 - x1.
//! let mut file = FileSpec::new("trr", &[2], 1, 1);
//! file.push_f64("expert.0.bias", &[1], &[0.5])
//!     .push_f64("expert.0.factor.0", &[1, 1, 2], &[1.0, -1.0]);
//! let bytes = file.to_bytes();
//! assert_eq!(bytes, file.to_bytes());
//! ```

#![deny(missing_docs)]

mod alloc;
mod control;
mod corpus;
mod file;
mod random;
mod rng;

pub use alloc::{allocations, peak_bytes_during, Counting};
pub use control::control_config;
pub use corpus::{corpus_dir, malformed_corpus, CorpusFile};
pub use file::{f32_tensor, f64_tensor, FileSpec, Tensor};
pub use random::{model_file, random_model, random_spd, Spec};
pub use rng::Rng;
pub use safetensors::Dtype;

#[cfg(test)]
#[global_allocator]
static GLOBAL: Counting = Counting;

#[cfg(test)]
mod tests {
    #[test]
    fn the_counter_sees_allocations_and_their_peak() {
        let before = super::allocations();
        let (peak, v) = super::peak_bytes_during(|| std::hint::black_box(vec![1u8; 4096]));
        assert!(super::allocations() > before);
        assert!(peak >= 4096, "{peak}");
        drop(v);
    }
}
