//! The fast paths (per-sample predictor with every available kernel, f32 path, batch
//! GEMM) against the naive evaluator on the CP factors, for random models.

mod tolerance;

use proptest::prelude::*;
use tme_core::{naive, Error, Kernel, Model, ModelKind, Parallelism, Predictor};
use tme_testkit::{model_file, Rng, Spec};
use tolerance::{assert_within, gamma, AbsModel, U32, U64};

fn kernels() -> Vec<Kernel> {
    [Kernel::Portable, Kernel::Avx2Fma]
        .into_iter()
        .filter(|k| k.is_available())
        .collect()
}

/// Checks every fast path of `model` against the naive evaluator on `n` random samples.
fn check_model(spec: &Spec, n: usize) {
    let model = Model::from_bytes(&model_file(spec).to_bytes()).expect("valid model");
    let p = model.n_inputs();
    let k = model.n_experts();
    let len = model.prediction_len();
    assert_eq!(p, spec.n_inputs());
    assert_eq!(model.n_outputs(), spec.d_out());
    let mut rng = Rng::new(spec.seed ^ 0x5eed);
    let xs: Vec<f64> = rng.vec(n * p).iter().map(|v| 2.0 * v).collect();

    // Every comparison below is within bounds derived from the sizes and the absolute
    // values of the summed terms (tolerance::AbsModel), not a fixed rtol: a
    // prediction near 0 made of large terms agrees only to what those terms allow.
    let abs = AbsModel::new(spec);
    let mut want_y = Vec::new();
    let mut want_g = Vec::new();
    let (mut tol_y, mut tol_g) = (Vec::new(), Vec::new());
    for x in xs.chunks_exact(p) {
        let y = naive::predict(&model, x).unwrap();
        let g = naive::gate_probabilities(&model, x).unwrap();
        assert_eq!(y.len(), len);
        assert_eq!(g.len(), k);
        // K quotients e_k / sum e, then summed: 2K + 1 roundings
        assert!((g.iter().sum::<f64>() - 1.0).abs() <= gamma(2 * k + 1, U64));
        want_y.extend(y);
        want_g.extend(g);
        let b = abs.bounds(&model, x, U64, 0.0);
        tol_y.extend(b.prediction);
        tol_g.extend(b.gate);
    }

    for kernel in kernels() {
        let mut pr = Predictor::new(model.clone()).with_kernel(kernel).unwrap();
        let tag = format!("{} {:?} {kernel:?}", spec.kind, spec.input_shape);
        let (mut y, mut g, mut y2, mut g2) =
            (vec![0.0; len], vec![0.0; k], vec![0.0; len], vec![0.0; k]);
        for (i, x) in xs.chunks_exact(p).enumerate() {
            let wy = &want_y[i * len..(i + 1) * len];
            let wg = &want_g[i * k..(i + 1) * k];
            let (ty, tg) = (&tol_y[i * len..(i + 1) * len], &tol_g[i * k..(i + 1) * k]);
            pr.predict(x, &mut y).unwrap();
            assert_within(&format!("{tag} predict"), &y, wy, ty);
            pr.gate(x, &mut g).unwrap();
            assert_within(&format!("{tag} gate"), &g, wg, tg);
            pr.predict_with_gate(x, &mut y2, &mut g2).unwrap();
            assert_within(&format!("{tag} predict_with_gate y"), &y2, wy, ty);
            assert_within(&format!("{tag} predict_with_gate g"), &g2, wg, tg);

            let x32: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            let x_rounded: Vec<f64> = x32.iter().map(|&v| v as f64).collect();
            let want32 = naive::predict(&model, &x_rounded).unwrap();
            let mut y32 = vec![0.0f32; len];
            pr.predict_f32(&x32, &mut y32).unwrap();
            let y32: Vec<f64> = y32.iter().map(|&v| v as f64).collect();
            // f32 weights, folded biases and sums; the result stored in f32
            let t32 = abs.bounds(&model, &x_rounded, U32, U32).prediction;
            assert_within(&format!("{tag} predict_f32"), &y32, &want32, &t32);

            let d = model.n_outputs();
            let mut cov = vec![0.0; d * d];
            if model.has_predictive_covariance() {
                let want = naive::predict_covariance(&model, x).unwrap();
                // The literal formula cancels terms of size |mu|^2: in the bound.
                let tc = abs.bounds(&model, x, U64, 0.0).covariance;
                pr.predict_covariance(x, &mut y, &mut cov).unwrap();
                assert_within(&format!("{tag} covariance"), &cov, &want, &tc);
                assert_within(&format!("{tag} covariance y"), &y, wy, ty);
                for a in 0..d {
                    assert!(cov[a * d + a] > 0.0, "{tag}: variance must be positive");
                    for b in 0..d {
                        assert_eq!(cov[a * d + b], cov[b * d + a], "{tag}: symmetric");
                    }
                }
            } else {
                let err = pr.predict_covariance(x, &mut y, &mut cov).unwrap_err();
                assert!(matches!(err, Error::Unsupported { .. }), "{err}");
                assert!(naive::predict_covariance(&model, x).is_err());
            }
        }
    }

    for (what, parallelism) in [
        ("predict_batch", Parallelism::Sequential),
        ("predict_batch threads", Parallelism::Threads(2)),
    ] {
        let mut ys = vec![0.0; n * len];
        model.predict_batch(&xs, &mut ys, parallelism).unwrap();
        assert_within(what, &ys, &want_y, &tol_y);
    }
    let mut gs = vec![0.0; n * k];
    model
        .gate_batch(&xs, &mut gs, Parallelism::Sequential)
        .unwrap();
    assert_within("gate_batch", &gs, &want_g, &tol_g);
    let mut probs = vec![0.0; n * k];
    let proba = model.predict_proba_batch(&xs, &mut probs, Parallelism::Sequential);
    if model.kind() == ModelKind::Tlr {
        proba.unwrap();
        assert_within("predict_proba_batch", &probs, &want_g, &tol_g);
    } else {
        assert!(matches!(proba, Err(Error::Unsupported { .. })));
    }
}

