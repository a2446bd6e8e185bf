//! NumPy input and output: which arrays are read without a copy, which are converted
//! once, how a shape is read as a batch or as one sample, and the checked `out=` buffers.

use std::collections::TryReserveError;

use numpy::ndarray::{ArrayD, IxDyn};
use numpy::npyffi::{self, NPY_ARRAY_WRITEABLE};
use numpy::{
    IntoPyArray, PyArray1, PyArrayDescr, PyArrayDescrMethods, PyArrayDyn, PyArrayMethods,
    PyReadonlyArrayDyn, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyMemoryError, PyRuntimeError, PyTypeError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use tme_core::Model;

use crate::errors::input_error;

/// A float64 ndarray of any shape, or the Python error: what most functions here and
/// the array methods of the bindings return.
pub(crate) type ArrayResult<'py> = PyResult<Bound<'py, PyArrayDyn<f64>>>;

/// `(8, 40)`, `(6,)`: a shape written as Python writes a tuple.
pub(crate) fn shape_text(shape: &[usize]) -> String {
    match shape {
        [one] => format!("({one},)"),
        _ => {
            let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
            format!("({})", dims.join(", "))
        }
    }
}

/// The accepted forms of a batch argument, e.g. `(n, 3, 4), (n, 12), (3, 4) or (12,)`.
fn batch_forms(model: &Model) -> String {
    let shape = model.input_shape();
    let p = model.n_inputs();
    let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
    if shape.len() == 1 {
        format!("(n, {p}) or ({p},)")
    } else {
        format!(
            "(n, {}), (n, {p}), {} or ({p},)",
            dims.join(", "),
            shape_text(shape)
        )
    }
}

/// The accepted forms of one sample, e.g. `(3, 4) or (12,)`.
fn sample_forms(model: &Model) -> String {
    let shape = model.input_shape();
    if shape.len() == 1 {
        shape_text(shape)
    } else {
        format!("{} or ({},)", shape_text(shape), model.n_inputs())
    }
}

/// Whether `shape` is one sample: exactly the input shape, or (P,).
fn is_one_sample(shape: &[usize], model: &Model) -> bool {
    shape == model.input_shape() || shape == [model.n_inputs()]
}

/// How a batch argument's shape is read: `Some((n, one_sample))`, or `None` if it fits
/// none of the forms. (n, *input_shape) comes first, then one sample, then (n, P): an
/// array of exactly the input shape is one sample even when it could also be read as
/// (n, P) (only possible when the first mode has size 1).
fn read_shape(shape: &[usize], model: &Model) -> Option<(usize, bool)> {
    let input = model.input_shape();
    match shape.split_first() {
        Some((&n, rest)) if rest == input => Some((n, false)),
        _ if is_one_sample(shape, model) => Some((1, true)),
        Some((&n, [p])) if *p == model.n_inputs() => Some((n, false)),
        _ => None,
    }
}

/// The NumPy functions the conversion path calls, imported once.
fn numpy_function<'py>(
    py: Python<'py>,
    cell: &'static PyOnceLock<Py<PyAny>>,
    name: &str,
) -> PyResult<Bound<'py, PyAny>> {
    cell.import(py, "numpy", name).cloned()
}

/// Samples taken from a batch argument (`X`): a float64 C-contiguous view, borrowed from
/// the caller's array when it already is one, else from a converted copy.
pub(crate) struct Samples<'py> {
    data: PyReadonlyArrayDyn<'py, f64>,
    /// Number of samples (0 is allowed).
    pub n: usize,
    /// Whether the caller passed one sample (the result then has no batch axis).
    pub one: bool,
    /// The caller's shape, for error messages.
    pub shape: Vec<usize>,
}

impl<'py> Samples<'py> {
    /// The n x P values, row-major.
    pub fn as_slice(&self) -> PyResult<&[f64]> {
        self.data.as_slice().map_err(|_| {
            // Unreachable: the array was checked (or made) aligned and C-contiguous.
            PyRuntimeError::new_err("internal error: sample array is not contiguous")
        })
    }

