//! Prediction: a per-sample [`Predictor`] that never allocates after construction, and
//! batch methods on [`Model`] that run one faer GEMM per chunk of rows.

use std::sync::Arc;

use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

use crate::error::{Error, Length};
use crate::finite::{all_finite, first_non_finite};
use crate::kernel::{clear_upper_vector_state, gemv_f32, gemv_f64, round_up, Kernel, LANES_F64};
use crate::model::Model;
use crate::parts::ModelKind;

/// How many threads a batch call may use.
///
/// Per-sample calls are always single-threaded. Threads need the crate feature
/// `parallel` (faer's rayon backend); without it every value runs sequentially.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
#[non_exhaustive]
pub enum Parallelism {
    /// One thread, the caller's (the default).
    #[default]
    Sequential,
    /// Up to this many threads of the global rayon pool (0: all of them).
    /// Sequential when the crate is built without the `parallel` feature.
    Threads(usize),
}

impl Parallelism {
    fn to_faer(self) -> Par {
        match self {
            Parallelism::Sequential => Par::Seq,
            #[cfg(feature = "parallel")]
            Parallelism::Threads(n) => Par::rayon(n),
            #[cfg(not(feature = "parallel"))]
            Parallelism::Threads(_) => Par::Seq,
        }
    }
}

/// Rows per GEMM in the batch methods: bounds the scratch matrix (rows x C) whatever
/// the batch size, while keeping each GEMM large enough to run at full speed.
const BATCH_ROWS: usize = 1024;

/// g = softmax(a), subtracting the maximum so that exp never overflows.
fn softmax(a: &[f64], g: &mut [f64]) {
    let max = a.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(v));
    let mut sum = 0.0;
    for (gk, &ak) in g.iter_mut().zip(a) {
        *gk = (ak - max).exp();
        sum += *gk;
    }
    let inv = 1.0 / sum;
    for gk in g.iter_mut() {
        *gk *= inv;
    }
}

/// From the C column values z (bias included): gate probabilities g (length K) and the
/// prediction y (length D_out, or K for tlr).
fn mix(model: &Model, z: &[f64], g: &mut [f64], y: &mut [f64]) {
    let k = model.n_experts();
    let d = model.n_outputs();
    match model.kind() {
        ModelKind::Tme => {
            softmax(&z[..k], g);
            y.fill(0.0);
            for (gk, mu) in g.iter().zip(z[k..].chunks_exact(d)) {
                for (yj, &m) in y.iter_mut().zip(mu) {
                    *yj += gk * m;
                }
            }
        }
        ModelKind::Trr => {
            g.fill(1.0);
            y.copy_from_slice(&z[..d]);
        }
        ModelKind::Tlr => {
            softmax(&z[..k], g);
            y.copy_from_slice(g);
        }
    }
}

/// Predicts one sample at a time, with every buffer allocated up front.
///
/// Create one per thread (it is `Send`); the [`Model`] behind it is shared through an
/// [`Arc`]. No method allocates, locks or spawns: a call costs one matrix-vector product
/// with the folded weights (P x C), a softmax over K and a K x D_out weighted sum.
///
/// Every method checks the lengths of its arguments ([`Error::Shape`]) and that the
/// sample is finite ([`Error::NonFinite`]); on any error the outputs are left untouched,
/// so they never receive NaN.
///
/// ```
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// # // trr on 2 inputs: y = 0.5 + x0 - x1
/// # let mut file = tme_testkit::FileSpec::new("trr", &[2], 1, 1);
/// # file.push_f64("expert.0.bias", &[1], &[0.5])
/// #     .push_f64("expert.0.factor.0", &[1, 1, 2], &[1.0, -1.0]);
/// # let model = tme_core::Model::from_bytes(&file.to_bytes())?;
/// use tme_core::Predictor;
/// let mut predictor = Predictor::new(model);
/// let x = vec![0.5; predictor.model().n_inputs()];
/// let mut y = vec![0.0; predictor.model().prediction_len()];
/// predictor.predict(&x, &mut y)?;
/// let bad = vec![f64::NAN; x.len()];
/// assert!(predictor.predict(&bad, &mut y).is_err());
/// assert!(y.iter().all(|v| v.is_finite()));
/// # Ok(())
/// # }
/// ```
#[derive(Debug, Clone)]
pub struct Predictor {
    model: Arc<Model>,
    kernel: Kernel,
    /// z = W^T x + bias, one value per column of the folded weights (padded).
    columns: Vec<f64>,
    /// The same from the f32 kernel.
    columns_f32: Vec<f32>,
    /// x - m in f32, for the f32 path (empty when the model has no input mean).
    centred_f32: Vec<f32>,
    gate: Vec<f64>,
    prediction: Vec<f64>,
    covariance: Vec<f64>,
}

