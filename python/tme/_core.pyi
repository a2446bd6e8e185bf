"""Type stubs of the compiled module ``tme._core`` (Rust core, pyo3 bindings).

Users reach :class:`Predictor` as ``tme.Predictor`` or through
``estimator.to_predictor()``, and the control classes through
:mod:`tme.control`.
"""

import os
from typing import Any, ClassVar, Literal, TypedDict, final

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "Command",
    "CommandMapper",
    "ControlConfig",
    "Controller",
    "LowPassFilter",
    "Predictor",
    "__version__",
    "check_model_size",
    "limits",
    "read_model_bytes",
    "read_model_path",
    "version",
]

__version__: str

def version() -> str:
    """Version of the compiled core (equals the Python package version).

    Examples
    --------
    >>> from tme import _core
    >>> _core.version() == _core.__version__
    True
    """

class _ModelFileDict(TypedDict):
    kind: Literal["tme", "trr", "tlr"]
    input_shape: list[int]
    n_experts: int
    n_outputs: int
    metadata: dict[str, str]
    tensors: dict[str, NDArray[np.float64]]

def read_model_bytes(data: bytes) -> _ModelFileDict:
    """Reads and validates a model file from its bytes (format v1), without
    folding it: the one reader of model files, used by :func:`tme.read_model`.

    Raises ``tme.ModelFormatError`` (with ``kind`` and ``subject``) for a
    malformed file."""

def read_model_path(path: str | os.PathLike[str]) -> _ModelFileDict:
    """Reads and validates a model file from disk (format v1), without folding
    it. Raises ``tme.PathError`` for a path that is not a regular file (refused
    before reading), ``tme.ModelFileNotFoundError`` for a missing one,
    ``tme.ModelFormatError`` for a malformed or oversized one."""

def limits() -> dict[str, int | float]:
    """The caps of format v1 (``tme_core::limits``), by lower-case name."""

def check_model_size(
    kind: str,
    input_shape: list[int],
    n_experts: int,
    n_outputs: int,
    gate_rank: int | None,
    expert_ranks: list[int],
) -> None:
    """Checks a model's sizes against the caps with the reader's own code; raises
    ``tme.ModelFormatError`` naming the cap a file of this model would break."""

