//! The C ABI as a C caller sees it: results equal to tme-core's, every caller error a
//! code with a message (null pointers, wrong lengths, NaN, malformed files, invalid
//! configurations), and the safe command on every failed control step.

mod common;

use std::path::PathBuf;
use std::ptr;

use common::*;
use tme_capi::*;
use tme_core::control::{ControlConfig, Controller, HoldState};
use tme_core::{Model, Predictor};
use tme_testkit::{model_file, Rng, Spec};

fn specs() -> Vec<Spec> {
    let tme = Spec {
        input_shape: vec![3, 4, 2],
        n_experts: 3,
        n_outputs: 2,
        expert_ranks: vec![1, 2, 2],
        ..Spec::small_tme()
    };
    let trr = Spec {
        kind: "trr",
        n_experts: 1,
        n_outputs: 3,
        expert_ranks: vec![2],
        trr_covariance: true,
        ..Spec::small_tme()
    };
    let tlr = Spec {
        kind: "tlr",
        n_experts: 4,
        mean: false,
        ..Spec::small_tme()
    };
    vec![tme, trr, tlr]
}

#[test]
fn predict_equals_the_core_predictor_bit_for_bit() {
    for spec in specs() {
        let bytes = model_file(&spec).to_bytes();
        let model = Model::from_bytes(&bytes).unwrap();
        let mut core = Predictor::new(model.clone());
        let mut p = Pred::from_bytes(&bytes).unwrap();
        assert_eq!(p.n_inputs(), model.n_inputs(), "{}", spec.kind);
        assert_eq!(p.n_outputs(), model.prediction_len(), "{}", spec.kind);
        if spec.kind == "tlr" {
            assert_eq!(p.n_outputs(), spec.n_experts, "K probabilities");
        }
        let mut rng = Rng::new(11);
        for _ in 0..50 {
            let x = rng.scaled_vec(p.n_inputs(), 3.0);
            let mut ours = vec![f64::NAN; p.n_outputs()];
            let mut theirs = vec![0.0; p.n_outputs()];
            assert_eq!(p.predict(&x, &mut ours), TME_OK);
            core.predict(&x, &mut theirs).unwrap();
            let bits = |v: &[f64]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&ours), bits(&theirs), "{}", spec.kind);
        }
    }
}

fn temp_path(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("tme-capi-{}-{name}", std::process::id()))
}

#[test]
fn load_from_a_path_equals_from_bytes() {
    let bytes = model_file(&Spec::small_tme()).to_bytes();
    let path = temp_path("model.tme");
    std::fs::write(&path, &bytes).unwrap();
    let mut a = Pred::load(&path).unwrap();
    let mut b = Pred::from_bytes(&bytes).unwrap();
    std::fs::remove_file(&path).unwrap();
    let x = Rng::new(3).vec(a.n_inputs());
    let (mut ya, mut yb) = (vec![0.0; a.n_outputs()], vec![1.0; b.n_outputs()]);
    assert_eq!(a.predict(&x, &mut ya), TME_OK);
    assert_eq!(b.predict(&x, &mut yb), TME_OK);
    assert_eq!(ya, yb);
}

#[test]
fn a_missing_file_or_a_directory_is_an_io_error_naming_the_path() {
    let path = temp_path("does-not-exist.tme");
    let (code, message) = Pred::load(&path).err().unwrap();
    assert_eq!(code, TME_E_IO);
    assert!(message.contains("does-not-exist.tme"), "{message}");
    let (code, message) = Pred::load(&std::env::temp_dir()).err().unwrap();
    assert_eq!(code, TME_E_IO);
    assert!(message.contains("regular file"), "{message}");
}

