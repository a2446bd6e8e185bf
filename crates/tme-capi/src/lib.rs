//! The C ABI of tme-core: load a model file, predict one sample into a caller's
//! buffer, and run the control loop (filter -> predictor -> command mapping), from C or
//! C++. The header `include/tme.h` is generated from this file by cbindgen
//! (`cbindgen.toml`; `tests/header.rs` fails if the committed header differs).
//!
//! The rules every function keeps:
//!
//! - no panic crosses the boundary: each body runs inside `catch_unwind`, and a caught
//!   panic is the code [`TME_E_INTERNAL`];
//! - a null pointer is [`TME_E_NULL`], a length that is not the model's is
//!   [`TME_E_LENGTH`], checked before any pointer is read, so neither is undefined
//!   behaviour;
//! - on failure the message is kept per thread for [`tme_last_error_message`]; a
//!   successful call leaves it as it was;
//! - on success [`tme_predictor_predict`] and [`tme_controller_step`] allocate nothing
//!   (`tests/alloc.rs` counts);
//! - on any failure [`tme_controller_step`] still writes the safe command
//!   (`valid = 0`: zero velocity and rate, posture and hold state kept) when `out` is
//!   not null.
//!
//! docs/deploy.md describes linking, the error codes, ownership and threads.

#![deny(missing_docs)]
#![deny(unsafe_op_in_unsafe_fn)]

use std::cell::RefCell;
use std::ffi::{c_char, CStr, CString};
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::ptr;

use tme_core::control::{Command, ControlConfig, Controller, HoldState};
use tme_core::{Error, Model, Predictor};

/// Success.
pub const TME_OK: i32 = 0;
/// A pointer argument that must not be null was null.
pub const TME_E_NULL: i32 = -1;
/// A length argument is not the one the model needs (`n_x`, `n_out`, `n`).
pub const TME_E_LENGTH: i32 = -2;
/// An input value is NaN or infinite.
pub const TME_E_NON_FINITE: i32 = -3;
/// Every input was finite, but a result left the floating-point range (the prediction,
/// or the command mapping of a control step).
pub const TME_E_OVERFLOW: i32 = -4;
/// A file could not be read (missing, no permission, not a regular file).
pub const TME_E_IO: i32 = -5;
/// The model file is malformed or not a tme model file (format v1).
pub const TME_E_FORMAT: i32 = -6;
/// The control configuration is invalid JSON, has a bad key or value, or does not fit
/// the model.
pub const TME_E_CONFIG: i32 = -7;
/// The operation does not exist for this kind of model (a controller for a tlr
/// classifier is reported as [`TME_E_CONFIG`]).
pub const TME_E_UNSUPPORTED: i32 = -8;
/// An argument is unusable for another reason: a misaligned pointer, input and output
/// buffers that overlap, a path that is not valid for this platform.
pub const TME_E_ARGUMENT: i32 = -9;
/// A bug in tme: a panic was caught at the boundary, or an error the ABI does not know.
pub const TME_E_INTERNAL: i32 = -10;

/// `TmeCommand.hold`: no grasp is held.
pub const TME_HOLD_FREE: i32 = 0;
/// `TmeCommand.hold`: a grasp is held (opening suppressed).
pub const TME_HOLD_HOLDING: i32 = 1;
/// `TmeCommand.hold`: the grasp is being released.
pub const TME_HOLD_RELEASING: i32 = 2;

/// A loaded model with the scratch buffers of one-sample prediction. Opaque: create it
/// with `tme_predictor_load` or `tme_predictor_from_bytes`, free it with
/// `tme_predictor_free`. Not for concurrent use: one thread at a time (it may move
/// between threads).
pub struct TmePredictor {
    inner: Predictor,
}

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
/// and `hand_rate`, `hand_posture` and `hold` kept); `flags` is 0 (reserved).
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
    /// Reserved, 0.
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
            flags: 0,
        }
    }
}

/// A failed call: its code and message. Built only on failure (it allocates).
struct Failure {
    code: i32,
    message: String,
}

impl Failure {
    fn new(code: i32, message: impl Into<String>) -> Failure {
        Failure {
            code,
            message: message.into(),
        }
    }

