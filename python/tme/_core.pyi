"""Type stubs of ``tme._core``: each docstring is the first line of the runtime one."""

import os
from typing import Any, ClassVar, Literal, TypedDict, final

import numpy as np
from numpy.typing import ArrayLike, NDArray
from typing_extensions import Self, disjoint_base

__all__ = [
    "FLAG_NOVEL_INPUT",
    "FLAG_SHIFT_MOVING",
    "Command",
    "CommandMapper",
    "ControlConfig",
    "Controller",
    "LowPassFilter",
    "Predictor",
    "__version__",
    "check_model_size",
    "content_digest",
    "limits",
    "read_model_bytes",
    "read_model_path",
    "version",
]

__version__: str
FLAG_NOVEL_INPUT: int
FLAG_SHIFT_MOVING: int

def version() -> str:
    """Version of the compiled core (equals the Python package version)."""

class _ModelFileDict(TypedDict):
    kind: Literal["tme", "trr", "tlr"]
    input_shape: list[int]
    n_experts: int
    n_outputs: int
    metadata: dict[str, str]
    tensors: dict[str, NDArray[np.float64]]

def read_model_bytes(data: bytes) -> _ModelFileDict:
    """Read and validate a model file (format v1) from its bytes, without folding."""

def read_model_path(path: str | os.PathLike[str]) -> _ModelFileDict:
    """Read and validate a model file (format v1) from disk, without folding."""

def content_digest(data: bytes) -> str:
    """The integrity digest of a file's content, as the writer records it."""

def limits() -> dict[str, int | float]:
    """The caps of format v1 (`tme_core::limits`), by lower-case name."""

def check_model_size(
    kind: str,
    input_shape: list[int],
    n_experts: int,
    n_outputs: int,
    gate_rank: int | None,
    expert_ranks: list[int],
) -> None:
    """Check a model's sizes against the caps with the reader's own code."""

