//! The validated model: kind, input shape, K, D_out, the CP factors as read from the file,
//! and the dense weights folded from them at load time (one matrix for gate and experts, f64 and f32).

use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

use crate::error::Error;
use crate::format::{self, ModelFile};
use crate::kernel::{round_up, AlignedBuf, LANES_F32, LANES_F64};
use crate::parts::{CpFactors, Expert, Gate, ModelKind, Novelty};

/// The folded form used for prediction: one weight matrix W (P x C) for gate and
/// experts, gate columns first (K), then expert k's output j at K + k*D_out + j.
#[derive(Clone)]
pub(crate) struct Dense {
    /// C, the number of columns.
    pub n_columns: usize,
    /// Row length of `weights`: C rounded up to a 256-bit vector of f64.
    pub stride: usize,
    /// W, row-major, P rows of `stride` values, the padding columns zero.
    pub weights: AlignedBuf<f64>,
    /// bias - W^T m (m the input centering), length C: the f64 paths read x as it is.
    pub centred_bias: Vec<f64>,
    /// Row length of `weights_f32`.
    pub stride_f32: usize,
    /// W rounded to f32, P rows of `stride_f32` values.
    pub weights_f32: AlignedBuf<f32>,
    /// The bias as in the file, length C: the f32 path centres x itself, in f64.
    pub file_bias: Vec<f64>,
}

/// A validated tme, trr or tlr model with its weights folded for prediction.
///
/// Cheap to share: wrap it in an [`Arc`](std::sync::Arc) and give each thread its own
/// [`Predictor`](crate::Predictor). `Model` is `Send + Sync` and immutable.
#[derive(Clone)]
pub struct Model {
    kind: ModelKind,
    input_shape: Vec<usize>,
    n_inputs: usize,
    n_experts: usize,
    n_outputs: usize,
    input_mean: Option<Vec<f64>>,
    gate: Option<Gate>,
    experts: Vec<Expert>,
    novelty: Option<Novelty>,
    metadata: BTreeMap<String, String>,
    pub(crate) dense: Dense,
}

impl fmt::Debug for Model {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Model")
            .field("kind", &self.kind)
            .field("input_shape", &self.input_shape)
            .field("n_experts", &self.n_experts)
            .field("n_outputs", &self.n_outputs)
            .field("gate_rank", &self.gate_rank())
            .field("expert_ranks", &self.expert_ranks())
            .field("centered", &self.input_mean.is_some())
            .finish_non_exhaustive()
    }
}

impl Model {
    /// Parses, validates and folds a model file held in memory.
    ///
    /// Every defect is an [`Error::Format`] naming the tensor or metadata key; no input
    /// makes this panic or allocate more than the [`limits`](crate::limits) allow.
    pub fn from_bytes(bytes: &[u8]) -> Result<Model, Error> {
        Ok(Model::from_file(format::parse(bytes)?))
    }

    /// Reads a model file from disk and loads it as [`Model::from_bytes`] does.
    ///
    /// A file that cannot be read is an [`Error::Io`] keeping the
    /// [`std::io::ErrorKind`] (e.g. `NotFound`); a path that is not a regular file (a
    /// directory, FIFO or device) is an [`Error::NotAFile`], refused before anything is
    /// read; a file larger than [`MAX_FILE_BYTES`](crate::limits::MAX_FILE_BYTES) is
    /// refused by its size, before it is read.
    pub fn load(path: impl AsRef<Path>) -> Result<Model, Error> {
        Model::from_bytes(&format::read_file(path.as_ref())?)
    }

    /// Folds a validated [`ModelFile`] for prediction.
    pub fn from_file(file: ModelFile) -> Model {
        let dense = fold(&file);
        Model {
            kind: file.kind,
            input_shape: file.input_shape,
            n_inputs: file.n_inputs,
            n_experts: file.n_experts,
            n_outputs: file.n_outputs,
            input_mean: file.input_mean,
            gate: file.gate,
            experts: file.experts,
            novelty: file.novelty,
            metadata: file.metadata,
            dense,
        }
    }

    /// The kind of model (tme, trr or tlr).
    pub fn kind(&self) -> ModelKind {
        self.kind
    }

    /// The shape of one input sample (I_0, ..., I_{D-1}).
    pub fn input_shape(&self) -> &[usize] {
        &self.input_shape
    }

    /// P, the number of inputs of one flattened sample (product of the input shape).
    pub fn n_inputs(&self) -> usize {
        self.n_inputs
    }

    /// K: the number of experts (tme; 1 for trr) or of classes (tlr).
    pub fn n_experts(&self) -> usize {
        self.n_experts
    }

    /// D_out, the number of regression outputs (0 for tlr).
    pub fn n_outputs(&self) -> usize {
        self.n_outputs
    }

