//! A caller's mistakes (wrong lengths, NaN/Inf in a sample, operations a model kind
//! lacks), loading from disk, and sharing a model between threads.

use std::sync::Arc;

use tme_core::{naive, Error, Length, Model, ModelKind, Parallelism, Predictor};
use tme_testkit::{f64_tensor, model_file, FileSpec, Rng, Spec};

fn small() -> Model {
    Model::from_bytes(&model_file(&Spec::small_tme()).to_bytes()).unwrap()
}

fn of_kind(kind: &'static str, trr_covariance: bool) -> Model {
    let spec = Spec {
        kind,
        n_experts: if kind == "trr" { 1 } else { 3 },
        expert_ranks: vec![1, 2, 1],
        trr_covariance,
        ..Spec::small_tme()
    };
    Model::from_bytes(&model_file(&spec).to_bytes()).unwrap()
}

fn assert_shape(err: Error, argument: &str, expected: Length, found: usize) {
    match err {
        Error::Shape {
            argument: a,
            expected: e,
            found: f,
        } => {
            assert_eq!((a, e, f), (argument, expected, found));
        }
        other => panic!("expected a shape error, got {other:?}"),
    }
}

const SENTINEL: f64 = 42.0;

#[test]
fn wrong_sample_length() {
    let mut p = Predictor::new(small());
    let mut y = [SENTINEL; 2];
    let mut g = [SENTINEL; 2];
    let mut cov = [SENTINEL; 4];
    for n in [0, 5, 7, 600] {
        let x = vec![0.5; n];
        let x32 = vec![0.5f32; n];
        let mut y32 = [0.0f32; 2];
        for err in [
            p.predict(&x, &mut y).unwrap_err(),
            p.gate(&x, &mut g).unwrap_err(),
            p.predict_with_gate(&x, &mut y, &mut g).unwrap_err(),
            p.predict_covariance(&x, &mut y, &mut cov).unwrap_err(),
            p.predict_f32(&x32, &mut y32).unwrap_err(),
        ] {
            assert_shape(err, "x", Length::Exactly(6), n);
        }
        assert!(naive::predict(p.model(), &x).is_err());
    }
    assert!(y.iter().chain(&g).chain(&cov).all(|&v| v == SENTINEL));
    let msg = p.predict(&[0.0; 5], &mut y).unwrap_err().to_string();
    assert!(
        msg.contains("`x`") && msg.contains("6") && msg.contains("5"),
        "{msg}"
    );
}

#[test]
fn wrong_output_length() {
    let mut p = Predictor::new(small());
    let x = [0.5; 6];
    let mut long = [SENTINEL; 3];
    for (err, argument, expected, found) in [
        (p.predict(&x, &mut long).unwrap_err(), "y", 2, 3),
        (p.gate(&x, &mut long).unwrap_err(), "g", 2, 3),
        (
            p.predict_with_gate(&x, &mut [0.0; 2], &mut long)
                .unwrap_err(),
            "g",
            2,
            3,
        ),
        (
            p.predict_with_gate(&x, &mut long, &mut [0.0; 2])
                .unwrap_err(),
            "y",
            2,
            3,
        ),
        (
            p.predict_covariance(&x, &mut [0.0; 2], &mut long)
                .unwrap_err(),
            "cov",
            4,
            3,
        ),
        (
            p.predict_f32(&[0.5f32; 6], &mut [0.0f32; 1]).unwrap_err(),
            "y",
            2,
            1,
        ),
    ] {
        assert_shape(err, argument, Length::Exactly(expected), found);
    }
    assert!(long.iter().all(|&v| v == SENTINEL));
    // tlr predicts K probabilities.
    let mut p = Predictor::new(of_kind("tlr", false));
    assert_eq!(p.model().prediction_len(), 3);
    assert_shape(
        p.predict(&x, &mut [0.0; 2]).unwrap_err(),
        "y",
        Length::Exactly(3),
        2,
    );
}