#[test]
fn null_pointers_are_error_codes() {
    let bytes = model_file(&Spec::small_tme()).to_bytes();
    let mut p = Pred::from_bytes(&bytes).unwrap();
    let x = vec![0.0; p.n_inputs()];
    let mut y = vec![7.0; p.n_outputs()];
    let mut out = ptr::null_mut();
    // SAFETY (all calls below): every pointer is NULL or valid for its length.
    unsafe {
        assert_eq!(tme_predictor_load(ptr::null(), &mut out), TME_E_NULL);
        assert!(last_error().contains("`path`"), "{}", last_error());
        assert_eq!(
            tme_predictor_load(c"x.tme".as_ptr(), ptr::null_mut()),
            TME_E_NULL
        );
        assert!(last_error().contains("`out`"));
        assert_eq!(
            tme_predictor_from_bytes(ptr::null(), 10, &mut out),
            TME_E_NULL
        );
        assert!(last_error().contains("`data`"));
        assert_eq!(
            tme_predictor_from_bytes(bytes.as_ptr(), bytes.len(), ptr::null_mut()),
            TME_E_NULL
        );
        assert!(out.is_null());

        assert_eq!(tme_predictor_n_inputs(ptr::null()), 0);
        assert_eq!(tme_predictor_n_outputs(ptr::null()), 0);
        let (n_x, n_y) = (x.len(), y.len());
        assert_eq!(
            tme_predictor_predict(ptr::null_mut(), x.as_ptr(), n_x, y.as_mut_ptr(), n_y),
            TME_E_NULL
        );
        assert!(last_error().contains("`p`"));
        assert_eq!(
            tme_predictor_predict(p.0, ptr::null(), n_x, y.as_mut_ptr(), n_y),
            TME_E_NULL
        );
        assert!(last_error().contains("`x`"));
        assert_eq!(
            tme_predictor_predict(p.0, x.as_ptr(), n_x, ptr::null_mut(), n_y),
            TME_E_NULL
        );
        assert!(last_error().contains("`out`"));
        tme_predictor_free(ptr::null_mut());
        tme_controller_free(ptr::null_mut());

        let model = control_model().to_bytes();
        let mut c = ptr::null_mut();
        let config = std::ffi::CString::new(CONFIG).unwrap();
        assert_eq!(
            tme_controller_new(ptr::null(), 0, config.as_ptr(), &mut c),
            TME_E_NULL
        );
        assert!(last_error().contains("`model`"));
        assert_eq!(
            tme_controller_new(model.as_ptr(), model.len(), ptr::null(), &mut c),
            TME_E_NULL
        );
        assert!(last_error().contains("`config_json`"));
        assert_eq!(
            tme_controller_new(
                model.as_ptr(),
                model.len(),
                config.as_ptr(),
                ptr::null_mut()
            ),
            TME_E_NULL
        );
        assert!(c.is_null());
    }
    assert!(y.iter().all(|&v| v == 7.0), "out untouched on failure");
    // The predictor still works after all of that.
    assert_eq!(p.predict(&x, &mut y), TME_OK);
}

#[test]
fn wrong_lengths_are_error_codes_and_leave_out_untouched() {
    let bytes = model_file(&Spec::small_tme()).to_bytes();
    let mut p = Pred::from_bytes(&bytes).unwrap();
    let (n_x, n_y) = (p.n_inputs(), p.n_outputs());
    let x = vec![0.5; n_x + 1];
    let mut y = vec![7.0; n_y + 1];
    assert_eq!(p.predict(&x[..n_x - 1], &mut y[..n_y]), TME_E_LENGTH);
    assert_eq!(
        last_error(),
        format!(
            "`n_x`: expected {n_x} (the model's n_inputs), found {}",
            n_x - 1
        )
    );
    assert_eq!(p.predict(&x, &mut y[..n_y]), TME_E_LENGTH);
    assert_eq!(p.predict(&x[..n_x], &mut y), TME_E_LENGTH);
    assert!(last_error().contains("`n_out`"), "{}", last_error());
    assert_eq!(p.predict(&x[..n_x], &mut y[..n_y - 1]), TME_E_LENGTH);
    assert_eq!(p.predict(&x[..0], &mut y[..n_y]), TME_E_LENGTH);
    // A length no buffer can have is refused before the pointer is read.
    // SAFETY: the pointers are valid; the lengths are checked before any read.
    let code = unsafe { tme_predictor_predict(p.0, x.as_ptr(), usize::MAX, y.as_mut_ptr(), n_y) };
    assert_eq!(code, TME_E_LENGTH);
    assert!(y.iter().all(|&v| v == 7.0));
    assert_eq!(p.predict(&x[..n_x], &mut y[..n_y]), TME_OK);
    assert!(y[..n_y].iter().all(|&v| v != 7.0));
}

#[test]
fn nan_and_infinite_inputs_are_error_codes() {
    let bytes = model_file(&Spec::small_tme()).to_bytes();
    let mut p = Pred::from_bytes(&bytes).unwrap();
    let mut y = vec![7.0; p.n_outputs()];
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        let mut x = vec![0.25; p.n_inputs()];
        x[4] = bad;
        assert_eq!(p.predict(&x, &mut y), TME_E_NON_FINITE, "{bad}");
        let message = last_error();
        assert!(
            message.contains("index 4") && message.contains("finite"),
            "{message}"
        );
        assert!(y.iter().all(|&v| v == 7.0));
    }
    let huge = vec![f64::MAX; p.n_inputs()];
    assert_eq!(p.predict(&huge, &mut y), TME_E_OVERFLOW, "{}", last_error());
    assert!(y.iter().all(|&v| v == 7.0));
}