    /// Length of one prediction: D_out for tme and trr, K (class probabilities) for tlr.
    pub fn prediction_len(&self) -> usize {
        match self.kind {
            ModelKind::Tlr => self.n_experts,
            _ => self.n_outputs,
        }
    }

    /// The novelty score of the inputs, if the file keeps one (docs/format.md).
    pub fn novelty(&self) -> Option<&Novelty> {
        self.novelty.as_ref()
    }

    /// The input centering m (flattened, length P), if the file has `input.mean`.
    pub fn input_mean(&self) -> Option<&[f64]> {
        self.input_mean.as_deref()
    }

    /// The gate (tme) or classifier (tlr); `None` for trr.
    pub fn gate(&self) -> Option<&Gate> {
        self.gate.as_ref()
    }

    /// Every metadata entry of the file it was loaded from (see [`ModelFile::metadata`]).
    pub fn metadata(&self) -> &BTreeMap<String, String> {
        &self.metadata
    }

    /// The experts (K for tme, 1 for trr, none for tlr).
    pub fn experts(&self) -> &[Expert] {
        &self.experts
    }

    /// The gate rank R_g; `None` for trr.
    pub fn gate_rank(&self) -> Option<usize> {
        self.gate.as_ref().map(Gate::rank)
    }

    /// The rank R_k of each expert.
    pub fn expert_ranks(&self) -> Vec<usize> {
        self.experts.iter().map(Expert::rank).collect()
    }

    /// The noise covariance of expert `k` (D_out x D_out, row-major), if present.
    pub fn covariance(&self, k: usize) -> Option<&[f64]> {
        self.experts.get(k)?.covariance()
    }

    /// Whether [`Predictor::predict_covariance`](crate::Predictor::predict_covariance)
    /// works for this model: always for tme, for trr when the file has a covariance.
    pub fn has_predictive_covariance(&self) -> bool {
        match self.kind {
            ModelKind::Tlr => false,
            _ => self.experts.iter().all(|e| e.covariance().is_some()),
        }
    }

    /// Number of columns C of the folded weight matrix (K + K*D_out for tme, D_out for
    /// trr, K for tlr).
    pub fn n_columns(&self) -> usize {
        self.dense.n_columns
    }
}

/// Writes the dense form of tensor `t` of `factors` into `dense` (length P, C order):
/// vec(sum_r a_r^(0) o ... o a_r^(D-1)) = sum_r kron(a_r^(0), ..., a_r^(D-1)).
///
/// Seen as a matrix of shape (P / I_last, I_last), the tensor is K F^T: K (P / I_last x
/// R) holds the Khatri-Rao products of the first D - 1 modes' vectors, one column per
/// rank-one term, F (I_last x R) the last mode's. So folding is a GEMM, instead of R
/// passes over P entries. K is built and multiplied a block of rows at a time, so that
/// `scratch` never holds more than about P values: a whole K would be R P / I_last
/// values, gigabytes for a small hostile file with a trailing mode of 1.
fn fold_tensor(factors: &CpFactors, t: usize, dense: &mut [f64], scratch: &mut Vec<f64>) {
    let rank = factors.rank();
    let shape = factors.input_shape();
    let (last_mode, last) = (shape.len() - 1, shape[shape.len() - 1]);
    let rows = dense.len() / last;
    // The (rank x I_d) block of tensor t in factor d, as stored.
    let block = |d: usize| {
        let dim = shape[d];
        factors
            .factor(d)
            .and_then(|f| f.get(t * rank * dim..(t + 1) * rank * dim))
            .unwrap_or(&[])
    };
    let f = block(last_mode);
    let rhs = MatRef::from_row_major_slice(f, rank, last);
    let block_rows = (dense.len() / rank).clamp(1, rows);
    scratch.clear();
    scratch.resize(block_rows * rank, 0.0);
    let mut digits = [0usize; crate::limits::MAX_MODES];
    let mut start = 0;
    while start < rows {
        let n = block_rows.min(rows - start);
        for (i, row) in scratch[..n * rank].chunks_exact_mut(rank).enumerate() {
            // The multi-index of K's row start + i over the first D - 1 modes (C order).
            let mut rest = start + i;
            for d in (0..last_mode).rev() {
                digits[d] = rest % shape[d];
                rest /= shape[d];
            }
            row.fill(1.0);
            for (d, &j) in digits[..last_mode].iter().enumerate() {
                let (factor, dim) = (block(d), shape[d]);
                for (r, k) in row.iter_mut().enumerate() {
                    *k *= factor.get(r * dim + j).copied().unwrap_or(0.0);
                }
            }
        }
        let lhs = MatRef::from_row_major_slice(&scratch[..n * rank], n, rank);
        let dst =
            MatMut::from_row_major_slice_mut(&mut dense[start * last..(start + n) * last], n, last);
        // Loading runs once, before any real-time work: one thread, as everywhere in the core.
        matmul(dst, Accum::Replace, lhs, rhs, 1.0, Par::Seq);
        start += n;
    }
}