fn spec_strategy() -> impl Strategy<Value = Spec> {
    (
        prop_oneof![Just("tme"), Just("trr"), Just("tlr")],
        prop::collection::vec(1usize..=4, 1..=3),
        1usize..=4,
        1usize..=4,
        1usize..=3,
        prop::collection::vec(1usize..=3, 4),
        any::<bool>(),
        any::<bool>(),
        any::<u64>(),
    )
        .prop_map(
            |(kind, input_shape, k, n_outputs, gate_rank, ranks, mean, trr_cov, seed)| {
                let n_experts = match kind {
                    "tlr" => k.max(2),
                    "trr" => 1,
                    _ => k,
                };
                Spec {
                    kind,
                    input_shape,
                    n_experts,
                    n_outputs,
                    gate_rank,
                    expert_ranks: ranks[..n_experts.min(4)].to_vec(),
                    mean,
                    trr_covariance: trr_cov,
                    covariance_shift: 0.5,
                    seed,
                }
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(256))]

    #[test]
    fn fast_paths_match_the_naive_evaluator(spec in spec_strategy()) {
        check_model(&spec, 3);
    }
}

/// Column counts from 2 to 272, so every kernel block width and the multi-block
/// split are exercised (the random models stay below 21 columns).
#[test]
fn wide_and_narrow_models_match_the_naive_evaluator() {
    let cases: &[(&str, &[usize], usize, usize)] = &[
        ("tlr", &[5, 7], 2, 0),
        ("tlr", &[3, 1, 2], 9, 0),
        ("trr", &[35], 1, 13),
        ("tme", &[5, 7], 8, 12),
        ("tme", &[2, 3, 5], 16, 16),
        ("tme", &[8, 40], 6, 6),
        ("tlr", &[4, 4], 40, 0),
    ];
    for (i, &(kind, shape, k, d_out)) in cases.iter().enumerate() {
        let spec = Spec {
            kind,
            input_shape: shape.to_vec(),
            n_experts: k,
            n_outputs: d_out,
            gate_rank: 2,
            expert_ranks: (0..k).map(|e| 1 + e % 3).collect(),
            mean: i % 2 == 0,
            trr_covariance: true,
            covariance_shift: 0.5,
            seed: 1000 + i as u64,
        };
        check_model(&spec, 5);
    }
}

/// A batch larger than one GEMM chunk (1024 rows) still matches the predictor.
#[test]
fn batches_span_several_chunks() {
    let spec = Spec::small_tme();
    let model = Model::from_bytes(&model_file(&spec).to_bytes()).unwrap();
    let p = model.n_inputs();
    let n = 2500;
    let xs = Rng::new(3).vec(n * p);
    let mut ys = vec![0.0; n * 2];
    model
        .predict_batch(&xs, &mut ys, Parallelism::Sequential)
        .unwrap();
    let abs = AbsModel::new(&spec);
    let mut pr = Predictor::new(model.clone());
    let mut y = [0.0; 2];
    for (i, x) in xs.chunks_exact(p).enumerate() {
        let tol = abs.bounds(&model, x, U64, 0.0).prediction;
        pr.predict(x, &mut y).unwrap();
        assert_within(&format!("row {i}"), &ys[i * 2..i * 2 + 2], &y, &tol);
    }
}

/// An empty batch is valid and writes nothing.
#[test]
fn empty_batch_is_ok() {
    let model = Model::from_bytes(&model_file(&Spec::small_tme()).to_bytes()).unwrap();
    let mut ys: [f64; 0] = [];
    model
        .predict_batch(&[], &mut ys, Parallelism::Sequential)
        .unwrap();
    model
        .gate_batch(&[], &mut ys, Parallelism::Sequential)
        .unwrap();
}
