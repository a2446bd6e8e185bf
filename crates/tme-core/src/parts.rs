//! The parts of a model as a file holds them: its kind, the gate, the experts and their
//! CP factors. A leaf module: the reader builds these, the model folds them, errors name
//! the kind.

use std::fmt;

/// The three kinds of model a file can hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ModelKind {
    /// Tensor-variate mixture of experts: a gate over K tensor ridge regression experts.
    Tme,
    /// Tensor ridge regression: one expert, no gate (the K = 1 case of tme).
    Trr,
    /// Tensor logistic regression: the gate alone, a K-class classifier.
    Tlr,
}

impl ModelKind {
    /// The name used in the file's `model` metadata (`"tme"`, `"trr"`, `"tlr"`).
    pub fn as_str(self) -> &'static str {
        match self {
            ModelKind::Tme => "tme",
            ModelKind::Trr => "trr",
            ModelKind::Tlr => "tlr",
        }
    }

    /// The number of columns C of the folded weight matrix: gate columns first (K),
    /// then the experts' (K * D_out). The caps keep this far from overflowing (K,
    /// D_out <= 256).
    pub(crate) fn folded_columns(self, n_experts: usize, n_outputs: usize) -> usize {
        match self {
            ModelKind::Tme => n_experts + n_experts * n_outputs,
            ModelKind::Trr => n_outputs,
            ModelKind::Tlr => n_experts,
        }
    }
}

impl fmt::Display for ModelKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A group of CP tensors sharing one rank: the K gate tensors, or the D_out weight
/// tensors of one expert. Tensor `t` is sum_r a_r^(0) o a_r^(1) o ... o a_r^(D-1), with
/// a_r^(d) = `vector(d, t, r)`.
#[derive(Debug, Clone, PartialEq)]
pub struct CpFactors {
    n_tensors: usize,
    rank: usize,
    input_shape: Vec<usize>,
    /// factors[d] has shape (n_tensors, rank, input_shape[d]), C order.
    factors: Vec<Vec<f64>>,
}

impl CpFactors {
    pub(crate) fn new(
        n_tensors: usize,
        rank: usize,
        input_shape: Vec<usize>,
        factors: Vec<Vec<f64>>,
    ) -> CpFactors {
        CpFactors {
            n_tensors,
            rank,
            input_shape,
            factors,
        }
    }

    /// Number of tensors in the group (K for the gate, D_out for an expert).
    pub fn n_tensors(&self) -> usize {
        self.n_tensors
    }

    /// The CP rank R shared by every tensor and mode of the group.
    pub fn rank(&self) -> usize {
        self.rank
    }

    /// Number of modes D.
    pub fn n_modes(&self) -> usize {
        self.input_shape.len()
    }

    /// The input shape (I_0, ..., I_{D-1}).
    pub fn input_shape(&self) -> &[usize] {
        &self.input_shape
    }

    /// Factor tensor `d` as stored in the file: shape (n_tensors, rank, I_d), C order.
    /// `None` if `d >= n_modes()`.
    pub fn factor(&self, d: usize) -> Option<&[f64]> {
        self.factors.get(d).map(Vec::as_slice)
    }

    /// The mode-`d` vector of rank-one term `r` of tensor `t` (length I_d), or `None`
    /// if an index is out of range.
    pub fn vector(&self, d: usize, t: usize, r: usize) -> Option<&[f64]> {
        if t >= self.n_tensors || r >= self.rank {
            return None;
        }
        let dim = *self.input_shape.get(d)?;
        let start = (t * self.rank + r) * dim;
        self.factors.get(d)?.get(start..start + dim)
    }
}

/// The accessors [`Gate`] and [`Expert`] share: both are `bias + <CP tensor, x - m>`
/// maps over `bias` and `factors` fields; each passes its own docs.
macro_rules! bias_and_factors {
    ($bias:literal, $factors:literal, $rank:literal) => {
        #[doc = $bias]
        pub fn bias(&self) -> &[f64] {
            &self.bias
        }

        #[doc = $factors]
        pub fn factors(&self) -> &CpFactors {
            &self.factors
        }

        #[doc = $rank]
        pub fn rank(&self) -> usize {
            self.factors.rank()
        }
    };
}

/// The gate (tme) or the classifier (tlr): logits `a_k = bias_k + <V_k, x - m>`.
#[derive(Debug, Clone, PartialEq)]
pub struct Gate {
    bias: Vec<f64>,
    factors: CpFactors,
}

impl Gate {
    pub(crate) fn new(bias: Vec<f64>, factors: CpFactors) -> Gate {
        Gate { bias, factors }
    }

    bias_and_factors!(
        "The K biases.",
        "The K CP tensors V_k.",
        "The gate rank R_g."
    );
}

/// One expert: means `mu_j = bias_j + <W_j, x - m>` and an optional noise covariance.
#[derive(Debug, Clone, PartialEq)]
pub struct Expert {
    bias: Vec<f64>,
    factors: CpFactors,
    covariance: Option<Vec<f64>>,
}

impl Expert {
    pub(crate) fn new(bias: Vec<f64>, factors: CpFactors, covariance: Option<Vec<f64>>) -> Expert {
        Expert {
            bias,
            factors,
            covariance,
        }
    }

