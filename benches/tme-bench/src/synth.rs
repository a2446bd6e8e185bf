//! A random, valid tme model file (format v1) for `--synthetic`, written with tme-testkit
//! (the workspace's one model-file writer, which also gives the random numbers).

use tme_core::limits;
use tme_testkit::{random_spd, FileSpec, Rng};

use crate::args::SynthSpec;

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

    let mut file = FileSpec::new("tme", shape, k, d_out);
    file.set_meta("producer", "tme-bench --synthetic");
    file.push_f64("input.mean", shape, &rng.vec(p));
    file.push_f64("gate.bias", &[k], &rng.scaled_vec(k, 0.5));
    for (d, &dim) in shape.iter().enumerate() {
        let r = spec.gate_rank;
        let values = rng.scaled_vec(k * r * dim, scale(r));
        file.push_f64(&format!("gate.factor.{d}"), &[k, r, dim], &values);
    }
    for e in 0..k {
        let r = spec.rank;
        file.push_f64(&format!("expert.{e}.bias"), &[d_out], &rng.vec(d_out));
        for (d, &dim) in shape.iter().enumerate() {
            let values = rng.scaled_vec(d_out * r * dim, scale(r));
            file.push_f64(&format!("expert.{e}.factor.{d}"), &[d_out, r, dim], &values);
        }
        let covariance = random_spd(&mut rng, d_out, 0.5);
        file.push_f64(
            &format!("expert.{e}.covariance"),
            &[d_out, d_out],
            &covariance,
        );
    }
    Ok(file.to_bytes())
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
