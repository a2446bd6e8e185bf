//! The Python module `tme._core`: thin bindings over tme-core, no math here.

use pyo3::prelude::*;

/// Version of the compiled core (equals the Python package version).
#[pyfunction]
fn version() -> &'static str {
    tme_core::version()
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(version, m)?)?;
    m.add("__version__", tme_core::version())?;
    Ok(())
}
