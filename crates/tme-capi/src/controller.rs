//! The control loop: the opaque [`TmeController`], the command it writes
//! ([`TmeCommand`], its `TME_HOLD_*` codes) and the `tme_controller_*` functions.

use std::ffi::{c_char, CStr};

use tme_core::control::{Command, ControlConfig, Controller, HoldState};

use crate::codes::{TME_E_CONFIG, TME_E_NON_FINITE, TME_E_OVERFLOW};
use crate::error::{guard, Failure};
use crate::raw::{clear_out, free_box, model_from_raw, put};

/// `TmeCommand.hold`: no grasp is held.
pub const TME_HOLD_FREE: i32 = 0;
/// `TmeCommand.hold`: a grasp is held (opening suppressed).
pub const TME_HOLD_HOLDING: i32 = 1;
/// `TmeCommand.hold`: the grasp is being released.
pub const TME_HOLD_RELEASING: i32 = 2;
/// `TmeCommand.flags` bit: the step's input scored above the model's novelty
/// threshold (the safe command when the configuration's `novelty.fallback` is on).
pub const TME_FLAG_NOVEL_INPUT: u32 = 1;
/// `TmeCommand.flags` bit: the online adaptation's shift estimate moved faster than its
/// `warn_rate` (the safe command when the configuration's `adaptation.fallback` is on).
pub const TME_FLAG_SHIFT_MOVING: u32 = 2;

/// A control loop (input filter, predictor, command mapping with holding assistance).
/// Opaque: create it with `tme_controller_new`, free it with `tme_controller_free`.
/// Not for concurrent use: one thread at a time (it may move between threads).
pub struct TmeController {
    inner: Controller,
}

/// One robot command, the result of one control step.
///
/// `hold` is 0 free, 1 holding, 2 releasing (`TME_HOLD_*`); `valid` is 1 when the command
/// comes from a valid frame and prediction, 0 for the safe command (zero `arm_velocity`
/// and `hand_rate`, `hand_posture` and `hold` kept); `flags` holds the controller's
/// reports as bits (`TME_FLAG_NOVEL_INPUT`, `TME_FLAG_SHIFT_MOVING`; the other bits are
/// reserved, 0).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TmeCommand {
    /// Arm velocity, in [-max_velocity, max_velocity] (positive: forward).
    pub arm_velocity: f64,
    /// Hand posture rate per second, in [-max_rate, max_rate] (positive: closing).
    pub hand_rate: f64,
    /// Hand posture after this step, in [posture_min, posture_max].
    pub hand_posture: f64,
    /// Holding-assistance state after this step: 0 free, 1 holding, 2 releasing.
    pub hold: i32,
    /// 1 when the command comes from a valid frame and prediction, 0 otherwise.
    pub valid: i32,
    /// Bits: `TME_FLAG_NOVEL_INPUT` when the input scored above the model's novelty
    /// threshold, `TME_FLAG_SHIFT_MOVING` when the online adaptation's estimate moved
    /// fast (docs/control.md); the other bits reserved, 0.
    pub flags: u32,
}

impl TmeCommand {
    /// The command written when nothing is known of the controller (it is null): zero
    /// velocity, rate and posture, free, not valid.
    const UNKNOWN_SAFE: TmeCommand = TmeCommand {
        arm_velocity: 0.0,
        hand_rate: 0.0,
        hand_posture: 0.0,
        hold: TME_HOLD_FREE,
        valid: 0,
        flags: 0,
    };

    fn from_core(c: Command) -> TmeCommand {
        TmeCommand {
            arm_velocity: c.arm_velocity,
            hand_rate: c.hand_rate,
            hand_posture: c.hand_posture,
            hold: match c.hold {
                HoldState::Free => TME_HOLD_FREE,
                HoldState::Holding => TME_HOLD_HOLDING,
                HoldState::Releasing => TME_HOLD_RELEASING,
            },
            valid: i32::from(c.valid),
            flags: c.flags,
        }
    }
}

/// Creates a controller from the `model_len` bytes of a model file at `model` and a
/// NUL-terminated UTF-8 JSON configuration (docs/control.md), stored in `*out`. Neither
/// argument is kept.
///
/// Returns 0, or `TME_E_NULL`, `TME_E_FORMAT` (malformed model), `TME_E_CONFIG` (invalid
/// JSON or UTF-8, a bad key or value, or a configuration that does not fit the model).
/// On failure `*out` is set to NULL (when `out` is not null). Free the controller with
/// `tme_controller_free`.
///
/// # Safety
///
/// `model` is NULL or valid for reads of `model_len` bytes; `config_json` is NULL or a
/// NUL-terminated string; `out` is NULL or valid for a write.
#[no_mangle]
pub unsafe extern "C" fn tme_controller_new(
    model: *const u8,
    model_len: usize,
    config_json: *const c_char,
    out: *mut *mut TmeController,
) -> i32 {
    guard(|| {
        // SAFETY: `out` is NULL or valid for a write (the caller's contract).
        unsafe { clear_out(out) }?;
        if config_json.is_null() {
            return Err(Failure::null("config_json"));
        }
        // SAFETY: `model` is NULL or valid for `model_len` bytes (the caller's contract).
        let model = unsafe { model_from_raw(model, model_len, "model") }?;
        // SAFETY: non-null and NUL-terminated by the caller's contract; read only here.
        let text = unsafe { CStr::from_ptr(config_json) }
            .to_str()
            .map_err(|e| {
                Failure::new(
                    TME_E_CONFIG,
                    format!(
                        "`config_json`: expected UTF-8 text, found an invalid byte at offset {}",
                        e.valid_up_to()
                    ),
                )
            })?;
        let config = ControlConfig::from_json(text)?;
        let inner = Controller::new(model, config)?;
        // SAFETY: checked non-null and aligned by `clear_out`.
        unsafe { put(out, TmeController { inner }) };
        Ok(())
    })
}

