//! `tme._core` control classes: `ControlConfig`, `LowPassFilter`, `CommandMapper`,
//! `Controller` and `Command`, thin wrappers of `tme_core::control` (no math here).

use std::path::PathBuf;
use std::sync::{Arc, Mutex, PoisonError};

use numpy::{PyArray1, PyArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBool, PyBytes, PyDict, PyFloat, PyInt, PyList, PyString, PyTuple};
use serde_json::Value;
use tme_core::control as core;
use tme_core::{Error, Model};

use crate::arrays;
use crate::errors::{config_error, io_error, Context, FileKind, TmeError};
use crate::gil::release_gil_if_long;
use crate::predictor::Predictor;

/// Locks a workspace. A poisoned lock is recovered: the core never panics, so a
/// poisoned guard can only come from a panic outside it, which leaves the state whole.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// A validated control configuration (see `tme.control`).
#[pyclass(name = "ControlConfig", module = "tme._core", frozen, eq)]
#[derive(PartialEq)]
pub struct ControlConfig {
    inner: core::ControlConfig,
}

/// Nesting depth past which a dict is refused (a real configuration has 3 levels; a
/// dict that contains itself would otherwise recurse forever).
const MAX_DICT_DEPTH: usize = 32;

fn join(path: &str, key: &str) -> String {
    if path.is_empty() {
        key.to_string()
    } else {
        format!("{path}.{key}")
    }
}

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type()
        .qualname()
        .map(|n| n.to_string())
        .unwrap_or_else(|_| "object".to_string())
}

/// Whether `obj` is a NumPy boolean scalar: an instance of `numpy.bool_`, the name
/// both NumPy 1 (where the type is called `bool_`) and NumPy 2 (`bool`) provide,
/// imported once.
fn is_numpy_bool(obj: &Bound<'_, PyAny>) -> PyResult<bool> {
    static NUMPY_BOOL: PyOnceLock<Py<PyAny>> = PyOnceLock::new();
    let numpy_bool = NUMPY_BOOL.import(obj.py(), "numpy", "bool_")?;
    obj.is_instance(numpy_bool)
}

/// An integer's repr for an error message, cut after 40 characters.
fn integer_text(obj: &Bound<'_, PyAny>) -> PyResult<String> {
    let repr = obj.repr()?.to_str()?.to_string();
    let mut cut: String = repr.chars().take(40).collect();
    if cut.len() < repr.len() {
        cut.push_str("...");
    }
    Ok(format!("the integer {cut}"))
}

/// A Python value as JSON, for `ControlConfig.from_dict`: dicts with str keys, lists,
/// tuples, str, bool, None, int and float (NumPy scalars included). The error names the
/// key path of the first value without a JSON form.
fn json_value(obj: &Bound<'_, PyAny>, path: &str, depth: usize) -> PyResult<Value> {
    let py = obj.py();
    let fail = |expected: &str, found: String| {
        let key = if path.is_empty() { "" } else { path };
        config_error(
            py,
            Error::Config {
                key: key.to_string(),
                expected: expected.to_string(),
                found,
            }
            .to_string(),
        )
    };
    if depth > MAX_DICT_DEPTH {
        return Err(fail(
            &format!("at most {MAX_DICT_DEPTH} levels of nesting"),
            "a deeper (or self-containing) structure".to_string(),
        ));
    }
    if obj.is_none() {
        return Ok(Value::Null);
    }
    if let Ok(b) = obj.cast::<PyBool>() {
        return Ok(Value::Bool(b.is_true()));
    }
    // numpy.bool_ is not a Python bool (nor an integer with a usable __index__).
    if is_numpy_bool(obj)? {
        return Ok(Value::Bool(obj.is_truthy()?));
    }
    if let Ok(s) = obj.cast::<PyString>() {
        return Ok(Value::String(s.to_str()?.to_string()));
    }
    if let Ok(d) = obj.cast::<PyDict>() {
        let mut map = serde_json::Map::new();
        for (k, v) in d.iter() {
            let Ok(key) = k.cast::<PyString>() else {
                return Err(fail(
                    "string keys",
                    format!("the key {} (a {})", k.repr()?, type_name(&k)),
                ));
            };
            let key = key.to_str()?.to_string();
            let value = json_value(&v, &join(path, &key), depth + 1)?;
            map.insert(key, value);
        }
        return Ok(Value::Object(map));
    }
    if obj.is_instance_of::<PyList>() || obj.is_instance_of::<PyTuple>() {
        let mut items = Vec::new();
        for (i, item) in obj.try_iter()?.enumerate() {
            items.push(json_value(&item?, &format!("{path}[{i}]"), depth + 1)?);
        }
        return Ok(Value::Array(items));
    }
    let is_float = obj.is_instance_of::<PyFloat>();
    if !is_float {
        // int, and anything with __index__ (NumPy integers); bool was taken above.
        if obj.is_instance_of::<PyInt>() || obj.hasattr("__index__")? {
            if let Ok(i) = obj.extract::<i64>() {
                return Ok(Value::from(i));
            }
            if let Ok(u) = obj.extract::<u64>() {
                return Ok(Value::from(u));
            }
            // Beyond 64 bits: the nearest float, as JSON reads 1e30 (the validation
            // then names the range); beyond the float range, an error.
            return match obj.extract::<f64>() {
                Ok(x) if x.is_finite() => match serde_json::Number::from_f64(x) {
                    Some(n) => Ok(Value::Number(n)),
                    None => Err(fail("a finite number", integer_text(obj)?)),
                },
                _ => Err(fail("a finite number", integer_text(obj)?)),
            };
        }
    }
    if is_float || obj.hasattr("__float__")? {
        let x: f64 = obj.extract()?;
        return match serde_json::Number::from_f64(x) {
            Some(n) => Ok(Value::Number(n)),
            None => Err(fail("a finite number", format!("{x}"))),
        };
    }
    Err(fail(
        "a JSON value (dict, list, str, int, float, bool or None)",
        format!("a {}", type_name(obj)),
    ))
}

