//! A counting global allocator proves that prediction and the control step allocate
//! nothing after construction, and that a hostile file cannot make loading allocate much.

use tme_core::control::{CommandMapper, ControlConfig, Controller, LowPass};
use tme_core::{Kernel, Model, Predictor};
use tme_testkit::{allocations, model_file, peak_bytes_during, Counting, Rng, Spec};

#[global_allocator]
static GLOBAL: Counting = Counting;

/// The tactile-sized tme model: 8 x 40 inputs, 6 experts of rank 2, 6 outputs.
fn tactile_spec() -> Spec {
    Spec {
        input_shape: vec![8, 40],
        n_experts: 6,
        n_outputs: 6,
        expert_ranks: vec![2; 6],
        ..Spec::small_tme()
    }
}

#[test]
fn the_counter_sees_allocations() {
    let before = allocations();
    let v = std::hint::black_box(vec![1u8; 100]);
    assert!(allocations() > before);
    drop(v);
}

#[test]
fn prediction_does_not_allocate() {
    for kind in ["tme", "trr", "tlr"] {
        let spec = Spec {
            kind,
            n_experts: if kind == "trr" { 1 } else { 3 },
            expert_ranks: vec![2, 1, 2],
            trr_covariance: true,
            input_shape: vec![8, 40],
            ..Spec::small_tme()
        };
        let model = Model::from_bytes(&model_file(&spec).to_bytes()).unwrap();
        let len = model.prediction_len();
        let k = model.n_experts();
        let d = model.n_outputs();
        let xs: Vec<Vec<f64>> = (0..10).map(|i| Rng::new(i).vec(320)).collect();
        let xs32: Vec<Vec<f32>> = xs
            .iter()
            .map(|x| x.iter().map(|&v| v as f32).collect())
            .collect();
        let mut bad = xs[0].clone();
        bad[17] = f64::NAN;
        let (mut y, mut g, mut cov) = (vec![0.0; len], vec![0.0; k], vec![0.0; d * d]);
        let mut y32 = vec![0.0f32; len];
        let kernels: Vec<Kernel> = [Kernel::Portable, Kernel::Avx2Fma]
            .into_iter()
            .filter(|k| k.is_available())
            .collect();
        for kernel in kernels {
            let mut p = Predictor::new(model.clone()).with_kernel(kernel).unwrap();
            let before = allocations();
            for i in 0..1000 {
                let x = &xs[i % xs.len()];
                p.predict(x, &mut y).unwrap();
                p.gate(x, &mut g).unwrap();
                p.predict_with_gate(x, &mut y, &mut g).unwrap();
                if kind != "tlr" {
                    p.predict_covariance(x, &mut y, &mut cov).unwrap();
                }
                p.predict_f32(&xs32[i % xs.len()], &mut y32).unwrap();
                // Error paths do not allocate either.
                assert!(p.predict(&bad, &mut y).is_err());
                assert!(p.predict(&x[1..], &mut y).is_err());
            }
            let during = allocations() - before;
            assert_eq!(
                during, 0,
                "{kind} {kernel:?}: {during} allocations in 1000 rounds of calls"
            );
            assert!(y.iter().all(|v| v.is_finite()));
        }
    }
}

#[test]
fn hostile_dimensions_do_not_allocate_much() {
    let mut f = model_file(&Spec::small_tme());
    f.set_meta("input_shape", "[100000, 100000]");
    let bytes = f.to_bytes();
    let (peak, loaded) = peak_bytes_during(|| Model::from_bytes(&bytes));
    assert!(loaded.is_err());
    assert!(
        peak < 1 << 20,
        "loading a hostile file peaked at {peak} bytes"
    );
    // For comparison, the real 8 x 40 model folds to a few hundred KB.
    let spec = Spec {
        input_shape: vec![8, 40],
        ..Spec::small_tme()
    };
    let bytes = model_file(&spec).to_bytes();
    let (peak, model) = peak_bytes_during(|| Model::from_bytes(&bytes).unwrap());
    assert!(peak < 1 << 20, "{peak}");
    drop(model);
}

