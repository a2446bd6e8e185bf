"""Recalibration on re-donned sessions: each method trained on one session and
tested on the transitions of the same session, of a second session with the
bracelet re-donned as it is, and of that session after recalibration from its
9.9 s calibration recording: by registration against the training recording,
against the same short recording made in the first session (as it is, and aligned
to the training recording), and by the model's own error (docs/adaptation.md).

Run ``python -m tme.experiments.tmg.adaptation --help``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...control import Controller
from ...datasets.tmg import (
    MECHANISM_GROUPS,
    N_ALONG,
    N_AROUND,
    SIMULATORS,
    preprocess,
    simulate_calibration,
    simulate_redonned,
)
from ...files import write_atomic
from ...io import read_model
from ...loading import from_model_file
from ...novelty import with_novelty
from ...options import check_out_option, int_at_least
from ...parallel import iter_tasks
from ...recalibration import recalibrate, with_reference
from ...validation import check_int
from ..common import method_inputs, rmse
from ..teleop.trial import controller_config
from .methods import ParticipantData, cv_groups, fit_estimator
from .settings import (
    TmgSettings,
    parameter_option,
    read_json_key,
    simulator_parameters,
)

__all__ = ["ADAPTED_METHODS", "adaptation_table", "guarded_rmse", "run_adaptation"]

#: Methods whose models recalibration adapts.
ADAPTED_METHODS = ("RR", "TME")
_FRAME = (N_ALONG, N_AROUND)
_COLUMNS = (
    "same_session",
    "redonned",
    "recalibrated",
    "recalibrated_by_reference",
    "recalibrated_aligned",
    "recalibrated_by_error",
    "online_same_session",
    "online",
)
#: The longest delay of the cue tried for a recording's patterns (seconds): the
#: participant's reaction, the contraction's rise and the 1 Hz low-pass.
MAX_DELAY_S = 1.5


def online_rmse(
    model: bytes,
    frames: NDArray,
    targets: NDArray,
    scored: NDArray,
    rate_hz: float,
    rows: int,
) -> tuple[float, tuple[float, float]]:
    """The RMSE on the samples ``scored`` of the activations that the Rust control
    loop predicts for ``frames`` in order, with its online adaptation on (default
    settings; docs/control.md, "Online adaptation"), and its final shift estimate.
    ``frames`` are model inputs (no filter, scale 1); ``model`` keeps a novelty
    score."""
    # the command mapping does not touch the activations scored here
    config = controller_config(
        rate_hz,
        holding=False,
        cutoff_hz=None,
        arm_gain=0.5,
        max_velocity=1.0,
        hand_gain=0.5,
    )
    config["adaptation"] = {"enabled": True, "rows": rows}
    ctrl = Controller(model, config)
    predicted = np.empty(targets.shape)
    for i, frame in enumerate(frames.reshape(len(frames), -1)):
        ctrl.step(frame)
        predicted[i] = ctrl.activations
    shift = ctrl.shift
    assert shift is not None  # the adaptation is on
    return rmse(predicted[scored], targets[scored]), shift


def _participant(p: int, s: TmgSettings, methods: tuple[str, ...]) -> list[dict]:
    """Every method of ``methods`` for participant ``p`` (one joblib task)."""
    first, second, donning = simulate_redonned(p, s.rate_hz, s.seed, s.parameters)
    cal = simulate_calibration(p, donning, s.rate_hz, s.seed, s.parameters)
    ref = simulate_calibration(p, None, s.rate_hz, s.seed, s.parameters)
    x1 = preprocess(first, center=False)
    mean = x1.mean(axis=0)  # a model in use centres with what it was trained on
    plateau = first.phase != "transition"
    centred = x1[plateau] - mean
    scale = float(centred.std()) or 1.0
    stamps = first.timestamps[plateau]
    data = ParticipantData(
        centred / scale,
        first.stimulus[plateau],
        first.movement[plateau],
        cv_groups(stamps, s.cv_folds),
        (x1[~plateau] - mean) / scale,
    )
    t2 = second.phase == "transition"
    x2_all = (preprocess(second, center=False) - mean) / scale
    x2, y2 = x2_all[t2], second.stimulus[t2]
    x_cal = (preprocess(cal, center=False) - mean) / scale
    x_ref = (preprocess(ref, center=False) - mean) / scale
    delay = round(MAX_DELAY_S * s.rate_hz)
    x_train = (x1 - mean) / scale  # every sample of the training recording
    rows = []
    for method in methods:
        fitted = fit_estimator(method, data, s)
        est = fitted.estimator
        frame = _FRAME if method == "RR" else None
        kept = with_reference(est, x_train, first.stimulus, frame, delay)
        adapted_bytes, found = recalibrate(
            kept, x_cal, cal.stimulus, frame_shape=frame, max_delay=delay
        )
        adapted = from_model_file(read_model(adapted_bytes))
        short = with_reference(est, x_ref, ref.stimulus, frame, delay)
        by_reference, found_by_reference = recalibrate(
            short,
            x_cal,
            cal.stimulus,
            frame_shape=frame,
            max_delay=delay,
            fit_gain=True,
        )
        adapted_by_reference = from_model_file(read_model(by_reference))
        aligned = with_reference(
            est, x_ref, ref.stimulus, frame, delay, (x_train, first.stimulus)
        )
        by_aligned, found_aligned = recalibrate(
            aligned,
            x_cal,
            cal.stimulus,
            frame_shape=frame,
            max_delay=delay,
            fit_gain=True,
        )
        adapted_aligned = from_model_file(read_model(by_aligned))
        by_error, found_by_error = recalibrate(
            est, x_cal, cal.stimulus, frame_shape=frame, method="prediction"
        )
        adapted_by_error = from_model_file(read_model(by_error))
        guarded = with_novelty(est, method_inputs(method, data.X_train))
        online_same, _ = online_rmse(
            guarded, x_train, first.stimulus, ~plateau, s.rate_hz, N_ALONG
        )
        online, shift = online_rmse(
            guarded, x2_all, second.stimulus, t2, s.rate_hz, N_ALONG
        )
        rows.append(
            {
                "participant": p,
                "method": method,
                "same_session": rmse(
                    est.predict(method_inputs(method, data.X_test)),
                    first.stimulus[~plateau],
                ),
                "redonned": rmse(est.predict(method_inputs(method, x2)), y2),
                "recalibrated": rmse(adapted.predict(method_inputs(method, x2)), y2),
                "recalibrated_by_reference": rmse(
                    adapted_by_reference.predict(method_inputs(method, x2)), y2
                ),
                "recalibrated_aligned": rmse(
                    adapted_aligned.predict(method_inputs(method, x2)), y2
                ),
                "recalibrated_by_error": rmse(
                    adapted_by_error.predict(method_inputs(method, x2)), y2
                ),
                "online_same_session": online_same,
                "online": online,
                "online_shift": list(shift),
                "donning": donning._asdict(),
                "found": asdict(found),
                "found_by_reference": asdict(found_by_reference),
                "found_aligned": asdict(found_aligned),
                "found_by_error": asdict(found_by_error),
                "hyperparameters": fitted.hyperparameters,
            }
        )
    return rows


def run_adaptation(
    settings: TmgSettings | None = None,
    methods: tuple[str, ...] = ADAPTED_METHODS,
    n_jobs: int | None = None,
    first: int = 0,
) -> list[dict[str, Any]]:
    """Every method of ``methods`` on every participant of ``settings``.

    Parameters
    ----------
    settings : TmgSettings, optional
        Participants, rate, seed, simulator parameters and the CV grids (its
        ``split`` and ``methods`` are not used). Default ``TmgSettings()``.
    methods : tuple of str
        Any of :data:`ADAPTED_METHODS`.
    n_jobs : int, optional
        Participants at once (:mod:`tme.parallel`).
    first : int
        The first participant: the study runs participants ``first`` to ``first +
        settings.n_participants - 1`` (each participant's draws depend on its
        number and the seed only, so a later range holds new participants).

    Returns
    -------
    list of dict
        Per participant and method: the test RMSE on the transitions of the same
        session, of the re-donned session, and of the re-donned session after
        recalibration by registration against the training recording
        (``recalibrated``), against the short protocol recorded in the first
        session (``recalibrated_by_reference``, with the gain fitted), against
        that recording aligned to the training recording
        (``recalibrated_aligned``, with the gain fitted) and by the model's error
        (``recalibrated_by_error``); with the online adaptation of the Rust
        control loop, unlabelled, on the whole same session
        (``online_same_session``) and re-donned session (``online``, and its
        final ``online_shift``); the donning; what each recalibration found; the
        chosen hyperparameters.
    """
    s = TmgSettings() if settings is None else settings
    first = check_int("first", first, 0)
    unknown = [m for m in methods if m not in ADAPTED_METHODS]
    if unknown or not methods:
        raise ValueError(f"methods must be among {ADAPTED_METHODS}; found {methods}")
    tasks = [(p, s, tuple(methods)) for p in range(first, first + s.n_participants)]
    return [row for rows in iter_tasks(_participant, tasks, n_jobs) for row in rows]


def guarded_rmse(row: dict[str, Any]) -> float:
    """The re-donned session's RMSE with the guarded recalibration.

    The recalibration on the aligned short reference is kept only where it
    lowered the model's error on the calibration recording itself
    (``rmse_after < rmse_before``), which a user can check without the
    session's targets; elsewhere it is refused and the re-donned RMSE stands.

    Parameters
    ----------
    row : dict
        A row of :func:`run_adaptation`.

    Returns
    -------
    float
        ``row["recalibrated_aligned"]`` or ``row["redonned"]``.

    Examples
    --------
    >>> row = {"redonned": 0.3, "recalibrated_aligned": 0.2,
    ...        "found_aligned": {"rmse_before": 0.5, "rmse_after": 0.4}}
    >>> guarded_rmse(row)
    0.2
    """
    found = row["found_aligned"]
    if found["rmse_after"] < found["rmse_before"]:
        return float(row["recalibrated_aligned"])
    return float(row["redonned"])


def adaptation_table(rows: list[dict[str, Any]]) -> str:
    """Mean +- s.d. (ddof = 1) over participants of each RMSE (the guarded one of
    :func:`guarded_rmse` among them), and the ratio of the recalibrated (on the
    aligned short reference) to the same-session RMSE, per method, as markdown."""
    lines = [
        "| method | same session | re-donned | registration on the training "
        "recording | on a short reference | on a short reference aligned to the "
        "training recording | model error | online, same session | online, "
        "re-donned | aligned, kept where it lowers the calibration recording's "
        "error | aligned / same session |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for method in dict.fromkeys(r["method"] for r in rows):
        mine = [r for r in rows if r["method"] == method]
        cells = []
        for key in (*_COLUMNS, "guarded"):
            v = np.array(
                [guarded_rmse(r) if key == "guarded" else r[key] for r in mine]
            )
            sd = float(np.std(v, ddof=1)) if len(v) > 1 else 0.0
            cells.append(f"{v.mean():.4f} +- {sd:.4f}")
        ratio = np.array([r["recalibrated_aligned"] / r["same_session"] for r in mine])
        cells.append(f"{ratio.mean():.3f} (max {ratio.max():.3f})")
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    chosen = parser.add_mutually_exclusive_group()
    chosen.add_argument(
        "--knobs",
        metavar="SEARCH_JSON",
        help="a calibration search file whose 'best' knobs make the simulator "
        "(default: the set of --simulator)",
    )
    chosen.add_argument(
        "--simulator",
        choices=tuple(SIMULATORS),
        help="the simulator's parameter set (default: calibrated)",
    )
    parser.add_argument(
        "--parameters",
        metavar="JSON",
        type=parameter_option,
        help="changes to the chosen set, a JSON object of TMGParameters fields, "
        "e.g. '{\"session_shift\": 0}'; not a field of a group given to "
        "--without (default: none)",
    )
    parser.add_argument(
        "--without",
        action="append",
        choices=tuple(MECHANISM_GROUPS),
        metavar="GROUP",
        help="switch a mechanism group of the chosen set off, for an ablation "
        f"(repeatable; one of {', '.join(MECHANISM_GROUPS)}; default: none)",
    )
    parser.add_argument(
        "--participants",
        type=int_at_least(1),
        help="how many participants (default: 9)",
    )
    parser.add_argument(
        "--first-participant",
        type=int_at_least(0),
        help="the number of the first participant (default: 0)",
    )
    parser.add_argument(
        "--jobs",
        type=int,
        help="participants at once (default: one at a time)",
    )
    parser.add_argument(
        "--out",
        metavar="ROWS_JSON",
        help="JSON file for the rows, checked before the run (default: none)",
    )
    parser.add_argument(
        "--table",
        metavar="ROWS_JSON",
        help="print the table of the rows that an earlier run wrote with --out, "
        "and run nothing (no other option goes with it)",
    )
    return parser


def _stored_table(path: str) -> str:
    """The table of the rows file at ``path``; a ValueError that says why not."""
    rows = read_json_key(path, "rows")
    try:
        return adaptation_table(rows)
    except KeyError as exc:
        raise ValueError(
            f"{path}: a row has no {exc.args[0]!r}: not written by --out of this "
            "version (the guarded column needs 'found_aligned')"
        ) from None
    except (TypeError, ValueError, AttributeError) as exc:
        raise ValueError(f"{path}: its rows are not --out's rows ({exc})") from None


def _settings(args: argparse.Namespace) -> TmgSettings:
    """The run's settings from its options; a ValueError says what is refused."""
    from .calibration import build_parameters, search_knobs

    changes = args.parameters or {}
    for group in args.without or ():
        # applied after --parameters, --without would undo such a change unseen
        clash = sorted(set(changes) & set(MECHANISM_GROUPS[group]))
        if clash:
            raise ValueError(
                f"argument --parameters: {', '.join(clash)}: in the group "
                f"{group!r}, which --without switches off"
            )
    if args.knobs:
        try:
            knobs = search_knobs(args.knobs)
        except ValueError as exc:
            raise ValueError(f"argument --knobs: {exc}") from None
        name = f"set of {args.knobs}"
    else:
        name = f"{args.simulator or 'calibrated'} set"
    try:
        if args.knobs:
            parameters = replace(build_parameters(knobs), **changes)
        else:
            parameters = simulator_parameters(args.simulator or "calibrated", changes)
    except ValueError as exc:
        raise ValueError(f"argument --parameters: in the {name}, {exc}") from None
    for group in args.without or ():
        parameters = parameters.without(group)
    n = 9 if args.participants is None else args.participants
    return TmgSettings(n_participants=n, parameters=parameters)


