//! A random, valid tme model file (format v1) built in memory with the safetensors
//! serializer, and the random numbers for it and for the samples.

use std::collections::HashMap;

use safetensors::{serialize, tensor::TensorView, Dtype};
use tme_core::limits;

use crate::args::SynthSpec;

/// splitmix64: deterministic, good enough for benchmark data.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed ^ 0x5851_f42d_4c95_7f2d)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in [-1, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }

    pub fn vec(&mut self, n: usize, scale: f64) -> Vec<f64> {
        (0..n).map(|_| scale * self.uniform()).collect()
    }
}

/// Checks the sizes against tme-core's caps before allocating anything, so that a huge
/// request is one clear error instead of an allocation failure.
fn check(spec: &SynthSpec) -> Result<(usize, usize), String> {
    let too = |what: &str, max: usize, found: usize| {
        format!("--synthetic: {what} must be at most {max} (tme_core::limits), found {found}")
    };
    if spec.shape.len() > limits::MAX_MODES {
        return Err(too(
            "the number of modes",
            limits::MAX_MODES,
            spec.shape.len(),
        ));
    }
    let p = spec
        .shape
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .filter(|&p| p <= limits::MAX_INPUTS)
        .ok_or_else(|| {
            format!(
                "--synthetic: the number of inputs (product of the shape) must be at most {}",
                limits::MAX_INPUTS
            )
        })?;
    for (flag, value, max) in [
        ("--experts", spec.experts, limits::MAX_EXPERTS),
        ("--outputs", spec.outputs, limits::MAX_OUTPUTS),
        ("--rank", spec.rank, limits::MAX_RANK),
        ("--gate-rank", spec.gate_rank, limits::MAX_RANK),
    ] {
        if value > max {
            return Err(too(flag, max, value));
        }
    }
    let (k, d) = (spec.experts, spec.outputs);
    let c = k + k * d;
    if p.saturating_mul(c) > limits::MAX_DENSE_ENTRIES {
        return Err(format!(
            "--synthetic: the folded weights P x C = {p} x {c} exceed tme-core's cap of {} entries",
            limits::MAX_DENSE_ENTRIES
        ));
    }
    let modes: usize = spec.shape.iter().sum();
    let elements = p + k + k * spec.gate_rank * modes + k * (d + d * spec.rank * modes + d * d);
    if elements > limits::MAX_TENSOR_ELEMENTS {
        return Err(format!(
            "--synthetic: the file would hold {elements} values, more than tme-core's cap of {}",
            limits::MAX_TENSOR_ELEMENTS
        ));
    }
    Ok((p, c))
}

/// A random symmetric positive definite matrix: A A^T / n + 0.5 I.
fn spd(rng: &mut Rng, n: usize) -> Vec<f64> {
    let a = rng.vec(n * n, 1.0);
    let mut s = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            let dot: f64 = (0..n).map(|t| a[i * n + t] * a[j * n + t]).sum();
            s[i * n + j] = dot / n as f64 + if i == j { 0.5 } else { 0.0 };
        }
    }
    s
}

/// The bytes of a random tme model file for `spec`.
///
/// Every factor entry is uniform in [-s, s) with s chosen so that a folded weight has
/// variance about 1 / (P R): logits and expert means then stay of order one for inputs
/// of order one, whatever the shape.
pub fn model_bytes(spec: &SynthSpec, seed: u64) -> Result<Vec<u8>, String> {
    let (p, _) = check(spec)?;
    let mut rng = Rng::new(seed);
    let (k, d_out) = (spec.experts, spec.outputs);
    let shape = &spec.shape;
    let modes = shape.len() as f64;
    let scale = |rank: usize| 3f64.sqrt() * ((p * rank) as f64).powf(-0.5 / modes);

    let mut tensors: Vec<(String, Vec<usize>, Vec<f64>)> = Vec::new();
    tensors.push(("input.mean".into(), shape.clone(), rng.vec(p, 1.0)));
    tensors.push(("gate.bias".into(), vec![k], rng.vec(k, 0.5)));
    for (d, &dim) in shape.iter().enumerate() {
        let r = spec.gate_rank;
        tensors.push((
            format!("gate.factor.{d}"),
            vec![k, r, dim],
            rng.vec(k * r * dim, scale(r)),
        ));
    }
    for e in 0..k {
        let r = spec.rank;
        tensors.push((format!("expert.{e}.bias"), vec![d_out], rng.vec(d_out, 1.0)));
        for (d, &dim) in shape.iter().enumerate() {
            tensors.push((
                format!("expert.{e}.factor.{d}"),
                vec![d_out, r, dim],
                rng.vec(d_out * r * dim, scale(r)),
            ));
        }
        tensors.push((
            format!("expert.{e}.covariance"),
            vec![d_out, d_out],
            spd(&mut rng, d_out),
        ));
    }

    let encoded: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .into_iter()
        .map(|(name, shape, values)| {
            let bytes = values.iter().flat_map(|v| v.to_le_bytes()).collect();
            (name, shape, bytes)
        })
        .collect();
    let views = encoded
        .iter()
        .map(|(name, shape, bytes)| {
            TensorView::new(Dtype::F64, shape.clone(), bytes).map(|v| (name.as_str(), v))
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| format!("building the synthetic model: {e}"))?;
    let input_shape = format!(
        "[{}]",
        shape
            .iter()
            .map(usize::to_string)
            .collect::<Vec<_>>()
            .join(", ")
    );
    let metadata: HashMap<String, String> = [
        ("format", "tme".to_string()),
        ("format_version", "1".to_string()),
        ("model", "tme".to_string()),
        ("input_shape", input_shape),
        ("n_experts", k.to_string()),
        ("n_outputs", d_out.to_string()),
        ("producer", "tme-bench --synthetic".to_string()),
    ]
    .into_iter()
    .map(|(key, v)| (key.to_string(), v))
    .collect();
    serialize(views, Some(metadata)).map_err(|e| format!("serializing the synthetic model: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tme_core::{Model, ModelKind, Predictor};

    #[test]
    fn synthetic_model_loads_and_predicts() {
        let spec = SynthSpec {
            shape: vec![3, 4, 2],
            experts: 3,
            outputs: 2,
            rank: 2,
            gate_rank: 1,
        };
        let model = Model::from_bytes(&model_bytes(&spec, 5).unwrap()).unwrap();
        assert_eq!(model.kind(), ModelKind::Tme);
        assert_eq!(model.input_shape(), &[3, 4, 2]);
        assert_eq!(model.n_columns(), 3 + 3 * 2);
        assert_eq!(model.gate_rank(), Some(1));
        let mut pr = Predictor::new(model);
        let mut y = [0.0; 2];
        pr.predict(&[0.5; 24], &mut y).unwrap();
        assert!(y.iter().all(|v| v.is_finite()));
    }

    #[test]
    fn oversized_requests_are_refused_before_allocating() {
        let mut spec = SynthSpec {
            shape: vec![100_000, 100_000],
            experts: 6,
            outputs: 6,
            rank: 2,
            gate_rank: 2,
        };
        assert!(model_bytes(&spec, 1).is_err());
        spec.shape = vec![8, 40];
        spec.experts = 100_000;
        assert!(model_bytes(&spec, 1).is_err());
    }
}
