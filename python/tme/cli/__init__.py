"""The ``tme`` command line: model files (fit, predict, inspect, bench, export,
calibrate), the demo and the paper's experiments; a failure caused by the user is
one line and exit status 2."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from .. import __version__
from ..exceptions import TmeError
from .calibrate import add_calibrate_command
from .experiments import add_experiment_commands
from .export import add_export_command
from .models import add_model_commands
from .parsing import CliError, Parser, UsageError, one_line

__all__ = ["CliError", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tme`` (exposed for the documentation and tests).

    Returns
    -------
    argparse.ArgumentParser
        Its ``error`` raises instead of exiting, for :func:`main` to report in one
        line; every option's help states its default.
    """
    parser = Parser(
        prog="tme",
        description="Tensor-variate mixture of experts: fit, predict and inspect "
        "model files, and rerun the paper's experiments on simulated data.",
    )
    parser.add_argument("--version", action="version", version=__version__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_experiment_commands(sub)
    add_model_commands(sub)
    add_export_command(sub)
    add_calibrate_command(sub)
    return parser


def _quiet_stdout() -> None:
    """Point stdout at /dev/null after a broken pipe (``tme predict ... | head``).

    The Python documentation's recipe (signal module, "Note on SIGPIPE"): without
    it, the interpreter's last flush of stdout raises BrokenPipeError again.
    """
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):  # stdout without a file descriptor (tests)
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``tme`` with ``argv`` (default: the process arguments); the exit status.

    0 on success; 2 for a bad command line, input or output, after one line on
    stderr (never a traceback); 130 after Ctrl-C (SIGINT); 141 when stdout is a
    pipe closed early (128 + SIGPIPE, what the shell reports for other programs in
    that case). Outputs are checked before any work starts and written atomically,
    so a failure or Ctrl-C leaves no partial file.

    Examples
    --------
    >>> main(["inspect", "no-such-file.tme"])
    2
    """
    prog = "tme"
    try:
        try:
            args = build_parser().parse_args(argv)
            prog = f"tme {args.command}"
            status = int(args.run(args))
            sys.stdout.flush()  # inside the try: a closed pipe fails here
            return status
        except BrokenPipeError:
            _quiet_stdout()
            return 141
    except KeyboardInterrupt:
        # Outputs are written atomically: nothing partial is left behind.
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except UsageError as exc:
        print(f"{exc.prog}: error: {exc}", file=sys.stderr)
    except FileNotFoundError as exc:
        name = exc.filename or str(exc)
        print(f"{prog}: error: {name}: no such file", file=sys.stderr)
    except (CliError, TmeError, ValueError, TypeError, OSError) as exc:
        print(f"{prog}: error: {one_line(str(exc))}", file=sys.stderr)
    except MemoryError as exc:
        print(f"{prog}: error: not enough memory ({exc})", file=sys.stderr)
    except ImportError as exc:
        print(
            f"{prog}: error: the compiled module is missing ({exc}); "
            "reinstall tme with pip",
            file=sys.stderr,
        )
    return 2
