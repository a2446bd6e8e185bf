//! `tme._core.Predictor`: a loaded model shared by any number of Python threads, with
//! batch methods (GIL released when long) and the per-sample `predict_one` fast path.

use std::path::PathBuf;
use std::sync::{Arc, Mutex, PoisonError};

use numpy::{PyArray1, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyTuple};
use tme_core::{Error, Model, ModelKind, Parallelism};

use crate::arrays::{self, ArrayResult, Samples};
use crate::errors::{Context, TmeError};
use crate::gil::release_gil_if_long;

/// What a row-wise method returns per sample.
#[derive(Clone, Copy)]
enum RowOutput {
    /// `predict`: D_out values (K class probabilities for tlr).
    Prediction,
    /// `gate_probabilities`: K values.
    Gate,
    /// `predict_proba` (tlr only): K values.
    Proba,
}

/// A tme, trr or tlr model file loaded into the Rust core, ready to predict.
///
/// The file is validated and its CP factors are folded into one dense weight matrix at
/// load time, so a sample costs one matrix-vector product, a softmax and a weighted
/// sum, whatever the ranks. Create one with `load`, `from_bytes` or an estimator's
/// `to_predictor()`; there is no public constructor.
///
/// Input arrays (`X`) of every method but `predict_one` may be any array-like of real
/// numbers (float or integer dtype), of shape `(n, *input_shape)` or `(n, P)` for a
/// batch, `input_shape` or `(P,)` for one sample (the result then has no batch axis;
/// an array of exactly `input_shape` is always one sample). A float64, C-contiguous
/// ndarray is read in place; anything else is converted once with
/// `numpy.require(X, numpy.float64, "CA")`.
///
/// Thread safety: immutable apart from a small workspace behind a mutex, so one
/// instance can be shared by many threads. Calls on a batch whose work reaches about
/// 2**18 multiply-adds (about 20 µs) release the GIL; shorter calls, and `predict_one`
/// always, keep it.
///
/// Errors: `tme.InputError` (a `ValueError`) for a wrong shape, dtype, layout or a
/// NaN/infinite value, saying what was expected, what was found and where;
/// `tme.ModelFormatError` (a `ValueError`) for a malformed model file;
/// `tme.ModelFileNotFoundError` (a `FileNotFoundError`) for a missing path, `OSError`
/// for other I/O failures; `tme.UnsupportedOperationError` (a `TmeError` and a
/// `TypeError`) for an operation the model kind does not have.
///
/// Examples
/// --------
///
///     >>> import numpy as np, tme
///     >>> rng = np.random.default_rng(0)
///     >>> X, y = rng.normal(size=(80, 3, 4)), rng.normal(size=(80, 2))
///     >>> est = tme.TensorRidge(rank=1).fit(X, y)
///     >>> predictor = est.to_predictor()
///     >>> predictor
///     Predictor(kind='trr', input_shape=(3, 4), n_experts=1, n_outputs=2)
///     >>> bool(np.allclose(predictor.predict(X), est.predict(X), rtol=1e-12))
///     True
///     >>> predictor.predict(X[0]).shape
///     (2,)
#[pyclass(name = "Predictor", module = "tme._core", frozen)]
pub struct Predictor {
    model: Arc<Model>,
    /// The bytes of the model file, which `__reduce__` pickles (the core keeps the
    /// folded weights only, not a writer).
    source: Arc<[u8]>,
    /// Workspace of the per-sample calls. It is locked only around pure Rust work (no
    /// Python call, no GIL release while held), so waiting for it cannot deadlock with
    /// the interpreter; under the GIL it is never contended.
    workspace: Mutex<tme_core::Predictor>,
}

impl Predictor {
    fn new(model: Model, source: Arc<[u8]>) -> Predictor {
        let model = Arc::new(model);
        Predictor {
            workspace: Mutex::new(tme_core::Predictor::new(Arc::clone(&model))),
            model,
            source,
        }
    }

    /// The model, for the control classes built from a Predictor.
    pub(crate) fn model(&self) -> &Arc<Model> {
        &self.model
    }

    /// The bytes of the model file, for the control classes built from a Predictor.
    pub(crate) fn source(&self) -> &Arc<[u8]> {
        &self.source
    }