    fn null(argument: &str) -> Failure {
        Failure::new(
            TME_E_NULL,
            format!("`{argument}`: expected a non-null pointer, found NULL"),
        )
    }

    fn length(argument: &str, expected: usize, what: &str, found: usize) -> Failure {
        Failure::new(
            TME_E_LENGTH,
            format!("`{argument}`: expected {expected} ({what}), found {found}"),
        )
    }

    fn misaligned(argument: &str, ty: &str) -> Failure {
        Failure::new(
            TME_E_ARGUMENT,
            format!("`{argument}`: expected a pointer aligned for {ty}, found a misaligned one"),
        )
    }
}

impl From<Error> for Failure {
    fn from(e: Error) -> Failure {
        let code = match &e {
            Error::Io { .. } | Error::NotAFile { .. } => TME_E_IO,
            Error::Format(_) => TME_E_FORMAT,
            Error::Shape { .. } => TME_E_LENGTH,
            Error::NonFinite { .. } => TME_E_NON_FINITE,
            Error::Overflow { .. } => TME_E_OVERFLOW,
            Error::Unsupported { .. } => TME_E_UNSUPPORTED,
            Error::Config { .. } => TME_E_CONFIG,
            _ => TME_E_INTERNAL,
        };
        Failure::new(code, e.to_string())
    }
}

thread_local! {
    /// The message of the last failed call on this thread (NUL-terminated).
    static LAST_ERROR: RefCell<Option<CString>> = const { RefCell::new(None) };
}

fn set_last_error(message: &str) {
    // An interior NUL (a JSON string can hold one) would cut the message short.
    let text = CString::new(message.replace('\0', "\\0")).unwrap_or_default();
    let _ = LAST_ERROR.try_with(|m| *m.borrow_mut() = Some(text));
}

/// Runs `body` with every panic caught: its code, the failure's message kept for
/// [`tme_last_error_message`]. Success touches nothing (no allocation).
fn guard(body: impl FnOnce() -> Result<(), Failure>) -> i32 {
    match catch_unwind(AssertUnwindSafe(body)) {
        Ok(Ok(())) => TME_OK,
        Ok(Err(failure)) => {
            set_last_error(&failure.message);
            failure.code
        }
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .copied()
                .or_else(|| payload.downcast_ref::<String>().map(String::as_str))
                .unwrap_or("a panic");
            set_last_error(&format!(
                "internal error (a bug in tme, please report it): {what}"
            ));
            TME_E_INTERNAL
        }
    }
}

/// As [`guard`], for functions that return a value rather than a code.
fn guard_value<T>(fallback: T, body: impl FnOnce() -> T) -> T {
    catch_unwind(AssertUnwindSafe(body)).unwrap_or(fallback)
}

/// Whether the byte ranges of two f64 slices given by pointer and length overlap.
fn overlaps(a: *const f64, n_a: usize, b: *const f64, n_b: usize) -> bool {
    let (a0, b0) = (a as usize, b as usize);
    let a1 = a0.saturating_add(n_a.saturating_mul(size_of::<f64>()));
    let b1 = b0.saturating_add(n_b.saturating_mul(size_of::<f64>()));
    n_a > 0 && n_b > 0 && a0 < b1 && b0 < a1
}

/// Stores a new box in `*out`.
///
/// # Safety
///
/// `out` is non-null, aligned and valid for a write.
unsafe fn put<T>(out: *mut *mut T, value: T) {
    let raw = Box::into_raw(Box::new(value));
    // SAFETY: the caller guarantees `out` is valid for a write of a pointer.
    unsafe { out.write(raw) };
}

/// Checks an out-pointer of a constructor and sets `*out = NULL`, so that `*out` is
/// NULL on every failure after this point.
///
/// # Safety
///
/// If non-null and aligned, `out` is valid for a write of a pointer.
unsafe fn clear_out<T>(out: *mut *mut T) -> Result<(), Failure> {
    if out.is_null() {
        return Err(Failure::null("out"));
    }
    if !out.is_aligned() {
        return Err(Failure::misaligned("out", "a pointer"));
    }
    // SAFETY: non-null and aligned, and valid for a write by the caller's contract.
    unsafe { out.write(ptr::null_mut()) };
    Ok(())
}