impl Predictor {
    /// A predictor for `model` (a [`Model`] or an `Arc<Model>`), with the fastest
    /// [`Kernel`] this CPU supports.
    pub fn new(model: impl Into<Arc<Model>>) -> Predictor {
        let model = model.into();
        let dense = &model.dense;
        let n_centred = if model.input_mean().is_some() {
            model.n_inputs()
        } else {
            0
        };
        let n_cov = if model.has_predictive_covariance() {
            model.n_outputs() * model.n_outputs()
        } else {
            0
        };
        Predictor {
            kernel: Kernel::detect(),
            columns: vec![0.0; dense.stride.max(dense.stride_f32)],
            columns_f32: vec![0.0; dense.stride_f32],
            centred_f32: vec![0.0; n_centred],
            gate: vec![0.0; model.n_experts()],
            prediction: vec![0.0; model.prediction_len()],
            covariance: vec![0.0; n_cov],
            model,
        }
    }

    /// The same predictor running `kernel` instead; an [`Error::Unsupported`] if this
    /// CPU cannot run it. Meant for tests and benchmarks: the default is the fastest.
    pub fn with_kernel(mut self, kernel: Kernel) -> Result<Predictor, Error> {
        if !kernel.is_available() {
            return Err(Error::Unsupported {
                operation: "with_kernel",
                kind: self.model.kind(),
                reason: "this CPU lacks the instructions the kernel needs",
            });
        }
        self.kernel = kernel;
        Ok(self)
    }

    /// The kernel this predictor runs.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// The model behind this predictor.
    pub fn model(&self) -> &Arc<Model> {
        &self.model
    }

    fn check_x_len(&self, len: usize) -> Result<(), Error> {
        let p = self.model.n_inputs();
        if len != p {
            return Err(Error::shape("x", p, len));
        }
        Ok(())
    }

    /// The checks every predicting call starts with: the sample `x`, then `y`.
    fn check_x_y_len(&self, x_len: usize, y_len: usize) -> Result<(), Error> {
        self.check_x_len(x_len)?;
        Self::check_len("y", self.prediction.len(), y_len)
    }

    fn check_len(argument: &'static str, expected: usize, found: usize) -> Result<(), Error> {
        if expected != found {
            return Err(Error::shape(argument, expected, found));
        }
        Ok(())
    }

    /// The error for non-finite column values: a non-finite input (every input feeds
    /// every column, and inf * 0 is NaN, so a bad input always shows), else an overflow.
    fn non_finite_error<T: Copy + Into<f64>>(x: &[T], operation: &'static str) -> Error {
        match first_non_finite(x) {
            Some((index, value)) => Error::NonFinite {
                argument: "x",
                index,
                value,
            },
            None => Error::Overflow { operation },
        }
    }

    /// z[..cols] = W^T x + bias', for the first `cols` columns (all, or the gate's).
    fn columns_f64(
        &mut self,
        x: &[f64],
        cols: usize,
        operation: &'static str,
    ) -> Result<(), Error> {
        let dense = &self.model.dense;
        let padded = round_up(cols, LANES_F64).min(dense.stride);
        gemv_f64(
            self.kernel,
            dense.weights.as_slice(),
            dense.stride,
            padded,
            x,
            &mut self.columns,
        );
        for (zc, &bc) in self.columns[..cols].iter_mut().zip(&dense.centred_bias) {
            *zc += bc;
        }
        if !all_finite(&self.columns[..cols]) {
            return Err(Self::non_finite_error(x, operation));
        }
        Ok(())
    }

    /// Gate and prediction into the scratch buffers, checked finite.
    fn forward(&mut self, x: &[f64], operation: &'static str) -> Result<(), Error> {
        self.columns_f64(x, self.model.dense.n_columns, operation)?;
        mix(
            &self.model,
            &self.columns,
            &mut self.gate,
            &mut self.prediction,
        );
        if !all_finite(&self.prediction) {
            return Err(Error::Overflow { operation });
        }
        Ok(())
    }

