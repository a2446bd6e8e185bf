//! `tme._core` control classes: `ControlConfig`, `LowPassFilter`, `CommandMapper`,
//! `Controller` and `Command`, thin wrappers of `tme_core::control` (no math here).
//! `tme.control` builds on them: it turns a dict into JSON text (the core reads only
//! text), and its `CommandMapper` and `Controller` are subclasses that accept a dict.

use std::path::PathBuf;
use std::sync::{Arc, Mutex, PoisonError};

use numpy::{PyArray1, PyUntypedArrayMethods};
use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBytes, PyDict, PyString, PyTuple};
use tme_core::control as core;
use tme_core::{Error, Model};

use crate::arrays::{self, type_name, ArrayResult};
use crate::errors::{io_error, Context, FileKind, TmeError};
use crate::gil::release_gil_if_long;
use crate::predictor::Predictor;

/// Locks a workspace. A poisoned lock is recovered: the core never panics, so a
/// poisoned guard can only come from a panic outside it, which leaves the state whole.
fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// A constructed core value behind the mutex of its binding, or its error as a
/// `tme` exception: the shared end of the `__new__` of the stateful classes.
fn guarded<T>(built: Result<T, Error>) -> PyResult<Mutex<T>> {
    Ok(Mutex::new(built.map_err(TmeError::from)?))
}

/// The `step` of `CommandMapper` and `Controller`: `values` (the argument `argument`)
/// read as in a control loop, then `step` on them under the lock.
fn command_step(
    values: &Bound<'_, PyAny>,
    argument: &'static str,
    step: impl FnOnce(&[f64]) -> core::Command,
) -> PyResult<Command> {
    let array = arrays::loop_values(values, argument)?;
    let inner = arrays::with_values(&array, step)?;
    Ok(Command { inner })
}

/// The Rust value inside `tme.control.ControlConfig` (which documents it).
#[pyclass(name = "ControlConfig", module = "tme._core", frozen, eq)]
#[derive(PartialEq)]
pub struct ControlConfig {
    inner: core::ControlConfig,
}

impl ControlConfig {
    fn from_core(inner: core::ControlConfig) -> ControlConfig {
        ControlConfig { inner }
    }

    /// The `config` argument of the constructors (`tme.control` turns a dict into one).
    fn from_argument(obj: &Bound<'_, PyAny>) -> PyResult<core::ControlConfig> {
        match obj.cast::<ControlConfig>() {
            Ok(c) => Ok(c.get().inner),
            Err(_) => Err(PyTypeError::new_err(format!(
                "`config`: expected a tme._core.ControlConfig, found a {}",
                type_name(obj)
            ))),
        }
    }
}

#[pymethods]
impl ControlConfig {
    /// Parse and validate a JSON document; raises `tme.ConfigError`.
    #[staticmethod]
    fn from_json(text: &str) -> PyResult<ControlConfig> {
        let inner = core::ControlConfig::from_json(text).map_err(TmeError::from)?;
        Ok(ControlConfig::from_core(inner))
    }

    /// Read and validate a JSON file; raises `OSError` or `tme.ConfigError`.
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

    /// Pickle support: rebuilt by `from_json` from `to_json()` (validated again).
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let rebuild = py.get_type::<ControlConfig>().getattr("from_json")?;
        let args = PyTuple::new(py, [self.inner.to_json()])?;
        PyTuple::new(py, [rebuild.into_any(), args.into_any()])
    }

    /// The configuration as a JSON document, every key written.
    fn to_json(&self) -> String {
        self.inner.to_json()
    }

    /// The configuration as a dict, every key written (defaults included).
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

/// The result of one control step.
///
/// When `valid` is false (a bad frame, a failed prediction, bad activations) the
/// command is the safe one: zero arm velocity and hand rate, posture and hold state
/// kept. Commands compare equal when every field is equal. There is no public
/// constructor.
#[pyclass(name = "Command", module = "tme._core", frozen, eq)]
#[derive(PartialEq)]
pub struct Command {
    inner: core::Command,
}

