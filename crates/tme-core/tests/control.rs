//! The control module: the filter against its closed-form step responses, the mapper's
//! thresholds, gains, limits and holding assistance, the controller's safety behaviour,
//! and one test per class of configuration error.

use std::f64::consts::PI;

use serde_json::{json, Value};
use tme_core::control::{
    Command, CommandMapper, ControlConfig, Controller, HoldState, LowPass, MAX_CONFIG_BYTES,
};
use tme_core::{limits, Error, Model, Predictor};
use tme_testkit::{f64_tensor, model_file, FileSpec, Rng, Spec};

// ------------------------------------------------------------------- helpers

/// The configuration of the shared spec, as a JSON value to edit: the testkit's
/// configuration with the filter, the input scale, the posture range and holding.
fn base() -> Value {
    let extra = json!({
        "filter": {"cutoff_hz": 1.0},
        "input_scale": 1.0,
        "holding": {"enabled": true, "release_threshold": 0.3}
    });
    let mut v: Value = serde_json::from_str(&tme_testkit::control_config(100.0, extra))
        .expect("the testkit's configuration is JSON");
    for (key, value) in [
        ("posture_min", 0.0),
        ("posture_max", 1.0),
        ("initial_posture", 0.0),
    ] {
        v["hand"][key] = json!(value);
    }
    v
}

fn config(v: &Value) -> ControlConfig {
    ControlConfig::from_json(&v.to_string()).expect("valid configuration")
}

/// `base()` with the value at a dotted path replaced (or removed for `None`).
fn edited(path: &str, value: Option<Value>) -> Value {
    let mut v = base();
    let mut keys: Vec<&str> = path.split('.').collect();
    let last = keys.pop().unwrap();
    let mut node = &mut v;
    for k in keys {
        node = node.get_mut(k).unwrap();
    }
    let map = node.as_object_mut().unwrap();
    match value {
        Some(x) => {
            map.insert(last.to_string(), x);
        }
        None => {
            map.remove(last);
        }
    }
    v
}

/// A trr model with `n` inputs and `d_out` outputs, y_j = x_j (zero bias): the
/// activations are the model input, so commands can be predicted by hand.
fn identity_model(n: usize, d_out: usize) -> Model {
    let mut weights = vec![0.0; d_out * n];
    for j in 0..d_out.min(n) {
        weights[j * n + j] = 1.0;
    }
    let mut f = FileSpec::new("trr", &[n], 1, d_out);
    f.push(f64_tensor("expert.0.bias", &[d_out], &vec![0.0; d_out]));
    f.push(f64_tensor("expert.0.factor.0", &[d_out, 1, n], &weights));
    Model::from_bytes(&f.to_bytes()).unwrap()
}

/// A random tme model of the tactile size (8 x 40 inputs, K = 3, 6 outputs).
fn tactile_model() -> Model {
    let spec = Spec {
        input_shape: vec![8, 40],
        n_experts: 3,
        n_outputs: 6,
        expert_ranks: vec![2, 1, 2],
        ..Spec::small_tme()
    };
    Model::from_bytes(&model_file(&spec).to_bytes()).unwrap()
}

/// A smooth random stream: slow sinusoids around `center` plus noise.
fn stream(n: usize, p: usize, seed: u64, center: f64, amplitude: f64) -> Vec<Vec<f64>> {
    let mut rng = Rng::new(seed);
    let freq: Vec<f64> = (0..p).map(|_| 0.9 + 0.6 * rng.uniform()).collect();
    let phase: Vec<f64> = (0..p).map(|_| PI * rng.uniform()).collect();
    (0..n)
        .map(|i| {
            let t = i as f64 / 100.0;
            (0..p)
                .map(|c| {
                    center
                        + amplitude * (2.0 * PI * freq[c] * t + phase[c]).sin()
                        + 0.05 * rng.uniform()
                })
                .collect()
        })
        .collect()
}

fn assert_config_error(err: Error, key: &str, expected: &str, found: &str) {
    let text = err.to_string();
    match err {
        Error::Config {
            key: k,
            expected: e,
            found: f,
        } => {
            assert_eq!(k, key, "{text}");
            assert!(e.contains(expected), "expected {expected:?} in {text}");
            assert!(f.contains(found), "found {found:?} in {text}");
            if !key.is_empty() {
                assert!(text.contains(&format!("`{key}`")), "{text}");
            }
        }
        other => panic!("not a configuration error: {other:?}"),
    }
}

fn config_err(v: &Value) -> Error {
    ControlConfig::from_json(&v.to_string()).unwrap_err()
}

// -------------------------------------------------------------------- filter

/// (cutoff_hz, rate_hz, b0, a1) from `scipy.signal.butter(1, cutoff_hz, fs=rate_hz)`
/// (SciPy 1.x, printed with repr).
const SCIPY_BUTTER: [(f64, f64, f64, f64); 4] = [
    (1.0, 100.0, 0.03046874709125383, -0.9390625058174923),
    (1.0, 1000.0, 0.0031317642291927056, -0.9937364715416147),
    (10.0, 100.0, 0.24523727525278557, -0.5095254494944288),
    (40.0, 100.0, 0.7547627247472144, 0.5095254494944288),
];

#[test]
fn filter_coefficients_are_scipys() {
    for (fc, fs, b0, a1) in SCIPY_BUTTER {
        let f = LowPass::new(3, fc, fs).unwrap();
        let [g0, g1] = f.b();
        // scipy and the core each round fewer than 32 times from x = pi fc / fs (SciPy's
        // printed value adds none: repr round-trips), amplified by the relative
        // condition of b0 = K / (1 + K) and a1 = (K - 1) / (K + 1) in x, K = tan x
        // (tan's own: 2x / sin 2x); a1 loses digits as K nears 1
        let u = f64::EPSILON / 2.0;
        let g32 = 2.0 * 32.0 * u / (1.0 - 32.0 * u);
        let x = PI * fc / fs;
        let (k, tan_cond) = (x.tan(), 2.0 * x / (2.0 * x).sin());
        let cond_b = 1.0 + tan_cond / (1.0 + k);
        let cond_a = 1.0 + tan_cond * 2.0 * k / (1.0 - k * k).abs();
        assert!(
            (g0 - b0).abs() <= g32 * cond_b * b0.abs(),
            "{fc} {fs}: {g0} vs {b0}"
        );
        assert_eq!(g0, g1);
        let [one, h1] = f.a();
        assert_eq!(one, 1.0);
        assert!(
            (h1 - a1).abs() <= g32 * cond_a * a1.abs(),
            "{fc} {fs}: {h1} vs {a1}"
        );
        assert_eq!((f.cutoff_hz(), f.rate_hz(), f.n_channels()), (fc, fs, 3));
    }
}