/// Loads and validates a model file (format v1) from `path` (a NUL-terminated path in
/// the platform's encoding) into a new predictor stored in `*out`.
///
/// Returns 0, or `TME_E_NULL`, `TME_E_IO` (missing, unreadable, not a regular file),
/// `TME_E_FORMAT` (malformed). On failure `*out` is set to NULL (when `out` is not
/// null). Free the predictor with `tme_predictor_free`.
///
/// # Safety
///
/// `path` is NULL or a NUL-terminated string; `out` is NULL or valid for a write.
#[no_mangle]
pub unsafe extern "C" fn tme_predictor_load(
    path: *const c_char,
    out: *mut *mut TmePredictor,
) -> i32 {
    guard(|| {
        // SAFETY: `out` is NULL or valid for a write (the caller's contract).
        unsafe { clear_out(out) }?;
        if path.is_null() {
            return Err(Failure::null("path"));
        }
        // SAFETY: non-null and NUL-terminated by the caller's contract; read only here.
        let bytes = unsafe { CStr::from_ptr(path) }.to_bytes();
        let model = Model::load(path_from_bytes(bytes)?)?;
        // SAFETY: checked non-null and aligned by `clear_out`.
        unsafe {
            put(
                out,
                TmePredictor {
                    inner: Predictor::new(model),
                },
            )
        };
        Ok(())
    })
}

#[cfg(unix)]
fn path_from_bytes(bytes: &[u8]) -> Result<&std::path::Path, Failure> {
    use std::os::unix::ffi::OsStrExt;
    Ok(std::path::Path::new(std::ffi::OsStr::from_bytes(bytes)))
}

#[cfg(not(unix))]
fn path_from_bytes(bytes: &[u8]) -> Result<&std::path::Path, Failure> {
    std::str::from_utf8(bytes)
        .map(std::path::Path::new)
        .map_err(|_| Failure::new(TME_E_ARGUMENT, "`path`: expected UTF-8, found other bytes"))
}

/// Reads `len` bytes at `data` as a model file.
///
/// # Safety
///
/// `data` is NULL or valid for reads of `len` bytes.
unsafe fn model_from_raw(data: *const u8, len: usize, argument: &str) -> Result<Model, Failure> {
    if data.is_null() {
        return Err(Failure::null(argument));
    }
    // SAFETY: non-null and valid for `len` bytes by the caller's contract; the bytes
    // are only read, and not kept past this call (the model copies what it needs).
    let bytes = unsafe { std::slice::from_raw_parts(data, len) };
    Ok(Model::from_bytes(bytes)?)
}

/// Validates the `len` bytes of a model file (format v1) at `data` into a new predictor
/// stored in `*out`. The bytes are not kept: free them whenever you like.
///
/// Returns 0, or `TME_E_NULL`, `TME_E_FORMAT`. On failure `*out` is set to NULL (when
/// `out` is not null). Free the predictor with `tme_predictor_free`.
///
/// # Safety
///
/// `data` is NULL or valid for reads of `len` bytes; `out` is NULL or valid for a write.
#[no_mangle]
pub unsafe extern "C" fn tme_predictor_from_bytes(
    data: *const u8,
    len: usize,
    out: *mut *mut TmePredictor,
) -> i32 {
    guard(|| {
        // SAFETY: `out` is NULL or valid for a write (the caller's contract).
        unsafe { clear_out(out) }?;
        // SAFETY: `data` is NULL or valid for `len` bytes (the caller's contract).
        let model = unsafe { model_from_raw(data, len, "data") }?;
        // SAFETY: checked non-null and aligned by `clear_out`.
        unsafe {
            put(
                out,
                TmePredictor {
                    inner: Predictor::new(model),
                },
            )
        };
        Ok(())
    })
}