#[test]
fn non_finite_sample_leaves_outputs_untouched() {
    for kind in ["tme", "trr", "tlr"] {
        let model = of_kind(kind, true);
        let len = model.prediction_len();
        let k = model.n_experts();
        let d = model.n_outputs();
        let mut p = Predictor::new(model);
        for (index, bad) in [(0, f64::NAN), (3, f64::INFINITY), (5, f64::NEG_INFINITY)] {
            let mut x = vec![0.25; 6];
            x[index] = bad;
            x[5.min(index + 1)] = if index < 5 { f64::NAN } else { x[5] }; // a later bad value too
            let mut y = vec![SENTINEL; len];
            let mut g = vec![SENTINEL; k];
            let mut cov = vec![SENTINEL; d * d];
            let check = |e: Error| match e {
                Error::NonFinite {
                    argument,
                    index: i,
                    value,
                } => {
                    assert_eq!(argument, "x");
                    assert_eq!(i, index, "{kind}: first bad index");
                    assert_eq!(value.to_bits(), bad.to_bits());
                }
                other => panic!("{kind}: expected NonFinite, got {other:?}"),
            };
            check(p.predict(&x, &mut y).unwrap_err());
            check(p.gate(&x, &mut g).unwrap_err());
            check(p.predict_with_gate(&x, &mut y, &mut g).unwrap_err());
            if kind != "tlr" {
                check(p.predict_covariance(&x, &mut y, &mut cov).unwrap_err());
            }
            let x32: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            let mut y32 = vec![SENTINEL as f32; len];
            check(p.predict_f32(&x32, &mut y32).unwrap_err());
            assert!(
                y.iter().chain(&g).chain(&cov).all(|&v| v == SENTINEL),
                "{kind}: outputs written"
            );
            assert!(y32.iter().all(|&v| v == SENTINEL as f32));
            let msg = p.predict(&x, &mut y).unwrap_err().to_string();
            assert!(msg.contains(&format!("index {index}")), "{msg}");
        }
    }
}

/// A trr model y = sum(x): finite but huge inputs overflow; the output is not written.
#[test]
fn overflow_is_an_error_not_an_infinity() {
    let mut f = FileSpec::new("trr", &[4], 1, 1);
    f.push(f64_tensor("expert.0.bias", &[1], &[0.0]))
        .push(f64_tensor("expert.0.factor.0", &[1, 1, 4], &[1.0; 4]));
    let mut p = Predictor::new(Model::from_bytes(&f.to_bytes()).unwrap());
    let mut y = [SENTINEL];
    p.predict(&[1.0, 2.0, 3.0, 4.0], &mut y).unwrap();
    assert_eq!(y, [10.0]);
    y = [SENTINEL];
    let err = p.predict(&[f64::MAX; 4], &mut y).unwrap_err();
    assert!(
        matches!(
            err,
            Error::Overflow {
                operation: "predict"
            }
        ),
        "{err:?}"
    );
    assert_eq!(y, [SENTINEL]);
    // f32: finite f32 inputs whose sum leaves the f32 range.
    let mut y32 = [1.5f32];
    let err = p.predict_f32(&[f32::MAX; 4], &mut y32).unwrap_err();
    assert!(matches!(err, Error::Overflow { .. }), "{err:?}");
    assert_eq!(y32, [1.5]);
    let mut ys = [SENTINEL];
    let err = p
        .model()
        .predict_batch(&[f64::MAX; 4], &mut ys, Parallelism::Sequential)
        .unwrap_err();
    assert!(matches!(err, Error::Overflow { .. }), "{err:?}");
    assert_eq!(ys, [SENTINEL]);
}

/// A tlr model with huge but finite logits: every batch method names itself in the
/// overflow error.
#[test]
fn batch_overflow_names_the_method() {
    let mut f = FileSpec::new("tlr", &[4], 2, 0);
    f.push_f64("gate.bias", &[2], &[0.0, 0.0])
        .push_f64("gate.factor.0", &[2, 1, 4], &[1.0; 8]);
    let model = Model::from_bytes(&f.to_bytes()).unwrap();
    let xs = [f64::MAX; 4];
    let mut out = [SENTINEL; 2];
    let par = Parallelism::Sequential;
    let errors = [
        model.predict_batch(&xs, &mut out, par),
        model.gate_batch(&xs, &mut out, par),
        model.predict_proba_batch(&xs, &mut out, par),
    ];
    let operations: Vec<_> = errors
        .into_iter()
        .map(|e| match e {
            Err(Error::Overflow { operation }) => operation,
            other => panic!("{other:?}"),
        })
        .collect();
    assert_eq!(
        operations,
        ["predict_batch", "gate_batch", "predict_proba_batch"]
    );
    assert_eq!(out, [SENTINEL; 2]);
}

