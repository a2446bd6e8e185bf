//! Fuzz target: any bytes given to `Model::from_bytes`, as they are and, when they
//! parse as safetensors, sealed (`tme_core::seal`: the integrity digest recomputed and
//! recorded), so that the checks behind the digest are reached.
//!
//! Loading must return `Ok` or `Err`, never panic. When a file loads, the model it gives
//! is exercised: the per-sample `Predictor` (predict, predict_f32, gate and, where the
//! model has one, predict_covariance) on an all-zeros and an all-ones sample, and
//! `Model::predict_batch` on those two rows. With a finite sample of the right length the
//! only acceptable error is `Error::Overflow` (a valid model may have weights large
//! enough to overflow on x = 1); when a call succeeds its outputs must be finite, of the
//! right length, and (for probabilities and covariances) well-formed; when it fails its
//! outputs must be untouched. Any panic or failed assertion is a finding.

#![no_main]

use std::sync::Arc;

use libfuzzer_sys::fuzz_target;
use tme_core::{Error, Model, ModelKind, Parallelism, Predictor};

/// What an output buffer holds before a call, to check that a failed call left it alone.
const SENTINEL: f64 = -12345.0;

fn check_error(operation: &str, e: &Error) {
    assert!(
        matches!(e, Error::Overflow { .. }),
        "{operation} on a finite sample of the right length failed with {e:?}"
    );
}

fn check_untouched(operation: &str, out: &[f64]) {
    assert!(
        out.iter().all(|&v| v == SENTINEL),
        "{operation} failed but wrote its output: {out:?}"
    );
}

fn check_finite(operation: &str, out: &[f64]) {
    assert!(
        out.iter().all(|v| v.is_finite()),
        "{operation} returned Ok with non-finite values: {out:?}"
    );
}

/// Probabilities: each in [0, 1], summing to 1.
fn check_probabilities(operation: &str, g: &[f64]) {
    let sum: f64 = g.iter().sum();
    assert!(
        g.iter().all(|&v| (0.0..=1.0).contains(&v)) && (sum - 1.0).abs() <= 1e-9,
        "{operation}: not a probability vector: {g:?} (sum {sum})"
    );
}

fn exercise(model: Arc<Model>) {
    let p = model.n_inputs();
    let k = model.n_experts();
    let d = model.n_outputs();
    let len = model.prediction_len();
    assert!(p >= 1 && k >= 1, "loaded a model with P = {p}, K = {k}");
    assert_eq!(
        len,
        if model.kind() == ModelKind::Tlr { k } else { d },
        "prediction_len"
    );

    let mut predictor = Predictor::new(Arc::clone(&model));
    for value in [0.0, 1.0] {
        let x = vec![value; p];

        let mut y = vec![SENTINEL; len];
        match predictor.predict(&x, &mut y) {
            Ok(()) => {
                check_finite("predict", &y);
                if model.kind() == ModelKind::Tlr {
                    check_probabilities("predict (tlr)", &y);
                }
            }
            Err(e) => {
                check_error("predict", &e);
                check_untouched("predict", &y);
            }
        }

        let mut g = vec![SENTINEL; k];
        match predictor.gate(&x, &mut g) {
            Ok(()) => check_probabilities("gate", &g),
            Err(e) => {
                check_error("gate", &e);
                check_untouched("gate", &g);
            }
        }

        let x32 = vec![value as f32; p];
        let mut y32 = vec![SENTINEL as f32; len];
        match predictor.predict_f32(&x32, &mut y32) {
            Ok(()) => assert!(
                y32.iter().all(|v| v.is_finite()),
                "predict_f32 returned Ok with non-finite values: {y32:?}"
            ),
            Err(e) => {
                check_error("predict_f32", &e);
                assert!(y32.iter().all(|&v| v == SENTINEL as f32));
            }
        }

        if model.has_predictive_covariance() {
            let mut y = vec![SENTINEL; len];
            let mut cov = vec![SENTINEL; d * d];
            match predictor.predict_covariance(&x, &mut y, &mut cov) {
                Ok(()) => {
                    check_finite("predict_covariance (y)", &y);
                    check_finite("predict_covariance (cov)", &cov);
                    for i in 0..d {
                        assert!(cov[i * d + i] >= 0.0, "negative variance {i}: {cov:?}");
                        for j in 0..i {
                            assert_eq!(cov[i * d + j], cov[j * d + i], "asymmetric cov");
                        }
                    }
                }
                Err(e) => {
                    check_error("predict_covariance", &e);
                    check_untouched("predict_covariance (y)", &y);
                    check_untouched("predict_covariance (cov)", &cov);
                }
            }
        } else {
            let mut y = vec![SENTINEL; len];
            let mut cov = vec![SENTINEL; d * d];
            let r = predictor.predict_covariance(&x, &mut y, &mut cov);
            assert!(
                matches!(r, Err(Error::Unsupported { .. })),
                "predict_covariance without covariances: {r:?}"
            );
        }
    }

    // Two rows, zeros then ones.
    let mut xs = vec![0.0; 2 * p];
    xs[p..].fill(1.0);
    let mut ys = vec![SENTINEL; 2 * len];
    match model.predict_batch(&xs, &mut ys, Parallelism::Sequential) {
        Ok(()) => check_finite("predict_batch", &ys),
        // Rows before the failing one may have been written (documented).
        Err(e) => check_error("predict_batch", &e),
    }
}

fuzz_target!(|data: &[u8]| {
    if let Ok(model) = Model::from_bytes(data) {
        exercise(Arc::new(model));
    }
    // The same input with its digest fixed up: a mutated file almost never matches the
    // digest it records, and this lets every validator behind the digest see it.
    if let Ok(sealed) = tme_core::seal(data) {
        if let Ok(model) = Model::from_bytes(&sealed) {
            exercise(Arc::new(model));
        }
    }
});