impl ControlConfig {
    fn from_core(inner: core::ControlConfig) -> ControlConfig {
        ControlConfig { inner }
    }

    /// A `ControlConfig` or a dict, as the `config` argument of the constructors.
    fn from_argument(obj: &Bound<'_, PyAny>) -> PyResult<core::ControlConfig> {
        if let Ok(c) = obj.cast::<ControlConfig>() {
            return Ok(c.get().inner);
        }
        if obj.is_instance_of::<PyDict>() {
            return Ok(Self::from_dict(obj)?.inner);
        }
        Err(PyTypeError::new_err(format!(
            "`config`: expected a tme.control.ControlConfig or a dict, found a {}",
            type_name(obj)
        )))
    }
}

#[pymethods]
impl ControlConfig {
    /// Parses and validates a JSON document.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<ControlConfig> {
        let inner = core::ControlConfig::from_json(text).map_err(TmeError::from)?;
        Ok(ControlConfig::from_core(inner))
    }

    /// Reads and validates a JSON file.
    #[staticmethod]
    fn load(py: Python<'_>, path: PathBuf) -> PyResult<ControlConfig> {
        match core::ControlConfig::load(&path) {
            Ok(inner) => Ok(ControlConfig::from_core(inner)),
            Err(Error::Io { path, source }) => Err(io_error(
                py,
                path.as_os_str(),
                &source,
                FileKind::ControlConfig,
            )),
            Err(e) => Err(TmeError::from(e).into()),
        }
    }

    /// Validates a dict of the same structure as the JSON document.
    #[staticmethod]
    fn from_dict(d: &Bound<'_, PyAny>) -> PyResult<ControlConfig> {
        if !d.is_instance_of::<PyDict>() {
            return Err(PyTypeError::new_err(format!(
                "`d`: expected a dict, found a {}",
                type_name(d)
            )));
        }
        let value = json_value(d, "", 0)?;
        Self::from_json(&value.to_string())
    }

    /// The configuration as a JSON document (every key written, defaults included).
    fn to_json(&self) -> String {
        self.inner.to_json()
    }

    /// The configuration as a dict (every key written, defaults included).
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        static LOADS: PyOnceLock<Py<PyAny>> = PyOnceLock::new();
        let loads = LOADS.import(py, "json", "loads")?;
        loads.call1((self.inner.to_json(),))
    }

    /// The loop rate in Hz.
    #[getter]
    fn rate_hz(&self) -> f64 {
        self.inner.rate_hz
    }

    fn __repr__(&self) -> String {
        let c = &self.inner;
        let filter = match &c.filter {
            Some(f) => format!("{:?} Hz", f.cutoff_hz),
            None => "none".to_string(),
        };
        format!(
            "ControlConfig(rate_hz={:?}, filter={filter}, holding={})",
            c.rate_hz,
            if c.holding.enabled { "on" } else { "off" }
        )
    }
}

/// One command of a control step (see `tme.control`).
#[pyclass(name = "Command", module = "tme._core", frozen, eq)]
#[derive(PartialEq)]
pub struct Command {
    inner: core::Command,
}

#[pymethods]
impl Command {
    /// Arm velocity in [-max_velocity, max_velocity] (positive: forward).
    #[getter]
    fn arm_velocity(&self) -> f64 {
        self.inner.arm_velocity
    }

    /// Hand posture rate per second (positive: closing), after holding assistance.
    #[getter]
    fn hand_rate(&self) -> f64 {
        self.inner.hand_rate
    }