#[test]
fn batch_argument_errors() {
    let model = small();
    let xs = vec![0.5; 18];
    let mut ys = vec![SENTINEL; 6];
    assert_shape(
        model
            .predict_batch(&xs[..17], &mut ys, Parallelism::Sequential)
            .unwrap_err(),
        "xs",
        Length::MultipleOf(6),
        17,
    );
    assert_shape(
        model
            .predict_batch(&xs, &mut ys[..5], Parallelism::Sequential)
            .unwrap_err(),
        "ys",
        Length::Exactly(6),
        5,
    );
    assert_shape(
        model
            .gate_batch(&xs, &mut [0.0; 5], Parallelism::Sequential)
            .unwrap_err(),
        "gs",
        Length::Exactly(6),
        5,
    );
    let mut bad = xs.clone();
    bad[13] = f64::NAN;
    bad[16] = f64::INFINITY;
    match model
        .predict_batch(&bad, &mut ys, Parallelism::Sequential)
        .unwrap_err()
    {
        Error::NonFinite {
            argument, index, ..
        } => assert_eq!((argument, index), ("xs", 13)),
        other => panic!("{other:?}"),
    }
    // rows 0 and 1 are fine and hold their predictions; row 2 (the NaN) is untouched
    let mut expected = vec![0.0; 4];
    model
        .predict_batch(&xs[..12], &mut expected, Parallelism::Sequential)
        .unwrap();
    assert_eq!(
        &ys[..4],
        &expected[..],
        "rows before the bad one are written"
    );
    assert!(
        ys[4..].iter().all(|&v| v == SENTINEL),
        "the bad row and those after it are untouched"
    );
    assert!(matches!(
        model.predict_proba_batch(&xs, &mut ys, Parallelism::Sequential),
        Err(Error::Unsupported {
            kind: ModelKind::Tme,
            ..
        })
    ));
}

/// The error `predict_covariance` gives on a model of `kind` that has none (with
/// buffers of the right sizes), checked to be an `Unsupported` naming both.
fn covariance_refused(p: &mut Predictor, d_out: usize, cov_len: usize, kind: ModelKind) -> Error {
    let err = p
        .predict_covariance(&[0.0; 6], &mut vec![0.0; d_out], &mut vec![0.0; cov_len])
        .unwrap_err();
    assert!(
        matches!(
            &err,
            Error::Unsupported {
                operation: "predict_covariance",
                kind: k,
                ..
            } if *k == kind
        ),
        "{err}"
    );
    err
}

#[test]
fn unsupported_operations() {
    let mut p = Predictor::new(of_kind("tlr", false));
    let err = covariance_refused(&mut p, 3, 0, ModelKind::Tlr);
    assert!(err.to_string().contains("tlr"));
    let mut p = Predictor::new(of_kind("trr", false));
    assert!(!p.model().has_predictive_covariance());
    covariance_refused(&mut p, 2, 4, ModelKind::Trr);
    // trr with its optional covariance: the predictive covariance is Sigma.
    let model = of_kind("trr", true);
    let sigma = model.covariance(0).unwrap().to_vec();
    let mut p = Predictor::new(model);
    let mut cov = [0.0; 4];
    p.predict_covariance(&[0.3; 6], &mut [0.0; 2], &mut cov)
        .unwrap();
    for (a, b) in cov.iter().zip(&sigma) {
        assert!((a - b).abs() <= 1e-15 * b.abs().max(1.0));
    }
}

#[test]
fn trr_gate_is_one_and_tlr_predicts_probabilities() {
    let mut p = Predictor::new(of_kind("trr", false));
    let mut g = [0.0];
    p.gate(&[0.7; 6], &mut g).unwrap();
    assert_eq!(g, [1.0]);
    let mut gs = [0.0; 2];
    p.model()
        .gate_batch(&[0.7; 12], &mut gs, Parallelism::Sequential)
        .unwrap();
    assert_eq!(gs, [1.0, 1.0]);
    let mut p = Predictor::new(of_kind("tlr", false));
    let (mut y, mut g) = ([0.0; 3], [0.0; 3]);
    p.predict_with_gate(&[0.7; 6], &mut y, &mut g).unwrap();
    assert_eq!(y, g);
    assert!((y.iter().sum::<f64>() - 1.0).abs() < 1e-12);
    assert!(y.iter().all(|&v| v > 0.0 && v < 1.0));
}