    /// The shape of a result with `row` per sample: (n, *row), or row for one sample.
    pub fn result_shape(&self, row: &[usize]) -> Vec<usize> {
        let mut shape = Vec::with_capacity(row.len() + 1);
        if !self.one {
            shape.push(self.n);
        }
        shape.extend_from_slice(row);
        shape
    }
}

/// Why a value is not an array of real numbers, as [`float64_array`] finds it.
enum NotReal<'py> {
    /// `numpy.asarray` raised (a ragged list, an object NumPy cannot read).
    Unreadable(PyErr),
    /// `numpy.asarray` returned something that is not an ndarray.
    NotAnArray,
    /// The dtype is neither float nor integer (complex, boolean, object, string, ...).
    Dtype(Bound<'py, PyArrayDescr>),
}

/// `obj` as a float64, aligned, C-contiguous ndarray: the caller's own array when it
/// already is one, else one conversion (`numpy.asarray`, a dtype check, then
/// `numpy.require(..., float64, "CA")`). The shape is the caller's.
fn float64_array<'py>(
    obj: &Bound<'py, PyAny>,
) -> PyResult<Result<Bound<'py, PyArrayDyn<f64>>, NotReal<'py>>> {
    if let Ok(a) = obj.cast::<PyArrayDyn<f64>>() {
        if a.is_c_contiguous() && a.is_aligned() {
            return Ok(Ok(a.clone()));
        }
    }
    static ASARRAY: PyOnceLock<Py<PyAny>> = PyOnceLock::new();
    static REQUIRE: PyOnceLock<Py<PyAny>> = PyOnceLock::new();
    let py = obj.py();
    let array = match obj.cast::<PyUntypedArray>() {
        Ok(a) => a.clone(),
        Err(_) => {
            let asarray = numpy_function(py, &ASARRAY, "asarray")?;
            let converted = match asarray.call1((obj,)) {
                Ok(c) => c,
                Err(cause) => return Ok(Err(NotReal::Unreadable(cause))),
            };
            match converted.cast_into::<PyUntypedArray>() {
                Ok(a) => a,
                Err(_) => return Ok(Err(NotReal::NotAnArray)),
            }
        }
    };
    let dtype = array.dtype();
    if !matches!(dtype.kind(), b'f' | b'i' | b'u') {
        return Ok(Err(NotReal::Dtype(dtype)));
    }
    // `require(..., "CA")`, not `ascontiguousarray`: an unaligned float64 C-contiguous
    // array is returned as is by the latter, and must be copied to be read as f64s.
    let require = numpy_function(py, &REQUIRE, "require")?;
    let converted = require
        .call1((array, numpy::dtype::<f64>(py), "CA"))?
        .cast_into::<PyArrayDyn<f64>>()
        .map_err(|e| PyRuntimeError::new_err(format!("internal error: {e}")))?;
    Ok(Ok(converted))
}

/// The error `cause` of `numpy.asarray`, chained to `err`.
fn caused_by(py: Python<'_>, err: PyErr, cause: PyErr) -> PyErr {
    err.set_cause(py, Some(cause));
    err
}

/// Reads a batch argument: any array-like of real numbers, of shape (n, *input_shape),
/// (n, P), input_shape or (P,), read in place or converted once (see
/// [`float64_array`]). Complex, boolean, object, string and other non-real dtypes are
/// an InputError naming the dtype found.
pub(crate) fn samples<'py>(
    obj: &Bound<'py, PyAny>,
    model: &Model,
    argument: &'static str,
) -> PyResult<Samples<'py>> {
    let py = obj.py();
    let array = match float64_array(obj)? {
        Ok(a) => a,
        Err(NotReal::Unreadable(cause)) => {
            let err = input_error(
                py,
                format!(
                    "`{argument}`: expected an array-like of real numbers, found a {} \
                     that NumPy cannot read as an array: {cause}",
                    type_name(obj)
                ),
            );
            return Err(caused_by(py, err, cause));
        }
        Err(NotReal::NotAnArray) => {
            return Err(input_error(
                py,
                format!(
                    "`{argument}`: expected an array-like, found {}",
                    type_name(obj)
                ),
            ))
        }
        Err(NotReal::Dtype(dtype)) => {
            return Err(input_error(
                py,
                format!(
                    "`{argument}`: expected real numbers (a float or integer dtype, converted \
                     to float64), found dtype {dtype}"
                ),
            ))
        }
    };
    let shape = array.shape().to_vec();
    let Some((n, one)) = read_shape(&shape, model) else {
        return Err(input_error(
            py,
            format!(
                "`{argument}`: expected an array of shape {}, found shape {}",
                batch_forms(model),
                shape_text(&shape)
            ),
        ));
    };
    let data = array.try_readonly().map_err(|e| {
        input_error(
            py,
            format!("`{argument}`: cannot be read while it is borrowed mutably ({e})"),
        )
    })?;
    Ok(Samples {
        data,
        n,
        one,
        shape,
    })
}