/// One control step: filters the `n` values of `frame` (one sample flattened in C
/// order, `n` = the model's n_inputs), predicts the activations and maps them to a
/// command written to `*out`, given whether the hand reports `contact` (non-zero).
/// Allocates nothing when it returns 0.
///
/// Returns 0 when `out->valid` is 1. Otherwise `*out` holds the safe command
/// (`valid` 0: zero velocity and rate, posture and hold state kept; all zero when `c`
/// is NULL) and the code says why:
///
/// - `TME_E_NULL` (`c`, `frame` or `out` NULL; nothing written when `out` is NULL),
///   `TME_E_LENGTH`, `TME_E_ARGUMENT` (a misaligned `frame`): refused before the step,
///   the controller's state and counters unchanged;
/// - `TME_E_NON_FINITE`: the frame holds NaN or an infinity; counted as an invalid
///   input, the filter state unchanged;
/// - `TME_E_OVERFLOW`: the filtering, the prediction or the mapping left the
///   floating-point range; counted as a failed prediction.
///
/// # Safety
///
/// `c` is NULL or a live controller not used by another thread during the call;
/// `frame` is NULL or valid for reads of `n` doubles; `out` is NULL or valid for a
/// write of a `TmeCommand`.
#[no_mangle]
pub unsafe extern "C" fn tme_controller_step(
    c: *mut TmeController,
    frame: *const f64,
    n: usize,
    contact: i32,
    out: *mut TmeCommand,
) -> i32 {
    // Every write to `out` is unaligned-safe: a misaligned `out` still gets its command.
    let write = |command: TmeCommand| {
        if !out.is_null() {
            // SAFETY: non-null and valid for a write of a TmeCommand (the caller's
            // contract); `write_unaligned` needs no alignment.
            unsafe { out.write_unaligned(command) };
        }
    };
    // First the safe command, so that every failure below, a caught panic included,
    // leaves one in `*out`.
    write(TmeCommand::UNKNOWN_SAFE);
    guard(|| {
        // SAFETY: NULL or a live controller used by this thread only (the caller's
        // contract), so the exclusive borrow is unique for the call.
        let c = match unsafe { c.as_mut() } {
            Some(c) => c,
            None => return Err(Failure::null("c")),
        };
        if out.is_null() {
            return Err(Failure::null("out"));
        }
        write(TmeCommand::from_core(c.inner.mapper().held()));
        if frame.is_null() {
            return Err(Failure::null("frame"));
        }
        let n_inputs = c.inner.model().n_inputs();
        if n != n_inputs {
            return Err(Failure::length("n", n_inputs, "the model's n_inputs", n));
        }
        if !frame.is_aligned() {
            return Err(Failure::misaligned("frame", "double"));
        }
        // SAFETY: non-null, aligned, of the model's length and valid for it by the
        // caller's contract; only read, within this call.
        let frame = unsafe { std::slice::from_raw_parts(frame, n) };
        let invalid_before = c.inner.stats().invalid_inputs;
        let command = c.inner.step(frame, contact != 0);
        write(TmeCommand::from_core(command));
        if command.valid {
            return Ok(());
        }
        if c.inner.stats().invalid_inputs != invalid_before {
            let (index, value) = frame
                .iter()
                .enumerate()
                .find(|(_, v)| !v.is_finite())
                .map_or((0, f64::NAN), |(i, &v)| (i, v));
            return Err(Failure::new(
                TME_E_NON_FINITE,
                format!(
                    "`frame`: expected finite values, found {value} at index {index}; \
                     the safe command was written"
                ),
            ));
        }
        Err(Failure::new(
            TME_E_OVERFLOW,
            "control step: the filtering, the prediction or the command mapping left the \
             floating-point range (the frame's values are too large for this model); the \
             safe command was written",
        ))
    })
}

/// Frees a controller; NULL is a no-op. The pointer must not be used afterwards.
///
/// # Safety
///
/// `c` is NULL or a controller from this library, not yet freed, not in use.
#[no_mangle]
pub unsafe extern "C" fn tme_controller_free(c: *mut TmeController) {
    // SAFETY: NULL or a controller from this library, not yet freed, not in use (the
    // caller's contract).
    unsafe { free_box(c) };
}

#[cfg(test)]
mod tests {
    use super::*;
    use tme_core::control::FLAG_NOVEL_INPUT;

    #[test]
    fn hold_codes_match_the_core_states() {
        let command = |hold| Command {
            arm_velocity: 1.0,
            hand_rate: 2.0,
            hand_posture: 3.0,
            hold,
            valid: true,
            flags: FLAG_NOVEL_INPUT,
        };
        let c = TmeCommand::from_core(command(HoldState::Releasing));
        assert_eq!((c.hold, c.valid, c.flags), (2, 1, TME_FLAG_NOVEL_INPUT));
        assert_eq!(TmeCommand::from_core(command(HoldState::Holding)).hold, 1);
        assert_eq!(TmeCommand::from_core(command(HoldState::Free)).hold, 0);
        assert_eq!(TME_FLAG_NOVEL_INPUT, FLAG_NOVEL_INPUT); // a literal, for cbindgen
        assert_eq!(TME_FLAG_SHIFT_MOVING, tme_core::control::FLAG_SHIFT_MOVING);
        assert_eq!(
            (c.arm_velocity, c.hand_rate, c.hand_posture),
            (1.0, 2.0, 3.0)
        );
    }
}
