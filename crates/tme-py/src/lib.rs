//! The Python module `tme._core`: thin bindings over tme-core (no math here), exposed
//! to users as `tme.Predictor`. Errors map to `tme.exceptions`; see `errors`.
//!
//! - `errors`: the one conversion from core errors to Python exceptions;
//! - `arrays`: NumPy input (borrowed or converted once) and output (`out=` buffers);
//! - `gil`: the one helper that releases the GIL around long calls;
//! - `model_file`: the one reader of model files, handing their content to `tme.io`;
//! - `predictor`: the `Predictor` class;
//! - `control`: the control-loop classes (`ControlConfig`, `LowPassFilter`,
//!   `CommandMapper`, `Controller`, `Command`), which `tme.control` builds on.
//!
//! The `///` comments of the Python-facing items are their docstrings (`__doc__`);
//! `python/tme/_core.pyi` repeats only their first lines.

#![deny(unsafe_op_in_unsafe_fn)]

use pyo3::prelude::*;

mod arrays;
mod control;
mod errors;
mod gil;
mod model_file;
mod predictor;

/// Version of the compiled core (equals the Python package version).
///
/// Examples
/// --------
///
///     >>> from tme import _core
///     >>> _core.version() == _core.__version__
///     True
#[pyfunction]
fn version() -> &'static str {
    tme_core::version()
}

/// The compiled core of tme (Rust): the model-file reader, the predictor and the control
/// loop.
#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(version, m)?)?;
    m.add("__version__", tme_core::version())?;
    m.add_function(wrap_pyfunction!(model_file::read_model_bytes, m)?)?;
    m.add_function(wrap_pyfunction!(model_file::read_model_path, m)?)?;
    m.add_function(wrap_pyfunction!(model_file::limits, m)?)?;
    m.add_function(wrap_pyfunction!(model_file::content_digest, m)?)?;
    m.add_function(wrap_pyfunction!(model_file::check_model_size, m)?)?;
    m.add_class::<predictor::Predictor>()?;
    m.add_class::<control::ControlConfig>()?;
    m.add_class::<control::Command>()?;
    m.add_class::<control::LowPassFilter>()?;
    m.add_class::<control::CommandMapper>()?;
    m.add_class::<control::Controller>()?;
    m.add("FLAG_NOVEL_INPUT", tme_core::control::FLAG_NOVEL_INPUT)?;
    m.add("FLAG_SHIFT_MOVING", tme_core::control::FLAG_SHIFT_MOVING)?;
    Ok(())
}