#[pymethods]
impl Command {
    /// Arm velocity in `[-max_velocity, max_velocity]` (positive: forward).
    #[getter]
    fn arm_velocity(&self) -> f64 {
        self.inner.arm_velocity
    }

    /// Hand posture rate per second (positive: closing).
    ///
    /// In `[-max_rate, max_rate]`, after the holding assistance.
    #[getter]
    fn hand_rate(&self) -> f64 {
        self.inner.hand_rate
    }

    /// Hand posture after this step, in `[posture_min, posture_max]`.
    #[getter]
    fn hand_posture(&self) -> f64 {
        self.inner.hand_posture
    }

    /// Holding-assistance state after this step.
    ///
    /// `"free"`, `"holding"` or `"releasing"`.
    #[getter]
    fn hold(&self) -> &'static str {
        self.inner.hold.as_str()
    }

    /// Whether the command comes from a valid frame and prediction.
    #[getter]
    fn valid(&self) -> bool {
        self.inner.valid
    }

    /// What the controller reports of the step, as bits.
    ///
    /// `tme.control.FLAG_NOVEL_INPUT` (1): the input scored above the model's novelty
    /// threshold; `tme.control.FLAG_SHIFT_MOVING` (2): the online adaptation's
    /// estimate moved faster than its `warn_rate`. 0 otherwise.
    #[getter]
    fn flags(&self) -> u32 {
        self.inner.flags
    }

    fn __repr__(&self) -> String {
        let c = &self.inner;
        format!(
            "Command(arm_velocity={:?}, hand_rate={:?}, hand_posture={:?}, hold='{}', \
             valid={}, flags={})",
            c.arm_velocity,
            c.hand_rate,
            c.hand_posture,
            c.hold.as_str(),
            if c.valid { "True" } else { "False" },
            c.flags
        )
    }
}

/// The Rust filter inside `tme.control.LowPassFilter` (which documents it).
#[pyclass(name = "LowPassFilter", module = "tme._core", frozen)]
pub struct LowPassFilter {
    inner: Mutex<core::LowPass>,
}

#[pymethods]
impl LowPassFilter {
    #[new]
    fn new(n_channels: usize, cutoff_hz: f64, rate_hz: f64) -> PyResult<LowPassFilter> {
        let inner = guarded(core::LowPass::new(n_channels, cutoff_hz, rate_hz))?;
        Ok(LowPassFilter { inner })
    }

    /// Filter one frame of n_channels values (any shape) into its own shape.
    fn step<'py>(&self, py: Python<'py>, x: &Bound<'py, PyAny>) -> ArrayResult<'py> {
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

    /// Forget the state: the next frame sets it to its own steady state.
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

    /// Numerator `[b0, b1]`, as `scipy.signal.butter` returns it.
    #[getter]
    fn b<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        // Copied under the lock, the guard dropped before NumPy is called.
        let b = lock(&self.inner).b();
        PyArray1::from_slice(py, &b)
    }

    /// Denominator `[1, a1]`, as `scipy.signal.butter` returns it.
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

/// The Rust mapper behind `tme.control.CommandMapper` (which documents it).
///
/// Built from a `ControlConfig`; the subclass in `tme.control` also takes a dict.
#[pyclass(name = "CommandMapper", module = "tme._core", frozen, subclass)]
pub struct CommandMapper {
    inner: Mutex<core::CommandMapper>,
}

#[pymethods]
impl CommandMapper {
    #[new]
    fn new(config: &Bound<'_, PyAny>) -> PyResult<CommandMapper> {
        let config = ControlConfig::from_argument(config)?;
        let inner = guarded(core::CommandMapper::new(&config))?;
        Ok(CommandMapper { inner })
    }

    /// The command for one vector of activations.
    ///
    /// `activations` is an array-like of real numbers, at least `required_activations`
    /// of them (extra ones are ignored), e.g. `Predictor.predict_one(x)`; `contact`
    /// says whether the fingertips report contact. Too few or non-finite activations
    /// give `valid=False` (the safe command): this never raises for a bad value, only
    /// a `TypeError` for an argument that is not an array-like of real numbers.
    #[pyo3(signature = (activations, contact=false))]
    fn step(&self, activations: &Bound<'_, PyAny>, contact: bool) -> PyResult<Command> {
        command_step(activations, "activations", |a| {
            lock(&self.inner).step(a, contact)
        })
    }