def main(argv: list[str] | None = None) -> int:
    """``python -m tme.experiments.tmg.adaptation``: prints the table, writes the
    rows as JSON."""
    parser = _parser()
    args = parser.parse_args(argv)
    if args.table is not None:
        given = [
            option
            for option, value in vars(args).items()
            if option != "table" and value is not None
        ]
        if given:
            parser.error(
                "argument --table: runs nothing, so it takes no other option; "
                f"found --{', --'.join(g.replace('_', '-') for g in given)}"
            )
        try:
            print(_stored_table(args.table))
        except ValueError as exc:
            parser.error(f"argument --table: {exc}")
        return 0
    try:
        s = _settings(args)
    except ValueError as exc:
        parser.error(str(exc))
    # before minutes of work, not after
    check_out_option(parser, args.out, [args.knobs] if args.knobs else [])
    first = args.first_participant or 0
    rows = run_adaptation(s, n_jobs=args.jobs, first=first)
    print(adaptation_table(rows))
    if args.out is not None:
        payload = {
            "knobs": args.knobs,
            "simulator": None if args.knobs else args.simulator or "calibrated",
            "parameters": args.parameters or {},
            "without": args.without or [],
            "first_participant": first,
            "rows": rows,
        }
        text = json.dumps(payload, indent=1)
        print("wrote", write_atomic(Path(args.out), text.encode()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