    /// Hand posture after this step.
    #[getter]
    fn hand_posture(&self) -> f64 {
        self.inner.hand_posture
    }

    /// Holding-assistance state after this step: "free", "holding" or "releasing".
    #[getter]
    fn hold(&self) -> &'static str {
        self.inner.hold.as_str()
    }

    /// Whether the command comes from a valid frame and prediction.
    #[getter]
    fn valid(&self) -> bool {
        self.inner.valid
    }

    fn __repr__(&self) -> String {
        let c = &self.inner;
        format!(
            "Command(arm_velocity={:?}, hand_rate={:?}, hand_posture={:?}, hold='{}', valid={})",
            c.arm_velocity,
            c.hand_rate,
            c.hand_posture,
            c.hold.as_str(),
            if c.valid { "True" } else { "False" }
        )
    }
}

/// A per-channel first-order Butterworth low-pass filter (see `tme.control`).
#[pyclass(name = "LowPassFilter", module = "tme._core", frozen)]
pub struct LowPassFilter {
    inner: Mutex<core::LowPass>,
}

#[pymethods]
impl LowPassFilter {
    #[new]
    fn new(n_channels: usize, cutoff_hz: f64, rate_hz: f64) -> PyResult<LowPassFilter> {
        let inner = core::LowPass::new(n_channels, cutoff_hz, rate_hz).map_err(TmeError::from)?;
        Ok(LowPassFilter {
            inner: Mutex::new(inner),
        })
    }

    /// Filters one frame of n_channels values (any shape); returns the same shape.
    fn step<'py>(
        &self,
        py: Python<'py>,
        x: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f64>>> {
        let array = arrays::loop_values(x, "x")?;
        let shape = array.shape().to_vec();
        let mut y = arrays::zeroed(array.len())?;
        let result = arrays::with_values(&array, |xs| lock(&self.inner).step(xs, &mut y))?;
        result.map_err(|e| {
            TmeError::with_context(
                e,
                Context {
                    method: "step",
                    argument: "x",
                    shape: &shape,
                },
            )
            .into_pyerr(py)
        })?;
        arrays::into_array(py, y, &shape)
    }

    /// Forgets the state: the next frame sets it to its own steady state.
    fn reset(&self) {
        lock(&self.inner).reset();
    }

    /// Number of channels.
    #[getter]
    fn n_channels(&self) -> usize {
        lock(&self.inner).n_channels()
    }

    /// Cut-off frequency in Hz.
    #[getter]
    fn cutoff_hz(&self) -> f64 {
        lock(&self.inner).cutoff_hz()
    }

    /// Sampling rate in Hz.
    #[getter]
    fn rate_hz(&self) -> f64 {
        lock(&self.inner).rate_hz()
    }

    /// Numerator [b0, b1], as scipy.signal.butter returns it.
    #[getter]
    fn b<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        // Copied under the lock, the guard dropped before NumPy is called.
        let b = lock(&self.inner).b();
        PyArray1::from_slice(py, &b)
    }

    /// Denominator [1, a1], as scipy.signal.butter returns it.
    #[getter]
    fn a<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let a = lock(&self.inner).a();
        PyArray1::from_slice(py, &a)
    }

    fn __repr__(&self) -> String {
        let f = lock(&self.inner);
        format!(
            "LowPassFilter(n_channels={}, cutoff_hz={:?}, rate_hz={:?})",
            f.n_channels(),
            f.cutoff_hz(),
            f.rate_hz()
        )
    }
}

/// Maps activations to commands (see `tme.control`).
#[pyclass(name = "CommandMapper", module = "tme._core", frozen)]
pub struct CommandMapper {
    inner: Mutex<core::CommandMapper>,
}

#[pymethods]
impl CommandMapper {
    #[new]
    fn new(config: &Bound<'_, PyAny>) -> PyResult<CommandMapper> {
        let config = ControlConfig::from_argument(config)?;
        let inner = core::CommandMapper::new(&config).map_err(TmeError::from)?;
        Ok(CommandMapper {
            inner: Mutex::new(inner),
        })
    }

    /// The command for one vector of activations and the contact flag.
    #[pyo3(signature = (activations, contact=false))]
    fn step(&self, activations: &Bound<'_, PyAny>, contact: bool) -> PyResult<Command> {
        let array = arrays::loop_values(activations, "activations")?;
        let inner = arrays::with_values(&array, |a| lock(&self.inner).step(a, contact))?;
        Ok(Command { inner })
    }

    /// Back to the initial posture and the "free" state.
    fn reset(&self) {
        lock(&self.inner).reset();
    }

    /// Holding-assistance state: "free", "holding" or "releasing".
    #[getter]
    fn state(&self) -> &'static str {
        lock(&self.inner).state().as_str()
    }

    /// Current hand posture.
    #[getter]
    fn hand_posture(&self) -> f64 {
        lock(&self.inner).hand_posture()
    }

    /// How many activations step needs (largest configured output + 1).
    #[getter]
    fn required_activations(&self) -> usize {
        lock(&self.inner).required_activations()
    }
}

