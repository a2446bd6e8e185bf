"""Blind calibration of the bracelet simulator: a parameter set tuned until ridge
regression and a Gaussian process, and nothing else, give on 9 simulated
participants the test RMSE that an earlier study reported for them on the real
bracelet data (docs/reproduction.md, "Calibrating the simulator").

Only RR and GP are ever fitted here (:func:`score_parameters` refuses any other
method), so that the set is chosen without seeing how TRR, ME or TME fare on it.

Run ``python -m tme.experiments.tmg.calibration --help``.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from ...datasets.tmg import MECHANISM_GROUPS, TMGParameters
from ...files import write_atomic
from ...options import check_out_option, int_at_least
from .settings import TmgSettings, checked_numbers, read_json_key
from .study import run_tmg

__all__ = [
    "CALIBRATION_METHODS",
    "KNOBS",
    "PER_SAMPLE_NORM_TARGETS",
    "READINGS",
    "REFERENCE",
    "TARGETS",
    "TOLERANCE",
    "CalibrationScore",
    "ablation",
    "build_parameters",
    "calibrate",
    "checked_knobs",
    "score_parameters",
    "search_knobs",
]

#: Mean and between-participant s.d. of the test RMSE (activations on the
#: stimulus's 0-1 scale) over 9 participants, as the earlier study of the same
#: bracelet data reported them (docs/sources.md, "Tactile myography").
TARGETS: dict[str, tuple[float, float]] = {"RR": (0.41, 0.23), "GP": (0.31, 0.05)}
#: The same figures read as the RMSE of each sample's activation vector (the
#: Euclidean norm over the 6 movements, then the root mean over samples), put on
#: this package's scale, the root mean over every entry, by dividing by sqrt(6).
#: Why this reading is plausible: docs/reproduction.md, "Calibration, third search".
PER_SAMPLE_NORM_TARGETS: dict[str, tuple[float, float]] = {
    m: (mean / math.sqrt(6), sd / math.sqrt(6)) for m, (mean, sd) in TARGETS.items()
}
#: The readings of the published figures that ``--reading`` offers.
READINGS: dict[str, dict[str, tuple[float, float]]] = {
    "per-entry": TARGETS,
    "per-sample-norm": PER_SAMPLE_NORM_TARGETS,
}
#: A mean or a spread is matched when within this relative distance of its target.
TOLERANCE = 0.20
#: The only methods calibration may fit.
CALIBRATION_METHODS = ("RR", "GP")

#: The strength of every mechanism at group scale 1, set before any calibration
#: run as a moderate value of each effect (docs/reproduction.md, "Calibrating the
#: simulator"); a group's scale multiplies its strengths, its shapes (the creep's
#: time constant, the number of sub-bumps, the power law's exponent) stay.
REFERENCE: dict[str, float] = {
    "effort_gain_sd": 0.3,
    "timing_jitter_s": 0.3,
    "ramp_shape_sd": 0.3,
    "pattern_shift_taxels": 1.0,
    "pattern_widen": 0.3,
    "recruitment_components": 2.0,
    "negative_loading": 0.2,
    "supination_taxels": 1.0,
    "drift_counts_per_min": 20.0,
    "creep_fraction": 0.2,
    "creep_tau_s": 5.0,
    "hysteresis": 0.2,
    "fatigue_per_min": 0.05,
    "power_law_exponent": 0.7,
    "taxel_gain_sd": 0.2,
    "dead_taxels": 0.02,
    "stuck_taxels": 0.01,
    "pink_noise_counts": 20.0,
    "spike_rate_hz": 0.05,
    "spike_counts": 200.0,
}
_SHAPES = ("creep_tau_s", "recruitment_components", "power_law_exponent")
_CAPPED = ("creep_fraction", "hysteresis", "negative_loading", "dead_taxels")


def build_parameters(knobs: dict[str, float]) -> TMGParameters:
    """The simulator parameters of a calibration point.

    ``knobs`` maps a mechanism group (``MECHANISM_GROUPS``) to its scale on
    :data:`REFERENCE` (a group not named stays off), and any other key to the
    value of that :class:`TMGParameters` field.

    Examples
    --------
    >>> build_parameters({"sensor": 2.0, "noise_counts": 16.0}).pink_noise_counts
    40.0
    """
    values: dict[str, float] = {}
    for key, value in knobs.items():
        if key in MECHANISM_GROUPS:
            for name in MECHANISM_GROUPS[key]:
                base = REFERENCE[name]
                scaled = base if name in _SHAPES else base * value
                values[name] = min(scaled, 1.0) if name in _CAPPED else scaled
        else:
            values[key] = value
    broken = values.get("dead_taxels", 0.0) + values.get("stuck_taxels", 0.0)
    if broken > 1:  # the two share the taxels
        values["dead_taxels"] /= broken
        values["stuck_taxels"] /= broken
    return TMGParameters(**values)


#: What a knob may name: a mechanism group (its scale) or a simulator parameter.
KNOBS = tuple(sorted({*MECHANISM_GROUPS, *(f.name for f in fields(TMGParameters))}))


def checked_knobs(values: Any) -> dict[str, float]:
    """Knobs (a decoded JSON object: knob -> value) as :func:`build_parameters`
    takes them, checked: every key one of :data:`KNOBS`, every value a number, and
    the parameters they make ones the simulator takes.

    Raises
    ------
    ValueError
        Otherwise; the message says which knob and what was found.

    Examples
    --------
    >>> checked_knobs({"sensor": 2})
    {'sensor': 2.0}
    >>> checked_knobs({"session_shift": -1})  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ValueError: session_shift must be finite and >= 0; found -1.0 (from the knobs ...)
    """
    knobs = checked_numbers(values, KNOBS, "knobs")
    try:  # the simulator's own checks, before any run
        build_parameters(knobs)
    except ValueError as exc:
        raise ValueError(f"{exc} (from the knobs {knobs})") from None
    return knobs


def search_knobs(path: str) -> dict[str, float]:
    """The best knobs of a calibration search file (what ``--out`` of this
    module's search wrote), checked by :func:`checked_knobs`.

    Raises
    ------
    ValueError
        When the file cannot be read, is not such a file, or its knobs are
        refused; the message names the file and says what was found.

    Examples
    --------
    >>> import json, tempfile
    >>> from pathlib import Path
    >>> with tempfile.TemporaryDirectory() as d:
    ...     path = Path(d) / "search.json"
    ...     _ = path.write_text(json.dumps({"best": {"sensor": 2}}))
    ...     search_knobs(str(path))
    {'sensor': 2.0}
    """
    knobs = read_json_key(path, "best")
    try:
        return checked_knobs(knobs)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


@dataclass(frozen=True)
class CalibrationScore:
    """How far one parameter set is from the targets.

    Attributes
    ----------
    rmse : dict of str to list of float
        Test RMSE of each method, one per participant.
    mean, sd : dict of str to float
        Their mean and sample standard deviation (ddof = 1).
    loss : float
        Sum over methods of log(mean / target)^2 + log(sd / target)^2: zero at
        the targets, symmetric in ratios.
    within : bool
        Every mean and every spread within :data:`TOLERANCE` of its target.
    """

    rmse: dict[str, list[float]]
    mean: dict[str, float]
    sd: dict[str, float]
    loss: float
    within: bool


def _score(
    rmse: dict[str, list[float]], targets: dict[str, tuple[float, float]]
) -> CalibrationScore:
    mean = {m: float(np.mean(v)) for m, v in rmse.items()}
    sd = {m: float(np.std(v, ddof=1)) if len(v) > 1 else 0.0 for m, v in rmse.items()}
    loss, within = 0.0, True
    for m, (t_mean, t_sd) in targets.items():
        for found, target in ((mean[m], t_mean), (sd[m], t_sd)):
            # a zero spread is infinitely far from a positive target
            loss += math.log(found / target) ** 2 if found > 0 else math.inf
            within &= abs(found / target - 1) <= TOLERANCE
    return CalibrationScore(rmse, mean, sd, loss, bool(within))


def score_parameters(
    parameters: TMGParameters,
    settings: TmgSettings | None = None,
    targets: dict[str, tuple[float, float]] | None = None,
    n_jobs: int | None = None,
) -> CalibrationScore:
    """RR and GP on the simulated participants of ``parameters``, against the
    targets.

    Parameters
    ----------
    parameters : TMGParameters
    settings : TmgSettings, optional
        The comparison's settings (participants, rate, grids); its ``methods``
        must be RR and GP only, and its ``parameters`` are replaced. Default:
        ``TmgSettings(methods=("RR", "GP"))``, 9 participants at 20 Hz.
    targets : dict, optional
        Default :data:`TARGETS`.
    n_jobs : int, optional
        Participants fitted at once (:func:`tme.experiments.tmg.run_tmg`).

    Returns
    -------
    CalibrationScore

    Raises
    ------
    ValueError
        When ``settings.methods`` holds anything but RR and GP.
    """
    s = TmgSettings(methods=CALIBRATION_METHODS) if settings is None else settings
    if not set(s.methods) <= set(CALIBRATION_METHODS):
        raise ValueError(
            f"calibration fits {CALIBRATION_METHODS} only (blind to the others); "
            f"found methods {s.methods}"
        )
    targets = TARGETS if targets is None else targets
    result = run_tmg(replace(s, parameters=parameters), n_jobs=n_jobs)
    rmse = {m: [f.rmse for f in result.fits if f.method == m] for m in s.methods}
    return _score(rmse, {m: t for m, t in targets.items() if m in s.methods})


def calibrate(
    start: dict[str, float],
    search: dict[str, tuple[float, ...]],
    rounds: int = 2,
    settings: TmgSettings | None = None,
    n_jobs: int | None = None,
    log: Any = None,
    targets: dict[str, tuple[float, float]] | None = None,
) -> tuple[dict[str, float], list[dict[str, Any]]]:
    """Coordinate search over the knobs of :func:`build_parameters`: for each knob
    of ``search`` in turn, the candidate with the lowest loss is kept; ``rounds``
    passes. ``targets`` default :data:`TARGETS`.

    Returns
    -------
    dict, list of dict
        The best knobs, and every evaluation (knobs, parameters, means, spreads,
        loss) in the order it ran.
    """
    history: list[dict[str, Any]] = []

    def evaluate(knobs: dict[str, float]) -> CalibrationScore:
        p = build_parameters(knobs)
        score = score_parameters(p, settings, targets, n_jobs=n_jobs)
        entry = {"knobs": dict(knobs), "parameters": asdict(p), **asdict(score)}
        history.append(entry)
        if log is not None:
            shown = {k: entry[k] for k in ("knobs", "mean", "sd", "loss", "within")}
            log(json.dumps(shown))
        return score

    best, best_score = dict(start), evaluate(start)
    for _ in range(rounds):
        for name, values in search.items():
            for value in values:
                if best.get(name) == value:
                    continue
                candidate = {**best, name: value}
                score = evaluate(candidate)
                if score.loss < best_score.loss:
                    best, best_score = candidate, score
    return best, history


def ablation(
    knobs: dict[str, float],
    settings: TmgSettings | None = None,
    n_jobs: int | None = None,
    log: Any = None,
    targets: dict[str, tuple[float, float]] | None = None,
) -> list[dict[str, Any]]:
    """RR and GP on the set of ``knobs`` with each mechanism group switched off in
    turn (``TMGParameters.without``), and with none off (first): what each group
    does to them.

    Returns
    -------
    list of dict
        ``off`` (the group, or None), ``mean``, ``sd``, ``loss``, ``within``.
    """
    full = build_parameters(knobs)
    rows = []
    for group in (None, *MECHANISM_GROUPS):
        p = full if group is None else full.without(group)
        score = score_parameters(p, settings, targets, n_jobs=n_jobs)
        row = {"off": group, **{k: getattr(score, k) for k in ("mean", "sd")}}
        row.update(loss=score.loss, within=score.within)
        rows.append(row)
        if log is not None:
            log(json.dumps(row))
    return rows


def _search_options(
    start: str, search: str
) -> tuple[dict[str, float], dict[str, tuple[float, ...]]]:
    """``--start`` (knob -> value) and ``--search`` (knob -> values) from their
    JSON, every point the search can visit checked by :func:`checked_knobs`; a
    ValueError that names the option and says what was found."""
    decoded = []
    for option, text in (("--start", start), ("--search", search)):
        try:
            decoded.append(json.loads(text))
        except (ValueError, RecursionError) as exc:
            raise ValueError(f"argument {option}: not JSON ({exc})") from None
    try:
        first = checked_knobs(decoded[0])
    except ValueError as exc:
        raise ValueError(f"argument --start: {exc}") from None
    if not isinstance(decoded[1], dict):
        raise ValueError(
            f"argument --search: expected a JSON object of knob -> [values]; "
            f"found {search!r:.80}"
        )
    grid: dict[str, tuple[float, ...]] = {}
    for knob, values in decoded[1].items():
        if not isinstance(values, list):
            raise ValueError(
                f"argument --search: {knob}: expected a list of values; "
                f"found {values!r:.80}"
            )
        try:  # every value in place of the start's, as the search tries it
            grid[knob] = tuple(checked_knobs({**first, knob: v})[knob] for v in values)
        except ValueError as exc:
            raise ValueError(f"argument --search: {exc}") from None
    return first, grid


def main(argv: list[str] | None = None) -> int:
    """``python -m tme.experiments.tmg.calibration``: search from ``--start`` over
    ``--search`` and write every evaluation as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--start", default="{}", help="JSON: knob -> value")
    parser.add_argument("--search", default="{}", help="JSON: knob -> [values]")
    parser.add_argument("--rounds", type=int_at_least(0), default=1)
    parser.add_argument("--participants", type=int_at_least(1), default=9)
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--out", help="JSON file for the evaluations")
    parser.add_argument(
        "--reading",
        choices=tuple(READINGS),
        default="per-entry",
        help="how the published RMSE is read: over every entry (this package's "
        "metric) or per sample's activation vector (the targets divided by sqrt(6))",
    )
    parser.add_argument(
        "--ablate",
        metavar="SEARCH_JSON",
        help="instead of searching: the ablation of the best knobs of this file "
        "(what --out wrote)",
    )
    args = parser.parse_args(argv)
    targets = READINGS[args.reading]
    try:
        settings = TmgSettings(
            n_participants=args.participants, methods=CALIBRATION_METHODS
        )
    except ValueError as exc:
        parser.error(str(exc))
    # before hours of work, not after
    check_out_option(parser, args.out, [args.ablate] if args.ablate else [])
    if args.ablate:
        try:
            knobs = search_knobs(args.ablate)
        except ValueError as exc:
            parser.error(f"argument --ablate: {exc}")
        rows = ablation(knobs, settings, n_jobs=args.jobs, log=print, targets=targets)
        if args.out:
            payload = {"knobs": knobs, "reading": args.reading, "targets": targets}
            text = json.dumps({**payload, "ablation": rows}, indent=1)
            print("wrote", write_atomic(Path(args.out), text.encode()))
        return 0
    try:
        start, search = _search_options(args.start, args.search)
    except ValueError as exc:
        parser.error(str(exc))
    best, history = calibrate(
        start, search, args.rounds, settings, args.jobs, print, targets
    )
    print("best:", json.dumps(best))
    if args.out:
        payload = {"best": best, "reading": args.reading, "targets": targets}
        payload["evaluations"] = history
        text = json.dumps(payload, indent=1)
        print("wrote", write_atomic(Path(args.out), text.encode()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