    bias_and_factors!(
        "The D_out biases.",
        "The D_out CP tensors W_j.",
        "The expert's rank R_k."
    );

    /// The noise covariance Sigma_k (D_out x D_out, row-major), exactly symmetric and
    /// positive definite; required for tme, optional for trr.
    pub fn covariance(&self) -> Option<&[f64]> {
        self.covariance.as_deref()
    }
}

/// A short recording made when the model was trained, kept for recalibration after
/// the sensor moves (docs/adaptation.md): the rest frame and, per output, the change
/// of the frame per unit of that output. Prediction does not use it.
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    rest: Vec<f64>,
    patterns: Vec<f64>,
}

impl Reference {
    pub(crate) fn new(rest: Vec<f64>, patterns: Vec<f64>) -> Reference {
        Reference { rest, patterns }
    }

    /// The rest frame, flattened (length P).
    pub fn rest(&self) -> &[f64] {
        &self.rest
    }

    /// The patterns, (D_out, P) row-major.
    pub fn patterns(&self) -> &[f64] {
        &self.patterns
    }
}

/// A low-rank Gaussian of the model's training inputs, for an input-novelty score
/// (docs/format.md, "Novelty score"): `q` orthonormal directions `u_i` of the centred
/// inputs with their variances `lambda_i`, the variance `sigma2` left in every other
/// direction, and the score's quantile on the training inputs. Prediction does not use
/// it; the controller may (docs/control.md).
#[derive(Debug, Clone, PartialEq)]
pub struct Novelty {
    basis: Vec<f64>,
    variance: Vec<f64>,
    residual: f64,
    threshold: f64,
}

impl Novelty {
    pub(crate) fn new(
        basis: Vec<f64>,
        variance: Vec<f64>,
        residual: f64,
        threshold: f64,
    ) -> Novelty {
        Novelty {
            basis,
            variance,
            residual,
            threshold,
        }
    }

    /// The number q of directions.
    pub fn n_components(&self) -> usize {
        self.variance.len()
    }

    /// The directions, (q, P) row-major.
    pub fn basis(&self) -> &[f64] {
        &self.basis
    }

    /// Their variances lambda_i (q values, > 0).
    pub fn variance(&self) -> &[f64] {
        &self.variance
    }

    /// The variance sigma2 in every other direction (> 0).
    pub fn residual(&self) -> f64 {
        self.residual
    }

    /// The score's quantile on the training inputs (> 0): a score above it is novel.
    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// The score of one input `x` (length P), centred on `mean` (zeros if `None`):
    /// `sum_i (u_i . z)^2 / lambda_i + (|z|^2 - sum_i (u_i . z)^2) / sigma2`, z = x - m,
    /// the squared Mahalanobis distance under the low-rank Gaussian. O(q P), no
    /// allocation; the lengths are the caller's to match (shorter ones are cut).
    pub fn score(&self, x: &[f64], mean: Option<&[f64]>) -> f64 {
        // one monomorphised loop per case: no branch on `mean` inside it
        match mean {
            Some(m) => self.score_of(x.len(), |j| x[j] - m[j]),
            None => self.score_of(x.len(), |j| x[j]),
        }
    }

    fn score_of(&self, p: usize, z: impl Fn(usize) -> f64) -> f64 {
        let norm2 = sum4(p, |j| {
            let v = z(j);
            v * v
        });
        let mut explained = 0.0;
        let mut score = 0.0;
        for (u, &lambda) in self.basis.chunks_exact(p.max(1)).zip(&self.variance) {
            let dot = sum4(p, |j| u[j] * z(j));
            explained += dot * dot;
            score += dot * dot / lambda;
        }
        // rounding can take the remainder a little below zero
        score + (norm2 - explained).max(0.0) / self.residual
    }
}

/// `sum_j f(j)` over j < n, in four running sums: a single sum waits on each
/// addition's latency, four keep the adder busy (about 3x faster for n = 320).
fn sum4(n: usize, f: impl Fn(usize) -> f64) -> f64 {
    let mut acc = [0.0f64; 4];
    let full = n - n % 4;
    for j in (0..full).step_by(4) {
        for (k, a) in acc.iter_mut().enumerate() {
            *a += f(j + k);
        }
    }
    for j in full..n {
        acc[0] += f(j);
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_indexing_checks_bounds() {
        let cp = CpFactors::new(2, 1, vec![3], vec![vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]]);
        assert_eq!(cp.vector(0, 1, 0), Some(&[4.0, 5.0, 6.0][..]));
        assert_eq!(cp.vector(0, 2, 0), None);
        assert_eq!(cp.vector(0, 0, 1), None);
        assert_eq!(cp.vector(1, 0, 0), None);
        assert_eq!(cp.factor(0).map(<[f64]>::len), Some(6));
    }

    #[test]
    fn kind_names_round_trip() {
        for k in [ModelKind::Tme, ModelKind::Trr, ModelKind::Tlr] {
            assert_eq!(k.to_string(), k.as_str());
        }
    }

    #[test]
    fn folded_columns_put_the_gate_first() {
        assert_eq!(ModelKind::Tme.folded_columns(6, 6), 42);
        assert_eq!(ModelKind::Trr.folded_columns(1, 4), 4);
        assert_eq!(ModelKind::Tlr.folded_columns(3, 0), 3);
    }
}
