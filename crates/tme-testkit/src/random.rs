//! Random valid models of any kind and size, and random covariances.

use crate::file::FileSpec;
use crate::rng::Rng;

/// A random symmetric positive definite `n x n` matrix (row-major):
/// `A A^T / n + shift * I` with the entries of A uniform in [-1, 1).
pub fn random_spd(rng: &mut Rng, n: usize, shift: f64) -> Vec<f64> {
    let a = rng.vec(n * n);
    let mut s = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            let dot: f64 = (0..n).map(|t| a[i * n + t] * a[j * n + t]).sum();
            s[i * n + j] = dot / n as f64 + if i == j { shift } else { 0.0 };
        }
    }
    s
}

/// What model [`model_file`] writes.
#[derive(Clone, Debug)]
pub struct Spec {
    /// `"tme"`, `"trr"` or `"tlr"`.
    pub kind: &'static str,
    /// The shape of one sample.
    pub input_shape: Vec<usize>,
    /// Experts (tme) or classes (tlr); ignored (1) for trr.
    pub n_experts: usize,
    /// Outputs; ignored (0) for tlr.
    pub n_outputs: usize,
    /// The gate's rank (tme, tlr).
    pub gate_rank: usize,
    /// One rank per expert (tme), one for trr.
    pub expert_ranks: Vec<usize>,
    /// Whether to write `input.mean`.
    pub mean: bool,
    /// For trr only: whether to write the optional covariance.
    pub trr_covariance: bool,
    /// What [`random_spd`] adds to the diagonal of each covariance.
    pub covariance_shift: f64,
    /// The seed of [`model_file`]'s random numbers.
    pub seed: u64,
}

impl Spec {
    /// The tme model many tests use: input 2 x 3, K = 2, D_out = 2, gate rank 2, expert
    /// ranks 1 and 2, centred.
    pub fn small_tme() -> Spec {
        Spec {
            kind: "tme",
            input_shape: vec![2, 3],
            n_experts: 2,
            n_outputs: 2,
            gate_rank: 2,
            expert_ranks: vec![1, 2],
            mean: true,
            trr_covariance: false,
            covariance_shift: 0.5,
            seed: 7,
        }
    }

    /// K as written in the file: 1 for trr.
    pub fn k(&self) -> usize {
        if self.kind == "trr" {
            1
        } else {
            self.n_experts
        }
    }

    /// D_out as written in the file: 0 for tlr.
    pub fn d_out(&self) -> usize {
        if self.kind == "tlr" {
            0
        } else {
            self.n_outputs
        }
    }

    /// P, the number of inputs.
    pub fn n_inputs(&self) -> usize {
        self.input_shape.iter().product()
    }
}

/// A valid model file for `spec`, every value drawn from `Rng::new(spec.seed)`.
pub fn model_file(spec: &Spec) -> FileSpec {
    random_model(spec, &mut Rng::new(spec.seed))
}

/// A valid model file for `spec` (its seed unused), every value drawn from `rng` in the
/// order of the file: `input.mean`, the gate's bias and factors, then for each expert
/// its bias, factors and covariance. Factors and biases are uniform in [-1, 1).
///
/// Besides the required metadata it has `producer` and `params`, and for tlr
/// `classes`, as the Python writer's files have.
pub fn random_model(spec: &Spec, rng: &mut Rng) -> FileSpec {
    let k = spec.k();
    let d_out = spec.d_out();
    let shape = &spec.input_shape;
    let mut f = FileSpec::new(spec.kind, shape, k, d_out);
    f.set_meta("producer", "tme tests")
        .set_meta("params", "{\"lambda\": 0.1}");
    if spec.kind == "tlr" {
        let labels: Vec<String> = (0..k).map(|c| format!("\"class {c}\"")).collect();
        f.set_meta("classes", &format!("[{}]", labels.join(", ")));
    }
    if spec.mean {
        f.push_f64("input.mean", shape, &rng.vec(spec.n_inputs()));
    }
    if spec.kind != "trr" {
        let rank = spec.gate_rank;
        f.push_f64("gate.bias", &[k], &rng.vec(k));
        for (d, &dim) in shape.iter().enumerate() {
            let values = rng.vec(k * rank * dim);
            f.push_f64(&format!("gate.factor.{d}"), &[k, rank, dim], &values);
        }
    }
    if spec.kind != "tlr" {
        for (e, &rank) in spec.expert_ranks[..k].iter().enumerate() {
            f.push_f64(&format!("expert.{e}.bias"), &[d_out], &rng.vec(d_out));
            for (d, &dim) in shape.iter().enumerate() {
                let values = rng.vec(d_out * rank * dim);
                f.push_f64(
                    &format!("expert.{e}.factor.{d}"),
                    &[d_out, rank, dim],
                    &values,
                );
            }
            if spec.kind == "tme" || spec.trr_covariance {
                let s = random_spd(rng, d_out, spec.covariance_shift);
                f.push_f64(&format!("expert.{e}.covariance"), &[d_out, d_out], &s);
            }
        }
    }
    f
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn covariances_are_symmetric_with_a_shifted_diagonal() {
        let s = random_spd(&mut Rng::new(1), 3, 0.25);
        for i in 0..3 {
            assert!(s[i * 3 + i] >= 0.25);
            for j in 0..3 {
                assert_eq!(s[i * 3 + j], s[j * 3 + i]);
            }
        }
    }

    #[test]
    fn every_kind_gets_its_tensors() {
        let names = |kind| {
            let spec = Spec {
                kind,
                n_experts: if kind == "trr" { 1 } else { 2 },
                ..Spec::small_tme()
            };
            let f = model_file(&spec);
            f.tensors.iter().map(|t| t.name.clone()).collect::<Vec<_>>()
        };
        assert_eq!(names("tme").len(), 1 + 3 + 2 * 4);
        assert_eq!(names("trr").len(), 1 + 3);
        assert_eq!(names("tlr").len(), 1 + 3);
        let f = model_file(&Spec::small_tme());
        assert_eq!(f.metadata["input_shape"], "[2, 3]");
        assert_eq!(f.values("input.mean").len(), 6);
    }
}