/// P, the number of values of one sample (the product of the input shape), the `n_x`
/// of `tme_predictor_predict`; 0 when `p` is NULL.
///
/// # Safety
///
/// `p` is NULL or a predictor from this library, not yet freed.
#[no_mangle]
pub unsafe extern "C" fn tme_predictor_n_inputs(p: *const TmePredictor) -> usize {
    guard_value(0, || {
        // SAFETY: NULL or a live predictor (the caller's contract); only read.
        match unsafe { p.as_ref() } {
            Some(p) => p.inner.model().n_inputs(),
            None => 0,
        }
    })
}

/// The number of values `tme_predictor_predict` writes (its `n_out`): D_out for tme and
/// trr, K class probabilities for tlr; 0 when `p` is NULL.
///
/// # Safety
///
/// `p` is NULL or a predictor from this library, not yet freed.
#[no_mangle]
pub unsafe extern "C" fn tme_predictor_n_outputs(p: *const TmePredictor) -> usize {
    guard_value(0, || {
        // SAFETY: NULL or a live predictor (the caller's contract); only read.
        match unsafe { p.as_ref() } {
            Some(p) => p.inner.model().prediction_len(),
            None => 0,
        }
    })
}

/// Predicts one sample: `x` holds the `n_x` values of the sample flattened in C order
/// (`n_x` = `tme_predictor_n_inputs`), `out` receives `n_out` values
/// (`n_out` = `tme_predictor_n_outputs`). Allocates nothing.
///
/// Returns 0, or `TME_E_NULL`, `TME_E_LENGTH`, `TME_E_ARGUMENT` (misaligned or
/// overlapping buffers), `TME_E_NON_FINITE` (NaN or infinity in `x`), `TME_E_OVERFLOW`.
/// On failure `out` is left untouched.
///
/// # Safety
///
/// `p` is NULL or a live predictor not used by another thread during the call; `x` is
/// NULL or valid for reads of `n_x` doubles; `out` is NULL or valid for writes of
/// `n_out` doubles.
#[no_mangle]
pub unsafe extern "C" fn tme_predictor_predict(
    p: *mut TmePredictor,
    x: *const f64,
    n_x: usize,
    out: *mut f64,
    n_out: usize,
) -> i32 {
    guard(|| {
        // SAFETY: NULL or a live predictor used by this thread only (the caller's
        // contract), so the exclusive borrow is unique for the call.
        let p = match unsafe { p.as_mut() } {
            Some(p) => p,
            None => return Err(Failure::null("p")),
        };
        if x.is_null() {
            return Err(Failure::null("x"));
        }
        if out.is_null() {
            return Err(Failure::null("out"));
        }
        let model = p.inner.model();
        let (n_inputs, n_outputs) = (model.n_inputs(), model.prediction_len());
        if n_x != n_inputs {
            return Err(Failure::length(
                "n_x",
                n_inputs,
                "the model's n_inputs",
                n_x,
            ));
        }
        if n_out != n_outputs {
            return Err(Failure::length(
                "n_out",
                n_outputs,
                "the model's n_outputs",
                n_out,
            ));
        }
        if !x.is_aligned() {
            return Err(Failure::misaligned("x", "double"));
        }
        if !out.is_aligned() {
            return Err(Failure::misaligned("out", "double"));
        }
        if overlaps(x, n_x, out, n_out) {
            return Err(Failure::new(
                TME_E_ARGUMENT,
                "`x` and `out`: expected separate buffers, found overlapping ones",
            ));
        }
        // SAFETY: non-null, aligned, of the model's lengths, valid for those lengths by
        // the caller's contract, and not overlapping (checked), so the shared and the
        // exclusive slice do not alias. They live only within this call.
        let (xs, ys) = unsafe {
            (
                std::slice::from_raw_parts(x, n_x),
                std::slice::from_raw_parts_mut(out, n_out),
            )
        };
        p.inner.predict(xs, ys)?;
        Ok(())
    })
}

/// Frees a predictor; NULL is a no-op. The pointer must not be used afterwards.
///
/// # Safety
///
/// `p` is NULL or a predictor from this library, not yet freed, not in use.
#[no_mangle]
pub unsafe extern "C" fn tme_predictor_free(p: *mut TmePredictor) {
    if p.is_null() {
        return;
    }
    guard_value((), || {
        // SAFETY: a pointer from `Box::into_raw` in this library, freed once (the
        // caller's contract).
        drop(unsafe { Box::from_raw(p) });
    });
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
    if c.is_null() {
        return;
    }
    guard_value((), || {
        // SAFETY: a pointer from `Box::into_raw` in this library, freed once (the
        // caller's contract).
        drop(unsafe { Box::from_raw(c) });
    });
}