    /// Predicts one sample: `x` is the sample flattened in C order (length P), `y`
    /// receives the prediction (length [`Model::prediction_len`]): the gated mean
    /// `sum_k g_k mu_k` for tme, the expert's mean for trr, the class probabilities for tlr.
    pub fn predict(&mut self, x: &[f64], y: &mut [f64]) -> Result<(), Error> {
        self.check_x_y_len(x.len(), y.len())?;
        self.forward(x, "predict")?;
        y.copy_from_slice(&self.prediction);
        Ok(())
    }

    /// The gate probabilities g(x) (length K): softmax of the gate logits for tme and
    /// tlr, `[1.0]` for trr. Computes only the gate's columns.
    pub fn gate(&mut self, x: &[f64], g: &mut [f64]) -> Result<(), Error> {
        self.check_x_len(x.len())?;
        Self::check_len("g", self.gate.len(), g.len())?;
        if self.model.kind() == ModelKind::Trr {
            if let Some((index, value)) = first_non_finite(x) {
                return Err(Error::NonFinite {
                    argument: "x",
                    index,
                    value,
                });
            }
            g.fill(1.0);
            return Ok(());
        }
        let k = self.model.n_experts();
        self.columns_f64(x, k, "gate")?;
        // Straight into `g`: without the mixing, the gate needs no scratch copy.
        softmax(&self.columns[..k], g);
        Ok(())
    }

    /// [`predict`](Predictor::predict) and [`gate`](Predictor::gate) from one
    /// matrix-vector product.
    pub fn predict_with_gate(
        &mut self,
        x: &[f64],
        y: &mut [f64],
        g: &mut [f64],
    ) -> Result<(), Error> {
        self.check_x_y_len(x.len(), y.len())?;
        Self::check_len("g", self.gate.len(), g.len())?;
        self.forward(x, "predict_with_gate")?;
        y.copy_from_slice(&self.prediction);
        g.copy_from_slice(&self.gate);
        Ok(())
    }

    /// The prediction `y` and the predictive covariance `cov` (D_out x D_out, row-major):
    /// `sum_k g_k (Sigma_k + mu_k mu_k^T) - y y^T`, computed as the equal and never
    /// indefinite `sum_k g_k (Sigma_k + (mu_k - y)(mu_k - y)^T)`. For trr it is Sigma.
    /// An [`Error::Unsupported`] for tlr and for a trr file without a covariance.
    pub fn predict_covariance(
        &mut self,
        x: &[f64],
        y: &mut [f64],
        cov: &mut [f64],
    ) -> Result<(), Error> {
        let model = Arc::clone(&self.model);
        if !model.has_predictive_covariance() {
            return Err(Error::Unsupported {
                operation: "predict_covariance",
                kind: model.kind(),
                reason: match model.kind() {
                    ModelKind::Tlr => "a classifier has no output covariance",
                    _ => "the model file has no expert covariance",
                },
            });
        }
        self.check_x_y_len(x.len(), y.len())?;
        Self::check_len("cov", self.covariance.len(), cov.len())?;
        self.forward(x, "predict_covariance")?;
        let d = model.n_outputs();
        let k = model.n_experts();
        let offset = if model.kind() == ModelKind::Tme { k } else { 0 };
        self.covariance.fill(0.0);
        for (e, expert) in model.experts().iter().enumerate() {
            let gk = self.gate[e];
            let sigma = expert.covariance().unwrap_or(&[]);
            let mu = &self.columns[offset + e * d..offset + (e + 1) * d];
            for i in 0..d {
                let di = mu[i] - self.prediction[i];
                let row = &mut self.covariance[i * d..(i + 1) * d];
                for j in 0..d {
                    let dj = mu[j] - self.prediction[j];
                    row[j] += gk * (sigma[i * d + j] + di * dj);
                }
            }
        }
        if !all_finite(&self.covariance) {
            return Err(Error::Overflow {
                operation: "predict_covariance",
            });
        }
        y.copy_from_slice(&self.prediction);
        cov.copy_from_slice(&self.covariance);
        Ok(())
    }

