//! The predictor: the opaque [`TmePredictor`] (a loaded model and the scratch buffers
//! of one-sample prediction) and the `tme_predictor_*` functions.

use std::ffi::{c_char, CStr};

use tme_core::{Model, Predictor};

use crate::codes::TME_E_ARGUMENT;
use crate::error::{guard, guard_value, Failure};
use crate::raw::{clear_out, free_box, model_from_raw, overlaps, put};

/// A loaded model with the scratch buffers of one-sample prediction. Opaque: create it
/// with `tme_predictor_load` or `tme_predictor_from_bytes`, free it with
/// `tme_predictor_free`. Not for concurrent use: one thread at a time (it may move
/// between threads).
pub struct TmePredictor {
    inner: Predictor,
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
        unsafe { put_predictor(out, model) };
        Ok(())
    })
}

/// Stores a new predictor of `model` in `*out` (the last step of both constructors).
///
/// # Safety
///
/// `out` is non-null, aligned and valid for a write.
unsafe fn put_predictor(out: *mut *mut TmePredictor, model: Model) {
    let predictor = TmePredictor {
        inner: Predictor::new(model),
    };
    // SAFETY: non-null, aligned and valid for a write (the caller's contract).
    unsafe { put(out, predictor) };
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
        unsafe { put_predictor(out, model) };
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
    // SAFETY: NULL or a predictor from this library, not yet freed (the caller's contract).
    unsafe { model_size(p, Model::n_inputs) }
}

/// The number of values `tme_predictor_predict` writes (its `n_out`): D_out for tme and
/// trr, K class probabilities for tlr; 0 when `p` is NULL.
///
/// # Safety
///
/// `p` is NULL or a predictor from this library, not yet freed.
#[no_mangle]
pub unsafe extern "C" fn tme_predictor_n_outputs(p: *const TmePredictor) -> usize {
    // SAFETY: NULL or a predictor from this library, not yet freed (the caller's contract).
    unsafe { model_size(p, Model::prediction_len) }
}

/// `size` of the predictor's model (inside the panic guard); 0 when `p` is NULL.
///
/// # Safety
///
/// `p` is NULL or a predictor from this library, not yet freed.
unsafe fn model_size(p: *const TmePredictor, size: impl FnOnce(&Model) -> usize) -> usize {
    guard_value(0, || {
        // SAFETY: NULL or a live predictor (the caller's contract); only read.
        match unsafe { p.as_ref() } {
            Some(p) => size(p.inner.model()),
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
    // SAFETY: NULL or a predictor from this library, not yet freed, not in use (the
    // caller's contract).
    unsafe { free_box(p) };
}
