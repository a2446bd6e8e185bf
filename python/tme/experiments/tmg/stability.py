"""Ranking stability: the five methods on one simulator set and on its variants with
each mechanism group switched off in turn, and which orderings of the methods hold
in every variant (docs/reproduction.md, "Ranking stability").

Run ``python -m tme.experiments.tmg.stability --help``.
"""

from __future__ import annotations

import argparse
import itertools
import json
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ...datasets.tmg import MECHANISM_GROUPS, TMGParameters
from ...files import write_atomic
from ...options import check_out_option, int_at_least
from .calibration import build_parameters, search_knobs
from .settings import METHODS, SPLITS, TmgSettings
from .study import run_tmg

__all__ = ["conclusions", "run_stability", "stability_table", "variants"]


def variants(parameters: TMGParameters) -> list[tuple[str, TMGParameters]]:
    """The set itself (``"all"``) and, for each mechanism group it uses, the set
    with that group off (``"<group> off"``).

    Examples
    --------
    >>> from tme.datasets.tmg import TMGParameters
    >>> [name for name, _ in variants(TMGParameters(drift_counts_per_min=5.0))]
    ['all', 'nonstationarity off']
    """
    found = [("all", parameters)]
    for group in MECHANISM_GROUPS:
        if parameters.uses(group):
            found.append((f"{group} off", parameters.without(group)))
    return found


def run_stability(
    parameters: TMGParameters,
    settings: TmgSettings | None = None,
    n_jobs: int | None = None,
    log: Any = None,
) -> list[dict[str, Any]]:
    """Every method of ``settings`` on every variant of ``parameters``.

    Returns
    -------
    list of dict
        Per variant: ``variant``, ``rmse`` (method -> one test RMSE per
        participant), ``hyperparameters`` (method -> the chosen ones per
        participant) and ``seconds``.
    """
    s = TmgSettings() if settings is None else settings
    rows = []
    for name, p in variants(parameters):
        result = run_tmg(replace(s, parameters=p), n_jobs=n_jobs)
        row = {
            "variant": name,
            "rmse": {m: result.rmse(m).tolist() for m in s.methods},
            "hyperparameters": {
                m: [f.hyperparameters for f in result.fits_of(m)] for m in s.methods
            },
            "seconds": result.total_time,
        }
        rows.append(row)
        if log is not None:
            log(json.dumps({k: row[k] for k in ("variant", "rmse", "seconds")}))
    return rows


def conclusions(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """For each pair of methods, in how many variants the first has the lower
    mean test RMSE, and on how many participants in all (summed over variants).

    A conclusion "A better than B" *survives* when A's mean is lower in every
    variant.

    Examples
    --------
    >>> rows = [{"variant": "all", "rmse": {"RR": [0.3, 0.4], "GP": [0.2, 0.4]}},
    ...         {"variant": "x off", "rmse": {"RR": [0.3, 0.3], "GP": [0.2, 0.2]}}]
    >>> [(c["better"], c["worse"], c["variants"], c["survives"])
    ...  for c in conclusions(rows)]
    [('GP', 'RR', 2, True)]
    """
    methods = list(rows[0]["rmse"])
    found = []
    for a, b in itertools.combinations(methods, 2):
        means = [(np.mean(r["rmse"][a]), np.mean(r["rmse"][b])) for r in rows]
        a_wins = sum(ma < mb for ma, mb in means)
        better, worse = (a, b) if a_wins * 2 >= len(rows) else (b, a)
        n_var = sum(
            np.mean(r["rmse"][better]) < np.mean(r["rmse"][worse]) for r in rows
        )
        n_part = sum(
            int(np.sum(np.asarray(r["rmse"][better]) < np.asarray(r["rmse"][worse])))
            for r in rows
        )
        total = sum(len(r["rmse"][better]) for r in rows)
        found.append(
            {
                "better": better,
                "worse": worse,
                "variants": int(n_var),
                "of_variants": len(rows),
                "participants": n_part,
                "of_participants": total,
                "survives": bool(n_var == len(rows)),
            }
        )
    return found


def stability_table(rows: list[dict[str, Any]]) -> str:
    """Mean +- s.d. (ddof = 1) of each method's test RMSE per variant, and the
    methods in order, as markdown."""
    methods = list(rows[0]["rmse"])
    lines = [
        "| variant | " + " | ".join(methods) + " | order (best first) |",
        "| --- | " + " | ".join("---" for _ in methods) + " | --- |",
    ]
    for r in rows:
        cells = []
        for m in methods:
            v = np.asarray(r["rmse"][m])
            sd = float(np.std(v, ddof=1)) if v.size > 1 else 0.0
            cells.append(f"{v.mean():.4f} +- {sd:.4f}")
        order = sorted(methods, key=lambda m: float(np.mean(r["rmse"][m])))
        lines.append(
            f"| {r['variant']} | " + " | ".join(cells) + f" | {' < '.join(order)} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m tme.experiments.tmg.stability``: the five methods on a set and its
    variants; prints the table and the conclusions, writes them as JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--knobs",
        required=True,
        metavar="SEARCH_JSON",
        help="the calibration search file whose 'best' knobs make the set",
    )
    parser.add_argument("--participants", type=int_at_least(1), default=9)
    parser.add_argument("--split", choices=SPLITS, default="paper")
    parser.add_argument("--methods", default=",".join(METHODS))
    parser.add_argument("--jobs", type=int, default=None)
    parser.add_argument("--out", help="JSON file for the runs and conclusions")
    args = parser.parse_args(argv)
    try:
        knobs = search_knobs(args.knobs)
    except ValueError as exc:
        parser.error(f"argument --knobs: {exc}")
    try:
        settings = TmgSettings(
            n_participants=args.participants,
            methods=tuple(args.methods.split(",")),
            split=args.split,
        )
    except ValueError as exc:
        parser.error(str(exc))
    check_out_option(parser, args.out, [args.knobs])  # before an hour of work
    rows = run_stability(build_parameters(knobs), settings, n_jobs=args.jobs, log=print)
    found = conclusions(rows)
    print(stability_table(rows))
    for c in found:
        print(
            f"{c['better']} better than {c['worse']}: {c['variants']} of "
            f"{c['of_variants']} variants, {c['participants']} of "
            f"{c['of_participants']} participant-variants"
            + (" (survives)" if c["survives"] else "")
        )
    if args.out:
        payload = {
            "knobs": knobs,
            "split": args.split,
            "runs": rows,
            "conclusions": found,
        }
        text = json.dumps(payload, indent=1)
        print("wrote", write_atomic(Path(args.out), text.encode()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
