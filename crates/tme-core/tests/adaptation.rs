//! Online adaptation to a moved sensor (`adaptation` in the control configuration):
//! the shift estimate follows a moved bracelet without labels, stays put without a
//! move, never moves faster than its limit, is flagged when it moves fast, and needs a
//! model with a novelty score.

use serde_json::{json, Value};
use tme_core::control::{ControlConfig, Controller, FLAG_SHIFT_MOVING};
use tme_core::{Error, Model};
use tme_testkit::{control_config, f64_tensor, FileSpec, Rng};

const ROWS: usize = 8;
const COLS: usize = 40;
/// Column and row of each movement's bump.
const BUMPS: [(f64, f64); 4] = [(3.0, 4.0), (4.0, 14.0), (3.5, 24.0), (4.5, 33.0)];

/// A smooth bump of width 2.5 taxels around (row, col + around), the columns wrapped.
fn bump(row: f64, col: f64, around: f64) -> Vec<f64> {
    let mut out = vec![0.0; ROWS * COLS];
    for i in 0..ROWS {
        for j in 0..COLS {
            let dc = (j as f64 - col - around).rem_euclid(COLS as f64);
            let dc = dc.min(COLS as f64 - dc);
            let dr = i as f64 - row;
            out[i * COLS + j] = (-(dr * dr + dc * dc) / (2.0 * 2.5 * 2.5)).exp();
        }
    }
    out
}

/// A trr model file of 8 x 40 frames with 4 outputs, no novelty score.
fn plain_file() -> FileSpec {
    let mut f = FileSpec::new("trr", &[ROWS, COLS], 1, 4);
    f.push(f64_tensor("expert.0.bias", &[4], &[0.0; 4]));
    f.push(f64_tensor(
        "expert.0.factor.0",
        &[4, 1, ROWS],
        &[0.1; 4 * ROWS],
    ));
    f.push(f64_tensor(
        "expert.0.factor.1",
        &[4, 1, COLS],
        &[0.1; 4 * COLS],
    ));
    f
}

/// A trr model of 8 x 40 frames with 4 outputs, and a novelty score whose span is
/// the four bumps (orthonormalised), variance 1 each, residual variance that of
/// uniform noise in [-noise, noise], noise^2 / 3.
fn model(noise: f64) -> Model {
    let mut basis: Vec<Vec<f64>> = Vec::new();
    for &(r, c) in &BUMPS {
        let mut v = bump(r, c, 0.0);
        for b in &basis {
            let dot: f64 = v.iter().zip(b).map(|(x, y)| x * y).sum();
            v.iter_mut().zip(b).for_each(|(x, y)| *x -= dot * y);
        }
        let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        basis.push(v.iter().map(|x| x / norm).collect());
    }
    let mut f = plain_file();
    f.push(f64_tensor(
        "novelty.basis",
        &[4, ROWS, COLS],
        &basis.concat(),
    ));
    f.push(f64_tensor("novelty.variance", &[4], &[1.0; 4]));
    f.push(f64_tensor("novelty.residual", &[1], &[noise * noise / 3.0]));
    f.push(f64_tensor("novelty.threshold", &[1], &[1e9]));
    Model::from_bytes(&f.to_bytes()).unwrap()
}

/// Frames of the four movements, one after another, each held for `hold` steps at a
/// random level, the sensor turned by `around` columns, with noise.
fn stream(n: usize, around: f64, noise: f64, seed: u64) -> Vec<Vec<f64>> {
    let bumps: Vec<Vec<f64>> = BUMPS.iter().map(|&(r, c)| bump(r, c, around)).collect();
    let mut rng = Rng::new(seed);
    let hold = 40;
    let mut level = 0.0;
    (0..n)
        .map(|t| {
            if t % hold == 0 {
                level = 0.5 * (1.0 + rng.uniform()); // in [0, 1)
            }
            let k = (t / hold) % BUMPS.len();
            bumps[k]
                .iter()
                .map(|b| level * b + noise * rng.uniform()) // uniform in [-1, 1)
                .collect()
        })
        .collect()
}

fn config(adaptation: Value) -> ControlConfig {
    let text = control_config(100.0, json!({"adaptation": adaptation}));
    ControlConfig::from_json(&text).unwrap()
}

/// The estimate after running `frames`, and the largest move of one step.
fn run(controller: &mut Controller, frames: &[Vec<f64>]) -> ((f64, f64), f64) {
    let mut last = controller.shift().unwrap();
    let mut largest: f64 = 0.0;
    for frame in frames {
        controller.step(frame, false);
        let now = controller.shift().unwrap();
        largest = largest.max((now.0 - last.0).hypot(now.1 - last.1));
        last = now;
    }
    (last, largest)
}