/// The name of an object's type, for error messages (`list`, `ndarray`, ...).
pub(crate) fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .qualname()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "object".to_string())
}

/// Values of a control-loop argument (a frame, activations) of any shape, read in place
/// or converted once (see [`float64_array`]).
///
/// Anything NumPy cannot read as an array of real numbers (None, a string, a ragged
/// list, complex or boolean values) is a `TypeError`: a control loop is not expected to
/// survive a programming error, whereas a bad value (NaN, a wrong size) is the
/// caller's to handle and is not checked here.
pub(crate) fn loop_values<'py>(
    obj: &Bound<'py, PyAny>,
    argument: &'static str,
) -> ArrayResult<'py> {
    let type_error = |found: String| {
        PyTypeError::new_err(format!(
            "`{argument}`: expected an array-like of real numbers, found {found}"
        ))
    };
    match float64_array(obj)? {
        Ok(a) => Ok(a),
        Err(NotReal::Unreadable(cause)) => {
            let err = type_error(format!(
                "a {} that NumPy cannot read as an array: {cause}",
                type_name(obj)
            ));
            Err(caused_by(obj.py(), err, cause))
        }
        Err(NotReal::NotAnArray) => Err(type_error(format!("a {}", type_name(obj)))),
        Err(NotReal::Dtype(dtype)) => Err(type_error(if obj.is_instance_of::<PyUntypedArray>() {
            format!("an ndarray of dtype {dtype}")
        } else {
            format!("a {} (read by NumPy as dtype {dtype})", type_name(obj))
        })),
    }
}

/// Runs `f` on the values of an array checked float64, aligned and C-contiguous (as
/// [`loop_values`] returns them), without rust-numpy's borrow tracking (which allocates).
pub(crate) fn with_values<T>(
    array: &Bound<'_, PyArrayDyn<f64>>,
    f: impl FnOnce(&[f64]) -> T,
) -> PyResult<T> {
    // SAFETY: the array is float64, aligned and C-contiguous. The slice lives only
    // within `f`, which the callers run under the GIL without calling Python code, so
    // no Python thread can resize or free the array meanwhile (with the GIL disabled,
    // another thread writing into it races as it would with any NumPy function).
    let values = unsafe { array.as_slice() };
    match values {
        Ok(v) => Ok(f(v)),
        Err(_) => Err(PyRuntimeError::new_err(
            "internal error: a checked array is not contiguous",
        )),
    }
}

/// Whether a NumPy array's memory may be written.
fn is_writeable(array: &Bound<'_, PyArray1<f64>>) -> bool {
    // SAFETY: `array` is a live ndarray and we are attached to the interpreter.
    let flags = unsafe { (*npyffi::_PyArray_GET_ITEM_DATA(array.as_array_ptr())).flags };
    flags & NPY_ARRAY_WRITEABLE != 0
}

/// What `predict_one` must be given, for error messages.
const STRICT_HINT: &str = "predict_one takes a float64 C-contiguous ndarray without converting \
     it: pass numpy.ascontiguousarray(x, dtype=numpy.float64), or call predict(), which converts";