    /// Runs `f` on the per-sample workspace. A poisoned lock is recovered: the workspace
    /// holds no state between calls (and the core does not panic).
    fn with_workspace<T>(&self, f: impl FnOnce(&mut tme_core::Predictor) -> T) -> T {
        let mut guard = self
            .workspace
            .lock()
            .unwrap_or_else(PoisonError::into_inner);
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
        what: RowOutput,
    ) -> ArrayResult<'py> {
        let model = &*self.model;
        let (method, row, columns) = match what {
            RowOutput::Prediction => ("predict", model.prediction_len(), model.n_columns()),
            RowOutput::Gate => ("gate_probabilities", model.n_experts(), model.n_experts()),
            RowOutput::Proba => ("predict_proba", model.n_experts(), model.n_experts()),
        };
        let samples = self.samples(x)?;
        let xs = samples.as_slice()?;
        let mut out = arrays::zeroed(arrays::result_len(py, samples.n, row)?)?;
        let result = if samples.n == 1 {
            self.with_workspace(|p| match what {
                RowOutput::Prediction | RowOutput::Proba => p.predict(xs, &mut out),
                RowOutput::Gate => p.gate(xs, &mut out),
            })
        } else {
            let work = samples
                .n
                .saturating_mul(model.n_inputs())
                .saturating_mul(columns);
            let seq = Parallelism::Sequential;
            release_gil_if_long(py, work, || match what {
                RowOutput::Prediction => model.predict_batch(xs, &mut out, seq),
                RowOutput::Gate => model.gate_batch(xs, &mut out, seq),
                RowOutput::Proba => model.predict_proba_batch(xs, &mut out, seq),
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
    /// Load a model file (format v1) from disk.
    ///
    /// Raises `tme.ModelFileNotFoundError` for a missing path, `OSError` for another
    /// read failure, `tme.PathError` for a path that is not a regular file, and
    /// `tme.ModelFormatError` for an invalid file (naming the tensor or metadata key,
    /// the expected and the found value).
    ///
    /// Examples
    /// --------
    ///
    ///     >>> import os, tempfile, numpy as np, tme
    ///     >>> X, y = np.random.default_rng(0).normal(size=(50, 6)), np.arange(50.0)
    ///     >>> path = os.path.join(tempfile.mkdtemp(), "model.tme")
    ///     >>> _ = tme.TensorRidge().fit(X, y).save(path)
    ///     >>> tme.Predictor.load(path).kind
    ///     'trr'
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<Predictor> {
        // As Model::load, keeping the bytes for pickling.
        let loaded = release_gil_if_long(py, usize::MAX, || {
            let bytes = tme_core::read_model_file(&path)?;
            Model::from_bytes(&bytes).map(|m| (m, bytes))
        });
        let (model, bytes) = loaded.map_err(TmeError::from)?;
        Ok(Predictor::new(model, bytes.into()))
    }

    /// Load a model file (format v1) from its bytes.
    ///
    /// The bytes of the whole file, e.g. `estimator.to_bytes()`. Raises `tme.ModelFormatError` for bytes that are not a valid model file.
    ///
    /// Examples
    /// --------
    ///
    ///     >>> import numpy as np, tme
    ///     >>> X, y = np.random.default_rng(0).normal(size=(50, 6)), np.arange(50.0)
    ///     >>> p = tme.Predictor.from_bytes(tme.TensorRidge().fit(X, y).to_bytes())
    ///     >>> (p.n_inputs, p.n_outputs)
    ///     (6, 1)
    #[staticmethod]
    fn from_bytes(py: Python<'_>, data: &Bound<'_, PyBytes>) -> PyResult<Predictor> {
        let bytes = data.as_bytes();
        let model = release_gil_if_long(py, bytes.len(), || Model::from_bytes(bytes));
        Ok(Predictor::new(model.map_err(TmeError::from)?, bytes.into()))
    }

    /// Pickle support: a Predictor pickles as the bytes of its model file and is
    /// rebuilt by `Predictor.from_bytes` (validated again), so it can go to a joblib
    /// or multiprocessing worker.
    ///
    /// Examples
    /// --------
    ///
    ///     >>> import pickle, numpy as np, tme
    ///     >>> X, y = np.random.default_rng(0).normal(size=(50, 6)), np.arange(50.0)
    ///     >>> p = tme.TensorRidge().fit(X, y).to_predictor()
    ///     >>> q = pickle.loads(pickle.dumps(p))
    ///     >>> bool((q.predict(X) == p.predict(X)).all())
    ///     True
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let rebuild = py.get_type::<Predictor>().getattr("from_bytes")?;
        let args = PyTuple::new(py, [PyBytes::new(py, &self.source)])?;
        PyTuple::new(py, [rebuild.into_any(), args.into_any()])
    }

    /// Predict a batch, or one sample.
    ///
    /// For tme, the gated mean `sum_k g_k(X) mu_k(X)`; for trr, the ridge prediction;
    /// for tlr, the class probabilities. The result has shape `(n, prediction_len)` or
    /// `(prediction_len,)`: a model fitted on a 1-D target still gives `(n, 1)` here
    /// (the estimator's `predict` gives `(n,)`). Raises `tme.InputError` for a shape
    /// that fits none of the forms, a non-real dtype, or a NaN/infinite value (reported
    /// as e.g. `X[2, 0, 1]`).
    ///
    /// Examples
    /// --------
    ///
    ///     >>> import numpy as np, tme
    ///     >>> rng = np.random.default_rng(0)
    ///     >>> X, y = rng.normal(size=(40, 2, 3)), rng.normal(size=(40, 2))
    ///     >>> p = tme.TensorRidge().fit(X, y).to_predictor()
    ///     >>> p.predict(X).shape, p.predict(X.reshape(40, 6)).shape, p.predict(X[0]).shape
    ///     ((40, 2), (40, 2), (2,))
    #[allow(non_snake_case)]
    fn predict<'py>(&self, py: Python<'py>, X: &Bound<'py, PyAny>) -> ArrayResult<'py> {
        self.per_row(py, X, RowOutput::Prediction)
    }

    /// Predict one sample: the fast path for control loops.
    ///
    /// Nothing is converted on this path: `x` must already be a float64, C-contiguous
    /// ndarray of shape `input_shape` or `(P,)`. With `out` (float64, shape
    /// `(prediction_len,)`, writeable, C-contiguous, not sharing memory with `x`) the
    /// prediction is written into it, `out` itself is returned, and the call allocates
    /// nothing. Raises `tme.InputError` for an `x` or `out` that does not fit (the
    /// message says what to pass instead) or an `x` holding a NaN or an infinity
    /// (`out` is then left untouched).
    ///
    /// Examples
    /// --------
    ///
    ///     >>> import numpy as np, tme
    ///     >>> rng = np.random.default_rng(0)
    ///     >>> X, y = rng.normal(size=(40, 2, 3)), rng.normal(size=(40, 2))
    ///     >>> p = tme.TensorRidge().fit(X, y).to_predictor()
    ///     >>> buf = np.empty(p.prediction_len)
    ///     >>> x = np.ascontiguousarray(X[0])
    ///     >>> p.predict_one(x, out=buf) is buf
    ///     True
    ///     >>> bool(np.allclose(buf, p.predict(x)))
    ///     True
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
        self.with_workspace(|p| p.predict(xs, ys))
            .map_err(|e| Self::fail(py, e, "predict_one", "x", x.shape()))?;
        Ok(match out {
            Some(o) => o.clone(),
            None => y.into_any(),
        })
    }

    /// Gate probabilities `g_k(X)`.
    ///
    /// Of shape `(n, n_experts)` or `(n_experts,)`: for tme the gate over the experts, for tlr the class probabilities, for trr (one
    /// expert, no gate) ones.
    ///
    /// Examples
    /// --------
    ///
    ///     >>> import numpy as np, tme
    ///     >>> rng = np.random.default_rng(0)
    ///     >>> X = rng.normal(size=(60, 4))
    ///     >>> y, labels = rng.normal(size=60), (X[:, 0] > 0).astype(int)
    ///     >>> est = tme.TensorMixtureOfExperts(n_experts=2, random_state=0)
    ///     >>> p = est.fit(X, y, init_labels=labels).to_predictor()
    ///     >>> g = p.gate_probabilities(X)
    ///     >>> g.shape, bool(np.allclose(g.sum(axis=1), 1.0))
    ///     ((60, 2), True)
    #[allow(non_snake_case)]
    fn gate_probabilities<'py>(&self, py: Python<'py>, X: &Bound<'py, PyAny>) -> ArrayResult<'py> {
        self.per_row(py, X, RowOutput::Gate)
    }

    /// Class probabilities of a tlr model (classifier).
    ///
    /// Of shape `(n, n_experts)` or `(n_experts,)`, one column per class in the order
    /// of the estimator's `classes_`. Raises
    /// `tme.UnsupportedOperationError` for a tme or trr model (use `predict` or
    /// `gate_probabilities`).
    ///
    /// Examples
    /// --------
    ///
    ///     >>> import numpy as np, tme
    ///     >>> rng = np.random.default_rng(0)
    ///     >>> X = rng.normal(size=(60, 2, 3))
    ///     >>> labels = (X[:, 0, 0] > 0).astype(int)
    ///     >>> p = tme.TensorLogisticRegression().fit(X, labels).to_predictor()
    ///     >>> proba = p.predict_proba(X)
    ///     >>> proba.shape, bool(np.allclose(proba.sum(axis=1), 1.0))
    ///     ((60, 2), True)
    #[allow(non_snake_case)]
    fn predict_proba<'py>(&self, py: Python<'py>, X: &Bound<'py, PyAny>) -> ArrayResult<'py> {
        if self.model.kind() != ModelKind::Tlr {
            return Err(self.unsupported(
                "predict_proba",
                "it is for tlr models (classifiers); use predict() for the prediction and \
                 gate_probabilities() for the gate of a tme model",
            ));
        }
        self.per_row(py, X, RowOutput::Proba)
    }

    /// Predictive covariance `sum_k g_k (Sigma_k + mu_k mu_k^T) - y y^T`.
    ///
    /// Of shape `(n, n_outputs, n_outputs)` or `(n_outputs, n_outputs)`. Available for
    /// tme models, and for trr models whose file has a noise covariance
    /// (see `has_predictive_covariance`); `tme.UnsupportedOperationError` otherwise.
    ///
    /// Examples
    /// --------
    ///
    ///     >>> import numpy as np, tme
    ///     >>> rng = np.random.default_rng(0)
    ///     >>> X = rng.normal(size=(60, 4))
    ///     >>> y, labels = rng.normal(size=(60, 2)), (X[:, 0] > 0).astype(int)
    ///     >>> est = tme.TensorMixtureOfExperts(n_experts=2, random_state=0)
    ///     >>> p = est.fit(X, y, init_labels=labels).to_predictor()
    ///     >>> p.predict_covariance(X).shape, p.predict_covariance(X[0]).shape
    ///     ((60, 2, 2), (2, 2))
    #[allow(non_snake_case)]
    fn predict_covariance<'py>(&self, py: Python<'py>, X: &Bound<'py, PyAny>) -> ArrayResult<'py> {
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
            self.with_workspace(|pr| pr.predict_covariance(xs, &mut y, &mut cov))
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

    /// The shape of one input sample, e.g. `(8, 40)`.
    #[getter]
    fn input_shape<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        PyTuple::new(py, self.model.input_shape())
    }

    /// P, the number of values in one sample (product of `input_shape`).
    #[getter]
    fn n_inputs(&self) -> usize {
        self.model.n_inputs()
    }

    /// D_out, the number of regression outputs (0 for tlr).
    #[getter]
    fn n_outputs(&self) -> usize {
        self.model.n_outputs()
    }

    /// K: the number of experts (tme), 1 (trr), or of classes (tlr).
    #[getter]
    fn n_experts(&self) -> usize {
        self.model.n_experts()
    }

    /// Length of one prediction: `n_outputs`, or `n_experts` for tlr.
    ///
    /// The length of the `out` buffer of `predict_one`.
    #[getter]
    fn prediction_len(&self) -> usize {
        self.model.prediction_len()
    }

    /// Whether `predict_covariance` works for this model.
    #[getter]
    fn has_predictive_covariance(&self) -> bool {
        self.model.has_predictive_covariance()
    }

    /// The kind of model: `"tme"`, `"trr"` or `"tlr"`.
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
