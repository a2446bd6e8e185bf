//! The one conversion from tme-core errors (and from bad arrays) to the Python exceptions
//! of `tme.exceptions`, so that Rust and Python raise the same classes.

use std::io;

use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::PyType;
use tme_core::Error;

/// The exception classes of `tme.exceptions` this module raises.
#[derive(Clone, Copy)]
enum Class {
    /// Root of the hierarchy; also raised for an operation the model kind lacks.
    Tme,
    ModelFormat,
    Input,
    ModelFileNotFound,
    Config,
    Path,
}

impl Class {
    fn name(self) -> &'static str {
        match self {
            Class::Tme => "TmeError",
            Class::ModelFormat => "ModelFormatError",
            Class::Input => "InputError",
            Class::ModelFileNotFound => "ModelFileNotFoundError",
            Class::Config => "ConfigError",
            Class::Path => "PathError",
        }
    }

    /// The class, imported from `tme.exceptions` once per interpreter.
    ///
    /// `pyo3::import_exception!` would panic if the import failed; here a failed import
    /// (a broken installation) degrades to the builtin base class instead, so no panic
    /// can reach Python.
    fn get(self, py: Python<'_>) -> Bound<'_, PyType> {
        static CLASSES: [PyOnceLock<Py<PyType>>; 6] = [
            PyOnceLock::new(),
            PyOnceLock::new(),
            PyOnceLock::new(),
            PyOnceLock::new(),
            PyOnceLock::new(),
            PyOnceLock::new(),
        ];
        match CLASSES[self as usize].import(py, "tme.exceptions", self.name()) {
            Ok(class) => class.clone(),
            Err(_) => match self {
                Class::Tme => py.get_type::<PyRuntimeError>(),
                Class::ModelFormat | Class::Input | Class::Config => py.get_type::<PyValueError>(),
                Class::ModelFileNotFound => py.get_type::<PyFileNotFoundError>(),
                Class::Path => py.get_type::<PyOSError>(),
            },
        }
    }

    fn err(self, py: Python<'_>, message: String) -> PyErr {
        PyErr::from_type(self.get(py), message)
    }
}

/// The class raised for an operation a kind of model does not have (a covariance of a
/// classifier, class probabilities of a regression).
///
/// It is `tme.exceptions.UnsupportedOperationError` if that module defines it (meant as
/// a subclass of TmeError and TypeError: the arguments are fine, the model is the wrong
/// kind), else `TmeError` itself. Either way `except tme.TmeError` catches it.
fn unsupported_class(py: Python<'_>) -> Bound<'_, PyType> {
    static CLASS: PyOnceLock<Py<PyType>> = PyOnceLock::new();
    match CLASS.import(py, "tme.exceptions", "UnsupportedOperationError") {
        Ok(class) => class.clone(),
        Err(_) => Class::Tme.get(py),
    }
}

/// `tme.InputError(message)`: for arrays the binding itself rejects (wrong dtype, shape,
/// layout, an `out` buffer that does not fit).
pub(crate) fn input_error(py: Python<'_>, message: String) -> PyErr {
    Class::Input.err(py, message)
}

/// What the binding knows about the call that failed, to word the core's errors in the
/// caller's terms (the Python method and argument names, the array's own shape).
pub(crate) struct Context<'a> {
    /// The Python method (`predict`, `predict_one`, ...).
    pub method: &'static str,
    /// The Python argument holding the samples (`X` or `x`).
    pub argument: &'static str,
    /// The shape of that argument as the caller passed it.
    pub shape: &'a [usize],
}

/// A tme-core error on its way to Python: the one place where core errors become
/// exceptions.
///
/// - `Format` -> `tme.ModelFormatError` (a ValueError);
/// - `Io` NotFound -> `tme.ModelFileNotFoundError` (a FileNotFoundError), other `Io` ->
///   `OSError` (which picks its subclass from the errno, e.g. PermissionError), with
///   `errno`, `strerror` and `filename` set;
/// - `NotAFile` (a directory, FIFO or device given as a file) -> `tme.PathError` (an
///   OSError);
/// - `Shape`, `NonFinite`, `Overflow` -> `tme.InputError` (a ValueError);
/// - `Config` -> `tme.ConfigError` (a ValueError);
/// - `Unsupported` and anything added later -> `tme.TmeError` (see [`unsupported_class`]).
pub(crate) struct TmeError<'a> {
    error: Error,
    context: Option<Context<'a>>,
}