/// y[n] = level + height * (1 - (1 - b0) p^n), p = 1 - 2 b0 = -a1, for a step of
/// `height` from the steady state `level`, n = 0 the first sample of the step.
#[test]
fn step_response_is_the_discrete_closed_form() {
    for (fc, fs, _, _) in SCIPY_BUTTER {
        let levels = [0.0, -3.0, 100.0];
        let heights = [1.0, 2.5, -40.0];
        let mut f = LowPass::new(3, fc, fs).unwrap();
        let mut y = [0.0; 3];
        f.step(&levels, &mut y).unwrap();
        assert_eq!(y, levels);
        let [b0, _] = f.b();
        let p = -f.a()[1];
        let x: Vec<f64> = levels.iter().zip(&heights).map(|(l, h)| l + h).collect();
        // Each filter step rounds within gamma(6) of |x| + |x'| + 3 |y| <= 5 (|l| + |h|)
        // and the recursion damps errors by p a step: 1 / (1 - p) = 1 / (2 b0) of them
        // add up; the closed form rounds p^n (2 log2 n + 1 multiplications) and 4 more
        let u = f64::EPSILON / 2.0;
        let gamma = |m: f64| m * u / (1.0 - m * u);
        for n in 0..5000 {
            f.step(&x, &mut y).unwrap();
            for c in 0..3 {
                let want = levels[c] + heights[c] * (1.0 - (1.0 - b0) * p.powi(n));
                let err = (y[c] - want).abs();
                let size = levels[c].abs() + heights[c].abs();
                let steps = 2.0 * f64::from(32 - (n as u32).leading_zeros()) + 5.0;
                let tol = gamma(6.0) * 5.0 * size / (2.0 * b0) + gamma(steps) * size;
                assert!(
                    err <= tol,
                    "fc {fc} fs {fs} n {n} channel {c}: {} vs {want} ({err:e})",
                    y[c]
                );
            }
        }
    }
}

/// Against the analytic continuous response 1 - exp(-2 pi fc t), t = n / fs.
///
/// With x = pi fc / fs, K = tan x (< 1 for fc < fs / 4), the discrete error is
/// e_d[n] = (1 - b0) p^n = exp(-2 n atanh K) / (1 + K) and the continuous one
/// e_c(t) = exp(-2 n x). Since atanh K >= K >= x, with d = atanh K - x:
///
///   0 <= y_d[n] - y_c(n / fs) = exp(-2nx) (1 - exp(-2nd) / (1 + K))
///                             <= exp(-2nx) (K + 2nd) <= K + d / (e x),
///
/// using exp(-a) >= 1 - a, 1 / (1 + K) >= 1 - K and max_t t exp(-t) = 1 / e. The
/// bound is about pi fc / fs (the bilinear filter leads by about half a sample) and,
/// for fc << fs, tight: at n = 0 the difference is b0 = K / (1 + K).
#[test]
fn step_response_is_within_the_derived_bound_of_the_continuous_one() {
    for (fc, fs) in [(1.0, 100.0), (1.0, 1000.0), (5.0, 100.0), (20.0, 100.0)] {
        let x = PI * fc / fs;
        let k = x.tan();
        assert!(k < 1.0);
        let d = k.atanh() - x;
        let bound = k + d / (std::f64::consts::E * x);
        let mut f = LowPass::new(1, fc, fs).unwrap();
        // Rounding: each step's error decays by p = 1 - 2 b0 a step, so at most a few
        // eps / (1 - p) accumulate.
        let tol = 4.0 * f64::EPSILON / (2.0 * f.b()[0]);
        let mut y = [0.0];
        f.step(&[0.0], &mut y).unwrap();
        let mut worst: f64 = 0.0;
        for n in 0..(20.0 * fs / fc) as i32 {
            f.step(&[1.0], &mut y).unwrap();
            let t = n as f64 / fs;
            let diff = y[0] - (1.0 - (-2.0 * PI * fc * t).exp());
            assert!(diff >= -tol, "fc {fc} fs {fs} n {n}: {diff}");
            assert!(
                diff <= bound + tol,
                "fc {fc} fs {fs} n {n}: {diff} > {bound}"
            );
            worst = worst.max(diff);
        }
        // For fc << fs the bound is tight: K + O(x^2) against the b0 = K / (1 + K) of n = 0.
        if x < 0.1 {
            assert!(worst >= 0.9 * bound, "the bound {bound} is loose: {worst}");
        }
        // at n = 0 the filter gives b0 = K / (1 + K) (one sum, one quotient) itself
        let b0 = k / (1.0 + k);
        assert!(
            (worst - b0).abs() <= 2.0 * 2.0 * f64::EPSILON / 2.0 * b0,
            "the worst is at n = 0"
        );
    }
}

#[test]
fn constant_input_passes_unchanged() {
    let mut rng = Rng::new(11);
    let x: Vec<f64> = (0..320).map(|_| 4095.0 * rng.uniform()).collect();
    let mut f = LowPass::new(320, 1.0, 1000.0).unwrap();
    let mut y = vec![0.0; 320];
    for _ in 0..10_000 {
        f.step(&x, &mut y).unwrap();
        assert_eq!(y, x);
    }
    // After a reset, the next frame is the new steady state: no transient.
    f.reset();
    assert!(!f.is_initialized());
    let x2: Vec<f64> = x.iter().map(|v| -v).collect();
    f.step(&x2, &mut y).unwrap();
    assert_eq!(y, x2);
    assert!(f.is_initialized());
}

