//! The naive evaluator: gate, expert means, prediction and predictive covariance straight
//! from the CP factors, visiting every multi-index (no folding, no kernel). It is the test oracle.
//!
//! It allocates and costs R * D multiplications per input and tensor, so it is slow;
//! use [`Predictor`](crate::Predictor) for real work. Each function checks the sample
//! as the predictor does (length, finiteness).
//!
//! ```
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! # // trr on 2 inputs: y = 0.5 + x0 - x1
//! # let mut file = tme_testkit::FileSpec::new("trr", &[2], 1, 1);
//! # file.push_f64("expert.0.bias", &[1], &[0.5])
//! #     .push_f64("expert.0.factor.0", &[1, 1, 2], &[1.0, -1.0]);
//! # let model = tme_core::Model::from_bytes(&file.to_bytes())?;
//! // y = 0.5 + 1 * x0 - 1 * x1
//! assert_eq!(tme_core::naive::predict(&model, &[3.0, 1.0])?, vec![2.5]);
//! # Ok(())
//! # }
//! ```

use crate::error::Error;
use crate::model::Model;
use crate::parts::{CpFactors, ModelKind};

/// `<T_t, x>` for tensor `t` of `factors` and a flattened sample `x` (C order): the sum
/// over all multi-indices `(i_0, ..., i_{D-1})` of `x[i_0, ..., i_{D-1}]` times
/// `sum_r prod_d a_r^(d)[i_d]`.
pub fn cp_inner_product(factors: &CpFactors, t: usize, x: &[f64]) -> f64 {
    let shape = factors.input_shape();
    let mut index = vec![0usize; shape.len()];
    let mut total = 0.0;
    for &xv in x {
        let mut weight = 0.0;
        for r in 0..factors.rank() {
            let mut product = 1.0;
            for (d, &i) in index.iter().enumerate() {
                product *= factors.vector(d, t, r).map_or(0.0, |v| v[i]);
            }
            weight += product;
        }
        total += weight * xv;
        // Next multi-index, last mode fastest (C order).
        for d in (0..shape.len()).rev() {
            index[d] += 1;
            if index[d] < shape[d] {
                break;
            }
            index[d] = 0;
        }
    }
    total
}

/// The centred sample x - m, after the same checks as the predictor.
fn centred(model: &Model, x: &[f64]) -> Result<Vec<f64>, Error> {
    if x.len() != model.n_inputs() {
        return Err(Error::shape("x", model.n_inputs(), x.len()));
    }
    if let Some(index) = x.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite {
            argument: "x",
            index,
            value: x[index],
        });
    }
    Ok(match model.input_mean() {
        Some(m) => x.iter().zip(m).map(|(a, b)| a - b).collect(),
        None => x.to_vec(),
    })
}

/// Gate probabilities `g_k = softmax(gate.bias + <V_k, x - m>)` (length K; `[1.0]` for trr).
pub fn gate_probabilities(model: &Model, x: &[f64]) -> Result<Vec<f64>, Error> {
    let xc = centred(model, x)?;
    let Some(gate) = model.gate() else {
        return Ok(vec![1.0]);
    };
    let logits: Vec<f64> = (0..model.n_experts())
        .map(|k| gate.bias()[k] + cp_inner_product(gate.factors(), k, &xc))
        .collect();
    let max = logits.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
    let exps: Vec<f64> = logits.iter().map(|a| (a - max).exp()).collect();
    let sum: f64 = exps.iter().sum();
    Ok(exps.iter().map(|e| e / sum).collect())
}

/// Expert means `mu_kj = expert.k.bias[j] + <W_kj, x - m>`, one vector of D_out per expert
/// (none for tlr).
pub fn expert_means(model: &Model, x: &[f64]) -> Result<Vec<Vec<f64>>, Error> {
    let xc = centred(model, x)?;
    Ok(model
        .experts()
        .iter()
        .map(|e| {
            (0..model.n_outputs())
                .map(|j| e.bias()[j] + cp_inner_product(e.factors(), j, &xc))
                .collect()
        })
        .collect())
}

/// The prediction: `sum_k g_k mu_k` (tme), `mu_0` (trr), the class probabilities (tlr).
pub fn predict(model: &Model, x: &[f64]) -> Result<Vec<f64>, Error> {
    let g = gate_probabilities(model, x)?;
    if model.kind() == ModelKind::Tlr {
        return Ok(g);
    }
    let mu = expert_means(model, x)?;
    let mut y = vec![0.0; model.n_outputs()];
    for (gk, mk) in g.iter().zip(&mu) {
        for (yj, m) in y.iter_mut().zip(mk) {
            *yj += gk * m;
        }
    }
    Ok(y)
}

/// The predictive covariance `sum_k g_k (Sigma_k + mu_k mu_k^T) - y y^T`, literally
/// (D_out x D_out, row-major); an [`Error::Unsupported`] where the predictor refuses it.
pub fn predict_covariance(model: &Model, x: &[f64]) -> Result<Vec<f64>, Error> {
    if !model.has_predictive_covariance() {
        return Err(Error::Unsupported {
            operation: "predict_covariance",
            kind: model.kind(),
            reason: "no expert covariance",
        });
    }
    let g = gate_probabilities(model, x)?;
    let mu = expert_means(model, x)?;
    let y = predict(model, x)?;
    let d = model.n_outputs();
    let mut cov = vec![0.0; d * d];
    for (k, expert) in model.experts().iter().enumerate() {
        let sigma = expert.covariance().unwrap_or(&[]);
        for i in 0..d {
            for j in 0..d {
                cov[i * d + j] += g[k] * (sigma[i * d + j] + mu[k][i] * mu[k][j]);
            }
        }
    }
    for i in 0..d {
        for j in 0..d {
            cov[i * d + j] -= y[i] * y[j];
        }
    }
    Ok(cov)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inner_product_of_a_rank_one_matrix() {
        // a = [1, 2], b = [3, 4, 5]: W = a b^T; <W, X> with X = ones -> (1+2)*(3+4+5)
        let cp = CpFactors::new(1, 1, vec![2, 3], vec![vec![1.0, 2.0], vec![3.0, 4.0, 5.0]]);
        assert_eq!(cp_inner_product(&cp, 0, &[1.0; 6]), 36.0);
        // X = e_(1, 2) (C order index 5) -> a[1] * b[2] = 10
        let mut x = [0.0; 6];
        x[5] = 1.0;
        assert_eq!(cp_inner_product(&cp, 0, &x), 10.0);
        // X = e_(0, 1) (index 1) -> a[0] * b[1] = 4
        let mut x = [0.0; 6];
        x[1] = 1.0;
        assert_eq!(cp_inner_product(&cp, 0, &x), 4.0);
    }

    #[test]
    fn inner_product_sums_ranks_and_selects_tensor() {
        // Two tensors, rank 2, order 1: tensor 1 = [5, 6] + [7, 8]
        let cp = CpFactors::new(
            2,
            2,
            vec![2],
            vec![vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]],
        );
        assert_eq!(cp_inner_product(&cp, 1, &[1.0, 10.0]), 12.0 + 140.0);
        assert_eq!(cp_inner_product(&cp, 0, &[1.0, 10.0]), 4.0 + 60.0);
    }
}