#[test]
fn misaligned_and_overlapping_buffers_are_refused() {
    let bytes = model_file(&Spec::small_tme()).to_bytes();
    let p = Pred::from_bytes(&bytes).unwrap();
    let (n_x, n_y) = (p.n_inputs(), p.n_outputs());
    let mut buf = vec![0.5f64; n_x + n_y + 1];
    let base = buf.as_mut_ptr();
    // SAFETY: pointers into `buf`, valid for the lengths given (the misaligned ones are
    // refused before any read, and within the buffer's bytes anyway).
    unsafe {
        // `out` inside `x`.
        assert_eq!(
            tme_predictor_predict(p.0, base, n_x, base.add(1), n_y),
            TME_E_ARGUMENT
        );
        assert!(last_error().contains("overlapping"));
        let odd = base.cast::<u8>().add(1).cast::<f64>();
        assert_eq!(
            tme_predictor_predict(p.0, odd, n_x, base.add(n_x + 1), n_y),
            TME_E_ARGUMENT
        );
        assert!(last_error().contains("aligned"));
        // Adjacent buffers do not overlap.
        assert_eq!(
            tme_predictor_predict(p.0, base, n_x, base.add(n_x), n_y),
            TME_OK
        );
    }
}

#[test]
fn every_malformed_file_is_a_format_error() {
    for entry in tme_testkit::malformed_corpus() {
        let (file, bytes) = (&entry.file, &entry.bytes);
        let (code, message) = Pred::from_bytes(bytes).err().expect(file);
        assert_eq!(code, TME_E_FORMAT, "{file}: {message}");
        assert!(
            message.starts_with("invalid model file"),
            "{file}: {message}"
        );
        let (code, _) = Pred::load(&entry.path).err().expect(file);
        assert_eq!(code, TME_E_FORMAT, "{file}");
        let (code, message) = Ctl::new(bytes, CONFIG).err().expect(file);
        assert_eq!(code, TME_E_FORMAT, "{file}: {message}");
    }
    // A sealed file with its last 64 bytes zeroed: the digest names the change.
    let good = control_model().to_bytes();
    let mut zeroed = tme_core::seal(&good).unwrap();
    let n = zeroed.len();
    zeroed[n - 64..].fill(0);
    for (code, message) in [
        Pred::from_bytes(&zeroed).err().unwrap(),
        Ctl::new(&zeroed, CONFIG).err().unwrap(),
    ] {
        assert_eq!(code, TME_E_FORMAT, "{message}");
        assert!(message.contains("do not match the digest"), "{message}");
    }
    // Zero bytes (a valid pointer, length 0), and a prefix of a good file.
    assert_eq!(Pred::from_bytes(&[]).err().unwrap().0, TME_E_FORMAT);
    assert_eq!(
        Pred::from_bytes(&good[..good.len() - 8]).err().unwrap().0,
        TME_E_FORMAT
    );
}

#[test]
fn invalid_configurations_are_config_errors_naming_the_key() {
    let model = control_model().to_bytes();
    let cases = [
        ("{", ""),
        ("[1, 2]", ""),
        (
            &CONFIG.replace("\"rate_hz\": 100.0", "\"rate_hz\": -1"),
            "rate_hz",
        ),
        (
            &CONFIG.replace("\"output\": 3", "\"output\": 4"),
            "hand.open.output",
        ),
        (&CONFIG.replace("\"max_rate\"", "\"max_rat\""), "hand"),
        (
            &CONFIG.replace("\"cutoff_hz\": 5.0", "\"cutoff_hz\": 60.0"),
            "filter.cutoff_hz",
        ),
    ];
    for (text, key) in cases {
        let (code, message) = Ctl::new(&model, text).err().expect(text);
        assert_eq!(code, TME_E_CONFIG, "{text}: {message}");
        assert!(message.starts_with("control configuration"), "{message}");
        if !key.is_empty() {
            assert!(message.contains(&format!("`{key}")), "{key}: {message}");
        }
    }
    // Not UTF-8.
    let bad = [b'{', 0xff, b'}', 0];
    let mut c = ptr::null_mut();
    // SAFETY: a NUL-terminated byte string, a valid model and out-pointer.
    let code =
        unsafe { tme_controller_new(model.as_ptr(), model.len(), bad.as_ptr().cast(), &mut c) };
    assert_eq!(code, TME_E_CONFIG);
    assert!(last_error().contains("UTF-8"), "{}", last_error());
    assert!(c.is_null());
    // A tlr classifier has no outputs to drive a command.
    let tlr = model_file(&specs()[2]).to_bytes();
    assert_eq!(Ctl::new(&tlr, CONFIG).err().unwrap().0, TME_E_CONFIG);
}