    /// [`predict`](Predictor::predict) in single precision: f32 weights and products,
    /// half the weight bytes to stream (about 1.5x faster on the tactile-sized model). The sample is centred in f64 before rounding to f32, and the
    /// softmax and mixing run in f64, so results stay within about 1e-5 relative of the
    /// f64 path (cancellation in an output can lose more, relative to that output).
    pub fn predict_f32(&mut self, x: &[f32], y: &mut [f32]) -> Result<(), Error> {
        self.check_x_y_len(x.len(), y.len())?;
        let model = &self.model;
        let dense = &model.dense;
        let xin: &[f32] = match model.input_mean() {
            Some(m) => {
                for ((c, &xp), &mp) in self.centred_f32.iter_mut().zip(x).zip(m) {
                    *c = (xp as f64 - mp) as f32;
                }
                &self.centred_f32
            }
            None => x,
        };
        gemv_f32(
            self.kernel,
            dense.weights_f32.as_slice(),
            dense.stride_f32,
            dense.stride_f32,
            xin,
            &mut self.columns_f32,
        );
        let c = dense.n_columns;
        for ((zc, &z32), &bc) in self.columns[..c]
            .iter_mut()
            .zip(&self.columns_f32)
            .zip(&dense.file_bias)
        {
            *zc = z32 as f64 + bc;
        }
        if !all_finite(&self.columns[..c]) {
            return Err(Self::non_finite_error(x, "predict_f32"));
        }
        mix(model, &self.columns, &mut self.gate, &mut self.prediction);
        let fits = self
            .prediction
            .iter()
            .all(|&v| v.is_finite() && v.abs() <= f32::MAX as f64);
        if !fits {
            return Err(Error::Overflow {
                operation: "predict_f32",
            });
        }
        for (o, &v) in y.iter_mut().zip(&self.prediction) {
            *o = v as f32;
        }
        Ok(())
    }
}

/// What a batch call writes per row.
#[derive(Clone, Copy, PartialEq, Eq)]
enum BatchOutput {
    /// [`Model::predict_batch`]: the predictions.
    Prediction,
    /// [`Model::gate_batch`]: the gate probabilities.
    Gate,
    /// [`Model::predict_proba_batch`]: the class probabilities (a tlr gate's).
    Proba,
}

impl BatchOutput {
    /// The method, as errors name it.
    fn operation(self) -> &'static str {
        match self {
            BatchOutput::Prediction => "predict_batch",
            BatchOutput::Gate => "gate_batch",
            BatchOutput::Proba => "predict_proba_batch",
        }
    }

    /// Whether the rows are the gate's softmax (of the first K columns only).
    fn is_gate(self) -> bool {
        self != BatchOutput::Prediction
    }
}

impl Model {
    /// Predicts `n` samples at once: `xs` holds them row-major (n x P, each flattened in
    /// C order), `ys` receives n x [`prediction_len`](Model::prediction_len) values.
    ///
    /// The column values of a chunk of rows come from one GEMM (faer), then each row gets
    /// its softmax and mixing. As in the per-sample path, a NaN or infinite input shows
    /// in every column value of its row (every input feeds every column), so `xs` is
    /// read once, by the GEMM, with no separate scan. On an error ([`Error::NonFinite`],
    /// reported with the flat index into `xs`, or [`Error::Overflow`]) the rows before
    /// the failing one hold their results and the rows from it on are left untouched.
    pub fn predict_batch(&self, xs: &[f64], ys: &mut [f64], par: Parallelism) -> Result<(), Error> {
        self.batch(xs, ys, "ys", par, BatchOutput::Prediction)
    }

    /// Gate probabilities of `n` samples: `gs` receives n x K values (all 1 for trr).
    pub fn gate_batch(&self, xs: &[f64], gs: &mut [f64], par: Parallelism) -> Result<(), Error> {
        self.batch(xs, gs, "gs", par, BatchOutput::Gate)
    }