    /// Back to the initial posture and the `"free"` state.
    fn reset(&self) {
        lock(&self.inner).reset();
    }

    /// Holding-assistance state: `"free"`, `"holding"` or `"releasing"`.
    #[getter]
    fn state(&self) -> &'static str {
        lock(&self.inner).state().as_str()
    }

    /// Current hand posture.
    #[getter]
    fn hand_posture(&self) -> f64 {
        lock(&self.inner).hand_posture()
    }

    /// How many activations `step` needs (largest configured output + 1).
    #[getter]
    fn required_activations(&self) -> usize {
        lock(&self.inner).required_activations()
    }
}

/// The Rust controller behind `tme.control.Controller` (which documents it).
///
/// Built from a model and a `ControlConfig`; the subclass in `tme.control` also takes
/// a dict.
#[pyclass(name = "Controller", module = "tme._core", frozen, subclass)]
pub struct Controller {
    model: Arc<Model>,
    /// The bytes of the model file, which `__reduce__` pickles.
    source: Arc<[u8]>,
    inner: Mutex<core::Controller>,
}

/// A model and the bytes of its file.
type Loaded = (Arc<Model>, Arc<[u8]>);

/// The `model` argument: a tme.Predictor, the bytes of a model file, or a path.
fn model_argument(py: Python<'_>, obj: &Bound<'_, PyAny>) -> PyResult<Loaded> {
    if let Ok(p) = obj.cast::<Predictor>() {
        let p = p.get();
        return Ok((Arc::clone(p.model()), Arc::clone(p.source())));
    }
    if let Ok(b) = obj.cast::<PyBytes>() {
        // As Predictor.from_bytes: the GIL released for a large model.
        let bytes = b.as_bytes();
        let model = release_gil_if_long(py, bytes.len(), || Model::from_bytes(bytes));
        return Ok((Arc::new(model.map_err(TmeError::from)?), bytes.into()));
    }
    if obj.is_instance_of::<PyString>() || obj.hasattr("__fspath__")? {
        let path: PathBuf = obj.extract()?;
        // As Predictor.load: the GIL released while the file is read and parsed.
        let loaded = release_gil_if_long(py, usize::MAX, || {
            let bytes = tme_core::read_model_file(&path)?;
            Model::from_bytes(&bytes).map(|m| (m, bytes))
        });
        return match loaded {
            Ok((m, bytes)) => Ok((Arc::new(m), bytes.into())),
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
        let (model, source) = model_argument(py, model)?;
        let config = ControlConfig::from_argument(config)?;
        let inner = guarded(core::Controller::new(Arc::clone(&model), config))?;
        Ok(Controller {
            model,
            source,
            inner,
        })
    }

    /// Pickle support: a Controller pickles as the bytes of its model file and its
    /// configuration, and is rebuilt by its class (the model validated again).
    ///
    /// What it keeps: the model, the configuration and a subclass's own attributes
    /// (its `__dict__`; a subclass is rebuilt as `cls(model_bytes, config)`, so its
    /// constructor must accept those two). What it does not: the filter state, the
    /// activations, the hold state and hand posture, and `stats`; the copy starts as
    /// after `reset()`, since a control loop in another process starts anew.
    ///
    /// Examples
    /// --------
    ///
    ///     >>> import pickle, numpy as np, tme
    ///     >>> from tme.control import Controller
    ///     >>> rng = np.random.default_rng(0)
    ///     >>> X, Y = rng.normal(size=(100, 2, 3)), rng.normal(size=(100, 4))
    ///     >>> ch = lambda k: {"output": k, "threshold": 0.2, "gain": 0.5}
    ///     >>> cfg = {"rate_hz": 100.0, "filter": {"cutoff_hz": 2.0},
    ///     ...        "arm": {"forward": ch(0), "backward": ch(1), "max_velocity": 0.25},
    ///     ...        "hand": {"close": ch(2), "open": ch(3), "max_rate": 1.0}}
    ///     >>> c = Controller(tme.TensorRidge().fit(X, Y).to_bytes(), cfg)
    ///     >>> d = pickle.loads(pickle.dumps(c))
    ///     >>> type(d).__name__, d.config == c.config, d.step(X[0]) == c.step(X[0])
    ///     ('Controller', True, True)
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyTuple>> {
        let py = slf.py();
        let this = slf.get();
        let config = ControlConfig::from_core(*lock(&this.inner).config());
        let args = PyTuple::new(
            py,
            [
                PyBytes::new(py, &this.source).into_any(),
                Bound::new(py, config)?.into_any(),
            ],
        )?;
        // A Python subclass's own attributes travel as the state pickle restores.
        let state = match slf.getattr("__dict__") {
            Ok(d) => d,
            Err(_) => py.None().into_bound(py),
        };
        PyTuple::new(py, [slf.get_type().into_any(), args.into_any(), state])
    }

    /// One control step: filter, predict, map.
    ///
    /// `frame` is an array-like of real numbers, any shape with `n_inputs` values (one
    /// sample, flattened in C order): a float64 C-contiguous ndarray is read in place,
    /// anything else converted once. `contact` says whether the fingertips report
    /// contact. A frame of the wrong size or with NaN/Inf (the filter state then stays
    /// as it was), or a failed prediction, gives `valid=False` (the safe command,
    /// counted in `stats`): this never raises for a bad value, only a `TypeError` for
    /// a frame that is not an array-like of real numbers.
    #[pyo3(signature = (frame, contact=false))]
    fn step(&self, frame: &Bound<'_, PyAny>, contact: bool) -> PyResult<Command> {
        command_step(frame, "frame", |x| lock(&self.inner).step(x, contact))
    }

    /// Forget the filter state; reset the mapper, activations and stats.
    fn reset(&self) {
        lock(&self.inner).reset();
    }

    /// A copy of the activations of the last successful step.
    ///
    /// Zeros before the first; a step that fails, including one whose activations the
    /// mapper refuses, leaves them unchanged.
    #[getter]
    fn activations<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        // Copied under the lock, the guard dropped before NumPy is called.
        let activations = lock(&self.inner).activations().to_vec();
        PyArray1::from_vec(py, activations)
    }

    /// Counts of what the controller has seen.
    ///
    /// `steps`, `invalid_inputs`, `failed_predictions`, `novel_inputs` and
    /// `shift_warnings`, since construction or the last `reset`.
    #[getter]
    fn stats<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let s = lock(&self.inner).stats();
        let d = PyDict::new(py);
        d.set_item("steps", s.steps)?;
        d.set_item("invalid_inputs", s.invalid_inputs)?;
        d.set_item("failed_predictions", s.failed_predictions)?;
        d.set_item("novel_inputs", s.novel_inputs)?;
        d.set_item("shift_warnings", s.shift_warnings)?;
        Ok(d)
    }

    /// Set the online adaptation's shift estimate (clamped to its bounds).
    ///
    /// Raises `tme.ConfigError` when the adaptation is off or a value is not finite.
    fn set_shift(&self, along: f64, around: f64) -> PyResult<()> {
        Ok(lock(&self.inner)
            .set_shift(along, around)
            .map_err(TmeError::from)?)
    }

    /// The online adaptation's shift estimate `(along, around)`, taxels.
    ///
    /// None when the configuration's adaptation is off.
    #[getter]
    fn shift(&self) -> Option<(f64, f64)> {
        lock(&self.inner).shift()
    }

    /// The novelty score of the last valid frame's input.
    ///
    /// NaN before the first one, or when the configuration's novelty guard is off.
    #[getter]
    fn novelty_score(&self) -> f64 {
        lock(&self.inner).novelty_score()
    }

    /// The configuration.
    #[getter]
    fn config(&self) -> ControlConfig {
        ControlConfig::from_core(*lock(&self.inner).config())
    }

    /// Holding-assistance state: `"free"`, `"holding"` or `"releasing"`.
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
