"""What ``tme fit`` shows of a fit that chooses on held-out samples: a progress bar
over the candidates while it runs and the table of what was tried after."""

from __future__ import annotations

import argparse
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from ..selection import Candidate, reporting

__all__ = ["candidate_bound", "candidate_table", "showing_candidates"]

COLUMNS = (
    "step",
    "experts",
    "gate rank",
    "expert ranks",
    "held-out log-lik. / sample",
    "held-out RMSE",
    "BIC (fitted part)",
    "seconds",
    "chosen",
)


def candidate_bound(args: argparse.Namespace) -> int:
    """The most candidates a ``tme fit`` of these options can score (the search
    over the number of experts may stop sooner).

    Examples
    --------
    >>> ns = argparse.Namespace(experts=2, rank="auto", gate_rank=1, n_init=1,
    ...                         max_rank=3, max_experts=8)
    >>> candidate_bound(ns)
    7
    >>> candidate_bound(argparse.Namespace(experts="auto", rank=1, gate_rank=1,
    ...                                    n_init=1, max_rank=3, max_experts=4))
    8
    """
    starts = args.n_init if args.n_init > 1 else 0
    per_fit = starts + 1  # a row per start, and one for the fit kept
    k = args.max_experts if args.experts == "auto" else args.experts
    ranks_auto = "auto" in (args.rank, args.gate_rank)
    if args.experts == "auto":
        total = args.max_experts * per_fit
        # from 3 experts on, the split start: its row, and the first start's
        # when it was the only one
        total += max(0, args.max_experts - 2) * (1 if starts else 2)
    else:
        total = 0 if ranks_auto else starts
    if ranks_auto:
        total += per_fit
        total += args.max_rank * (args.gate_rank == "auto")
        total += args.max_rank * k * (args.rank == "auto")
    return total


def _row(c: Candidate) -> list[str]:
    return [
        c.step,
        str(c.n_experts),
        str(c.gate_rank),
        ", ".join(str(r) for r in c.expert_ranks),
        f"{c.held_out:.4f} +- {c.held_out_se:.4f}",
        f"{c.held_out_rmse:.4g}",
        f"{c.bic:.1f}",
        f"{c.seconds:.2f}",
        "yes" if c.chosen else "",
    ]


def candidate_table(rows: Sequence[dict[str, Any]]) -> str:
    """``selection_`` as a markdown table.

    Examples
    --------
    >>> row = dict(step="experts", n_experts=2, gate_rank=1, expert_ranks=[1, 1],
    ...            held_out=-1.5, held_out_se=0.02, held_out_rmse=0.25, bic=300.0,
    ...            seconds=0.1, chosen=True)
    >>> print(candidate_table([row]).splitlines()[2])
    | experts | 2 | 1 | 1, 1 | -1.5000 +- 0.0200 | 0.25 | 300.0 | 0.10 | yes |
    """
    from ..experiments.common import markdown_table

    cands = [Candidate(**{**r, "expert_ranks": tuple(r["expert_ranks"])}) for r in rows]
    return markdown_table(COLUMNS, [_row(c) for c in cands])


@contextmanager
def showing_candidates(total: int, quiet: bool) -> Iterator[None]:
    """A progress bar over the candidates of the fits run in the block, each
    candidate a line above it as it is scored."""
    from ..experiments.common import progress_lines

    with progress_lines(total, "candidates", quiet=quiet) as progress:

        def show(c: Candidate) -> None:
            progress(
                f"{c.step}: {c.n_experts} expert(s), gate rank {c.gate_rank}, "
                f"expert ranks {list(c.expert_ranks)}: held-out "
                f"{c.held_out:.4f} +- {c.held_out_se:.4f} per sample, RMSE "
                f"{c.held_out_rmse:.4g}, "
                f"{c.seconds:.2f} s"
            )

        with reporting(show):
            yield