impl<'a> TmeError<'a> {
    /// The error with the call's context, so that a non-finite value is reported at its
    /// index in the caller's array, e.g. `X[2, 0, 1]`.
    pub(crate) fn with_context(error: Error, context: Context<'a>) -> TmeError<'a> {
        TmeError {
            error,
            context: Some(context),
        }
    }

    pub(crate) fn into_pyerr(self, py: Python<'_>) -> PyErr {
        let TmeError { error, context } = self;
        match &error {
            Error::Format(e) => {
                let err = Class::ModelFormat.err(py, error.to_string());
                // Which check failed and on what, for code that handles errors by kind.
                let value = err.value(py);
                let kind = value.setattr("kind", e.kind().name());
                let subject = value.setattr("subject", e.subject());
                match kind.and(subject) {
                    Ok(()) => err,
                    Err(set_failed) => set_failed,
                }
            }
            Error::Io { path, source } => io_error(py, path.as_os_str(), source, FileKind::Model),
            Error::NotAFile { .. } => Class::Path.err(py, error.to_string()),
            Error::Shape { .. } => Class::Input.err(py, error.to_string()),
            Error::NonFinite {
                argument,
                index,
                value,
            } => {
                let message = match &context {
                    Some(c) => format!(
                        "`{arg}`: expected finite values, found {value} at {arg}[{at}] \
                         (flat index {index})",
                        arg = c.argument,
                        at = unravel(*index, c.shape),
                    ),
                    None => format!(
                        "`{argument}`: expected finite values, found {value} at index {index}"
                    ),
                };
                Class::Input.err(py, message)
            }
            Error::Overflow { .. } => {
                let message = match &context {
                    Some(c) => format!(
                        "{}: an intermediate result overflowed although every value of \
                         `{}` was finite (the sample's values are too large for this model)",
                        c.method, c.argument
                    ),
                    None => error.to_string(),
                };
                Class::Input.err(py, message)
            }
            Error::Unsupported { .. } => PyErr::from_type(unsupported_class(py), error.to_string()),
            Error::Config { .. } => Class::Config.err(py, error.to_string()),
            _ => Class::Tme.err(py, error.to_string()),
        }
    }
}

impl From<Error> for TmeError<'_> {
    fn from(error: Error) -> Self {
        TmeError {
            error,
            context: None,
        }
    }
}

impl From<TmeError<'_>> for PyErr {
    fn from(err: TmeError<'_>) -> PyErr {
        // Every caller is attached to the interpreter already; this only fetches the token.
        Python::attach(|py| err.into_pyerr(py))
    }
}

/// Which kind of file an I/O error is about.
#[derive(Clone, Copy)]
pub(crate) enum FileKind {
    /// A model file: a missing one is `tme.ModelFileNotFoundError`.
    Model,
    /// A control configuration: a missing one is the builtin `FileNotFoundError`.
    ControlConfig,
}

/// `OSError(errno, strerror, filename)`, the form Python's own `open` raises.
pub(crate) fn io_error(
    py: Python<'_>,
    path: &std::ffi::OsStr,
    source: &io::Error,
    kind: FileKind,
) -> PyErr {
    let filename = path.to_string_lossy().into_owned();
    let what = match kind {
        FileKind::Model => "model file",
        FileKind::ControlConfig => "control configuration",
    };
    let not_found = || match kind {
        FileKind::Model => Class::ModelFileNotFound.get(py),
        FileKind::ControlConfig => py.get_type::<PyFileNotFoundError>(),
    };
    let Some(errno) = source.raw_os_error() else {
        let message = format!("cannot read {what} `{filename}`: {source}");
        return if source.kind() == io::ErrorKind::NotFound {
            PyErr::from_type(not_found(), message)
        } else {
            PyOSError::new_err(message)
        };
    };
    // io::Error's text ends in " (os error N)"; Python shows the errno itself.
    let text = source.to_string();
    let reason = text.split(" (os error").next().unwrap_or(&text);
    let strerror = format!("cannot read {what}: {reason}");
    if source.kind() == io::ErrorKind::NotFound {
        PyErr::from_type(not_found(), (errno, strerror, filename))
    } else {
        PyOSError::new_err((errno, strerror, filename))
    }
}

/// The C-order multi-index of flat position `index` in an array of `shape`, as `2, 0, 1`.
fn unravel(mut index: usize, shape: &[usize]) -> String {
    let mut at = vec![0usize; shape.len()];
    for (slot, &dim) in at.iter_mut().zip(shape).rev() {
        if dim > 0 {
            *slot = index % dim;
            index /= dim;
        }
    }
    at.iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::unravel;

    #[test]
    fn unravel_is_c_order() {
        assert_eq!(unravel(0, &[2, 3, 4]), "0, 0, 0");
        assert_eq!(unravel(4 * 3 + 2 * 4 + 1, &[2, 3, 4]), "1, 2, 1");
        assert_eq!(unravel(5, &[6]), "5");
    }
}
