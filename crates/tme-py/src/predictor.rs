//! `tme._core.Predictor`: a loaded model shared by any number of Python threads, with
//! batch methods (GIL released when long) and the per-sample `predict_one` fast path.

use std::path::PathBuf;
use std::sync::{Arc, Mutex, PoisonError};

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyTuple};
use tme_core::{Error, Model, ModelKind, Parallelism};

use crate::arrays::{self, Samples};
use crate::errors::{Context, TmeError};
use crate::gil::release_gil_if_long;

/// What a row-wise method returns per sample.
#[derive(Clone, Copy)]
enum Rows {
    /// `predict`: D_out values (K class probabilities for tlr).
    Prediction,
    /// `gate_probabilities`: K values.
    Gate,
    /// `predict_proba` (tlr only): K values.
    Proba,
}

/// A validated model file, folded to dense weights, ready to predict.
///
/// Immutable apart from the per-sample workspace, which a mutex guards: one Predictor
/// can be shared by several threads (each call is independent of the others).
#[pyclass(name = "Predictor", module = "tme._core", frozen)]
pub struct Predictor {
    model: Arc<Model>,
    /// Workspace of the per-sample calls. It is locked only around pure Rust work (no
    /// Python call, no GIL release while held), so waiting for it cannot deadlock with
    /// the interpreter; under the GIL it is never contended.
    scratch: Mutex<tme_core::Predictor>,
}

impl Predictor {
    fn new(model: Model) -> Predictor {
        let model = Arc::new(model);
        Predictor {
            scratch: Mutex::new(tme_core::Predictor::new(Arc::clone(&model))),
            model,
        }
    }

    /// The model, for the control classes built from a Predictor.
    pub(crate) fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// Runs `f` on the per-sample workspace. A poisoned lock is recovered: the workspace
    /// holds no state between calls (and the core does not panic).
    fn with_scratch<T>(&self, f: impl FnOnce(&mut tme_core::Predictor) -> T) -> T {
        let mut guard = self.scratch.lock().unwrap_or_else(PoisonError::into_inner);
        f(&mut guard)
    }

    fn fail(
        py: Python<'_>,
        error: Error,
        method: &'static str,
        argument: &'static str,
        shape: &[usize],
    ) -> PyErr {
        TmeError::with_context(
            error,
            Context {
                method,
                argument,
                shape,
            },
        )
        .into_pyerr(py)
    }

    fn unsupported(&self, operation: &'static str, reason: &'static str) -> PyErr {
        TmeError::from(Error::Unsupported {
            operation,
            kind: self.model.kind(),
            reason,
        })
        .into()
    }

    /// Shared body of `predict`, `gate_probabilities` and `predict_proba`: the
    /// per-sample call for one sample (GIL kept), the batch call for several.
    fn per_row<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        what: Rows,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let model = &*self.model;
        let (method, row, columns) = match what {
            Rows::Prediction => ("predict", model.prediction_len(), model.n_columns()),
            Rows::Gate => ("gate_probabilities", model.n_experts(), model.n_experts()),
            Rows::Proba => ("predict_proba", model.n_experts(), model.n_experts()),
        };
        let samples = self.samples(x)?;
        let xs = samples.as_slice()?;
        let mut out = arrays::zeroed(arrays::result_len(py, samples.n, row)?)?;
        let result = if samples.n == 1 {
            self.with_scratch(|p| match what {
                Rows::Prediction | Rows::Proba => p.predict(xs, &mut out),
                Rows::Gate => p.gate(xs, &mut out),
            })
        } else {
            let work = samples
                .n
                .saturating_mul(model.n_inputs())
                .saturating_mul(columns);
            let seq = Parallelism::Sequential;
            release_gil_if_long(py, work, || match what {
                Rows::Prediction => model.predict_batch(xs, &mut out, seq),
                Rows::Gate => model.gate_batch(xs, &mut out, seq),
                Rows::Proba => model.predict_proba_batch(xs, &mut out, seq),
            })
        };
        result.map_err(|e| Self::fail(py, e, method, "X", &samples.shape))?;
        arrays::into_array(py, out, &samples.result_shape(&[row]))
    }

    fn samples<'py>(&self, x: &Bound<'py, PyAny>) -> PyResult<Samples<'py>> {
        arrays::samples(x, &self.model, "X")
    }
}