/// The message of the last failed call on this thread, as UTF-8 text; "" if no call has
/// failed on it. Owned by the library: do not free it. Valid until the next call into
/// the library on this thread (a successful call leaves it as it was).
#[no_mangle]
pub extern "C" fn tme_last_error_message() -> *const c_char {
    guard_value(c"".as_ptr(), || {
        LAST_ERROR
            .try_with(|m| m.borrow().as_ref().map_or(c"".as_ptr(), |s| s.as_ptr()))
            .unwrap_or(c"".as_ptr())
    })
}

/// The library's version, e.g. "0.1.0" (static; do not free).
#[no_mangle]
pub extern "C" fn tme_version() -> *const c_char {
    const VERSION: &CStr =
        match CStr::from_bytes_with_nul(concat!(env!("CARGO_PKG_VERSION"), "\0").as_bytes()) {
            Ok(v) => v,
            Err(_) => c"",
        };
    VERSION.as_ptr()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn last_error() -> String {
        // SAFETY: the returned pointer is a NUL-terminated string owned by the library,
        // valid until the next call on this thread; copied at once.
        unsafe { CStr::from_ptr(tme_last_error_message()) }
            .to_string_lossy()
            .into_owned()
    }

    #[test]
    fn a_panic_is_caught_and_reported() {
        let code = guard(|| panic!("boom"));
        assert_eq!(code, TME_E_INTERNAL);
        assert!(last_error().contains("boom"), "{}", last_error());
        let code = guard(|| panic!("{}", String::from("formatted")));
        assert_eq!(code, TME_E_INTERNAL);
        assert!(last_error().contains("formatted"));
        assert_eq!(guard_value(7, || panic!("value")), 7);
    }

    #[test]
    fn success_keeps_the_last_message() {
        assert_eq!(guard(|| Err(Failure::new(TME_E_IO, "first"))), TME_E_IO);
        assert_eq!(guard(|| Ok(())), TME_OK);
        assert_eq!(last_error(), "first");
    }

    #[test]
    fn interior_nul_does_not_cut_the_message() {
        assert_eq!(
            guard(|| Err(Failure::new(TME_E_CONFIG, "a\0b"))),
            TME_E_CONFIG
        );
        assert_eq!(last_error(), "a\\0b");
    }

    #[test]
    fn overlap_detection() {
        let buf = [0.0f64; 8];
        let p = buf.as_ptr();
        // SAFETY: offsets within the array.
        let (p2, p4) = unsafe { (p.add(2), p.add(4)) };
        assert!(overlaps(p, 4, p2, 4));
        assert!(overlaps(p2, 4, p, 4));
        assert!(!overlaps(p, 4, p4, 4));
        assert!(!overlaps(p4, 4, p, 4));
        assert!(!overlaps(p, 0, p, 4));
    }

    #[test]
    fn version_matches_the_manifest() {
        // SAFETY: a static NUL-terminated string.
        let v = unsafe { CStr::from_ptr(tme_version()) };
        assert_eq!(v.to_str(), Ok(env!("CARGO_PKG_VERSION")));
    }

    #[test]
    fn hold_codes_match_the_core_states() {
        let command = |hold| Command {
            arm_velocity: 1.0,
            hand_rate: 2.0,
            hand_posture: 3.0,
            hold,
            valid: true,
        };
        let c = TmeCommand::from_core(command(HoldState::Releasing));
        assert_eq!((c.hold, c.valid, c.flags), (2, 1, 0));
        assert_eq!(TmeCommand::from_core(command(HoldState::Holding)).hold, 1);
        assert_eq!(TmeCommand::from_core(command(HoldState::Free)).hold, 0);
        assert_eq!(
            (c.arm_velocity, c.hand_rate, c.hand_posture),
            (1.0, 2.0, 3.0)
        );
    }
}
