//! Tolerances derived from the problem, as tests/_tolerance.py does on the Python
//! side: two evaluations of a model's forward pass (the fast kernels, the batch GEMM,
//! the naive evaluator on the CP factors) sum the same terms in other orders, so they
//! differ by at most Higham's gamma_m times the absolute values of those terms
//! (N. J. Higham, Accuracy and Stability of Numerical Algorithms, 2nd ed., eq. 3.5),
//! carried through the softmax and the mixture to first order.

use tme_core::{naive, Model, ModelKind};
use tme_testkit::{f64_tensor, model_file, Spec};

/// Unit roundoff of f64 and of f32.
pub const U64: f64 = f64::EPSILON / 2.0;
pub const U32: f64 = f32::EPSILON as f64 / 2.0;

/// gamma_m = m u / (1 - m u): the relative error bound of m roundings.
pub fn gamma(m: usize, u: f64) -> f64 {
    let mu = m as f64 * u;
    assert!(mu < 0.5, "gamma({m}) at unit roundoff {u} is meaningless");
    mu / (1.0 - mu)
}

/// Per-sample bounds on the difference of two evaluations.
pub struct Bounds {
    pub gate: Vec<f64>,
    pub prediction: Vec<f64>,
    /// Row-major D_out x D_out (empty without a predictive covariance).
    pub covariance: Vec<f64>,
}

/// The model with |factors| and |biases| and no centering: its CP inner products at
/// |x| + |mean| are, per logit or mean, the absolute sum of the terms that every
/// evaluation adds (W x + (b - W mean) in the fast paths, W (x - mean) + b in the
/// naive one, weights folded in any order).
pub struct AbsModel {
    abs: Model,
    /// Roundings of one logit or mean: P products of D numbers, R terms, the bias and
    /// the centering.
    m: usize,
}

impl AbsModel {
    pub fn new(spec: &Spec) -> AbsModel {
        let mut file = model_file(spec);
        let names: Vec<String> = file.tensors.iter().map(|t| t.name.clone()).collect();
        for name in names {
            if name == "input.mean" {
                file.remove_tensor(&name);
            } else if name.contains(".factor.") || name.ends_with(".bias") {
                let shape = file.tensor(&name).shape.clone();
                let abs: Vec<f64> = file.values(&name).iter().map(|v| v.abs()).collect();
                file.replace(f64_tensor(&name, &shape, &abs));
            }
        }
        let rank = spec
            .expert_ranks
            .iter()
            .copied()
            .chain([spec.gate_rank])
            .max();
        let m = spec.n_inputs() * rank.unwrap_or(1) + spec.input_shape.len() + 2;
        AbsModel {
            abs: Model::from_bytes(&file.to_bytes()).expect("valid |model|"),
            m,
        }
    }