/// Frames around 0.6 with a pattern of contact, NaN and infinite frames.
fn frames(n_inputs: usize) -> Vec<(Vec<f64>, bool)> {
    let mut rng = Rng::new(5);
    (0..300)
        .map(|i| {
            let mut f: Vec<f64> = rng.scaled_vec(n_inputs, 2.0);
            if i % 37 == 5 {
                f[i % n_inputs] = f64::NAN;
            }
            if i % 53 == 7 {
                f[0] = f64::NEG_INFINITY;
            }
            (f, (i / 40) % 2 == 1)
        })
        .collect()
}

#[test]
fn step_equals_the_core_controller_and_codes_follow_valid() {
    let bytes = control_model().to_bytes();
    let model = Model::from_bytes(&bytes).unwrap();
    let mut core = Controller::new(model, ControlConfig::from_json(CONFIG).unwrap()).unwrap();
    let mut c = Ctl::new(&bytes, CONFIG).unwrap();
    let (mut seen_valid, mut seen_invalid, mut seen_hold) = (0, 0, [0usize; 3]);
    for (frame, contact) in frames(core.model().n_inputs()) {
        let want = core.step(&frame, contact);
        let mut got = POISON;
        let code = c.step(&frame, contact, &mut got);
        assert_eq!(got.arm_velocity.to_bits(), want.arm_velocity.to_bits());
        assert_eq!(got.hand_rate.to_bits(), want.hand_rate.to_bits());
        assert_eq!(got.hand_posture.to_bits(), want.hand_posture.to_bits());
        let hold = match want.hold {
            HoldState::Free => TME_HOLD_FREE,
            HoldState::Holding => TME_HOLD_HOLDING,
            HoldState::Releasing => TME_HOLD_RELEASING,
        };
        assert_eq!(
            (got.hold, got.valid, got.flags),
            (hold, i32::from(want.valid), 0)
        );
        seen_hold[hold as usize] += 1;
        if want.valid {
            assert_eq!(code, TME_OK);
            seen_valid += 1;
        } else {
            assert_eq!(code, TME_E_NON_FINITE, "{}", last_error());
            assert!(last_error().contains("safe command"));
            assert_eq!((got.arm_velocity, got.hand_rate), (0.0, 0.0));
            seen_invalid += 1;
        }
    }
    assert!(
        seen_valid > 200 && seen_invalid >= 10,
        "{seen_valid} {seen_invalid}"
    );
    assert!(
        seen_hold[1] > 0,
        "the sequence reaches the holding state: {seen_hold:?}"
    );
}

