"""The argument parsing of every ``tme`` subcommand: one-line errors instead of
argparse's usage block, and the option types with their messages."""

from __future__ import annotations

import argparse
import re
from collections.abc import Callable
from typing import Any

import numpy as np

from ..options import int_at_least

__all__ = [
    "QUIET_HELP",
    "SEED_HELP",
    "SEED_MAX",
    "CliError",
    "Parser",
    "UsageError",
    "add_subcommand",
    "fraction",
    "int_at_least",
    "int_at_least_or_auto",
    "non_negative_float",
    "one_line",
    "random_seed",
    "sample_shape",
]

#: Largest seed: numpy.random.RandomState, which scikit-learn seeds, takes 32 bits.
SEED_MAX = 2**32 - 1
SEED_HELP = "random seed: the same seed gives the same run (default: 0)"
QUIET_HELP = "no progress bars and no report (default: off)"


class CliError(Exception):
    """A problem to report as one line, with exit status 2."""


class UsageError(CliError):
    """A bad command line, found by argparse; ``prog`` is the (sub)command."""

    def __init__(self, prog: str, message: str) -> None:
        super().__init__(message)
        self.prog = prog


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors that :func:`tme.cli.main` reports (exit 2).

    argparse prints the whole usage block and exits; a mistyped option should cost
    one line, and ``main()`` called from Python should return rather than exit.
    """

    def error(self, message: str) -> Any:  # type: ignore[override]
        # "argument --calls: must be ..." reads better as "--calls must be ..."
        found = re.match(r"argument (\S+): (must .*)", message, flags=re.S)
        if found:
            message = f"{found.group(1).split('/')[-1]} {found.group(2)}"
        raise UsageError(self.prog, f"{message} (see: {self.prog} --help)")


def add_subcommand(sub: Any, name: str, summary: str, details: str = "") -> Any:
    """A subcommand of ``sub`` (a subparsers action), its summary as description."""
    return sub.add_parser(
        name,
        help=summary,
        description=summary[0].upper() + summary[1:] + "." + details,
    )


def one_line(text: str, limit: int = 400) -> str:
    """The first non-empty line of a message, at most ``limit`` characters.

    Some messages of numpy and scikit-learn go on to print the whole array (one
    complex X gave 321 lines); the first line says what is wrong.

    Examples
    --------
    >>> one_line("bad value\\n[1, 2, 3]")
    'bad value'
    """
    lines = [ln.strip() for ln in str(text).splitlines() if ln.strip()]
    line = lines[0] if lines else str(text)
    return line if len(line) <= limit else line[: limit - 3] + "..."


def int_at_least_or_auto(minimum: int) -> Callable[[str], int | str]:
    """An argparse ``type=`` for an integer option >= ``minimum``, or ``auto``."""
    integer = int_at_least(minimum)

    def parse(text: str) -> int | str:
        if text == "auto":
            return text
        try:
            return integer(text)
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(
                f"must be an integer >= {minimum} or 'auto'; found {text!r}"
            ) from None

    return parse


def random_seed(text: str) -> int:
    """An argparse ``type=`` for a random seed, as numpy accepts it."""
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or not 0 <= value <= SEED_MAX:
        raise argparse.ArgumentTypeError(
            f"must be an integer from 0 to {SEED_MAX}; found {text!r}"
        )
    return value


def _float_where(text: str, accept: Callable[[float], bool], expected: str) -> float:
    """``text`` as a float that ``accept`` takes, else an ArgumentTypeError saying
    ``must be {expected}``; text that is no number counts as NaN."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not accept(value):
        raise argparse.ArgumentTypeError(f"must be {expected}; found {text!r}")
    return value


def fraction(text: str) -> float:
    """An argparse ``type=`` for a number strictly between 0 and 1."""
    return _float_where(
        text, lambda v: 0 < v < 1, "a number between 0 and 1 (both excluded)"
    )


def non_negative_float(text: str) -> float:
    """An argparse ``type=`` for a finite number >= 0 (penalties, tolerances)."""
    return _float_where(
        text, lambda v: bool(np.isfinite(v)) and v >= 0, "a finite number >= 0"
    )


def sample_shape(text: str) -> tuple[int, ...]:
    """An argparse ``type=`` for a sample shape such as ``8x40``."""
    try:
        shape = tuple(int(v) for v in text.lower().replace(",", "x").split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a shape like 8x40, found {text!r}"
        ) from None
    if not shape or min(shape) < 1:
        raise argparse.ArgumentTypeError(
            f"expected positive dimensions like 8x40, found {text!r}"
        )
    return shape
