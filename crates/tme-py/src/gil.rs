//! The one place where the GIL is released: around calls long enough to pay for it.
//! Microsecond calls keep it, since handing it back can cost a whole switch interval.

use pyo3::marker::Ungil;
use pyo3::Python;

/// Multiply-adds below which a call keeps the GIL: about 20 µs of work with the folded
/// weights, well above the cost of releasing and taking back the GIL (uncontended) and
/// far below the interpreter's 5 ms switch interval that a contended take-back can cost.
pub(crate) const LONG_CALL_MULTIPLY_ADDS: usize = 1 << 18;

/// Runs `f` with the GIL released (`Python::detach`) when `work` (in multiply-adds, or
/// `usize::MAX` for I/O) reaches [`LONG_CALL_MULTIPLY_ADDS`], else on the spot.
///
/// `f` sees only Rust data (slices of arrays borrowed or created before the call), so
/// other Python threads run while it computes.
pub(crate) fn release_gil_if_long<T, F>(py: Python<'_>, work: usize, f: F) -> T
where
    F: Ungil + FnOnce() -> T,
    T: Ungil,
{
    if work >= LONG_CALL_MULTIPLY_ADDS {
        py.detach(f)
    } else {
        f()
    }
}
