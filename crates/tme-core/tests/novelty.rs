//! The novelty score a model file may keep (`novelty.*`): read by the one reader,
//! refused when malformed, the score's formula, and the controller's guard (flag,
//! counter, fallback).

use serde_json::{json, Value};
use tme_core::control::{ControlConfig, Controller, FLAG_NOVEL_INPUT};
use tme_core::{Error, FormatErrorKind as K, Model, ModelFile};
use tme_testkit::{control_config, f64_tensor, FileSpec};

/// y = x (4 inputs, 4 outputs) centred on `mean`, with a novelty score whose one
/// direction is the first input (variance 4), every other direction variance 1, and
/// threshold 10: score(x) = z0^2 / 4 + z1^2 + z2^2 + z3^2, z = x - mean.
fn file(mean: Option<[f64; 4]>) -> FileSpec {
    let mut weights = vec![0.0; 16];
    for j in 0..4 {
        weights[j * 4 + j] = 1.0;
    }
    let mut f = FileSpec::new("trr", &[4], 1, 4);
    f.push(f64_tensor("expert.0.bias", &[4], &[0.0; 4]));
    f.push(f64_tensor("expert.0.factor.0", &[4, 1, 4], &weights));
    if let Some(m) = mean {
        f.push(f64_tensor("input.mean", &[4], &m));
    }
    f.push(f64_tensor("novelty.basis", &[1, 4], &[1.0, 0.0, 0.0, 0.0]));
    f.push(f64_tensor("novelty.variance", &[1], &[4.0]));
    f.push(f64_tensor("novelty.residual", &[1], &[1.0]));
    f.push(f64_tensor("novelty.threshold", &[1], &[10.0]));
    f
}

fn format_kind(bytes: &[u8]) -> (K, Option<String>, String) {
    match ModelFile::from_bytes(bytes) {
        Err(Error::Format(e)) => (e.kind(), e.subject().map(str::to_string), e.to_string()),
        other => panic!("expected a format error, got {other:?}"),
    }
}

#[test]
fn the_score_is_the_low_rank_mahalanobis_distance() {
    let read = ModelFile::from_bytes(&file(None).to_bytes()).unwrap();
    let nov = read.novelty().unwrap();
    assert_eq!(
        (nov.n_components(), nov.residual(), nov.threshold()),
        (1, 1.0, 10.0)
    );
    let x = [2.0, 1.0, -1.0, 0.5];
    let want = 4.0 / 4.0 + 1.0 + 1.0 + 0.25;
    assert!((nov.score(&x, None) - want).abs() < 1e-12);
    let mean = [1.0, 1.0, 1.0, 1.0];
    let want = 1.0 / 4.0 + 0.0 + 4.0 + 0.25;
    assert!((nov.score(&x, Some(&mean)) - want).abs() < 1e-12);
    // the model keeps it, and predicts as without it
    let model = Model::from_bytes(&file(None).to_bytes()).unwrap();
    assert_eq!(model.novelty(), Some(nov));
}

#[test]
fn a_malformed_novelty_score_is_refused() {
    let names = [
        "novelty.basis",
        "novelty.variance",
        "novelty.residual",
        "novelty.threshold",
    ];
    for name in names {
        let mut f = file(None);
        f.remove_tensor(name);
        let (kind, subject, text) = format_kind(&f.to_bytes());
        assert_eq!(kind, K::MissingTensor, "{text}");
        assert_eq!(subject.as_deref(), Some(name));
        assert!(text.contains("go together"), "{text}");
    }
    type Case<'a> = (&'a str, &'a [usize], &'a [f64], K, &'a str);
    let cases: [Case<'_>; 6] = [
        (
            "novelty.basis",
            &[1, 3],
            &[1.0, 0.0, 0.0],
            K::Shape,
            "[q, 4]",
        ),
        (
            "novelty.basis",
            &[5, 4],
            &[0.0; 20],
            K::Shape,
            "1 <= q <= 4",
        ),
        ("novelty.variance", &[2], &[1.0, 1.0], K::Shape, "[1]"),
        (
            "novelty.variance",
            &[1],
            &[0.0],
            K::NotPositive,
            "expected values > 0",
        ),
        (
            "novelty.threshold",
            &[1],
            &[-1.0],
            K::NotPositive,
            "found -1",
        ),
        (
            "novelty.residual",
            &[1],
            &[f64::NAN],
            K::NonFinite,
            "finite",
        ),
    ];
    for (name, shape, values, want, fragment) in cases {
        let mut f = file(None);
        f.replace(f64_tensor(name, shape, values));
        let (kind, subject, text) = format_kind(&f.to_bytes());
        assert_eq!(kind, want, "{text}");
        assert_eq!(subject.as_deref(), Some(name), "{text}");
        assert!(text.contains(fragment), "{fragment:?} not in {text}");
    }
    assert_eq!(K::NotPositive.name(), "not_positive");
}

