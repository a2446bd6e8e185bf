"""The settings of the tactile-myography comparison, in one frozen dataclass, and
the methods it compares."""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from ...datasets.tmg import CALIBRATED, SIMULATORS, TMGParameters
from ...validation import check_int
from ..common import check_methods

__all__ = [
    "METHODS",
    "QUICK",
    "SPLITS",
    "TmgSettings",
    "checked_numbers",
    "parameter_changes",
    "parameter_option",
    "parameters_from_json",
    "read_json_key",
    "simulator_parameters",
]

#: Methods of the comparison, in table order.
METHODS = ("RR", "ME", "GP", "TRR", "TME")
#: What is trained on and what is tested (:class:`TmgSettings`, ``split``).
SPLITS = ("paper", "repetition", "redonned")


@dataclass(frozen=True)
class TmgSettings:
    """Everything a run of the tactile-myography comparison depends on.

    Parameters
    ----------
    n_participants : int, default=9
        Virtual participants 0 .. n - 1 of
        :func:`tme.datasets.tmg.simulate_participant`.
    methods : tuple of str, default=METHODS
        Any of ``"RR"``, ``"ME"``, ``"GP"``, ``"TRR"``, ``"TME"``.
    rate_hz : float, default=20.0
        Sampling rate of the simulated recordings.
    cv_folds : int, default=3
        Folds of the grouped CV (by repetition up to 3, by cycle above).
    rr_alphas : tuple of float, default=(1e-2, 1e-1, 1, 10, 100)
        Penalties tried for RR.
    me_alphas : tuple of float, default=(1e-2, 1)
        Penalties (gate and experts) tried for ME.
    trr_ranks : tuple of int, default=(1, 2, 3)
        CP ranks tried for TRR.
    tme_ranks : tuple of (int, int), default=((1, 1), (2, 2))
        (gate rank, expert rank) pairs tried for TME.
    max_train : int, optional
        Use at most this many training samples (evenly in time) for every method.
    max_train_gp : int, default=600
        Training samples of the GP (evenly in time).
    n_timing : int, default=200
        Test samples of the one-sample timing loop of RR, ME and GP.
    seed : int or None, default=0
        Seed of the simulation and of the estimators.
    parameters : TMGParameters, default=tme.datasets.tmg.CALIBRATED
        Simulator parameters: by default the calibrated set, every mechanism on;
        ``TMGParameters()`` is the original simulator, with none.
    split : {"paper", "repetition", "redonned"}, default="paper"
        Where the training and the test samples come from; training samples are
        always rest and full activation, test samples always transitions.
        ``"paper"``: both from every repetition of one recording.
        ``"repetition"``: training from the first repetitions, test from the
        last. ``"redonned"``: training from one session, test from a second
        session with the bracelet taken off and put back
        (:func:`tme.datasets.tmg.simulate_redonned`). In the last two, the test
        frames are centred with the mean of every frame of the training part
        (all phases), as a model in use would see them.

    Raises
    ------
    ValueError
        For an unknown method, an empty grid or a count below its minimum.

    Examples
    --------
    >>> TmgSettings(methods=("TRR", "TME"), trr_ranks=[1, 2]).trr_ranks
    (1, 2)
    >>> TmgSettings(methods=("SVM",))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: methods must be distinct names from (...); found ('SVM',)
    """

    n_participants: int = 9
    methods: tuple[str, ...] = METHODS
    rate_hz: float = 20.0
    cv_folds: int = 3
    rr_alphas: tuple[float, ...] = (1e-2, 1e-1, 1.0, 10.0, 100.0)
    me_alphas: tuple[float, ...] = (1e-2, 1.0)
    trr_ranks: tuple[int, ...] = (1, 2, 3)
    tme_ranks: tuple[tuple[int, int], ...] = ((1, 1), (2, 2))
    max_train: int | None = None
    max_train_gp: int = 600
    n_timing: int = 200
    seed: int | None = 0
    parameters: TMGParameters = field(default_factory=lambda: CALIBRATED)
    split: str = "paper"

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)  # frozen: set once, here

        put("methods", check_methods(self.methods, METHODS))
        put("n_participants", check_int("n_participants", self.n_participants, 1))
        put("cv_folds", check_int("cv_folds", self.cv_folds, 2))
        put("max_train_gp", check_int("max_train_gp", self.max_train_gp, 1))
        put("n_timing", check_int("n_timing", self.n_timing, 1))
        put("rate_hz", float(self.rate_hz))
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}; found {self.split!r}")
        grids = {
            "RR": ("rr_alphas", tuple(float(a) for a in self.rr_alphas)),
            "ME": ("me_alphas", tuple(float(a) for a in self.me_alphas)),
            "TRR": ("trr_ranks", tuple(int(r) for r in self.trr_ranks)),
            "TME": ("tme_ranks", tuple((int(g), int(e)) for g, e in self.tme_ranks)),
        }
        for method, (name, grid) in grids.items():
            if method in self.methods and not grid:
                raise ValueError(f"the candidate grid of {method} is empty")
            put(name, grid)
        if self.parameters is None:  # accepted for "the defaults"
            put("parameters", CALIBRATED)