#[test]
fn filter_refuses_bad_frames_and_keeps_its_state() {
    let frames = stream(50, 5, 3, 0.5, 1.0);
    let mut f = LowPass::new(5, 2.0, 100.0).unwrap();
    let mut fresh = f.clone();
    let (mut y, mut want) = (vec![0.0; 5], vec![0.0; 5]);
    for x in &frames[..20] {
        f.step(x, &mut y).unwrap();
        fresh.step(x, &mut want).unwrap();
    }
    for (at, bad) in [(0, f64::NAN), (2, f64::INFINITY), (4, f64::NEG_INFINITY)] {
        let mut x = frames[20].clone();
        x[at] = bad;
        y.fill(7.0);
        match f.step(&x, &mut y) {
            Err(Error::NonFinite {
                argument: "x",
                index,
                value,
            }) => {
                assert_eq!(index, at);
                assert!(value.is_nan() == bad.is_nan() && (bad.is_nan() || value == bad));
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(y, vec![7.0; 5], "y untouched");
    }
    // finite values whose differences overflow (on a filter of its own: `f` must
    // keep its state for the comparison below)
    let (huge, minus) = (vec![f64::MAX; 5], vec![-f64::MAX; 5]);
    let mut g = LowPass::new(5, 2.0, 100.0).unwrap();
    for _ in 0..3 {
        g.step(&huge, &mut y).unwrap(); // a constant, however large, is fine
        assert_eq!(y, huge);
    }
    y.fill(7.0);
    assert!(matches!(
        g.step(&minus, &mut y),
        Err(Error::Overflow { .. })
    ));
    assert_eq!(y, vec![7.0; 5], "y untouched");
    g.step(&huge, &mut y).unwrap();
    assert_eq!(y, huge, "the state was kept");
    assert!(matches!(
        f.step(&frames[20][..4], &mut y),
        Err(Error::Shape {
            argument: "x",
            found: 4,
            ..
        })
    ));
    assert!(matches!(
        f.step(&frames[20], &mut y[..3]),
        Err(Error::Shape {
            argument: "y",
            found: 3,
            ..
        })
    ));
    for x in &frames[20..] {
        f.step(x, &mut y).unwrap();
        fresh.step(x, &mut want).unwrap();
        assert_eq!(y, want, "the bad frames did not move the state");
    }
}

#[test]
fn filter_arguments_are_checked() {
    let cases: [(usize, f64, f64, &str, &str); 10] = [
        (0, 1.0, 100.0, "n_channels", "0"),
        (limits::MAX_INPUTS + 1, 1.0, 100.0, "n_channels", "16777217"),
        (3, 0.0, 100.0, "cutoff_hz", "0"),
        (3, 50.0, 100.0, "cutoff_hz", "50"),
        (3, f64::NAN, 100.0, "cutoff_hz", "NaN"),
        (3, 1.0, -100.0, "rate_hz", "-100"),
        (3, 1.0, f64::INFINITY, "rate_hz", "inf"),
        // a subnormal rate would give an infinite dt
        (3, 1e-320, 1e-310, "rate_hz", "1e-310"),
        (3, 1e-4, 1e-4, "rate_hz", "0.0001"),
        (3, 1.0, 2e6, "rate_hz", "2000000"),
    ];
    for (n, fc, fs, key, found) in cases {
        let err = LowPass::new(n, fc, fs).unwrap_err();
        assert_config_error(err, key, "", found);
    }
    let err = LowPass::new(3, 50.0, 100.0).unwrap_err();
    assert_eq!(
        err.to_string(),
        "control configuration `cutoff_hz`: expected a number in (0, rate_hz / 2) = (0, 50) \
         (below the Nyquist frequency), found 50"
    );
}

// -------------------------------------------------------------------- mapper

fn mapper(v: &Value) -> CommandMapper {
    CommandMapper::new(&config(v)).unwrap()
}

/// Each command checked with it is at most 64 roundings (up to 50 posture steps, the
/// gain, threshold and clamp) of numbers no larger than 4 (gains <= 1.5 times
/// |a - t| <= 2, a posture <= 1): within 64 u 4 / (1 - 64 u) of its exact value.
fn close(a: f64, b: f64) -> bool {
    let u = f64::EPSILON / 2.0;
    (a - b).abs() <= 4.0 * 64.0 * u / (1.0 - 64.0 * u)
}

#[test]
fn thresholds_and_gains() {
    // forward: threshold 0.2 gain 0.5; backward: 0.2, 0.5; close: 0.2, 1.5; open 0.2, 1.5
    let v = edited(
        "arm.backward",
        Some(json!({"output": 1, "threshold": -0.1, "gain": 0.25})),
    );
    let cases: [([f64; 4], f64, f64); 8] = [
        ([0.0, -0.5, 0.0, 0.0], 0.0, 0.0), // everything below threshold
        ([0.2, -0.1, 0.2, 0.2], 0.0, 0.0), // exactly at the thresholds
        ([0.4, -0.5, 0.0, 0.0], 0.5 * 0.2, 0.0), // forward only
        ([0.0, 0.3, 0.0, 0.0], -0.25 * 0.4, 0.0), // backward only (own threshold)
        ([0.4, 0.3, 0.0, 0.0], 0.5 * 0.2 - 0.25 * 0.4, 0.0), // both: the difference
        ([0.0, -1.0, 0.5, 0.0], 0.0, 1.5 * 0.3), // closing
        ([0.0, -1.0, 0.0, 0.6], 0.0, -1.5 * 0.4), // opening
        ([0.0, -1.0, 0.5, 0.4], 0.0, 1.5 * 0.3 - 1.5 * 0.2), // both
    ];
    for (a, v_arm, rate) in cases {
        let mut m = mapper(&v);
        let cmd = m.step(&a, false);
        assert!(cmd.valid);
        assert!(close(cmd.arm_velocity, v_arm), "{a:?}: {cmd:?}");
        assert!(close(cmd.hand_rate, rate), "{a:?}: {cmd:?}");
        assert!(
            close(cmd.hand_posture, rate.max(0.0) / 100.0),
            "{a:?}: {cmd:?}"
        );
        assert_eq!(cmd.hold, HoldState::Free);
    }
    // the drive is linear in the activation above the threshold
    let mut m = mapper(&base());
    let c1 = m.step(&[0.3, 0.0, 0.0, 0.0], false).arm_velocity;
    let c2 = m.step(&[0.4, 0.0, 0.0, 0.0], false).arm_velocity;
    assert!(close(c2, 2.0 * c1));
}

#[test]
fn velocity_and_rate_are_limited() {
    let mut m = mapper(&base());
    let cmd = m.step(&[100.0, 0.0, 100.0, 0.0], false);
    assert_eq!((cmd.arm_velocity, cmd.hand_rate), (0.25, 1.0));
    let cmd = m.step(&[0.0, 100.0, 0.0, 100.0], false);
    assert_eq!((cmd.arm_velocity, cmd.hand_rate), (-0.25, -1.0));
    // just under the limits they are proportional
    let cmd = m.step(&[0.2 + 0.49 / 1.0, 0.0, 0.2 + 0.66, 0.0], false);
    assert!(close(cmd.arm_velocity, 0.245) && close(cmd.hand_rate, 0.99));
}

#[test]
fn posture_integrates_and_stays_within_its_limits() {
    let v = edited("hand.posture_min", Some(json!(0.1)));
    let v = {
        let mut v = v;
        v["hand"]["posture_max"] = json!(0.8);
        v["hand"]["initial_posture"] = json!(0.5);
        v
    };
    let mut m = mapper(&v);
    assert_eq!(m.hand_posture(), 0.5);
    // hand_rate 0.6 / s at 100 Hz: + 0.006 a step
    for n in 1..=50 {
        let cmd = m.step(&[0.0, 0.0, 0.6, 0.0], false);
        let want = (0.5 + 0.006 * n as f64).min(0.8);
        assert!(close(cmd.hand_posture, want), "{n} {cmd:?}");
    }
    for _ in 0..100 {
        assert_eq!(m.step(&[0.0, 0.0, 0.6, 0.0], false).hand_posture, 0.8);
    }
    for _ in 0..200 {
        m.step(&[0.0, 0.0, 0.0, 5.0], false);
    }
    assert_eq!(m.hand_posture(), 0.1);
    m.reset();
    assert_eq!((m.hand_posture(), m.state()), (0.5, HoldState::Free));
}

/// (activations, contact) -> (hold state after the step, sign of hand_rate: -1, 0, 1).
fn run_script(m: &mut CommandMapper, script: &[([f64; 4], bool, HoldState, i32)]) {
    for (i, &(a, contact, hold, sign)) in script.iter().enumerate() {
        let before = m.hand_posture();
        let cmd = m.step(&a, contact);
        assert!(cmd.valid);
        assert_eq!(cmd.hold, hold, "step {i}: {cmd:?}");
        assert_eq!(m.state(), hold);
        let got = if cmd.hand_rate > 0.0 {
            1
        } else if cmd.hand_rate < 0.0 {
            -1
        } else {
            0
        };
        assert_eq!(got, sign, "step {i}: {cmd:?}");
        assert!(close(
            cmd.hand_posture,
            (before + cmd.hand_rate / 100.0).clamp(0.0, 1.0)
        ));
    }
}

#[test]
fn holding_assistance_transitions() {
    use HoldState::*;
    let mut m = mapper(&base());
    const CLOSE: [f64; 4] = [0.0, 0.0, 0.8, 0.0];
    const REST: [f64; 4] = [0.0, 0.0, 0.0, 0.0];
    const WEAK_OPEN: [f64; 4] = [0.0, 0.0, 0.0, 0.28]; // above open threshold 0.2, below release 0.3
    const AT_RELEASE: [f64; 4] = [0.0, 0.0, 0.0, 0.3]; // not above: still held
    const OPEN: [f64; 4] = [0.0, 0.0, 0.0, 0.9];
    run_script(
        &mut m,
        &[
            (CLOSE, false, Free, 1),        // closing, no contact yet
            (WEAK_OPEN, false, Free, -1),   // free: opening applies
            (CLOSE, true, Holding, 1),      // contact: holding, closing still applies
            (WEAK_OPEN, true, Holding, 0),  // opening suppressed
            (AT_RELEASE, true, Holding, 0), // at the release threshold: still held
            (REST, false, Holding, 0),      // contact lost without a release command: held
            (WEAK_OPEN, false, Holding, 0),
            (CLOSE, true, Holding, 1),
            (OPEN, true, Releasing, -1), // clear opening: release, it applies now
            (CLOSE, true, Releasing, 1), // contact persists: no re-grasp
            (REST, true, Releasing, 0),
            (WEAK_OPEN, true, Releasing, -1), // opening is not suppressed while releasing
            (REST, false, Free, 0),           // contact ended: free
            (WEAK_OPEN, false, Free, -1),
            (CLOSE, true, Holding, 1), // a new grasp
        ],
    );
    // contact and a clear opening command on the same step: hold, then release at once
    let mut m = mapper(&base());
    run_script(
        &mut m,
        &[(OPEN, true, Releasing, -1), (REST, false, Free, 0)],
    );
}

#[test]
fn without_assistance_contact_is_ignored() {
    use HoldState::*;
    let v = edited(
        "holding",
        Some(json!({"enabled": false, "release_threshold": 0.3})),
    );
    let mut m = mapper(&v);
    run_script(
        &mut m,
        &[
            ([0.0, 0.0, 0.8, 0.0], true, Free, 1),
            ([0.0, 0.0, 0.0, 0.28], true, Free, -1), // a weak opening opens the hand
            ([0.0, 0.0, 0.0, 0.9], true, Free, -1),
            ([0.0, 0.0, 0.0, 0.0], false, Free, 0),
        ],
    );
    // `holding` omitted or null: no assistance either
    for v in [
        edited("holding", None),
        edited("holding", Some(Value::Null)),
    ] {
        let c = config(&v);
        assert!(!c.holding.enabled);
        let mut m = CommandMapper::new(&c).unwrap();
        m.step(&[0.0, 0.0, 0.8, 0.0], true);
        assert_eq!(m.step(&[0.0, 0.0, 0.0, 0.28], true).hold, Free);
    }
}

#[test]
fn bad_activations_give_the_safe_command() {
    let mut m = mapper(&base());
    m.step(&[0.0, 0.0, 0.9, 0.0], true);
    let good = m.step(&[0.5, 0.0, 0.9, 0.0], true);
    assert_eq!(good.hold, HoldState::Holding);
    let bads: [&[f64]; 5] = [
        &[0.5, 0.0, 0.9],
        &[],
        &[f64::NAN, 0.0, 0.9, 0.0],
        &[0.5, 0.0, 0.9, f64::INFINITY],
        &[0.5, 0.0, 0.9, 0.0, f64::NEG_INFINITY], // an unused extra value is checked too
    ];
    for bad in bads {
        let cmd = m.step(bad, false);
        assert_eq!(
            cmd,
            Command {
                arm_velocity: 0.0,
                hand_rate: 0.0,
                hand_posture: good.hand_posture,
                hold: HoldState::Holding,
                valid: false,
                flags: 0,
            },
            "{bad:?}"
        );
        assert_eq!(cmd, m.held());
    }
    // extra finite activations are ignored
    let cmd = m.step(&[0.5, 0.0, 0.9, 0.0, 123.0, -4.0], true);
    assert!(cmd.valid && close(cmd.arm_velocity, 0.15));
    assert_eq!(m.required_activations(), 4);
    // drives that overflow on both sides of a pair: inf - inf
    let mut v = base();
    v["arm"]["forward"]["gain"] = json!(1e6);
    v["arm"]["backward"]["gain"] = json!(1e6);
    let mut m = mapper(&v);
    let cmd = m.step(&[f64::MAX, f64::MAX, 0.0, 0.0], false);
    assert!(!cmd.valid && cmd.arm_velocity == 0.0);
    let cmd = m.step(&[f64::MAX, 0.0, 0.0, 0.0], false); // one side: the limit
    assert!(cmd.valid && cmd.arm_velocity == 0.25);
}

// ---------------------------------------------------------------- controller

fn tactile_config() -> ControlConfig {
    let mut v = base();
    v["rate_hz"] = json!(1000.0);
    v["filter"] = json!({"cutoff_hz": 5.0});
    v["input_scale"] = json!(0.5);
    v["hand"]["open"]["output"] = json!(5);
    // activations of order 5 at 1 kHz: a fast hand, so that a few seconds of stream
    // open and close it fully
    v["hand"]["max_rate"] = json!(20.0);
    v["hand"]["close"]["gain"] = json!(10.0);
    v["hand"]["open"]["gain"] = json!(10.0);
    config(&v)
}

#[test]
fn controller_is_its_parts_composed() {
    let model = tactile_model();
    let cfg = tactile_config();
    let mut controller = Controller::new(model.clone(), cfg).unwrap();
    let mut filter = LowPass::new(320, 5.0, 1000.0).unwrap();
    let mut predictor = Predictor::new(model);
    let mut mapper = CommandMapper::new(&cfg).unwrap();
    let (mut y, mut a) = (vec![0.0; 320], vec![0.0; 6]);
    assert_eq!(controller.activations(), &[0.0; 6][..]);
    let mut contact = false;
    let mut states = std::collections::HashSet::new();
    for frame in stream(3000, 320, 5, 0.0, 3.0) {
        filter.step(&frame, &mut y).unwrap();
        for v in y.iter_mut() {
            *v *= 0.5;
        }
        predictor.predict(&y, &mut a).unwrap();
        let want = mapper.step(&a, contact);
        let got = controller.step(&frame, contact);
        assert_eq!(got, want);
        assert_eq!(controller.activations(), &a[..]);
        contact = got.hand_posture > 0.3;
        states.insert(got.hold);
    }
    assert_eq!(controller.stats().steps, 3000);
    assert_eq!(controller.stats().invalid_inputs, 0);
    assert_eq!(states.len(), 3, "{states:?}");
}

#[test]
fn bad_frames_give_the_safe_command_are_counted_and_leave_the_filter_alone() {
    let model = tactile_model();
    let mut controller = Controller::new(model.clone(), tactile_config()).unwrap();
    let mut fresh = controller.clone();
    let frames = stream(600, 320, 8, 0.0, 3.0);
    let mut contact = false;
    for frame in &frames[..300] {
        let cmd = controller.step(frame, contact);
        assert_eq!(fresh.step(frame, contact), cmd);
        contact = cmd.hand_posture > 0.3;
    }
    let last = controller.step(&frames[300], contact);
    fresh.step(&frames[300], contact);
    let activations = controller.activations().to_vec();
    let mut bads: Vec<Vec<f64>> = vec![vec![], frames[301][..319].to_vec(), {
        let mut f = frames[301].clone();
        f.push(0.0);
        f
    }];
    for (at, value) in [
        (0, f64::NAN),
        (137, f64::INFINITY),
        (319, f64::NEG_INFINITY),
    ] {
        let mut f = frames[301].clone();
        f[at] = value;
        bads.push(f);
    }
    for (i, bad) in bads.iter().enumerate() {
        let cmd = controller.step(bad, !contact);
        assert!(!cmd.valid, "{i}");
        assert_eq!((cmd.arm_velocity, cmd.hand_rate), (0.0, 0.0), "{i}");
        assert_eq!((cmd.hand_posture, cmd.hold), (last.hand_posture, last.hold));
        assert_eq!(controller.activations(), &activations[..]);
    }
    let stats = controller.stats();
    assert_eq!(
        (stats.steps, stats.invalid_inputs, stats.failed_predictions),
        (301 + bads.len() as u64, bads.len() as u64, 0)
    );
    for frame in &frames[301..] {
        let cmd = controller.step(frame, contact);
        assert!(cmd.valid);
        assert_eq!(cmd, fresh.step(frame, contact));
        contact = cmd.hand_posture > 0.3;
    }
}

#[test]
fn failed_predictions_give_the_safe_command_are_counted_and_the_loop_goes_on() {
    // No filter, a large scale: a finite frame whose model input overflows.
    let mut v = base();
    v["filter"] = Value::Null;
    v["input_scale"] = json!(1e10);
    let mut controller = Controller::new(identity_model(4, 4), config(&v)).unwrap();
    let good = [0.0, 0.0, 0.9e-10, 0.0]; // 0.9 on output 2: closing
    let first = controller.step(&good, false);
    assert!(first.valid && first.hand_rate > 0.0);
    let cmd = controller.step(&[0.0, 1e300, 0.0, 0.0], false);
    assert_eq!(cmd, controller.mapper().held());
    assert!(!cmd.valid && cmd.hand_posture == first.hand_posture);
    assert_eq!(controller.activations(), &[0.0, 0.0, 0.9, 0.0][..]);
    let s = controller.stats();
    assert_eq!((s.steps, s.invalid_inputs, s.failed_predictions), (2, 0, 1));
    let next = controller.step(&good, false);
    assert!(next.valid && next.hand_posture > first.hand_posture);

    // With a filter: finite frames whose filtering overflows. Also a failure, and the
    // filter state is kept.
    let mut controller = Controller::new(identity_model(4, 4), config(&base())).unwrap();
    let mut fresh = controller.clone();
    let big = [f64::MAX, 0.0, 0.0, 0.0];
    let ones = [0.5, 0.0, 0.0, 0.0];
    controller.step(&big, false);
    fresh.step(&big, false);
    // -MAX - MAX overflows in the filter
    let cmd = controller.step(&[-f64::MAX, 0.0, 0.0, 0.0], false);
    assert!(!cmd.valid);
    let s = controller.stats();
    assert_eq!((s.invalid_inputs, s.failed_predictions), (0, 1));
    assert_eq!(controller.step(&ones, false), fresh.step(&ones, false));
}

#[test]
fn a_failed_mapping_keeps_the_last_activations() {
    // No filter, gains of 1e6: activations of f64::MAX on both arm outputs are a
    // valid prediction whose drives overflow on both sides (inf - inf): the mapper
    // refuses them, and activations() must keep the last accepted prediction.
    let mut v = base();
    v["filter"] = Value::Null;
    v["arm"]["forward"]["gain"] = json!(1e6);
    v["arm"]["backward"]["gain"] = json!(1e6);
    let mut controller = Controller::new(identity_model(4, 4), config(&v)).unwrap();
    let good = [0.3, 0.0, 0.9, 0.0];
    let first = controller.step(&good, false);
    assert!(first.valid);
    assert_eq!(controller.activations(), &good[..]);
    let cmd = controller.step(&[f64::MAX, f64::MAX, 0.0, 0.0], false);
    assert!(!cmd.valid);
    assert_eq!(cmd, controller.mapper().held());
    assert_eq!(controller.activations(), &good[..]);
    let s = controller.stats();
    assert_eq!((s.steps, s.invalid_inputs, s.failed_predictions), (2, 0, 1));
    // and the next valid step takes its own prediction
    let next = [0.0, 0.5, 0.0, 0.0];
    assert!(controller.step(&next, false).valid);
    assert_eq!(controller.activations(), &next[..]);
}

#[test]
fn a_bad_first_frame_leaves_the_filter_uninitialised() {
    // Bad frames before any valid one: the filter must start from the first valid
    // frame, exactly as a fresh controller fed only the valid frames.
    let model = tactile_model();
    let frames = stream(400, 320, 11, 0.0, 3.0);
    let mut nan = frames[0].clone();
    nan[7] = f64::NAN;
    let mut inf = frames[1].clone();
    inf[300] = f64::NEG_INFINITY;
    let mut controller = Controller::new(model.clone(), tactile_config()).unwrap();
    let mut fresh = Controller::new(model, tactile_config()).unwrap();
    for bad in [&nan, &inf, &nan] {
        let cmd = controller.step(bad, false);
        assert!(!cmd.valid);
        assert!(!controller.filter().unwrap().is_initialized());
    }
    assert_eq!(controller.activations(), &[0.0; 6][..]);
    let mut contact = false;
    for frame in &frames[2..] {
        let cmd = controller.step(frame, contact);
        assert!(cmd.valid);
        assert_eq!(cmd, fresh.step(frame, contact));
        assert_eq!(controller.activations(), fresh.activations());
        contact = cmd.hand_posture > 0.3;
    }
    let s = controller.stats();
    assert_eq!((s.invalid_inputs, s.failed_predictions), (3, 0));

    // The filter on its own, the same.
    let mut f = LowPass::new(320, 5.0, 1000.0).unwrap();
    let mut clean = LowPass::new(320, 5.0, 1000.0).unwrap();
    let (mut y, mut want) = (vec![0.0; 320], vec![0.0; 320]);
    assert!(f.step(&nan, &mut y).is_err());
    assert!(!f.is_initialized());
    for frame in &frames[2..50] {
        f.step(frame, &mut y).unwrap();
        clean.step(frame, &mut want).unwrap();
        assert_eq!(y, want);
    }
}

#[test]
fn controller_checks_the_configuration_against_the_model() {
    let err = Controller::new(
        identity_model(4, 4),
        config(&edited("hand.open.output", Some(json!(4)))),
    )
    .unwrap_err();
    assert_eq!(
        err.to_string(),
        "control configuration `hand.open.output`: expected an output index below the trr \
         model's n_outputs = 4, found 4"
    );
    let spec = Spec {
        kind: "tlr",
        ..Spec::small_tme()
    };
    let tlr = Model::from_bytes(&model_file(&spec).to_bytes()).unwrap();
    let err = Controller::new(tlr, config(&base())).unwrap_err();
    assert_config_error(err, "arm.forward.output", "tlr classifier", "0");
    // a configuration edited in code is validated again
    let mut cfg = config(&base());
    cfg.arm.max_velocity = f64::NAN;
    assert_config_error(
        Controller::new(identity_model(4, 4), cfg).unwrap_err(),
        "arm.max_velocity",
        "(0, 1000000]",
        "NaN",
    );
    assert_config_error(
        CommandMapper::new(&cfg).unwrap_err(),
        "arm.max_velocity",
        "(0, 1000000]",
        "NaN",
    );
}

#[test]
fn reset_starts_over() {
    let mut controller = Controller::new(tactile_model(), tactile_config()).unwrap();
    let frames = stream(500, 320, 2, 0.0, 3.0);
    let run = |c: &mut Controller| -> Vec<Command> {
        let mut contact = false;
        frames
            .iter()
            .map(|f| {
                let cmd = c.step(f, contact);
                contact = cmd.hand_posture > 0.3;
                cmd
            })
            .collect()
    };
    let first = run(&mut controller);
    controller.step(&[f64::NAN; 320], false);
    controller.reset();
    assert_eq!(controller.stats(), Default::default());
    assert_eq!(controller.activations(), &[0.0; 6][..]);
    assert!(!controller.filter().unwrap().is_initialized());
    assert_eq!(controller.mapper().state(), HoldState::Free);
    assert_eq!(run(&mut controller), first);
}

// ------------------------------------------------------- configuration errors

#[test]
fn config_round_trips_and_fills_defaults() {
    let c = config(&base());
    assert_eq!(ControlConfig::from_json(&c.to_json()).unwrap(), c);
    let text = c.to_json();
    let keys: Vec<usize> = ["rate_hz", "filter", "input_scale", "arm", "hand", "holding"]
        .iter()
        .map(|k| text.find(&format!("\"{k}\"")).unwrap())
        .collect();
    assert!(
        keys.windows(2).all(|w| w[0] < w[1]),
        "document order: {text}"
    );

    let mut v = base();
    let o = v.as_object_mut().unwrap();
    o.remove("filter");
    o.remove("input_scale");
    o.remove("holding");
    for k in ["posture_min", "posture_max", "initial_posture"] {
        v["hand"].as_object_mut().unwrap().remove(k);
    }
    let c = config(&v);
    assert_eq!(c.filter, None);
    assert_eq!(c.input_scale, 1.0);
    assert!(!c.holding.enabled);
    assert_eq!(c.holding.release_threshold, c.hand.open.threshold);
    assert_eq!(
        (
            c.hand.posture_min,
            c.hand.posture_max,
            c.hand.initial_posture
        ),
        (0.0, 1.0, 0.0)
    );
    assert!(c.to_json().contains("\"filter\": null"));
    assert_eq!(ControlConfig::from_json(&c.to_json()).unwrap(), c);
    v["holding"] = json!({});
    v["hand"]["posture_min"] = json!(-1.0);
    let c = config(&v);
    assert!(c.holding.enabled);
    assert_eq!(c.hand.initial_posture, -1.0);
}

#[test]
fn config_error_json_syntax() {
    for (text, found) in [
        ("{", "EOF while parsing an object at line 1 column 1"),
        ("{\"rate_hz\": 100,}", "trailing comma at line 1 column 17"),
        ("{\"rate_hz\": NaN}", "expected value at line 1 column 13"),
        ("{\"rate_hz\": 1e999}", "number out of range"),
        ("", "EOF while parsing a value"),
    ] {
        let err = ControlConfig::from_json(text).unwrap_err();
        assert_config_error(err, "", "a JSON document", found);
    }
    let err = ControlConfig::from_json("{").unwrap_err();
    assert!(err
        .to_string()
        .starts_with("control configuration: expected a JSON document, found invalid JSON ("));
}

#[test]
fn config_error_not_an_object() {
    for (text, found) in [
        ("[]", "an array"),
        ("3", "3"),
        ("null", "null"),
        ("\"x\"", "the string \"x\""),
    ] {
        assert_config_error(
            ControlConfig::from_json(text).unwrap_err(),
            "",
            "a JSON object",
            found,
        );
    }
    assert_config_error(
        config_err(&edited("arm", Some(json!(1)))),
        "arm",
        "an object",
        "1",
    );
    assert_config_error(
        config_err(&edited("arm.forward", Some(json!([0, 0.2, 0.5])))),
        "arm.forward",
        "an object",
        "an array",
    );
    assert_config_error(
        config_err(&edited("filter", Some(json!(1.0)))),
        "filter",
        "an object",
        "1",
    );
}

#[test]
fn config_error_missing_key() {
    for (path, expected) in [
        ("rate_hz", "a number"),
        ("arm", "an object"),
        ("hand", "an object"),
        ("arm.backward", "an object"),
        ("arm.max_velocity", "a number"),
        ("hand.max_rate", "a number"),
        ("hand.close.output", "a non-negative integer"),
        ("hand.close.threshold", "a number"),
        ("hand.open.gain", "a number"),
        ("filter.cutoff_hz", "a number"),
    ] {
        assert_config_error(
            config_err(&edited(path, None)),
            path,
            expected,
            "missing key",
        );
    }
}

#[test]
fn config_error_unknown_key() {
    for (path, expected) in [
        (
            "speed",
            "`rate_hz`, `filter`, `input_scale`, `arm`, `hand`, `holding`",
        ),
        ("arm.forward.offset", "`output`, `threshold`, `gain`"),
        ("hand.wrist", "`close`, `open`, `max_rate`"),
        ("holding.mode", "`enabled`, `release_threshold`"),
        ("filter.order", "`cutoff_hz`"),
    ] {
        let err = config_err(&edited(path, Some(json!(1))));
        assert_config_error(err, path, expected, "an unknown key");
    }
}

#[test]
fn config_error_wrong_type() {
    for (path, value, expected, found) in [
        ("rate_hz", json!("fast"), "a number", "the string \"fast\""),
        ("input_scale", json!(true), "a number", "true"),
        ("arm.forward.gain", json!([1]), "a number", "an array"),
        (
            "hand.close.output",
            json!(1.5),
            "a non-negative integer",
            "1.5",
        ),
        (
            "hand.close.output",
            json!(-1),
            "a non-negative integer",
            "-1",
        ),
        (
            "hand.close.output",
            json!("2"),
            "a non-negative integer",
            "the string \"2\"",
        ),
        ("holding.enabled", json!(1), "true or false", "1"),
        ("hand.max_rate", Value::Null, "a number", "null"),
        (
            "rate_hz",
            json!("a".repeat(100)),
            "a number",
            "aaaaaaaaaa...",
        ),
    ] {
        assert_config_error(
            config_err(&edited(path, Some(value))),
            path,
            expected,
            found,
        );
    }
}

#[test]
fn config_error_out_of_range() {
    for (path, value, expected, found) in [
        (
            "rate_hz",
            json!(0.0),
            "a number in [0.001, 1000000] (Hz)",
            "0",
        ),
        ("rate_hz", json!(-100), "[0.001, 1000000]", "-100"),
        ("input_scale", json!(0), "a finite number > 0", "0"),
        (
            "filter.cutoff_hz",
            json!(50.0),
            "(0, rate_hz / 2) = (0, 50)",
            "50",
        ),
        ("filter.cutoff_hz", json!(-1), "(0, rate_hz / 2)", "-1"),
        (
            "arm.forward.gain",
            json!(-0.5),
            "a number in [0, 1000000]",
            "-0.5",
        ),
        (
            "arm.max_velocity",
            json!(0),
            "a number in (0, 1000000]",
            "0",
        ),
        ("hand.max_rate", json!(-1), "(0, 1000000]", "-1"),
        (
            "hand.posture_max",
            json!(0.0),
            "> hand.posture_min (0)",
            "0",
        ),
        (
            "hand.initial_posture",
            json!(1.5),
            "[hand.posture_min, hand.posture_max] = [0, 1]",
            "1.5",
        ),
        ("hand.initial_posture", json!(-0.1), "[0, 1]", "-0.1"),
        // beyond the magnitude bound of 1e6
        (
            "arm.forward.gain",
            json!(1.5e6),
            "a number in [0, 1000000]",
            "1500000",
        ),
        ("hand.open.gain", json!(1e300), "[0, 1000000]", "1e300"),
        (
            "arm.backward.threshold",
            json!(-1e300),
            "a number in [-1000000, 1000000]",
            "-1e300",
        ),
        (
            "hand.close.threshold",
            json!(2e6),
            "[-1000000, 1000000]",
            "2000000",
        ),
        (
            "arm.max_velocity",
            json!(1e300),
            "a number in (0, 1000000]",
            "1e300",
        ),
        ("hand.max_rate", json!(1e7), "(0, 1000000]", "10000000"),
        (
            "hand.posture_min",
            json!(-2e6),
            "[-1000000, 1000000]",
            "-2000000",
        ),
        (
            "hand.posture_max",
            json!(1e30),
            "> hand.posture_min (0) and <= 1000000",
            "1e30",
        ),
        (
            "holding.release_threshold",
            json!(2e6),
            "[hand.open.threshold, 1000000] = [0.2, 1000000]",
            "2000000",
        ),
    ] {
        assert_config_error(
            config_err(&edited(path, Some(value))),
            path,
            expected,
            found,
        );
    }
    // the filter's range follows the rate
    let mut v = edited("filter.cutoff_hz", Some(json!(400.0)));
    v["rate_hz"] = json!(1000.0);
    config(&v);
    v["rate_hz"] = json!(500.0);
    assert_config_error(config_err(&v), "filter.cutoff_hz", "(0, 250)", "400");
    // non-finite values set in code (JSON has none)
    let mut c = config(&base());
    c.hand.close.threshold = f64::INFINITY;
    assert_config_error(
        c.validate().unwrap_err(),
        "hand.close.threshold",
        "a number in [-1000000, 1000000]",
        "inf",
    );
    for (set, key, found) in [
        (
            (|c: &mut ControlConfig| c.arm.forward.gain = f64::MAX) as fn(&mut ControlConfig),
            "arm.forward.gain",
            "1.7976931348623157e308",
        ),
        (|c| c.arm.forward.gain = f64::NAN, "arm.forward.gain", "NaN"),
        (
            |c| c.hand.open.threshold = -f64::MAX,
            "hand.open.threshold",
            "-1.7976931348623157e308",
        ),
        (|c| c.hand.max_rate = f64::NAN, "hand.max_rate", "NaN"),
        (
            |c| c.hand.posture_max = f64::INFINITY,
            "hand.posture_max",
            "inf",
        ),
        (|c| c.hand.posture_min = f64::NAN, "hand.posture_min", "NaN"),
    ] {
        let mut c = config(&base());
        set(&mut c);
        assert_config_error(c.validate().unwrap_err(), key, "", found);
    }
    let mut c = config(&base());
    c.holding.release_threshold = f64::NAN;
    assert_config_error(
        c.validate().unwrap_err(),
        "holding.release_threshold",
        "[hand.open.threshold, 1000000]",
        "NaN",
    );
    // the largest values still map to finite commands
    let mut v = base();
    v["filter"] = Value::Null;
    for ch in ["forward", "backward"] {
        v["arm"][ch]["gain"] = json!(1e6);
        v["arm"][ch]["threshold"] = json!(-1e6);
    }
    v["arm"]["max_velocity"] = json!(1e6);
    v["hand"]["max_rate"] = json!(1e6);
    v["hand"]["posture_min"] = json!(-1e6);
    v["hand"]["posture_max"] = json!(1e6);
    v["holding"]["release_threshold"] = json!(1e6);
    let mut m = mapper(&v);
    let cmd = m.step(&[1e6, -1e6, 0.0, 0.0], false);
    assert!(cmd.valid && cmd.arm_velocity == 1e6, "{cmd:?}");
}

#[test]
fn a_subnormal_or_extreme_rate_is_refused() {
    // 1e-310 is a positive finite number, but dt = 1 / 1e-310 = inf: before the rate
    // range, this configuration validated and every posture was NaN with valid = true.
    for rate in [1e-310, 5e-324, 1e-4, 1.5e6, 1e300] {
        let mut v = edited("rate_hz", Some(json!(rate)));
        v["filter"] = Value::Null;
        assert_config_error(
            config_err(&v),
            "rate_hz",
            "a number in [0.001, 1000000] (Hz)",
            "",
        );
        let mut c = config(&base());
        c.rate_hz = rate;
        c.filter = None;
        assert!(c.validate().is_err(), "{rate}");
        assert!(CommandMapper::new(&c).is_err(), "{rate}");
    }
    let mut v = edited("rate_hz", Some(json!(1e-310)));
    v["filter"] = Value::Null;
    assert_eq!(
        config_err(&v).to_string(),
        "control configuration `rate_hz`: expected a number in [0.001, 1000000] (Hz), \
         found 1e-310"
    );
    // the ends of the range are valid, and give finite postures
    for rate in [1e-3, 1e6] {
        let mut v = edited("rate_hz", Some(json!(rate)));
        v["filter"] = Value::Null;
        let mut m = mapper(&v);
        let cmd = m.step(&[0.0, 0.0, 0.9, 0.0], false);
        assert!(cmd.valid && cmd.hand_posture.is_finite() && cmd.hand_posture > 0.0);
    }
}

#[test]
fn a_release_threshold_below_the_open_threshold_is_refused() {
    // Below hand.open.threshold, an open activation between the two releases a held
    // grasp while its opening drive is still zero: noise could drop the object.
    let err = config_err(&edited("holding.release_threshold", Some(json!(0.1))));
    assert_eq!(
        err.to_string(),
        "control configuration `holding.release_threshold`: expected a number in \
         [hand.open.threshold, 1000000] = [0.2, 1000000] (below the open threshold, an \
         activation that does not drive the opening would release a held grasp), found 0.1"
    );
    // also when holding is off (turning it on must not make the configuration unsafe)
    let mut v = edited(
        "holding",
        Some(json!({"enabled": false, "release_threshold": 0.1})),
    );
    assert_config_error(
        config_err(&v),
        "holding.release_threshold",
        "[hand.open.threshold",
        "0.1",
    );
    // it follows the open threshold
    v["hand"]["open"]["threshold"] = json!(0.05);
    config(&v);
    // equal is valid (the default when the key is omitted)
    config(&edited("holding.release_threshold", Some(json!(0.2))));
    config(&edited("holding.release_threshold", None));
    // set in code
    let mut c = config(&base());
    c.hand.open.threshold = 0.5;
    assert_config_error(
        c.validate().unwrap_err(),
        "holding.release_threshold",
        "= [0.5, 1000000]",
        "0.3",
    );
}

#[test]
fn config_error_shared_output() {
    let err = config_err(&edited("hand.open.output", Some(json!(1))));
    assert_eq!(
        err.to_string(),
        "control configuration `hand.open.output`: expected an output not already driving \
         `arm.backward` (each channel needs its own output), found 1"
    );
    let err = config_err(&edited("arm.backward.output", Some(json!(0))));
    assert_config_error(err, "arm.backward.output", "`arm.forward`", "0");
}

#[test]
fn config_error_files() {
    let dir = std::env::temp_dir().join(format!("tme-control-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("control.json");
    std::fs::write(&path, base().to_string()).unwrap();
    assert_eq!(ControlConfig::load(&path).unwrap(), config(&base()));

    let missing = dir.join("missing.json");
    let err = ControlConfig::load(&missing).unwrap_err();
    assert_eq!(err.io_kind(), Some(std::io::ErrorKind::NotFound));
    assert!(err.to_string().contains("missing.json"), "{err}");

    let big = vec![b' '; MAX_CONFIG_BYTES as usize + 1];
    let cases: [(&str, &[u8], &str, &str, &str); 3] = [
        ("big.json", &big, "", "at most 1048576 bytes", "big.json"),
        (
            "latin1.json",
            b"{\"rate_hz\": \"\xe9\"}",
            "",
            "UTF-8",
            "byte 13",
        ),
        (
            "control.json",
            b"{\"rate_hz\": 100}",
            "arm",
            "an object",
            "missing key",
        ),
    ];
    for (name, bytes, key, expected, found) in cases {
        let file = dir.join(name);
        std::fs::write(&file, bytes).unwrap();
        assert_config_error(
            ControlConfig::load(&file).unwrap_err(),
            key,
            expected,
            found,
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