    /// Class probabilities of `n` samples for a tlr classifier (n x K values); an
    /// [`Error::Unsupported`] for the regression models (use
    /// [`gate_batch`](Model::gate_batch) for a tme gate).
    pub fn predict_proba_batch(
        &self,
        xs: &[f64],
        probs: &mut [f64],
        par: Parallelism,
    ) -> Result<(), Error> {
        if self.kind() != ModelKind::Tlr {
            return Err(Error::Unsupported {
                operation: "predict_proba_batch",
                kind: self.kind(),
                reason: "only a tlr classifier predicts class probabilities (gate_batch gives a tme gate's)",
            });
        }
        self.batch(xs, probs, "probs", par, BatchOutput::Proba)
    }

    fn batch(
        &self,
        xs: &[f64],
        out: &mut [f64],
        out_name: &'static str,
        par: Parallelism,
        what: BatchOutput,
    ) -> Result<(), Error> {
        let p = self.n_inputs();
        if !xs.len().is_multiple_of(p) {
            return Err(Error::Shape {
                argument: "xs",
                expected: Length::MultipleOf(p),
                found: xs.len(),
            });
        }
        let n = xs.len() / p;
        let row_len = if what.is_gate() {
            self.n_experts()
        } else {
            self.prediction_len()
        };
        match n.checked_mul(row_len) {
            Some(expected) if expected == out.len() => {}
            _ => {
                return Err(Error::Shape {
                    argument: out_name,
                    expected: Length::Exactly(n.saturating_mul(row_len)),
                    found: out.len(),
                })
            }
        }
        if n == 0 {
            return Ok(());
        }
        let operation = what.operation();
        if what.is_gate() && self.kind() == ModelKind::Trr {
            // no product to carry a bad input into: scan for it
            if let Some((index, value)) = first_non_finite(xs) {
                return Err(Error::NonFinite {
                    argument: "xs",
                    index,
                    value,
                });
            }
            out.fill(1.0);
            return Ok(());
        }
        // A row whose column values are not finite: a bad input, else an overflow.
        let row_error = |row: usize| -> Error {
            let x_row = &xs[row * p..(row + 1) * p];
            match first_non_finite(x_row) {
                Some((i, value)) => Error::NonFinite {
                    argument: "xs",
                    index: row * p + i,
                    value,
                },
                None => Error::Overflow { operation },
            }
        };

        let dense = &self.dense;
        let cols = if what.is_gate() {
            self.n_experts()
        } else {
            dense.n_columns
        };
        let w = MatRef::from_row_major_slice_with_stride(
            dense.weights.as_slice(),
            p,
            cols,
            dense.stride,
        );
        let chunk = n.min(BATCH_ROWS);
        let mut z = vec![0.0; chunk * cols];
        let mut g = vec![0.0; self.n_experts()];
        let mut y = vec![0.0; self.prediction_len()];
        for (c, (x_rows, out_rows)) in xs
            .chunks(chunk * p)
            .zip(out.chunks_mut(chunk * row_len))
            .enumerate()
        {
            let m = x_rows.len() / p;
            let z = &mut z[..m * cols];
            let lhs = MatRef::from_row_major_slice(x_rows, m, p);
            let dst = MatMut::from_row_major_slice_mut(z, m, cols);
            matmul(dst, Accum::Replace, lhs, w, 1.0, par.to_faer());
            clear_upper_vector_state();
            for (r, (z_row, o)) in z
                .chunks_exact_mut(cols)
                .zip(out_rows.chunks_exact_mut(row_len))
                .enumerate()
            {
                for (zc, &bc) in z_row.iter_mut().zip(&dense.centred_bias) {
                    *zc += bc;
                }
                if !all_finite(z_row) {
                    return Err(row_error(c * chunk + r));
                }
                if what.is_gate() {
                    softmax(z_row, o);
                } else {
                    mix(self, z_row, &mut g, &mut y);
                    if !all_finite(&y) {
                        return Err(Error::Overflow { operation });
                    }
                    o.copy_from_slice(&y);
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn softmax_is_stable_and_normalised() {
        let mut g = [0.0; 3];
        softmax(&[1000.0, 1000.0, -1000.0], &mut g);
        assert!((g[0] - 0.5).abs() < 1e-15 && (g[1] - 0.5).abs() < 1e-15);
        assert_eq!(g[2], 0.0);
        softmax(&[0.0, 2.0_f64.ln(), 0.0], &mut g);
        assert!((g[1] - 0.5).abs() < 1e-15);
        assert!((g.iter().sum::<f64>() - 1.0).abs() < 1e-15);
    }
}