/// Folding a tensor whose last mode is small builds its Khatri-Rao rows in blocks: a
/// small file (a trr of [256, 256, 1], rank 64) must not make loading hold rank x P
/// values (33 MB here, gigabytes for [4096, 4096, 1]), only a few copies of P.
#[test]
fn folding_a_small_last_mode_stays_near_p_values() {
    let spec = Spec {
        kind: "trr",
        input_shape: vec![256, 256, 1],
        n_experts: 1,
        n_outputs: 1,
        expert_ranks: vec![64],
        ..Spec::small_tme()
    };
    let bytes = model_file(&spec).to_bytes();
    let p = 256 * 256;
    let (peak, model) = peak_bytes_during(|| Model::from_bytes(&bytes).unwrap());
    // The parsed factors (under 0.3 MB), the folded weights in f64 and f32 with their
    // padding (8 + 8 values per row at most), one dense tensor and the block scratch
    // (P values each): well under 32 P f64 values, against 64 P for a whole K.
    assert!(peak < 32 * 8 * p, "loading peaked at {peak} bytes");
    drop(model);
}

/// Every path of `Controller::step` (valid frames, wrong lengths, NaN/Inf, a failed
/// prediction with the filter off and, with it on, after the filter accepted the frame,
/// a failed filter step) and of `LowPass::step` and `CommandMapper::step`, many times
/// over: no allocation.
#[test]
fn control_steps_do_not_allocate() {
    const STEPS: usize = 5_000;
    const ROUNDS: u64 = STEPS as u64 / 100;
    let spec = tactile_spec();
    let model = Model::from_bytes(&model_file(&spec).to_bytes()).unwrap();
    let text = |filter: &str, scale: f64| {
        format!(
            r#"{{"rate_hz": 1000, "filter": {filter}, "input_scale": {scale},
                "arm": {{"forward": {{"output": 0, "threshold": 0.2, "gain": 0.5}},
                        "backward": {{"output": 1, "threshold": 0.2, "gain": 0.5}},
                        "max_velocity": 0.25}},
                "hand": {{"close": {{"output": 2, "threshold": 0.2, "gain": 10}},
                         "open": {{"output": 3, "threshold": 0.2, "gain": 10}},
                         "max_rate": 20}},
                "holding": {{"enabled": true, "release_threshold": 0.3}}}}"#
        )
    };
    let mut rng = Rng::new(3);
    let frames: Vec<Vec<f64>> = (0..64).map(|_| rng.vec(320)).collect();
    let mut nan = frames[0].clone();
    nan[100] = f64::NAN;
    let mut inf = frames[1].clone();
    inf[0] = f64::INFINITY;
    // with input_scale 1e300, a frame of 1e10 overflows in the model input
    let overflow = vec![1e10; 320];
    let (huge, minus) = (vec![f64::MAX; 320], vec![-f64::MAX; 320]);
    for (config, filtered) in [
        (text(r#"{"cutoff_hz": 5}"#, 1e300), true),
        (text("null", 1e300), false),
    ] {
        let config = ControlConfig::from_json(&config).unwrap();
        let mut controller = Controller::new(model.clone(), config).unwrap();
        // A controller whose filter sees frames that overflow it (a valid frame enters
        // the filter state, so this one stays spoiled: every step fails).
        let mut spoiled = controller.clone();
        // With the filter on: a finite frame the filter accepts, whose scaled value
        // (1e10 * 1e300) overflows in the model input, so the predictor fails. Its own
        // controller, since the frame stays in the filter state.
        let mut overflowing = controller.clone();
        let mut filter = LowPass::new(320, 5.0, 1000.0).unwrap();
        let mut mapper = CommandMapper::new(&config).unwrap();
        let mut y = vec![0.0; 320];
        let small: Vec<Vec<f64>> = frames
            .iter()
            .map(|f| f.iter().map(|v| v * 1e-300).collect())
            .collect();
        let before = allocations();
        let mut contact = false;
        for i in 0..STEPS {
            let cmd = controller.step(&small[i % small.len()], contact);
            contact = cmd.hand_posture > 0.5;
            match i % 100 {
                0 => assert!(!controller.step(&nan, contact).valid),
                1 => assert!(!controller.step(&inf, contact).valid),
                2 => assert!(!controller.step(&small[0][..319], contact).valid),
                3 => assert!(!controller.step(&[], contact).valid),
                // a model input that overflows (without a filter: with one, this
                // valid frame would stay in its state for thousands of steps)
                4 if !filtered => assert!(!controller.step(&overflow, contact).valid),
                5 => {
                    spoiled.step(&huge, contact);
                    assert!(!spoiled.step(&minus, contact).valid);
                }
                6 if filtered => assert!(!overflowing.step(&overflow, contact).valid),
                _ => {}
            }
            filter.step(&frames[i % frames.len()], &mut y).unwrap();
            assert!(filter.step(&nan, &mut y).is_err());
            mapper.step(controller.activations(), contact);
            mapper.step(&y[..3], contact);
        }
        let during = allocations() - before;
        assert_eq!(during, 0, "{during} allocations in {STEPS} control steps");
        let stats = controller.stats();
        assert_eq!(stats.invalid_inputs, 4 * ROUNDS);
        let overflows = if filtered { 0 } else { ROUNDS };
        assert_eq!(stats.failed_predictions, overflows);
        assert_eq!(stats.steps, STEPS as u64 + 4 * ROUNDS + overflows);
        assert!(spoiled.stats().failed_predictions >= ROUNDS);
        if filtered {
            let s = overflowing.stats();
            assert_eq!((s.invalid_inputs, s.failed_predictions), (0, ROUNDS));
            assert!(overflowing.filter().unwrap().is_initialized());
        }
    }
}

/// The novelty guard's score and flag and the online adaptation (familiar and novel
/// frames, flag only and with the fallbacks): no allocation either.
#[test]
fn the_novelty_guard_does_not_allocate() {
    use tme_testkit::{control_config, f64_tensor};
    let spec = tactile_spec();
    let mut file = model_file(&spec);
    let mut rng = Rng::new(9);
    file.push(f64_tensor("novelty.basis", &[8, 8, 40], &rng.vec(8 * 320)));
    file.push(f64_tensor("novelty.variance", &[8], &[2.0; 8]));
    file.push(f64_tensor("novelty.residual", &[1], &[1.0]));
    file.push(f64_tensor("novelty.threshold", &[1], &[400.0]));
    let model = Model::from_bytes(&file.to_bytes()).unwrap();
    let frames: Vec<Vec<f64>> = (0..64)
        .map(|i| {
            let scale = if i % 2 == 0 { 0.01 } else { 100.0 };
            rng.vec(320).iter().map(|v| v * scale).collect()
        })
        .collect();
    for fallback in [false, true] {
        let extra = serde_json::json!({
            "novelty": {"fallback": fallback},
            "adaptation": {"fallback": fallback, "warn_rate": 0.01}
        });
        let config = ControlConfig::from_json(&control_config(1000.0, extra)).unwrap();
        let mut controller = Controller::new(model.clone(), config).unwrap();
        let before = allocations();
        for i in 0..5_000 {
            controller.step(&frames[i % frames.len()], false);
        }
        assert_eq!(allocations() - before, 0);
        // both paths ran: some steps flagged, not all
        let stats = controller.stats();
        let flagged = stats.novel_inputs + stats.shift_warnings;
        assert!(flagged > 0 && stats.novel_inputs < 5_000, "{stats:?}");
    }
}
