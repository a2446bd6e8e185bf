//! Caps on what a model file may declare. A file is untrusted input: these bound every
//! allocation and every loop that a file can cause, so a hostile file gets a clean
//! [`FormatErrorKind::TooLarge`](crate::FormatErrorKind::TooLarge) (or a layout error)
//! instead of gigabytes of memory or minutes of work.
//!
//! The real models this crate is made for are far below the caps: the tactile model
//! (8 x 40 inputs, 6 experts, 6 outputs) folds to 320 x 42 = 13,440 weights.

/// Largest JSON header accepted, in bytes (16 MiB). The safetensors crate's own cap
/// (100 MB) is higher; a v1 header with the largest allowed model is far smaller.
pub const MAX_HEADER_BYTES: usize = 16 << 20;
/// Largest number of f64 elements over all tensors of a file (2^25, i.e. 256 MiB of data).
pub const MAX_TENSOR_ELEMENTS: usize = 1 << 25;
/// Largest file that [`Model::load`](crate::Model::load) reads: the length prefix, the
/// largest header and the largest tensor data.
pub const MAX_FILE_BYTES: u64 = 8 + MAX_HEADER_BYTES as u64 + 8 * MAX_TENSOR_ELEMENTS as u64;
/// Largest number of input modes D (the length of `input_shape`).
pub const MAX_MODES: usize = 16;
/// Largest number of inputs P (the product of `input_shape`, and so each dimension).
pub const MAX_INPUTS: usize = 1 << 24;
/// Largest number of experts (tme), or of classes (tlr).
pub const MAX_EXPERTS: usize = 256;
/// Largest number of outputs D_out.
pub const MAX_OUTPUTS: usize = 256;
/// Largest CP rank of any gate or expert.
pub const MAX_RANK: usize = 256;
/// Largest folded weight matrix, P x (number of columns), in entries (2^24: at most
/// 128 MiB of f64 weights plus 64 MiB for their f32 copy).
pub const MAX_DENSE_ENTRIES: usize = 1 << 24;
/// Largest amount of work loading may cost, in multiply-adds (2^31, about a second):
/// folding the CP factors plus the Cholesky factorizations of the covariances.
pub const MAX_LOAD_WORK: u64 = 1 << 31;
/// Relative tolerance of the covariance symmetry check: |S_ij - S_ji| must not exceed
/// this times the largest absolute entry of S.
pub const SYMMETRY_RTOL: f64 = 1e-8;