#[pymethods]
impl Predictor {
    /// Loads a model file (format v1) from disk.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Predictor> {
        let model = release_gil_if_long(py, usize::MAX, || Model::load(&path));
        Ok(Predictor::new(model.map_err(TmeError::from)?))
    }

    /// Loads a model file (format v1) from its bytes.
    #[staticmethod]
    fn from_bytes(py: Python<'_>, data: &Bound<'_, PyBytes>) -> PyResult<Predictor> {
        let bytes = data.as_bytes();
        let model = release_gil_if_long(py, bytes.len(), || Model::from_bytes(bytes));
        Ok(Predictor::new(model.map_err(TmeError::from)?))
    }

    /// Predictions of a batch or of one sample: (n, D_out) or (D_out,); class
    /// probabilities (n, K) or (K,) for a tlr model.
    #[allow(non_snake_case)]
    fn predict<'py>(
        &self,
        py: Python<'py>,
        X: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.per_row(py, X, Rows::Prediction)
    }

    /// The per-sample fast path: `x` must be a float64 C-contiguous ndarray of shape
    /// input_shape or (P,); the prediction is written into `out` (returned) or a new array.
    #[pyo3(signature = (x, out=None))]
    fn predict_one<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
        out: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let len = self.model.prediction_len();
        let x = arrays::one_sample(x, &self.model)?;
        let y = match out {
            Some(o) => arrays::out_buffer(o, len, &x)?,
            None => PyArray1::<f64>::zeros(py, len, false),
        };
        // SAFETY: both arrays were checked float64, aligned and C-contiguous, `y` is
        // writeable and its bytes do not overlap those of `x` (or `y` is new). The
        // slices live only within this call, which keeps the GIL and runs no Python
        // code, so no Python thread can resize or free them meanwhile. (With the GIL
        // disabled, another thread writing into `x` or `out` during the call races as
        // it would with any NumPy function.)
        let (xs, ys) = unsafe { (x.as_slice(), y.as_slice_mut()) };
        let (Ok(xs), Ok(ys)) = (xs, ys) else {
            return Err(pyo3::exceptions::PyRuntimeError::new_err(
                "internal error: checked arrays are not contiguous",
            ));
        };
        self.with_scratch(|p| p.predict(xs, ys))
            .map_err(|e| Self::fail(py, e, "predict_one", "x", x.shape()))?;
        Ok(match out {
            Some(o) => o.clone(),
            None => y.into_any(),
        })
    }

    /// Gate probabilities (n, K) or (K,): the gate of a tme model, the class
    /// probabilities of a tlr model, ones for trr.
    #[allow(non_snake_case)]
    fn gate_probabilities<'py>(
        &self,
        py: Python<'py>,
        X: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        self.per_row(py, X, Rows::Gate)
    }

    /// Class probabilities (n, K) or (K,) of a tlr model.
    #[allow(non_snake_case)]
    fn predict_proba<'py>(
        &self,
        py: Python<'py>,
        X: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        if self.model.kind() != ModelKind::Tlr {
            return Err(self.unsupported(
                "predict_proba",
                "it is for tlr models (classifiers); use predict() for the prediction and \
                 gate_probabilities() for the gate of a tme model",
            ));
        }
        self.per_row(py, X, Rows::Proba)
    }

    /// Predictive covariance (n, D_out, D_out) or (D_out, D_out) of a tme model, or of a
    /// trr model whose file has a noise covariance.
    #[allow(non_snake_case)]
    fn predict_covariance<'py>(
        &self,
        py: Python<'py>,
        X: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        if !self.model.has_predictive_covariance() {
            return Err(self.unsupported(
                "predict_covariance",
                match self.model.kind() {
                    ModelKind::Tlr => {
                        "a classifier has no output covariance (predict_proba gives its \
                         class probabilities)"
                    }
                    _ => "the model file has no expert covariance",
                },
            ));
        }
        let samples = self.samples(X)?;
        let xs = samples.as_slice()?;
        let d = self.model.n_outputs();
        let p = self.model.n_inputs();
        let mut cov = arrays::zeroed(arrays::result_len(py, samples.n, d * d)?)?;
        let mut y = arrays::zeroed(d)?;
        let result = if samples.n == 1 {
            self.with_scratch(|pr| pr.predict_covariance(xs, &mut y, &mut cov))
        } else {
            let k = self.model.n_experts();
            let work = samples
                .n
                .saturating_mul(p.saturating_mul(self.model.n_columns()) + k * d * d);
            let model = &self.model;
            release_gil_if_long(py, work, || {
                // The core has no batch covariance: one sample at a time, on a workspace
                // of this call's own (the shared one stays free for predict_one).
                let mut pr = tme_core::Predictor::new(Arc::clone(model));
                let rows = xs
                    .chunks_exact(p.max(1))
                    .zip(cov.chunks_exact_mut((d * d).max(1)));
                for (i, (x, c)) in rows.enumerate() {
                    pr.predict_covariance(x, &mut y, c).map_err(|e| match e {
                        Error::NonFinite { index, value, .. } => Error::NonFinite {
                            argument: "xs",
                            index: i * p + index,
                            value,
                        },
                        other => other,
                    })?;
                }
                Ok(())
            })
        };
        result.map_err(|e| Self::fail(py, e, "predict_covariance", "X", &samples.shape))?;
        arrays::into_array(py, cov, &samples.result_shape(&[d, d]))
    }

    /// The shape of one input sample.
    #[getter]
    fn input_shape<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        PyTuple::new(py, self.model.input_shape())
    }

    /// P, the number of values in one sample.
    #[getter]
    fn n_inputs(&self) -> usize {
        self.model.n_inputs()
    }

    /// D_out, the number of regression outputs (0 for tlr).
    #[getter]
    fn n_outputs(&self) -> usize {
        self.model.n_outputs()
    }

    /// K: experts (tme), 1 (trr) or classes (tlr).
    #[getter]
    fn n_experts(&self) -> usize {
        self.model.n_experts()
    }

    /// Length of one prediction: D_out, or K for tlr.
    #[getter]
    fn prediction_len(&self) -> usize {
        self.model.prediction_len()
    }

    /// Whether predict_covariance works for this model.
    #[getter]
    fn has_predictive_covariance(&self) -> bool {
        self.model.has_predictive_covariance()
    }

    /// "tme", "trr" or "tlr".
    #[getter]
    fn kind(&self) -> &'static str {
        self.model.kind().as_str()
    }

    fn __repr__(&self) -> String {
        format!(
            "Predictor(kind='{}', input_shape={}, n_experts={}, n_outputs={})",
            self.model.kind().as_str(),
            arrays::shape_text(self.model.input_shape()),
            self.model.n_experts(),
            self.model.n_outputs()
        )
    }
}