/// Folds all CP tensors into the dense matrix, and the centering into the bias.
/// Sizes were bounded by the format checks (P * C <= MAX_DENSE_ENTRIES).
fn fold(parsed: &ModelFile) -> Dense {
    let p = parsed.n_inputs;
    let k = parsed.n_experts;
    let n_out = parsed.n_outputs;
    let n_columns = parsed.kind.folded_columns(k, n_out);
    let stride = round_up(n_columns, LANES_F64);
    let stride_f32 = round_up(n_columns, LANES_F32);
    let mut weights = AlignedBuf::<f64>::zeroed(p * stride);
    let mut file_bias = vec![0.0; n_columns];
    let (mut dense, mut scratch) = (vec![0.0; p], Vec::new());
    let w = weights.as_mut_slice();
    let mut col = 0;
    let mut put = |factors: &CpFactors, t: usize, col: usize, w: &mut [f64]| {
        fold_tensor(factors, t, &mut dense, &mut scratch);
        for (row, &v) in w.chunks_exact_mut(stride).zip(&dense) {
            row[col] = v;
        }
    };
    if let Some(gate) = &parsed.gate {
        for t in 0..k {
            put(gate.factors(), t, col, w);
            file_bias[col] = gate.bias()[t];
            col += 1;
        }
    }
    for expert in &parsed.experts {
        for j in 0..n_out {
            put(expert.factors(), j, col, w);
            file_bias[col] = expert.bias()[j];
            col += 1;
        }
    }
    debug_assert_eq!(col, n_columns);

    let mut centred_bias = file_bias.clone();
    if let Some(m) = &parsed.input_mean {
        for (row, &mp) in w.chunks_exact(stride).zip(m) {
            for (bc, &wc) in centred_bias.iter_mut().zip(row) {
                *bc -= wc * mp;
            }
        }
    }

    let mut weights_f32 = AlignedBuf::<f32>::zeroed(p * stride_f32);
    for (r32, r64) in weights_f32
        .as_mut_slice()
        .chunks_exact_mut(stride_f32)
        .zip(w.chunks_exact(stride))
    {
        for (a32, &a64) in r32.iter_mut().zip(&r64[..n_columns]) {
            *a32 = a64 as f32;
        }
    }

    Dense {
        n_columns,
        stride,
        weights,
        centred_bias,
        stride_f32,
        weights_f32,
        file_bias,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fold_tensor_is_the_c_order_kronecker_sum() {
        // One tensor, rank 2, shape [2, 3].
        let f0 = vec![1.0, 2.0, /* r=1 */ -1.0, 0.5];
        let f1 = vec![1.0, 10.0, 100.0, /* r=1 */ 3.0, 0.0, -2.0];
        let cp = CpFactors::new(1, 2, vec![2, 3], vec![f0, f1]);
        let mut w = vec![f64::NAN; 6];
        fold_tensor(&cp, 0, &mut w, &mut Vec::new());
        // W[i, j] = 1*[1,10,100][j] * [1,2][i] + [-1,0.5][i] * [3,0,-2][j]
        let expected = [1.0 - 3.0, 10.0, 100.0 + 2.0, 2.0 + 1.5, 20.0, 200.0 - 1.0];
        assert_eq!(w, expected);
    }

    #[test]
    fn fold_tensor_in_several_row_blocks_equals_the_kronecker_sum() {
        // Shape [4, 3, 1], rank 3: P = 12, so K (12 x 3) is built in blocks of 4 rows.
        let shape = vec![4, 3, 1];
        let f: Vec<Vec<f64>> = shape
            .iter()
            .enumerate()
            .map(|(d, &dim)| (0..3 * dim).map(|i| (i as f64) * 0.5 - d as f64).collect())
            .collect();
        let cp = CpFactors::new(1, 3, shape.clone(), f.clone());
        let mut w = vec![f64::NAN; 12];
        fold_tensor(&cp, 0, &mut w, &mut Vec::new());
        for (p, &got) in w.iter().enumerate() {
            let (i, j) = (p / 3, p % 3);
            let expected: f64 = (0..3)
                .map(|r| f[0][r * 4 + i] * f[1][r * 3 + j] * f[2][r])
                .sum();
            assert!(
                (got - expected).abs() <= 1e-12 * expected.abs().max(1.0),
                "{p}"
            );
        }
    }
}
