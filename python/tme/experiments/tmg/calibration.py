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
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ...datasets.tmg import TMGParameters
from ...files import write_atomic
from .settings import TmgSettings
from .study import run_tmg

__all__ = [
    "CALIBRATION_METHODS",
    "TARGETS",
    "TOLERANCE",
    "CalibrationScore",
    "calibrate",
    "score_parameters",
]

#: Mean and between-participant s.d. of the test RMSE (activations on the
#: stimulus's 0-1 scale) over 9 participants, as the earlier study of the same
#: bracelet data reported them (docs/sources.md, "Tactile myography").
TARGETS: dict[str, tuple[float, float]] = {"RR": (0.41, 0.23), "GP": (0.31, 0.05)}
#: A mean or a spread is matched when within this relative distance of its target.
TOLERANCE = 0.20
#: The only methods calibration may fit.
CALIBRATION_METHODS = ("RR", "GP")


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
    start: TMGParameters,
    search: dict[str, tuple[float, ...]],
    rounds: int = 2,
    settings: TmgSettings | None = None,
    n_jobs: int | None = None,
    log: Any = None,
) -> tuple[TMGParameters, list[dict[str, Any]]]:
    """Coordinate search: for each parameter of ``search`` in turn, the value of
    its candidates with the lowest loss is kept; ``rounds`` passes.

    Returns
    -------
    TMGParameters, list of dict
        The best set, and every evaluation (parameters, means, spreads, loss) in
        the order it ran.
    """
    history: list[dict[str, Any]] = []

    def evaluate(p: TMGParameters) -> CalibrationScore:
        score = score_parameters(p, settings, n_jobs=n_jobs)
        entry = {"parameters": asdict(p), **asdict(score)}
        history.append(entry)
        if log is not None:
            log(json.dumps({k: entry[k] for k in ("mean", "sd", "loss", "within")}))
        return score

    best, best_score = start, evaluate(start)
    for _ in range(rounds):
        for name, values in search.items():
            for value in values:
                if getattr(best, name) == value:
                    continue
                candidate = replace(best, **{name: value})
                score = evaluate(candidate)
                if score.loss < best_score.loss:
                    best, best_score = candidate, score
    return best, history


def main(argv: list[str] | None = None) -> int:
    """``python -m tme.experiments.tmg.calibration``: score one parameter set, or
    search, and write the evaluations as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parameters", default="{}", help="start: JSON object")
    parser.add_argument("--search", default="{}", help="JSON: name -> [values]")
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--participants", type=int, default=9)
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--out", help="JSON file for the evaluations")
    args = parser.parse_args(argv)
    from .settings import parameters_from_json

    start = parameters_from_json(args.parameters)
    search = {k: tuple(v) for k, v in json.loads(args.search).items()}
    settings = TmgSettings(
        n_participants=args.participants, methods=CALIBRATION_METHODS
    )
    best, history = calibrate(
        start, search, args.rounds, settings, n_jobs=args.jobs, log=print
    )
    print("best:", json.dumps(asdict(best)))
    if args.out:
        text = json.dumps({"best": asdict(best), "evaluations": history}, indent=1)
        print("wrote", write_atomic(Path(args.out), text.encode()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