#[test]
fn load_from_disk_and_missing_file() {
    let dir = std::env::temp_dir().join(format!("tme-core-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("model.safetensors");
    let bytes = model_file(&Spec::small_tme()).to_bytes();
    std::fs::write(&path, &bytes).unwrap();
    let from_disk = Model::load(&path).unwrap();
    let in_memory = Model::from_bytes(&bytes).unwrap();
    let x = Rng::new(5).vec(6);
    let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
    Predictor::new(from_disk).predict(&x, &mut a).unwrap();
    Predictor::new(in_memory).predict(&x, &mut b).unwrap();
    assert_eq!(a, b);

    let missing = dir.join("does-not-exist.safetensors");
    let err = Model::load(&missing).unwrap_err();
    assert_eq!(err.io_kind(), Some(std::io::ErrorKind::NotFound));
    assert!(matches!(&err, Error::Io { path, .. } if path == &missing));
    assert!(err.to_string().contains("does-not-exist.safetensors"));
    // A directory is not a model file either, and it says so.
    let err = Model::load(&dir).unwrap_err();
    assert!(
        matches!(
            &err,
            Error::NotAFile {
                found: "a directory",
                ..
            }
        ),
        "{err:?}"
    );
    // A malformed file on disk is a format error, not an I/O error.
    std::fs::write(&path, &bytes[..bytes.len() - 1]).unwrap();
    assert!(matches!(Model::load(&path), Err(Error::Format(_))));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn one_model_many_threads() {
    let model = Arc::new(small());
    let xs: Vec<Vec<f64>> = (0..4).map(|i| Rng::new(i).vec(6)).collect();
    let want: Vec<Vec<f64>> = xs
        .iter()
        .map(|x| naive::predict(&model, x).unwrap())
        .collect();
    std::thread::scope(|s| {
        for (x, w) in xs.iter().zip(&want) {
            let model = Arc::clone(&model);
            s.spawn(move || {
                let mut p = Predictor::new(model);
                let mut y = [0.0; 2];
                for _ in 0..200 {
                    p.predict(x, &mut y).unwrap();
                    for (a, b) in y.iter().zip(w) {
                        assert!((a - b).abs() <= 1e-12 * b.abs().max(1.0));
                    }
                }
            });
        }
    });
    // A predictor can be moved to another thread.
    let mut p = Predictor::new(Arc::clone(&model));
    std::thread::spawn(move || p.predict(&[0.0; 6], &mut [0.0; 2]).unwrap())
        .join()
        .unwrap();
}

#[test]
fn kernels_can_be_chosen() {
    let p = Predictor::new(small());
    assert_eq!(p.kernel(), tme_core::Kernel::detect());
    let p = p.with_kernel(tme_core::Kernel::Portable).unwrap();
    assert_eq!(p.kernel(), tme_core::Kernel::Portable);
    if !tme_core::Kernel::Avx2Fma.is_available() {
        assert!(p.with_kernel(tme_core::Kernel::Avx2Fma).is_err());
    }
}

#[test]
fn batch_reports_the_first_bad_input_wherever_it_is() {
    let model = small();
    let p = model.n_inputs();
    let len = model.prediction_len();
    let n = 5;
    let xs: Vec<f64> = (0..n * p).map(|i| (i as f64 * 0.37).sin()).collect();
    let mut clean = vec![0.0; n * len];
    model
        .predict_batch(&xs, &mut clean, Parallelism::Sequential)
        .unwrap();
    for bad_at in 0..n * p {
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut x = xs.clone();
            x[bad_at] = bad;
            // a second bad value later in the same row must not hide the first
            if bad_at % p + 1 < p {
                x[bad_at + 1] = f64::NAN;
            }
            let mut ys = vec![SENTINEL; n * len];
            match model.predict_batch(&x, &mut ys, Parallelism::Sequential) {
                Err(Error::NonFinite {
                    argument, index, ..
                }) => assert_eq!((argument, index), ("xs", bad_at)),
                other => panic!("bad value at {bad_at}: {other:?}"),
            }
            let row = bad_at / p;
            assert_eq!(&ys[..row * len], &clean[..row * len]);
            assert!(ys[row * len..].iter().all(|&v| v == SENTINEL));
        }
    }
}

/// A FIFO would block `open` until a writer came, and a device such as /dev/zero never
/// ends: both are refused by their type, before anything is read.
#[cfg(unix)]
#[test]
fn non_regular_paths_are_refused_before_reading() {
    let dir = std::env::temp_dir().join(format!("tme-core-fifo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fifo = dir.join("model.fifo");
    let status = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .expect("mkfifo runs");
    assert!(status.success());
    let is_fifo = |err: &Error| {
        matches!(
            err,
            Error::NotAFile {
                found: "a FIFO",
                ..
            }
        )
    };
    let err = Model::load(&fifo).unwrap_err();
    assert!(is_fifo(&err), "{err:?}");
    assert!(err.to_string().contains("model.fifo"), "{err}");
    let err = tme_core::control::ControlConfig::load(&fifo).unwrap_err();
    assert!(is_fifo(&err), "{err:?}");
    let err = Model::load("/dev/zero").unwrap_err();
    assert!(
        matches!(
            &err,
            Error::NotAFile {
                found: "a character device",
                ..
            }
        ),
        "{err:?}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