/// The sample of `predict_one`: a float64, aligned, C-contiguous ndarray of shape
/// input_shape or (P,). Nothing is converted on this path.
pub(crate) fn one_sample<'py>(obj: &Bound<'py, PyAny>, model: &Model) -> ArrayResult<'py> {
    let py = obj.py();
    let array = match obj.cast::<PyArrayDyn<f64>>() {
        Ok(a) => a,
        Err(_) => {
            let found = match obj.cast::<PyUntypedArray>() {
                Ok(a) => format!("an ndarray of dtype {}", a.dtype()),
                Err(_) => format!("a {}", type_name(obj)),
            };
            return Err(input_error(
                py,
                format!("`x`: expected a float64 ndarray, found {found}; {STRICT_HINT}"),
            ));
        }
    };
    if !is_one_sample(array.shape(), model) {
        return Err(input_error(
            py,
            format!(
                "`x`: expected one sample of shape {}, found shape {}; predict() takes a batch",
                sample_forms(model),
                shape_text(array.shape())
            ),
        ));
    }
    if !(array.is_c_contiguous() && array.is_aligned()) {
        return Err(input_error(
            py,
            format!("`x`: expected a C-contiguous aligned array, found a strided, Fortran-ordered or unaligned view; {STRICT_HINT}"),
        ));
    }
    Ok(array.clone())
}

/// The `out` buffer of `predict_one`: a writeable, aligned, C-contiguous float64 array
/// of shape (len,) that does not share memory with `x`.
pub(crate) fn out_buffer<'py>(
    obj: &Bound<'py, PyAny>,
    len: usize,
    x: &Bound<'py, PyArrayDyn<f64>>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let py = obj.py();
    // The message is built only on failure: this runs on every predict_one call,
    // which must not allocate.
    let fail = |found: String| {
        input_error(
            py,
            format!(
                "`out`: expected a writeable float64 C-contiguous array of shape \
                 ({len},), found {found}"
            ),
        )
    };
    let array = match obj.cast::<PyArray1<f64>>() {
        Ok(a) => a,
        Err(_) => {
            return Err(match obj.cast::<PyUntypedArray>() {
                Ok(a) if a.ndim() != 1 => fail(format!("shape {}", shape_text(a.shape()))),
                Ok(a) => fail(format!("dtype {}", a.dtype())),
                Err(_) => fail(format!("a {}", type_name(obj))),
            })
        }
    };
    if array.len() != len {
        return Err(fail(format!("shape {}", shape_text(array.shape()))));
    }
    if !(array.is_c_contiguous() && array.is_aligned()) {
        return Err(fail("a strided or unaligned view".to_string()));
    }
    if !is_writeable(array) {
        return Err(fail("a read-only array".to_string()));
    }
    let bytes = |start: *mut f64, n: usize| {
        let start = start as usize;
        start..start + n * std::mem::size_of::<f64>()
    };
    let (xr, outr) = (bytes(x.data(), x.len()), bytes(array.data(), array.len()));
    if len > 0 && xr.start < outr.end && outr.start < xr.end {
        return Err(fail("an array sharing memory with `x`".to_string()));
    }
    Ok(array.clone())
}

/// A zeroed buffer of `len` values, or a MemoryError (never an abort) if it cannot be had.
pub(crate) fn zeroed(len: usize) -> PyResult<Vec<f64>> {
    let mut v = Vec::new();
    v.try_reserve_exact(len).map_err(|e: TryReserveError| {
        PyMemoryError::new_err(format!("{len} float64 values: {e}"))
    })?;
    v.resize(len, 0.0);
    Ok(v)
}

/// `rows * row` as a checked product, for the length of a result.
pub(crate) fn result_len(py: Python<'_>, rows: usize, row: usize) -> PyResult<usize> {
    rows.checked_mul(row).ok_or_else(|| {
        input_error(
            py,
            format!("the result of {rows} samples x {row} values does not fit in memory"),
        )
    })
}

/// Hands a result to NumPy without copying it.
pub(crate) fn into_array<'py>(
    py: Python<'py>,
    data: Vec<f64>,
    shape: &[usize],
) -> ArrayResult<'py> {
    let array = ArrayD::from_shape_vec(IxDyn(shape), data)
        .map_err(|e| PyRuntimeError::new_err(format!("internal error: result shape: {e}")))?;
    Ok(array.into_pyarray(py))
}

#[cfg(test)]
mod tests {
    use super::shape_text;

    #[test]
    fn shapes_read_like_python_tuples() {
        assert_eq!(shape_text(&[8, 40]), "(8, 40)");
        assert_eq!(shape_text(&[6]), "(6,)");
        assert_eq!(shape_text(&[]), "()");
    }
}
