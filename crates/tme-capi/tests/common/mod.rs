//! Safe wrappers of the C ABI for the tests: each owns its pointer and frees it on drop,
//! and each call returns the code (and the message on failure), as a C caller sees them.

#![allow(dead_code)]

use std::ffi::{CStr, CString};
use std::ptr;

use tme_capi::*;
use tme_testkit::{model_file, FileSpec, Spec};

/// The message of the last failed call on this thread.
pub fn last_error() -> String {
    // SAFETY: a NUL-terminated string owned by the library, valid until the next call on
    // this thread; copied at once.
    unsafe { CStr::from_ptr(tme_last_error_message()) }
        .to_str()
        .expect("UTF-8 message")
        .to_string()
}

pub struct Pred(pub *mut TmePredictor);

impl Pred {
    pub fn from_bytes(bytes: &[u8]) -> Result<Pred, (i32, String)> {
        let mut p = ptr::null_mut();
        // SAFETY: a valid slice and a valid out-pointer.
        let code = unsafe { tme_predictor_from_bytes(bytes.as_ptr(), bytes.len(), &mut p) };
        if code == TME_OK {
            assert!(!p.is_null());
            Ok(Pred(p))
        } else {
            assert!(p.is_null(), "*out is NULL on failure");
            Err((code, last_error()))
        }
    }

    pub fn load(path: &std::path::Path) -> Result<Pred, (i32, String)> {
        let c = CString::new(path.as_os_str().as_encoded_bytes()).unwrap();
        let mut p = ptr::null_mut();
        // SAFETY: a NUL-terminated path and a valid out-pointer.
        let code = unsafe { tme_predictor_load(c.as_ptr(), &mut p) };
        if code == TME_OK {
            assert!(!p.is_null());
            Ok(Pred(p))
        } else {
            assert!(p.is_null(), "*out is NULL on failure");
            Err((code, last_error()))
        }
    }

    pub fn n_inputs(&self) -> usize {
        // SAFETY: a live predictor.
        unsafe { tme_predictor_n_inputs(self.0) }
    }

    pub fn n_outputs(&self) -> usize {
        // SAFETY: a live predictor.
        unsafe { tme_predictor_n_outputs(self.0) }
    }

    /// Predicts with the slices' own lengths.
    pub fn predict(&mut self, x: &[f64], out: &mut [f64]) -> i32 {
        // SAFETY: a live predictor used by this thread, and slices valid for their lengths.
        unsafe { tme_predictor_predict(self.0, x.as_ptr(), x.len(), out.as_mut_ptr(), out.len()) }
    }
}

impl Drop for Pred {
    fn drop(&mut self) {
        // SAFETY: created by this library, freed once.
        unsafe { tme_predictor_free(self.0) };
    }
}

pub struct Ctl(pub *mut TmeController);

impl Ctl {
    pub fn new(model: &[u8], config: &str) -> Result<Ctl, (i32, String)> {
        let text = CString::new(config).unwrap();
        let mut c = ptr::null_mut();
        // SAFETY: a valid slice, a NUL-terminated string and a valid out-pointer.
        let code =
            unsafe { tme_controller_new(model.as_ptr(), model.len(), text.as_ptr(), &mut c) };
        if code == TME_OK {
            assert!(!c.is_null());
            Ok(Ctl(c))
        } else {
            assert!(c.is_null(), "*out is NULL on failure");
            Err((code, last_error()))
        }
    }

    pub fn step(&mut self, frame: &[f64], contact: bool, out: &mut TmeCommand) -> i32 {
        // SAFETY: a live controller used by this thread, a valid frame and out-pointer.
        unsafe { tme_controller_step(self.0, frame.as_ptr(), frame.len(), i32::from(contact), out) }
    }
}

impl Drop for Ctl {
    fn drop(&mut self) {
        // SAFETY: created by this library, freed once.
        unsafe { tme_controller_free(self.0) };
    }
}

/// A tme model on 4 x 5 inputs with K = 3 experts and 4 outputs (the four channels of
/// a control configuration).
pub fn control_spec() -> Spec {
    Spec {
        input_shape: vec![4, 5],
        n_experts: 3,
        n_outputs: 4,
        expert_ranks: vec![1, 2, 2],
        ..Spec::small_tme()
    }
}

pub fn control_model() -> FileSpec {
    model_file(&control_spec())
}

/// A valid configuration for [`control_model`], with the filter and holding on.
pub const CONFIG: &str = r#"{
    "rate_hz": 100.0,
    "filter": {"cutoff_hz": 5.0},
    "arm": {"forward":  {"output": 0, "threshold": 0.1, "gain": 0.5},
            "backward": {"output": 1, "threshold": 0.1, "gain": 0.5},
            "max_velocity": 0.25},
    "hand": {"close": {"output": 2, "threshold": 0.0, "gain": 1.5},
             "open":  {"output": 3, "threshold": 0.1, "gain": 1.5},
             "max_rate": 1.0},
    "holding": {"enabled": true, "release_threshold": 0.3}
}"#;

/// A command that no step writes (to see whether a call wrote one).
pub const POISON: TmeCommand = TmeCommand {
    arm_velocity: 99.0,
    hand_rate: 99.0,
    hand_posture: 99.0,
    hold: 99,
    valid: 99,
    flags: 99,
};