/// Filter, predictor and mapper in one step (see `tme.control`).
#[pyclass(name = "Controller", module = "tme._core", frozen)]
pub struct Controller {
    model: Arc<Model>,
    inner: Mutex<core::Controller>,
}

/// The `model` argument: a tme.Predictor, the bytes of a model file, or a path.
fn model_argument(py: Python<'_>, obj: &Bound<'_, PyAny>) -> PyResult<Arc<Model>> {
    if let Ok(p) = obj.cast::<Predictor>() {
        return Ok(Arc::clone(p.get().model()));
    }
    if let Ok(b) = obj.cast::<PyBytes>() {
        // As Predictor.from_bytes: the GIL released for a large model.
        let bytes = b.as_bytes();
        let model = release_gil_if_long(py, bytes.len(), || Model::from_bytes(bytes));
        return Ok(Arc::new(model.map_err(TmeError::from)?));
    }
    if obj.is_instance_of::<PyString>() || obj.hasattr("__fspath__")? {
        let path: PathBuf = obj.extract()?;
        // As Predictor.load: the GIL released while the file is read and parsed.
        let model = release_gil_if_long(py, usize::MAX, || Model::load(&path));
        return match model {
            Ok(m) => Ok(Arc::new(m)),
            Err(Error::Io { path, source }) => {
                Err(io_error(py, path.as_os_str(), &source, FileKind::Model))
            }
            Err(e) => Err(TmeError::from(e).into()),
        };
    }
    Err(PyTypeError::new_err(format!(
        "`model`: expected a path (str or os.PathLike), the bytes of a model file or a \
         tme.Predictor, found a {}",
        type_name(obj)
    )))
}

#[pymethods]
impl Controller {
    #[new]
    fn new(
        py: Python<'_>,
        model: &Bound<'_, PyAny>,
        config: &Bound<'_, PyAny>,
    ) -> PyResult<Controller> {
        let model = model_argument(py, model)?;
        let config = ControlConfig::from_argument(config)?;
        let inner = core::Controller::new(Arc::clone(&model), config).map_err(TmeError::from)?;
        Ok(Controller {
            model,
            inner: Mutex::new(inner),
        })
    }

    /// One control step: filter, predict, map. A bad frame gives valid=False.
    #[pyo3(signature = (frame, contact=false))]
    fn step(&self, frame: &Bound<'_, PyAny>, contact: bool) -> PyResult<Command> {
        let array = arrays::loop_values(frame, "frame")?;
        let inner = arrays::with_values(&array, |x| lock(&self.inner).step(x, contact))?;
        Ok(Command { inner })
    }

    /// Forgets the filter state, resets the mapper and the statistics.
    fn reset(&self) {
        lock(&self.inner).reset();
    }

    /// A copy of the activations of the last successful step.
    #[getter]
    fn activations<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        // Copied under the lock, the guard dropped before NumPy is called.
        let activations = lock(&self.inner).activations().to_vec();
        PyArray1::from_vec(py, activations)
    }

    /// steps, invalid_inputs, failed_predictions since construction or reset.
    #[getter]
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = lock(&self.inner).stats();
        let d = PyDict::new(py);
        d.set_item("steps", s.steps)?;
        d.set_item("invalid_inputs", s.invalid_inputs)?;
        d.set_item("failed_predictions", s.failed_predictions)?;
        Ok(d)
    }

    /// The configuration.
    #[getter]
    fn config(&self) -> ControlConfig {
        ControlConfig::from_core(*lock(&self.inner).config())
    }

    /// Holding-assistance state: "free", "holding" or "releasing".
    #[getter]
    fn state(&self) -> &'static str {
        lock(&self.inner).mapper().state().as_str()
    }

    /// Current hand posture.
    #[getter]
    fn hand_posture(&self) -> f64 {
        lock(&self.inner).mapper().hand_posture()
    }

    /// The shape of one input frame.
    #[getter]
    fn input_shape<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        PyTuple::new(py, self.model.input_shape())
    }

    /// Number of values in one frame.
    #[getter]
    fn n_inputs(&self) -> usize {
        self.model.n_inputs()
    }

    /// Number of model outputs (activations).
    #[getter]
    fn n_outputs(&self) -> usize {
        self.model.n_outputs()
    }

    fn __repr__(&self) -> String {
        format!(
            "Controller(kind='{}', input_shape={}, n_outputs={}, rate_hz={:?})",
            self.model.kind().as_str(),
            arrays::shape_text(self.model.input_shape()),
            self.model.n_outputs(),
            lock(&self.inner).config().rate_hz
        )
    }
}