    /// Bounds for sample `x` of `model`. `unit` is the unit roundoff of the linear
    /// part (U32 for the f32 path, whose weights and folded biases also round once
    /// each: 2 more); `out_unit` that of the stored result.
    pub fn bounds(&self, model: &Model, x: &[f64], unit: f64, out_unit: f64) -> Bounds {
        let mean = model.input_mean().map(<[f64]>::to_vec);
        let mean = mean.unwrap_or_else(|| vec![0.0; x.len()]);
        let xc: Vec<f64> = x.iter().zip(&mean).map(|(a, b)| a - b).collect();
        let z: Vec<f64> = x
            .iter()
            .zip(&mean)
            .map(|(a, b)| a.abs() + b.abs())
            .collect();
        let lin = gamma(self.m + 2, unit);
        let k = model.n_experts();
        let (mut g, mut g_err) = (vec![1.0; k], vec![0.0; k]);
        if let (Some(gate), Some(abs_gate)) = (model.gate(), self.abs.gate()) {
            let logits: Vec<f64> = (0..k)
                .map(|c| naive::cp_inner_product(gate.factors(), c, &xc) + gate.bias()[c])
                .collect();
            let da: Vec<f64> = (0..k)
                .map(|c| {
                    lin * (naive::cp_inner_product(abs_gate.factors(), c, &z) + abs_gate.bias()[c])
                })
                .collect();
            let top = logits.iter().fold(f64::NEG_INFINITY, |a, &b| a.max(b));
            let shifted: Vec<f64> = logits.iter().map(|a| a - top).collect();
            let e: Vec<f64> = shifted.iter().map(|s| s.exp()).collect();
            let sum: f64 = e.iter().sum();
            g = e.iter().map(|v| v / sum).collect();
            // dg_k = g_k ((1 - g_k) da_k - sum_{l != k} g_l da_l) to first order, plus
            // the roundings of a_k - max (u |a_k - max| in the exponent), exp, the sum
            // and the division
            let weighted: f64 = g.iter().zip(&da).map(|(gl, d)| gl * d).sum();
            let own: f64 = g.iter().zip(&shifted).map(|(gl, s)| gl * s.abs()).sum();
            for c in 0..k {
                let spread = (1.0 - g[c]) * da[c] + (weighted - g[c] * da[c]);
                let round = U64 * (shifted[c].abs() + own) + gamma(k + 3, U64);
                g_err[c] = g[c] * (spread + round) + f64::MIN_POSITIVE;
            }
        }
        let mut out = Bounds {
            gate: g_err.iter().map(|v| 2.0 * v).collect(),
            prediction: Vec::new(),
            covariance: Vec::new(),
        };
        if model.kind() == ModelKind::Tlr {
            out.prediction = (0..k).map(|c| 2.0 * g_err[c] + out_unit * g[c]).collect();
            return out;
        }
        let d = model.n_outputs();
        let mu = naive::expert_means(model, x).expect("finite means");
        let mu_err: Vec<Vec<f64>> = self
            .abs
            .experts()
            .iter()
            .map(|e| {
                (0..d)
                    .map(|j| lin * (naive::cp_inner_product(e.factors(), j, &z) + e.bias()[j]))
                    .collect()
            })
            .collect();
        if model.kind() == ModelKind::Trr {
            out.prediction = (0..d)
                .map(|j| 2.0 * mu_err[0][j] + out_unit * mu[0][j].abs())
                .collect();
            // the predictive covariance of a ridge is its stored one; the naive
            // evaluator forms it as (S + mu mu^T) - y y^T with y = mu: 3 roundings
            if let Some(s) = model.covariance(0) {
                let m0 = &mu[0];
                out.covariance = (0..d * d)
                    .map(|i| {
                        let outer = m0[i / d].abs() * m0[i % d].abs();
                        2.0 * gamma(3, U64) * (s[i].abs() + outer)
                    })
                    .collect();
            }
            return out;
        }
        let mix = gamma(k + 1, U64);
        let y: Vec<f64> = (0..d)
            .map(|j| (0..k).map(|c| g[c] * mu[c][j]).sum())
            .collect();
        out.prediction = (0..d)
            .map(|j| {
                let e: f64 = (0..k)
                    .map(|c| g_err[c] * mu[c][j].abs() + g[c] * mu_err[c][j])
                    .sum();
                let s: f64 = (0..k).map(|c| g[c] * mu[c][j].abs()).sum();
                2.0 * (e + mix * s) + out_unit * y[j].abs()
            })
            .collect();
        if model.has_predictive_covariance() {
            // first order: dC = sum_k dg_k (S_k + d_k d_k^T) + g_k (dmu_k d_k^T +
            // d_k dmu_k^T) (the terms in dy cancel as sum_k g_k d_k = 0), plus the
            // rounding of either form: sum_k g_k (S_k + mu_k mu_k^T) - y y^T or the
            // stable sum_k g_k (S_k + d_k d_k^T)
            let rnd = gamma(k + 4, U64);
            let mut cov = vec![0.0; d * d];
            for c in 0..k {
                let s = model.covariance(c).expect("covariance");
                for a in 0..d {
                    for b in 0..d {
                        let (da_, db_) = ((mu[c][a] - y[a]).abs(), (mu[c][b] - y[b]).abs());
                        let spread = s[a * d + b].abs() + da_ * db_;
                        let second = s[a * d + b].abs() + mu[c][a].abs() * mu[c][b].abs();
                        cov[a * d + b] += g_err[c] * spread
                            + g[c] * (mu_err[c][a] * db_ + da_ * mu_err[c][b])
                            + rnd * g[c] * (second + spread);
                    }
                }
            }
            for a in 0..d {
                for b in 0..d {
                    cov[a * d + b] = 2.0 * (cov[a * d + b] + rnd * y[a].abs() * y[b].abs());
                }
            }
            out.covariance = cov;
        }
        out
    }
}

/// |got - want| <= bound entry by entry.
pub fn assert_within(what: &str, got: &[f64], want: &[f64], bound: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    assert_eq!(got.len(), bound.len(), "{what}: bound length");
    for (i, ((g, w), b)) in got.iter().zip(want).zip(bound).enumerate() {
        assert!(
            (g - w).abs() <= *b,
            "{what}[{i}]: got {g}, want {w}: |difference| {} exceeds the derived bound {b}",
            (g - w).abs()
        );
    }
}