fn config(novelty: Value) -> ControlConfig {
    let text = control_config(100.0, json!({"novelty": novelty}));
    ControlConfig::from_json(&text).unwrap()
}

#[test]
fn the_guard_flags_counts_and_can_fall_back() {
    let model = Model::from_bytes(&file(Some([0.0, 0.0, 0.5, 0.0])).to_bytes()).unwrap();
    let familiar = [0.6, 0.0, 0.5, 0.0]; // score 0.09
    let novel = [0.6, 0.0, 4.5, 0.0]; // score 16.09 > 10
    let mut flag_only = Controller::new(model.clone(), config(json!({}))).unwrap();
    let cmd = flag_only.step(&familiar, false);
    assert!(cmd.valid && cmd.flags == 0 && cmd.arm_velocity > 0.0);
    assert!((flag_only.novelty_score() - 0.09).abs() < 1e-12);
    let cmd = flag_only.step(&novel, false);
    assert!(cmd.valid && cmd.flags == FLAG_NOVEL_INPUT && cmd.hand_rate > 0.0);
    assert!((flag_only.novelty_score() - 16.09).abs() < 1e-9);
    assert_eq!(flag_only.stats().novel_inputs, 1);

    let mut safe = Controller::new(model.clone(), config(json!({"fallback": true}))).unwrap();
    safe.step(&familiar, false);
    let cmd = safe.step(&novel, false);
    assert_eq!(cmd.flags, FLAG_NOVEL_INPUT);
    assert!(!cmd.valid && cmd.arm_velocity == 0.0 && cmd.hand_rate == 0.0);
    assert_eq!(
        (safe.stats().novel_inputs, safe.stats().failed_predictions),
        (1, 0)
    );
    // a larger threshold lets it through
    let scaled = config(json!({"fallback": true, "threshold_scale": 2.0}));
    let mut lenient = Controller::new(model.clone(), scaled).unwrap();
    assert_eq!(lenient.step(&novel, false).flags, 0);
    // off: no score, no flag
    let mut off = Controller::new(model, config(json!(null))).unwrap();
    assert_eq!(off.step(&novel, false).flags, 0);
    assert!(off.novelty_score().is_nan());
    off.reset();
    assert_eq!(off.stats().novel_inputs, 0);
}

#[test]
fn the_guard_needs_a_model_with_a_score_and_a_valid_scale() {
    let mut f = file(None);
    for name in [
        "novelty.basis",
        "novelty.variance",
        "novelty.residual",
        "novelty.threshold",
    ] {
        f.remove_tensor(name);
    }
    let plain = Model::from_bytes(&f.to_bytes()).unwrap();
    match Controller::new(plain, config(json!({"enabled": true}))) {
        Err(Error::Config { key, expected, .. }) => {
            assert_eq!(key, "novelty.enabled");
            assert!(expected.contains("a novelty score"), "{expected}");
        }
        other => panic!("expected a configuration error, got {other:?}"),
    }
    let text = config(json!({}))
        .to_json()
        .replace("\"threshold_scale\": 1.0", "\"threshold_scale\": 0");
    match ControlConfig::from_json(&text) {
        Err(Error::Config { key, .. }) => assert_eq!(key, "novelty.threshold_scale"),
        other => panic!("expected a configuration error, got {other:?}"),
    }
    let round = config(json!({"fallback": true, "threshold_scale": 3.5}));
    assert_eq!(ControlConfig::from_json(&round.to_json()).unwrap(), round);
}
