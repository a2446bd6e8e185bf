"""Command-line option types and checks shared by the ``tme`` command line
(:mod:`tme.cli`) and the experiments' own commands (``python -m
tme.experiments.tmg.adaptation`` and the like), which sit below the command line
and may not import it."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Iterable

from .files import check_output_path

__all__ = ["check_out_option", "int_at_least"]


def int_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse ``type=`` for an integer option >= ``minimum``.

    Examples
    --------
    >>> int_at_least(1)("3")
    3
    >>> int_at_least(1)("0")
    Traceback (most recent call last):
    argparse.ArgumentTypeError: must be an integer >= 1; found 0
    """

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be an integer >= {minimum}; found {text!r}"
            ) from None
        if value < minimum:
            raise argparse.ArgumentTypeError(
                f"must be an integer >= {minimum}; found {value}"
            )
        return value

    return parse


def check_out_option(
    parser: argparse.ArgumentParser, path: str | None, inputs: Iterable[str] = ()
) -> None:
    """Before any work: a usage error of ``parser`` (exit code 2) when ``--out``'s
    file ``path`` cannot be written or is one of the command's ``inputs``
    (:func:`tme.files.check_output_path`); nothing when there is no ``--out``.

    Examples
    --------
    >>> parser = argparse.ArgumentParser(prog="study")
    >>> check_out_option(parser, None)
    >>> check_out_option(parser, "/nonexistent-tme-folder/rows.json")
    Traceback (most recent call last):
    SystemExit: 2
    """
    if path is None:
        return
    try:
        check_output_path(path, inputs=list(inputs))
    except OSError as exc:
        parser.error(f"argument --out: {exc}")