#[test]
fn a_failed_step_writes_the_safe_command() {
    let bytes = control_model().to_bytes();
    let mut c = Ctl::new(&bytes, CONFIG).unwrap();
    let n = Model::from_bytes(&bytes).unwrap().n_inputs();
    // Close the hand a little first, so that the kept posture is not zero.
    let mut last = POISON;
    let mut rng = Rng::new(2);
    for _ in 0..50 {
        let frame = rng.scaled_vec(n, 2.0);
        assert_eq!(c.step(&frame, false, &mut last), TME_OK);
    }
    let check = |cmd: &TmeCommand, posture: f64, hold: i32| {
        assert_eq!(
            (cmd.arm_velocity, cmd.hand_rate, cmd.valid, cmd.flags),
            (0.0, 0.0, 0, 0)
        );
        assert_eq!((cmd.hand_posture, cmd.hold), (posture, hold));
    };
    let frame = vec![0.0; n + 1];
    let mut cmd = POISON;
    // Wrong length, NULL frame: refused before the step, the held command written.
    assert_eq!(c.step(&frame, false, &mut cmd), TME_E_LENGTH);
    check(&cmd, last.hand_posture, last.hold);
    assert!(last_error().contains("`n`"), "{}", last_error());
    cmd = POISON;
    // SAFETY: a live controller and a valid out-pointer; the NULL frame is refused.
    let code = unsafe { tme_controller_step(c.0, ptr::null(), n, 0, &mut cmd) };
    assert_eq!(code, TME_E_NULL);
    check(&cmd, last.hand_posture, last.hold);
    // NULL controller: the all-zero safe command.
    cmd = POISON;
    // SAFETY: a valid frame and out-pointer; the NULL controller is refused.
    let code = unsafe { tme_controller_step(ptr::null_mut(), frame.as_ptr(), n, 0, &mut cmd) };
    assert_eq!(code, TME_E_NULL);
    check(&cmd, 0.0, TME_HOLD_FREE);
    // NULL out: an error, nothing to write.
    // SAFETY: a live controller and a valid frame.
    let code = unsafe { tme_controller_step(c.0, frame.as_ptr(), n, 0, ptr::null_mut()) };
    assert_eq!(code, TME_E_NULL);
    // A frame too large for the model: a failed prediction. Here a trr whose 4 outputs
    // are each the sum of the 4 inputs, so that 4 x f64::MAX overflows for sure.
    let mut sums = tme_testkit::FileSpec::new("trr", &[4], 1, 4);
    sums.push_f64("expert.0.bias", &[4], &[0.0; 4]).push_f64(
        "expert.0.factor.0",
        &[4, 1, 4],
        &[1.0; 16],
    );
    // Without the filter, which would scale the jump down.
    let unfiltered = CONFIG.replace(r#"{"cutoff_hz": 5.0}"#, "null");
    let mut big = Ctl::new(&sums.to_bytes(), &unfiltered).unwrap();
    cmd = POISON;
    assert_eq!(big.step(&[0.5; 4], false, &mut cmd), TME_OK);
    let posture = cmd.hand_posture;
    assert!(posture > 0.0);
    cmd = POISON;
    assert_eq!(
        big.step(&[f64::MAX; 4], false, &mut cmd),
        TME_E_OVERFLOW,
        "{}",
        last_error()
    );
    assert!(last_error().contains("floating-point range"));
    check(&cmd, posture, TME_HOLD_FREE);
    // A misaligned `out` still gets its command.
    let mut raw = [0u8; size_of::<TmeCommand>() + 1];
    let odd = raw.as_mut_ptr().wrapping_add(1).cast::<TmeCommand>();
    // SAFETY: a live controller, a NULL frame (refused) and `odd` valid for an
    // unaligned write of a TmeCommand.
    let code = unsafe { tme_controller_step(c.0, ptr::null(), n, 0, odd) };
    assert_eq!(code, TME_E_NULL);
    // SAFETY: written just above; read unaligned.
    let written = unsafe { odd.read_unaligned() };
    check(&written, last.hand_posture, last.hold);
    // And the loop goes on.
    assert_eq!(c.step(&vec![0.1; n], false, &mut cmd), TME_OK);
    assert_eq!(cmd.valid, 1);
}

#[test]
fn the_last_error_message_is_per_thread() {
    assert_eq!(
        Pred::from_bytes(b"not a model").err().unwrap().0,
        TME_E_FORMAT
    );
    let mine = last_error();
    let theirs = std::thread::spawn(|| {
        let fresh = last_error();
        let _ = Pred::load(std::path::Path::new("/nonexistent/x.tme"));
        (fresh, last_error())
    })
    .join()
    .unwrap();
    assert_eq!(theirs.0, "", "a new thread has no message");
    assert!(theirs.1.contains("/nonexistent/x.tme"), "{}", theirs.1);
    assert_eq!(last_error(), mine);
    // A successful call leaves the message as it was.
    let bytes = model_file(&Spec::small_tme()).to_bytes();
    let _p = Pred::from_bytes(&bytes).unwrap();
    assert_eq!(last_error(), mine);
}

#[test]
fn a_predictor_may_move_to_another_thread() {
    let bytes = model_file(&Spec::small_tme()).to_bytes();
    let p = Pred::from_bytes(&bytes).unwrap();
    let addr = p.0 as usize;
    std::mem::forget(p);
    let y = std::thread::spawn(move || {
        let mut p = Pred(addr as *mut TmePredictor);
        let x = vec![0.3; p.n_inputs()];
        let mut y = vec![0.0; p.n_outputs()];
        assert_eq!(p.predict(&x, &mut y), TME_OK);
        y
    })
    .join()
    .unwrap();
    let mut core = Predictor::new(Model::from_bytes(&bytes).unwrap());
    let mut want = vec![0.0; y.len()];
    core.predict(&vec![0.3; core.model().n_inputs()], &mut want)
        .unwrap();
    assert_eq!(y, want);
}