#: The settings of ``--quick`` (the rest as in :class:`TmgSettings`).
QUICK: dict[str, Any] = {
    "n_participants": 2,
    "rate_hz": 10.0,
    "rr_alphas": (1e-1, 10.0),
    "me_alphas": (1.0,),
    "trr_ranks": (1, 2),
    "tme_ranks": ((2, 2),),
    "max_train_gp": 300,
}


def read_json_key(path: str, key: str) -> Any:
    """The ``key`` of the JSON object in the file at ``path`` (a study's input:
    a calibration search, a stored rows file).

    Raises
    ------
    ValueError
        When the file cannot be read, is not JSON, or is not an object with
        ``key``; the message names the file and says what was found.

    Examples
    --------
    An empty file is refused with its name:

    >>> import os
    >>> read_json_key(os.devnull, "best")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ValueError: ...: not a JSON file (Expecting value: line 1 column 1 (char 0))
    """
    try:
        payload = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ValueError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    except (ValueError, RecursionError) as exc:  # also bad UTF-8, deep nesting
        raise ValueError(f"{path}: not a JSON file ({exc})") from None
    if not isinstance(payload, dict) or key not in payload:
        raise ValueError(f"{path}: expected a JSON object with {key!r}; not found")
    return payload[key]


def parameter_changes(text: str) -> dict[str, float]:
    """The simulator parameters a JSON object names, checked: known
    :class:`TMGParameters` fields with numeric values (``--parameters``).

    Raises
    ------
    ValueError
        For text that is not a JSON object of known fields with numeric values.

    Examples
    --------
    >>> parameter_changes('{"noise_counts": 32}')
    {'noise_counts': 32.0}
    """
    try:
        values = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ValueError(f"not JSON ({exc})") from None
    if not isinstance(values, dict):
        raise ValueError(f"expected a JSON object; found {text!r}")
    return _parameter_numbers(values)


def parameter_option(text: str) -> dict[str, float]:
    """:func:`parameter_changes` as an argparse ``type`` (``--parameters``): the
    same checks, a refusal raised as :class:`argparse.ArgumentTypeError`.

    Examples
    --------
    >>> parameter_option('{"session_shift": 0}')
    {'session_shift': 0.0}
    """
    try:
        return parameter_changes(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def checked_numbers(values: Any, known: Iterable[str], what: str) -> dict[str, float]:
    """``values`` (a decoded JSON object) as floats, if it is an object whose every
    key is one of ``known`` and every value a number a float holds.

    Raises
    ------
    ValueError
        Otherwise; the message names ``what`` the keys are and says what was found.

    Examples
    --------
    >>> checked_numbers({"a": 1}, ["a", "b"], "knobs")
    {'a': 1.0}
    >>> checked_numbers({"c": 1}, ["a", "b"], "knobs")
    Traceback (most recent call last):
    ValueError: unknown knobs ['c']; expected some of ['a', 'b']
    """
    known = list(known)
    if not isinstance(values, dict):
        raise ValueError(f"expected a JSON object of {what}; found {values!r:.80}")
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ValueError(f"unknown {what} {unknown}; expected some of {known}")
    out = {}
    for key, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(
                f"every value must be a number; found {key}: {value!r:.80}"
            )
        try:
            out[key] = float(value)
        except OverflowError:
            raise ValueError(f"{key}: a number too large for a float") from None
    return out


def _parameter_numbers(values: Any) -> dict[str, float]:
    """:func:`checked_numbers` for :class:`TMGParameters` fields."""
    return checked_numbers(
        values, [f.name for f in fields(TMGParameters)], "simulator parameters"
    )


def simulator_parameters(
    simulator: str = "calibrated", changes: dict[str, float] | None = None
) -> TMGParameters:
    """The parameter set named ``simulator`` (a key of
    :data:`tme.datasets.tmg.SIMULATORS`) with ``changes`` applied
    (``--simulator`` and ``--parameters``).

    Raises
    ------
    ValueError
        For an unknown name, or changes that :class:`TMGParameters` refuses.

    Examples
    --------
    >>> simulator_parameters("original", {"noise_counts": 32.0}).supination_taxels
    0.0
    >>> simulator_parameters().supination_taxels
    4.0
    """
    if simulator not in SIMULATORS:
        raise ValueError(
            f"simulator must be one of {tuple(SIMULATORS)}; found {simulator!r}"
        )
    return replace(SIMULATORS[simulator], **_parameter_numbers(changes or {}))


def parameters_from_json(text: str, simulator: str = "calibrated") -> TMGParameters:
    """Simulator parameters from a JSON object of :class:`TMGParameters` fields.

    The fields not named keep their values in the set named ``simulator``: the
    calibrated set by default (before the calibrated set became the studies'
    default, they kept those of ``TMGParameters()``, now ``"original"``).

    Raises
    ------
    ValueError
        For text that is not a JSON object of known fields with numeric values, or
        values that :class:`TMGParameters` refuses.

    Examples
    --------
    >>> parameters_from_json('{"noise_counts": 32}').noise_counts
    32.0
    >>> parameters_from_json('{}', "original").pattern_shift_taxels
    0.0
    """
    return simulator_parameters(simulator, parameter_changes(text))