@final
class Predictor:
    """A tme, trr or tlr model file loaded into the Rust core, ready to predict."""

    @staticmethod
    def load(path: str | os.PathLike[str]) -> Predictor:
        """Load a model file (format v1) from disk."""

    @staticmethod
    def from_bytes(data: bytes) -> Predictor:
        """Load a model file (format v1) from its bytes."""

    def predict(self, X: ArrayLike) -> NDArray[np.float64]:
        """Predict a batch, or one sample."""

    def predict_one(
        self, x: NDArray[np.float64], out: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        """Predict one sample: the fast path for control loops."""

    def gate_probabilities(self, X: ArrayLike) -> NDArray[np.float64]:
        """Gate probabilities `g_k(X)`."""

    def predict_covariance(self, X: ArrayLike) -> NDArray[np.float64]:
        """Predictive covariance `sum_k g_k (Sigma_k + mu_k mu_k^T) - y y^T`."""

    def predict_proba(self, X: ArrayLike) -> NDArray[np.float64]:
        """Class probabilities of a tlr model (classifier)."""

    @property
    def input_shape(self) -> tuple[int, ...]:
        """The shape of one input sample, e.g. `(8, 40)`."""

    @property
    def n_inputs(self) -> int:
        """P, the number of values in one sample (product of `input_shape`)."""

    @property
    def n_outputs(self) -> int:
        """D_out, the number of regression outputs (0 for tlr)."""

    @property
    def n_experts(self) -> int:
        """K: the number of experts (tme), 1 (trr), or of classes (tlr)."""

    @property
    def prediction_len(self) -> int:
        """Length of one prediction: `n_outputs`, or `n_experts` for tlr."""

    @property
    def has_predictive_covariance(self) -> bool:
        """Whether `predict_covariance` works for this model."""

    @property
    def kind(self) -> Literal["tme", "trr", "tlr"]:
        """The kind of model: `"tme"`, `"trr"` or `"tlr"`."""

_HoldState = Literal["free", "holding", "releasing"]

class _ControlStats(TypedDict):
    """What `Controller.stats` returns."""

    steps: int
    invalid_inputs: int
    failed_predictions: int
    novel_inputs: int
    shift_warnings: int

@final
class ControlConfig:
    """The Rust value inside `tme.control.ControlConfig` (which documents it)."""

    @staticmethod
    def from_json(text: str) -> ControlConfig:
        """Parse and validate a JSON document; raises `tme.ConfigError`."""

    @staticmethod
    def load(path: str | os.PathLike[str]) -> ControlConfig:
        """Read and validate a JSON file; raises `OSError` or `tme.ConfigError`."""

    def to_json(self) -> str:
        """The configuration as a JSON document, every key written."""

    def to_dict(self) -> dict[str, Any]:
        """The configuration as a dict, every key written (defaults included)."""

    @property
    def rate_hz(self) -> float:
        """The loop rate in Hz."""

    def __eq__(self, other: object, /) -> bool: ...
    __hash__: ClassVar[None]  # type: ignore[assignment]

@final
class Command:
    """The result of one control step."""

    @property
    def arm_velocity(self) -> float:
        """Arm velocity in `[-max_velocity, max_velocity]` (positive: forward)."""

    @property
    def hand_rate(self) -> float:
        """Hand posture rate per second (positive: closing)."""

    @property
    def hand_posture(self) -> float:
        """Hand posture after this step, in `[posture_min, posture_max]`."""

    @property
    def hold(self) -> _HoldState:
        """Holding-assistance state after this step."""

    @property
    def valid(self) -> bool:
        """Whether the command comes from a valid frame and prediction."""

    @property
    def flags(self) -> int:
        """What the controller reports of the step, as bits."""

    def __eq__(self, other: object, /) -> bool: ...
    __hash__: ClassVar[None]  # type: ignore[assignment]

@final
class LowPassFilter:
    """The Rust filter inside `tme.control.LowPassFilter` (which documents it)."""

    def __new__(
        cls, n_channels: int, cutoff_hz: float, rate_hz: float
    ) -> LowPassFilter: ...
    def step(self, x: ArrayLike) -> NDArray[np.float64]:
        """Filter one frame of n_channels values (any shape) into its own shape."""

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
        """Numerator `[b0, b1]`, as `scipy.signal.butter` returns it."""

    @property
    def a(self) -> NDArray[np.float64]:
        """Denominator `[1, a1]`, as `scipy.signal.butter` returns it."""

@disjoint_base
class CommandMapper:
    """The Rust mapper behind `tme.control.CommandMapper` (which documents it)."""

    def __new__(cls, config: ControlConfig) -> Self: ...
    def step(self, activations: ArrayLike, contact: bool = False) -> Command:
        """The command for one vector of activations."""

    def reset(self) -> None:
        """Back to the initial posture and the `"free"` state."""

    @property
    def state(self) -> _HoldState:
        """Holding-assistance state: `"free"`, `"holding"` or `"releasing"`."""

    @property
    def hand_posture(self) -> float:
        """Current hand posture."""

    @property
    def required_activations(self) -> int:
        """How many activations `step` needs (largest configured output + 1)."""

@disjoint_base
class Controller:
    """The Rust controller behind `tme.control.Controller` (which documents it)."""

    def __new__(
        cls,
        model: str | os.PathLike[str] | bytes | Predictor,
        config: ControlConfig,
    ) -> Self: ...
    def step(self, frame: ArrayLike, contact: bool = False) -> Command:
        """One control step: filter, predict, map."""

    def reset(self) -> None:
        """Forget the filter state; reset the mapper, activations and stats."""

    @property
    def activations(self) -> NDArray[np.float64]:
        """A copy of the activations of the last successful step."""

    @property
    def stats(self) -> _ControlStats:
        """Counts of what the controller has seen."""

    @property
    def novelty_score(self) -> float:
        """The novelty score of the last valid frame's input."""

    @property
    def shift(self) -> tuple[float, float] | None:
        """The online adaptation's shift estimate `(along, around)`, taxels."""

    def set_shift(self, along: float, around: float) -> None:
        """Set the online adaptation's shift estimate (clamped to its bounds)."""

    @property
    def config(self) -> ControlConfig:
        """The configuration."""

    @property
    def state(self) -> _HoldState:
        """Holding-assistance state: `"free"`, `"holding"` or `"releasing"`."""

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