#[test]
fn the_estimate_follows_a_turned_bracelet_and_stays_without_a_move() {
    let noise = 0.02;
    // 80 s at 100 Hz with the default settings (time constant 10 s, at most 0.2
    // taxel/s): a turn of 2 columns takes 10 s at the rate limit, then about four
    // time constants to settle. Each frame's slope carries the cross term of the
    // pattern and the noise, which the step's small gain averages over about a time
    // constant; 0.1 taxel, under half the 0.25 spacing, is far outside that noise.
    let settings = json!({});
    for (around, seed) in [(1.5, 1), (-2.0, 2)] {
        let mut c = Controller::new(model(noise), config(settings.clone())).unwrap();
        let ((a, b), largest) = run(&mut c, &stream(8_000, around, noise, seed));
        assert!(
            (b - around).abs() < 0.1,
            "around {b} for a turn of {around}"
        );
        assert!(a.abs() < 0.1, "along {a}");
        // the rate limit: 0.2 taxel/s at 100 Hz, 0.002 a step on each axis
        assert!(largest <= 0.002 * 2f64.sqrt() + 1e-12, "{largest}");
    }
    let mut still = Controller::new(model(noise), config(settings)).unwrap();
    let ((a, b), _) = run(&mut still, &stream(8_000, 0.0, noise, 3));
    assert!(a.abs() < 0.1 && b.abs() < 0.1, "({a}, {b}) without a move");
    still.reset();
    assert_eq!(still.shift(), Some((0.0, 0.0)));
    still.set_shift(1.0, -9.0).unwrap();
    assert_eq!(still.shift(), Some((1.0, -4.0))); // clamped to max_around
    assert!(still.set_shift(f64::NAN, 0.0).is_err());
    let mut off = Controller::new(model(noise), config(Value::Null)).unwrap();
    assert!(off.set_shift(0.0, 0.0).is_err() && off.shift().is_none());
}

#[test]
fn a_long_contraction_drags_the_estimate_no_faster_than_its_limit() {
    // One novel pattern (a bump between two trained ones) held for 10 s: the
    // estimate may move, by at most max_rate * 10 s.
    let noise = 0.02;
    let mut c = Controller::new(model(noise), config(json!({"max_rate": 0.05}))).unwrap();
    let odd = bump(3.0, 9.0, 0.0);
    let frames: Vec<Vec<f64>> = (0..1000).map(|_| odd.clone()).collect();
    let ((a, b), _) = run(&mut c, &frames);
    assert!(a.hypot(b) <= 0.05 * 10.0 * 2f64.sqrt() + 1e-9, "({a}, {b})");
}

#[test]
fn a_fast_estimate_is_flagged_and_can_fall_back() {
    let noise = 0.02;
    let fast = json!({"time_constant_s": 0.5, "max_rate": 1.0, "warn_rate": 0.2});
    let frames = stream(400, 2.0, noise, 3);
    let mut c = Controller::new(model(noise), config(fast.clone())).unwrap();
    let flagged = frames
        .iter()
        .filter(|f| c.step(f, false).flags & FLAG_SHIFT_MOVING != 0)
        .count() as u64;
    assert!(flagged > 0);
    assert_eq!(c.stats().shift_warnings, flagged);
    let mut safe_cfg = fast;
    safe_cfg["fallback"] = json!(true);
    let mut safe = Controller::new(model(noise), config(safe_cfg)).unwrap();
    let safes = frames
        .iter()
        .map(|f| safe.step(f, false))
        .filter(|cmd| cmd.flags & FLAG_SHIFT_MOVING != 0)
        .inspect(|cmd| assert!(!cmd.valid && cmd.arm_velocity == 0.0))
        .count();
    assert!(safes > 0);
}

#[test]
fn the_adaptation_needs_a_score_frames_and_valid_settings() {
    let plain = Model::from_bytes(&plain_file().to_bytes()).unwrap();
    let key_of = |r: Result<Controller, Error>| match r {
        Err(Error::Config { key, .. }) => key,
        other => panic!("expected a configuration error, got {other:?}"),
    };
    assert_eq!(
        key_of(Controller::new(plain, config(json!({})))),
        "adaptation.enabled"
    );
    assert_eq!(
        key_of(Controller::new(model(0.1), config(json!({"rows": 5})))),
        "adaptation.rows"
    );
    for (key, value) in [
        ("max_rate", json!(0.0)),
        ("time_constant_s", json!(-1.0)),
        ("max_along", json!(-0.5)),
        ("spacing", json!(2e6)),
    ] {
        let mut text = config(json!({})).to_json();
        let mut v: Value = serde_json::from_str(&text).unwrap();
        v["adaptation"][key] = value;
        text = v.to_string();
        match ControlConfig::from_json(&text) {
            Err(Error::Config { key: k, .. }) => assert_eq!(k, format!("adaptation.{key}")),
            other => panic!("expected an error for {key}, got {other:?}"),
        }
    }
    let round = config(json!({"max_rate": 0.3, "rows": 8, "fallback": true}));
    assert_eq!(ControlConfig::from_json(&round.to_json()).unwrap(), round);
    assert!(!config(Value::Null).adaptation.enabled);
}
