//! The helpers over the caller's raw pointers: a new box stored in an out-pointer
//! ([`clear_out`], [`put`]) and freed ([`free_box`]), the bytes of a model file
//! ([`model_from_raw`]), and whether two buffers overlap ([`overlaps`]).

use std::ptr;

use tme_core::Model;

use crate::error::{guard_value, Failure};

/// Whether the byte ranges of two f64 slices given by pointer and length overlap.
pub(crate) fn overlaps(a: *const f64, n_a: usize, b: *const f64, n_b: usize) -> bool {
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
pub(crate) unsafe fn put<T>(out: *mut *mut T, value: T) {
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
pub(crate) unsafe fn clear_out<T>(out: *mut *mut T) -> Result<(), Failure> {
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

/// Frees a box stored by [`put`]; NULL is a no-op.
///
/// # Safety
///
/// `p` is NULL or a pointer stored by [`put`], not yet freed, not in use.
pub(crate) unsafe fn free_box<T>(p: *mut T) {
    if p.is_null() {
        return;
    }
    guard_value((), || {
        // SAFETY: a pointer from `Box::into_raw` in this library, freed once (the
        // caller's contract).
        drop(unsafe { Box::from_raw(p) });
    });
}

/// Reads `len` bytes at `data` as a model file.
///
/// # Safety
///
/// `data` is NULL or valid for reads of `len` bytes.
pub(crate) unsafe fn model_from_raw(
    data: *const u8,
    len: usize,
    argument: &str,
) -> Result<Model, Failure> {
    if data.is_null() {
        return Err(Failure::null(argument));
    }
    // SAFETY: non-null and valid for `len` bytes by the caller's contract; the bytes
    // are only read, and not kept past this call (the model copies what it needs).
    let bytes = unsafe { std::slice::from_raw_parts(data, len) };
    Ok(Model::from_bytes(bytes)?)
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