@final
class Predictor:
    """A tme, trr or tlr model file loaded into the Rust core, ready to predict.

    The file is validated and its CP factors are folded into one dense weight
    matrix at load time, so a sample costs one matrix-vector product, a softmax
    and a weighted sum, whatever the ranks.

    Create one with :meth:`load`, :meth:`from_bytes` or an estimator's
    ``to_predictor()``; there is no public constructor.

    Input arrays (``X``) of every method but :meth:`predict_one` may be any
    array-like of real numbers (float or integer dtype), of shape
    ``(n, *input_shape)``, ``(n, P)`` for a batch, or ``input_shape``, ``(P,)``
    for one sample (the result then has no batch axis; an array of exactly
    ``input_shape`` is always one sample). A float64, C-contiguous ndarray is
    read in place; anything else (float32, integers, lists, Fortran order,
    strided views) is converted once with
    ``numpy.require(X, numpy.float64, "CA")`` (C order, aligned). Complex, boolean,
    object and string dtypes raise :class:`tme.InputError`.

    Thread safety: a Predictor is immutable apart from a small workspace behind
    a mutex, so one instance can be shared by many threads. Calls on a batch
    whose work reaches about 2**18 multiply-adds (about 20 µs) release the GIL;
    shorter calls, and :meth:`predict_one` always, keep it, since handing the
    GIL back to a busy interpreter can cost far more than the call itself.

    Errors: :class:`tme.InputError` (a ``ValueError``) for a wrong shape,
    dtype, layout or a NaN/infinite value (the message says what was expected
    and what was found, and where the bad value is);
    :class:`tme.ModelFormatError` (a ``ValueError``) for a malformed model file;
    :class:`tme.ModelFileNotFoundError` (a ``FileNotFoundError``) for a missing
    path, ``OSError`` for other I/O failures;
    :class:`tme.UnsupportedOperationError` (a ``TmeError`` and a ``TypeError``,
    not a ``ValueError``: the arguments are fine, the model kind is wrong) for an
    operation the model kind does not have (:meth:`predict_proba` of a
    regression, :meth:`predict_covariance` of a classifier).

    Examples
    --------
    >>> import numpy as np, tme
    >>> rng = np.random.default_rng(0)
    >>> X, y = rng.normal(size=(80, 3, 4)), rng.normal(size=(80, 2))
    >>> est = tme.TensorRidge(rank=1).fit(X, y)
    >>> predictor = est.to_predictor()
    >>> predictor
    Predictor(kind='trr', input_shape=(3, 4), n_experts=1, n_outputs=2)
    >>> bool(np.allclose(predictor.predict(X), est.predict(X), rtol=1e-12))
    True
    >>> predictor.predict(X[0]).shape
    (2,)
    """

    @staticmethod
    def load(path: str | os.PathLike[str]) -> Predictor:
        """Load a model file (format v1) from disk.

        Parameters
        ----------
        path : str or path-like

        Returns
        -------
        Predictor

        Raises
        ------
        tme.ModelFileNotFoundError
            If the path does not exist (also a ``FileNotFoundError``).
        OSError
            If the file cannot be read otherwise (e.g. ``PermissionError``).
        tme.ModelFormatError
            If the file is not a valid model file; the message names the
            tensor or metadata key, the expected and the found value.

        Examples
        --------
        >>> import os, tempfile, numpy as np, tme
        >>> X, y = np.random.default_rng(0).normal(size=(50, 6)), np.arange(50.0)
        >>> path = os.path.join(tempfile.mkdtemp(), "model.tme")
        >>> _ = tme.TensorRidge().fit(X, y).save(path)
        >>> tme.Predictor.load(path).kind
        'trr'
        """

    @staticmethod
    def from_bytes(data: bytes) -> Predictor:
        """Load a model file (format v1) from its bytes.

        Parameters
        ----------
        data : bytes
            The whole file, e.g. ``estimator.to_bytes()``.

        Returns
        -------
        Predictor

        Raises
        ------
        tme.ModelFormatError
            If the bytes are not a valid model file.

        Examples
        --------
        >>> import numpy as np, tme
        >>> X, y = np.random.default_rng(0).normal(size=(50, 6)), np.arange(50.0)
        >>> p = tme.Predictor.from_bytes(tme.TensorRidge().fit(X, y).to_bytes())
        >>> (p.n_inputs, p.n_outputs)
        (6, 1)
        """

    def predict(self, X: ArrayLike) -> NDArray[np.float64]:
        """Predict a batch, or one sample.

        For tme, the gated mean ``sum_k g_k(X) mu_k(X)``; for trr, the ridge
        prediction; for tlr, the class probabilities.

        Parameters
        ----------
        X : array_like of shape (n, *input_shape), (n, P), input_shape or (P,)

        Returns
        -------
        ndarray of shape (n, prediction_len) or (prediction_len,)
            ``prediction_len`` is ``n_outputs`` (tme, trr) or ``n_experts``
            (tlr). A model fitted on a 1-D target still gives
            ``(n, 1)`` here (the estimator's ``predict`` gives ``(n,)``).

        Raises
        ------
        tme.InputError
            For a shape that fits none of the forms, a non-real dtype, or a
            NaN/infinite value (reported as e.g. ``X[2, 0, 1]``).

        Examples
        --------
        >>> import numpy as np, tme
        >>> rng = np.random.default_rng(0)
        >>> X, y = rng.normal(size=(40, 2, 3)), rng.normal(size=(40, 2))
        >>> p = tme.TensorRidge().fit(X, y).to_predictor()
        >>> p.predict(X).shape, p.predict(X.reshape(40, 6)).shape, p.predict(X[0]).shape
        ((40, 2), (40, 2), (2,))
        """

    def predict_one(
        self, x: NDArray[np.float64], out: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        """Predict one sample: the fast path for control loops.

        Nothing is converted on this path: ``x`` must already be a float64,
        C-contiguous ndarray. With ``out`` given, the prediction is written
        into it and ``out`` itself is returned, and the call allocates nothing.

        Parameters
        ----------
        x : ndarray of float64, shape input_shape or (P,), C-contiguous
        out : ndarray of float64, shape (prediction_len,), optional
            Writeable and C-contiguous, not sharing memory with ``x``.

        Returns
        -------
        ndarray of shape (prediction_len,)
            ``out`` when given, else a new array.

        Raises
        ------
        tme.InputError
            If ``x`` is not a float64 C-contiguous ndarray of one sample's
            shape (the message says what to pass instead), if ``out`` has the
            wrong shape, dtype or layout, is read-only or overlaps ``x``, or if
            ``x`` holds a NaN or an infinity (``out`` is then left untouched).

        Examples
        --------
        >>> import numpy as np, tme
        >>> rng = np.random.default_rng(0)
        >>> X, y = rng.normal(size=(40, 2, 3)), rng.normal(size=(40, 2))
        >>> p = tme.TensorRidge().fit(X, y).to_predictor()
        >>> buf = np.empty(p.prediction_len)
        >>> x = np.ascontiguousarray(X[0])
        >>> p.predict_one(x, out=buf) is buf
        True
        >>> bool(np.allclose(buf, p.predict(x)))
        True
        """

    def gate_probabilities(self, X: ArrayLike) -> NDArray[np.float64]:
        """Gate probabilities ``g_k(X)``.

        For tme the gate over the experts, for tlr the class probabilities,
        for trr (one expert, no gate) ones.

        Parameters
        ----------
        X : array_like of shape (n, *input_shape), (n, P), input_shape or (P,)

        Returns
        -------
        ndarray of shape (n, n_experts) or (n_experts,)

        Examples
        --------
        >>> import numpy as np, tme
        >>> rng = np.random.default_rng(0)
        >>> X = rng.normal(size=(60, 4))
        >>> y, labels = rng.normal(size=60), (X[:, 0] > 0).astype(int)
        >>> est = tme.TensorMixtureOfExperts(n_experts=2, random_state=0)
        >>> p = est.fit(X, y, init_labels=labels).to_predictor()
        >>> g = p.gate_probabilities(X)
        >>> g.shape, bool(np.allclose(g.sum(axis=1), 1.0))
        ((60, 2), True)
        """

    def predict_covariance(self, X: ArrayLike) -> NDArray[np.float64]:
        """Predictive covariance ``sum_k g_k (Sigma_k + mu_k mu_k^T) - y y^T``.

        Available for tme models, and for trr models whose file has a noise
        covariance (see :attr:`has_predictive_covariance`).

        Parameters
        ----------
        X : array_like of shape (n, *input_shape), (n, P), input_shape or (P,)

        Returns
        -------
        ndarray of shape (n, n_outputs, n_outputs) or (n_outputs, n_outputs)

        Raises
        ------
        tme.UnsupportedOperationError
            For a tlr model, or a trr model without covariance.

        Examples
        --------
        >>> import numpy as np, tme
        >>> rng = np.random.default_rng(0)
        >>> X = rng.normal(size=(60, 4))
        >>> y, labels = rng.normal(size=(60, 2)), (X[:, 0] > 0).astype(int)
        >>> est = tme.TensorMixtureOfExperts(n_experts=2, random_state=0)
        >>> p = est.fit(X, y, init_labels=labels).to_predictor()
        >>> p.predict_covariance(X).shape, p.predict_covariance(X[0]).shape
        ((60, 2, 2), (2, 2))
        """

    def predict_proba(self, X: ArrayLike) -> NDArray[np.float64]:
        """Class probabilities of a tlr model (classifier).

        Parameters
        ----------
        X : array_like of shape (n, *input_shape), (n, P), input_shape or (P,)

        Returns
        -------
        ndarray of shape (n, n_experts) or (n_experts,)
            One column per class, in the order of the estimator's ``classes_``.

        Raises
        ------
        tme.UnsupportedOperationError
            For a tme or trr model (use :meth:`predict` or
            :meth:`gate_probabilities`).

        Examples
        --------
        >>> import numpy as np, tme
        >>> rng = np.random.default_rng(0)
        >>> X = rng.normal(size=(60, 2, 3))
        >>> labels = (X[:, 0, 0] > 0).astype(int)
        >>> p = tme.TensorLogisticRegression().fit(X, labels).to_predictor()
        >>> proba = p.predict_proba(X)
        >>> proba.shape, bool(np.allclose(proba.sum(axis=1), 1.0))
        ((60, 2), True)
        """

    @property
    def input_shape(self) -> tuple[int, ...]:
        """The shape of one input sample, e.g. ``(8, 40)``."""

    @property
    def n_inputs(self) -> int:
        """P, the number of values in one sample (product of ``input_shape``)."""

    @property
    def n_outputs(self) -> int:
        """D_out, the number of regression outputs (0 for tlr)."""

    @property
    def n_experts(self) -> int:
        """K: the number of experts (tme), 1 (trr), or of classes (tlr)."""

    @property
    def prediction_len(self) -> int:
        """Length of one prediction: ``n_outputs``, or ``n_experts`` for tlr.

        The length of the ``out`` buffer of :meth:`predict_one`.
        """

    @property
    def has_predictive_covariance(self) -> bool:
        """Whether :meth:`predict_covariance` works for this model."""

    @property
    def kind(self) -> Literal["tme", "trr", "tlr"]:
        """The kind of model: ``"tme"``, ``"trr"`` or ``"tlr"``."""

_HoldState = Literal["free", "holding", "releasing"]

class _ControlStats(TypedDict):
    """What :attr:`Controller.stats` returns."""

    steps: int
    invalid_inputs: int
    failed_predictions: int

@final
class ControlConfig:
    """A validated control configuration.

    Loop rate, input filter, input scale, the four command channels (arm
    forward and backward, hand close and open: each a model output, a
    threshold and a gain), the limits and the holding assistance. The keys,
    their defaults and their valid values are listed in ``docs/control.md``.

    Create one with :meth:`from_json`, :meth:`load` or :meth:`from_dict`;
    there is no public constructor. Two configurations compare equal when
    every value is equal.

    Raises
    ------
    tme.ConfigError
        From every constructor, for a document that is not JSON, a missing or
        unknown key, a value of the wrong type or out of its range, or two
        channels on one output. The message names the key path (e.g.
        ``arm.forward.gain``), the expected and the found value.

    Examples
    --------
    >>> from tme.control import ControlConfig
    >>> d = {
    ...     "rate_hz": 100.0,
    ...     "arm": {
    ...         "forward": {"output": 0, "threshold": 0.2, "gain": 0.5},
    ...         "backward": {"output": 1, "threshold": 0.2, "gain": 0.5},
    ...         "max_velocity": 0.25,
    ...     },
    ...     "hand": {
    ...         "close": {"output": 2, "threshold": 0.2, "gain": 1.5},
    ...         "open": {"output": 3, "threshold": 0.2, "gain": 1.5},
    ...         "max_rate": 1.0,
    ...     },
    ... }
    >>> cfg = ControlConfig.from_dict(d)
    >>> cfg
    ControlConfig(rate_hz=100.0, filter=none, holding=off)
    >>> cfg.to_dict()["hand"]["posture_max"]  # defaults are filled in
    1.0
    >>> ControlConfig.from_json(cfg.to_json()) == cfg
    True
    """

    @staticmethod
    def from_json(text: str) -> ControlConfig:
        """Parse and validate a JSON document.

        Parameters
        ----------
        text : str

        Returns
        -------
        ControlConfig

        Raises
        ------
        tme.ConfigError
            If the text is not valid JSON (the message gives the line and
            column) or not a valid configuration.
        """

    @staticmethod
    def load(path: str | os.PathLike[str]) -> ControlConfig:
        """Read and validate a JSON file (at most 1 MiB).

        Parameters
        ----------
        path : str or path-like

        Returns
        -------
        ControlConfig

        Raises
        ------
        FileNotFoundError
            If the path does not exist; ``OSError`` for other I/O failures.
        tme.ConfigError
            If the file is not a valid configuration.
        """

    @staticmethod
    def from_dict(d: dict[str, Any]) -> ControlConfig:
        """Validate a dict of the same structure as the JSON document.

        Values may be dicts (str keys), lists, str, bool, None, int and float,
        NumPy scalars included. An int beyond 64 bits is read as the nearest
        float (as JSON reads ``1e30``), and then checked against its range.

        Parameters
        ----------
        d : dict

        Returns
        -------
        ControlConfig

        Raises
        ------
        TypeError
            If ``d`` is not a dict.
        tme.ConfigError
            If a value has no JSON form (e.g. NaN, an object) or the
            configuration is not valid; the message names the key.

        Examples
        --------
        >>> import tme
        >>> from tme.control import ControlConfig
        >>> try:
        ...     ControlConfig.from_dict({"rate_hz": float("nan")})
        ... except tme.ConfigError as e:
        ...     print(e)
        control configuration `rate_hz`: expected a finite number, found NaN
        """

    def to_json(self) -> str:
        """The configuration as a JSON document, every key written.

        Returns
        -------
        str
        """

    def to_dict(self) -> dict[str, Any]:
        """The configuration as a dict, every key written (defaults included).

        Returns
        -------
        dict
        """

    @property
    def rate_hz(self) -> float:
        """The loop rate in Hz (one step every ``1 / rate_hz`` seconds)."""

    def __eq__(self, other: object, /) -> bool: ...
    __hash__: ClassVar[None]  # type: ignore[assignment]

@final
class Command:
    """The result of one control step.

    When :attr:`valid` is false (a bad frame, a failed prediction, bad
    activations) the command is the safe one: zero arm velocity and hand
    rate, posture and hold state kept. Commands compare equal when every
    field is equal. There is no public constructor.
    """

    @property
    def arm_velocity(self) -> float:
        """Arm velocity in ``[-max_velocity, max_velocity]`` (positive: forward)."""

    @property
    def hand_rate(self) -> float:
        """Hand posture rate per second in ``[-max_rate, max_rate]`` (positive:
        closing), after the holding assistance."""

    @property
    def hand_posture(self) -> float:
        """Hand posture after this step, in ``[posture_min, posture_max]``."""

    @property
    def hold(self) -> _HoldState:
        """Holding-assistance state after this step."""

    @property
    def valid(self) -> bool:
        """Whether the command comes from a valid frame and prediction."""

    def __eq__(self, other: object, /) -> bool: ...
    __hash__: ClassVar[None]  # type: ignore[assignment]

@final
class LowPassFilter:
    """First-order Butterworth low-pass filter, one per channel.

    The same discrete filter as ``scipy.signal.butter(1, cutoff_hz,
    fs=rate_hz)`` run with ``scipy.signal.lfilter``, with the state set to the
    steady state of the first frame (``lfilter_zi(b, a) * x[0]``): a constant
    input passes unchanged. Thread-safe (a mutex guards the state).

    Parameters
    ----------
    n_channels : int
        Number of channels, at least 1.
    cutoff_hz : float
        Cut-off frequency, in ``(0, rate_hz / 2)``.
    rate_hz : float
        Sampling rate in Hz, in ``[0.001, 1e6]``.

    Raises
    ------
    tme.ConfigError
        For an argument out of its range; the message names it.

    Examples
    --------
    >>> import numpy as np
    >>> from tme.control import LowPassFilter
    >>> filt = LowPassFilter(3, cutoff_hz=1.0, rate_hz=100.0)
    >>> filt.step(np.zeros(3))
    array([0., 0., 0.])
    >>> y = filt.step(np.ones(3))  # a unit step: y = b0 on the first sample
    >>> bool(np.allclose(y, filt.b[0], rtol=1e-15))
    True
    """

    def __new__(
        cls, n_channels: int, cutoff_hz: float, rate_hz: float
    ) -> LowPassFilter: ...
    def step(self, x: ArrayLike) -> NDArray[np.float64]:
        """Filter one frame.

        Parameters
        ----------
        x : array_like of n_channels real numbers, any shape

        Returns
        -------
        ndarray of the shape of ``x``

        Raises
        ------
        TypeError
            If ``x`` is not an array-like of real numbers.
        tme.InputError
            If ``x`` has the wrong number of values or holds a NaN or an
            infinity (the state is then left unchanged).
        """

    def reset(self) -> None:
        """Forget the state: the next frame sets it to its own steady state."""

    @property
    def n_channels(self) -> int:
        """Number of channels."""

    @property
    def cutoff_hz(self) -> float:
        """Cut-off frequency in Hz."""

    @property
    def rate_hz(self) -> float:
        """Sampling rate in Hz."""

    @property
    def b(self) -> NDArray[np.float64]:
        """Numerator ``[b0, b1]``, as ``scipy.signal.butter`` returns it."""

    @property
    def a(self) -> NDArray[np.float64]:
        """Denominator ``[1, a1]``, as ``scipy.signal.butter`` returns it."""

@final
class CommandMapper:
    """Maps predicted activations to commands.

    Per step, with ``dt = 1 / rate_hz`` and ``u_c = gain_c * max(a[output_c]
    - threshold_c, 0)``: ``arm_velocity = clip(u_forward - u_backward,
    -max_velocity, max_velocity)``, ``hand_rate = clip(u_close - u_open,
    -max_rate, max_rate)`` (opening suppressed while holding),
    ``hand_posture = clip(hand_posture + hand_rate * dt, posture_min,
    posture_max)``. Holding assistance: ``"free"`` + contact -> ``"holding"``;
    ``"holding"`` -> ``"releasing"`` when ``a[open.output] >
    release_threshold``; ``"releasing"`` -> ``"free"`` once contact ends.

    Parameters
    ----------
    config : ControlConfig or dict

    Raises
    ------
    tme.ConfigError
        For an invalid configuration.

    Examples
    --------
    >>> import numpy as np
    >>> from tme.control import CommandMapper, ControlConfig
    >>> cfg = ControlConfig.from_dict({
    ...     "rate_hz": 100.0,
    ...     "arm": {"forward": {"output": 0, "threshold": 0.2, "gain": 0.5},
    ...             "backward": {"output": 1, "threshold": 0.2, "gain": 0.5},
    ...             "max_velocity": 0.25},
    ...     "hand": {"close": {"output": 2, "threshold": 0.2, "gain": 1.5},
    ...              "open": {"output": 3, "threshold": 0.2, "gain": 1.5},
    ...              "max_rate": 1.0},
    ... })
    >>> mapper = CommandMapper(cfg)
    >>> cmd = mapper.step(np.array([0.6, 0.0, 0.5, 0.0]))
    >>> [round(v, 12) for v in (cmd.arm_velocity, cmd.hand_rate, cmd.hand_posture)]
    [0.2, 0.45, 0.0045]
    >>> mapper.step(np.array([np.nan, 0.0, 0.0, 0.0])).valid
    False
    """

    def __new__(cls, config: ControlConfig | dict[str, Any]) -> CommandMapper: ...
    def step(self, activations: ArrayLike, contact: bool = False) -> Command:
        """The command for one vector of activations.

        Parameters
        ----------
        activations : array_like of real numbers
            At least :attr:`required_activations` values (extra ones are
            ignored), e.g. ``Predictor.predict_one(x)``.
        contact : bool, default False
            Whether the fingertips report contact.

        Returns
        -------
        Command
            ``valid=False`` (the safe command) for too few or non-finite
            activations; this never raises for a bad value.

        Raises
        ------
        TypeError
            If ``activations`` is not an array-like of real numbers.
        """

    def reset(self) -> None:
        """Back to the initial posture and the ``"free"`` state."""

    @property
    def state(self) -> _HoldState:
        """Holding-assistance state."""

    @property
    def hand_posture(self) -> float:
        """Current hand posture."""

    @property
    def required_activations(self) -> int:
        """How many activations :meth:`step` needs (largest output + 1)."""

@final
class Controller:
    """Filter, predictor and mapper in one :meth:`step`.

    Per step: the frame is low-pass filtered (if the configuration has a
    filter), multiplied by ``input_scale``, predicted by the model, and the
    activations are mapped to a :class:`Command`. The step runs in Rust
    without allocating (apart from the returned Python objects) and keeps the
    GIL; reading a model file (``model`` a path) releases it. Thread-safe (a
    mutex guards the state; a frame must not be changed by another thread
    while :meth:`step` reads it).

    Parameters
    ----------
    model : str, path-like, bytes or Predictor
        A model file's path, its bytes (e.g. ``estimator.to_bytes()``), or a
        loaded :class:`Predictor` (its model is shared, not copied).
    config : ControlConfig or dict

    Raises
    ------
    tme.ConfigError
        For an invalid configuration, or one whose outputs the model does not
        have (a tlr classifier has none).
    tme.ModelFormatError, tme.ModelFileNotFoundError, OSError
        As :meth:`Predictor.load` and :meth:`Predictor.from_bytes`.
    TypeError
        For a ``model`` or ``config`` of another type.

    Examples
    --------
    >>> import numpy as np, tme
    >>> from tme.control import Controller
    >>> rng = np.random.default_rng(0)
    >>> X, Y = rng.normal(size=(100, 2, 3)), rng.normal(size=(100, 4))
    >>> cfg = {
    ...     "rate_hz": 100.0,
    ...     "filter": {"cutoff_hz": 2.0},
    ...     "arm": {"forward": {"output": 0, "threshold": 0.2, "gain": 0.5},
    ...             "backward": {"output": 1, "threshold": 0.2, "gain": 0.5},
    ...             "max_velocity": 0.25},
    ...     "hand": {"close": {"output": 2, "threshold": 0.2, "gain": 1.5},
    ...              "open": {"output": 3, "threshold": 0.2, "gain": 1.5},
    ...              "max_rate": 1.0},
    ... }
    >>> ctrl = Controller(tme.TensorRidge().fit(X, Y).to_bytes(), cfg)
    >>> ctrl
    Controller(kind='trr', input_shape=(2, 3), n_outputs=4, rate_hz=100.0)
    >>> commands = [ctrl.step(x) for x in X[:10]]
    >>> all(c.valid for c in commands), ctrl.step(X[0, :1]).valid
    (True, False)
    >>> ctrl.stats
    {'steps': 11, 'invalid_inputs': 1, 'failed_predictions': 0}
    """

    def __new__(
        cls,
        model: str | os.PathLike[str] | bytes | Predictor,
        config: ControlConfig | dict[str, Any],
    ) -> Controller: ...
    def step(self, frame: ArrayLike, contact: bool = False) -> Command:
        """One control step.

        Parameters
        ----------
        frame : array_like of real numbers, any shape with n_inputs values
            One sample (flattened in C order). A float64 C-contiguous ndarray
            is read in place; anything else is converted once.
        contact : bool, default False
            Whether the fingertips report contact.

        Returns
        -------
        Command
            ``valid=False`` (the safe command, counted in :attr:`stats`) for
            a frame of the wrong size or with NaN/Inf (the filter state is
            then left unchanged), or when the prediction fails. This never
            raises for a bad value.

        Raises
        ------
        TypeError
            If ``frame`` is not an array-like of real numbers.
        """

    def reset(self) -> None:
        """Forget the filter state; reset the mapper, activations and stats."""

    @property
    def activations(self) -> NDArray[np.float64]:
        """A copy of the activations of the last successful step (zeros
        before the first): a step that fails, including one whose activations
        the mapper refuses, leaves them unchanged."""

    @property
    def stats(self) -> _ControlStats:
        """``steps``, ``invalid_inputs`` and ``failed_predictions`` since
        construction or the last :meth:`reset`."""

    @property
    def config(self) -> ControlConfig:
        """The configuration."""

    @property
    def state(self) -> _HoldState:
        """Holding-assistance state."""

    @property
    def hand_posture(self) -> float:
        """Current hand posture."""

    @property
    def input_shape(self) -> tuple[int, ...]:
        """The shape of one input frame."""

    @property
    def n_inputs(self) -> int:
        """Number of values in one frame."""

    @property
    def n_outputs(self) -> int:
        """Number of model outputs (activations)."""
