"""The experiment subcommands of ``tme`` (``demo``, ``reproduce shapes|tmg|hdemg``,
``teleop``), in one table: each declares its options once and builds its settings."""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..files import check_output_path
from ..parallel import workers
from .parsing import (
    QUIET_HELP,
    SEED_HELP,
    CliError,
    UsageError,
    add_subcommand,
    int_at_least,
    random_seed,
)

__all__ = ["EXPERIMENTS", "Experiment", "Option", "add_experiment_commands"]


@dataclass(frozen=True)
class Option:
    """One option of a subcommand: its flags and the keywords of ``add_argument``."""

    flags: tuple[str, ...]
    keywords: dict[str, Any] = field(default_factory=dict)


def _option(*flags: str, **keywords: Any) -> Option:
    return Option(flags, keywords)


def _quick(what: str) -> Option:
    return _option("--quick", action="store_true", help=f"{what} (default: off)")


def _out(what: str) -> Option:
    return _option("--out", help=f"folder for {what} (default: none, nothing written)")


_SEED = _option("--seed", type=random_seed, default=0, help=SEED_HELP)
_JOBS = _option(
    "--jobs",
    type=int_at_least(1),
    metavar="N",
    help="participants (and other independent fits) run at once on this machine, "
    "or in flight on the cluster of --scheduler (default: 1; the results do not "
    "depend on it)",
)
_SCHEDULER = _option(
    "--scheduler",
    metavar="ADDRESS",
    help="run the independent fits on the Dask cluster whose scheduler listens at "
    "ADDRESS, e.g. tcp://10.0.0.5:8786 (needs tme[distributed]; default: this "
    "machine)",
)
_QUIET = _option("--quiet", action="store_true", help=QUIET_HELP)


@dataclass(frozen=True)
class Experiment:
    """One experiment subcommand.

    Attributes
    ----------
    words : tuple of str
        The subcommand, e.g. ``("reproduce", "shapes")``.
    summary : str
        One line for the help (with a running time, the machine named).
    options : tuple of Option
    run : callable
        ``run(args)``: builds the experiment's settings from the parsed options
        and runs it, once the output folder has been checked.
    """

    words: tuple[str, ...]
    summary: str
    options: tuple[Option, ...]
    run: Callable[[argparse.Namespace], object]


def _preset(quick: bool, preset: dict[str, Any], **given: Any) -> dict[str, Any]:
    """The ``--quick`` preset (or nothing), then the options given (not None)."""
    chosen = dict(preset) if quick else {}
    chosen.update({k: v for k, v in given.items() if v is not None})
    return chosen


def _run_demo(args: argparse.Namespace) -> None:
    from ..demo import run_demo

    run_demo(
        args.out, n_participants=args.participants, seed=args.seed, quiet=args.quiet
    )


def _run_shapes(args: argparse.Namespace) -> None:
    from ..experiments import shapes

    seeds = tuple(range(args.seed, args.seed + args.sweep_seeds))
    settings = shapes.ShapesSettings(
        **_preset(args.quick, shapes.QUICK, seed=args.seed, sweep_seeds=seeds)
    )
    shapes.reproduce(settings, args.out, args.quiet, sweeps=args.sweeps)


def _run_tmg(args: argparse.Namespace) -> None:
    from ..experiments import tmg

    settings = tmg.TmgSettings(
        **_preset(
            args.quick,
            tmg.QUICK,
            seed=args.seed,
            n_participants=args.participants,
            parameters=args.simulator_parameters,
            split=args.split,
        )
    )
    tmg.reproduce(settings, args.out, args.quiet)


def _run_teleop(args: argparse.Namespace) -> None:
    from ..experiments import teleop

    settings = teleop.TeleopSettings(
        **_preset(
            args.quick,
            teleop.QUICK,
            seed=args.seed,
            n_participants=args.participants,
            parameters=args.simulator_parameters,
            shift_taxels=args.shift,
            adapt=args.adapt,
        )
    )
    teleop.reproduce(settings, args.out, args.quiet)


def _run_hdemg(args: argparse.Namespace) -> None:
    from ..experiments import hdemg

    settings = hdemg.HdemgSettings(
        seed=args.seed, cache_dir=args.cache, recording=args.recording
    )
    hdemg.reproduce(settings, args.out)


def _parameter_changes(text: str) -> Any:
    """``--parameters``: a JSON object of TMGParameters fields."""
    # imported here, so that the CLI's start does not load the experiments
    from ..experiments.tmg import parameter_option

    return parameter_option(text)


def _simulator(args: argparse.Namespace, prog: str) -> Any:
    """The parameter set of ``--simulator`` with ``--parameters`` applied; a
    change the set's other values refuse is a usage error of ``prog``."""
    from ..experiments.tmg import simulator_parameters

    try:
        return simulator_parameters(args.simulator, args.parameters)
    except ValueError as exc:
        raise UsageError(
            prog, f"argument --parameters: in the {args.simulator} set, {exc}"
        ) from None


_PARAMETERS = _option(
    "--parameters",
    type=_parameter_changes,
    metavar="JSON",
    help="simulator parameters to change in the set of --simulator, as a JSON "
    "object, e.g. '{\"noise_counts\": 32}' (see tme.datasets.tmg.TMGParameters; "
    "default: none changed)",
)
#: The names of ``tme.datasets.tmg.SIMULATORS`` (a test checks they agree), here
#: so that ``tme --help`` does not import the simulator.
_SIMULATORS = ("calibrated", "original")
_SIMULATOR = _option(
    "--simulator",
    choices=_SIMULATORS,
    default="calibrated",
    help="the simulator's parameter set: calibrated (every mechanism on, tuned "
    "blind on RR and GP; docs/reproduction.md) or original (no mechanism) "
    "(default: calibrated)",
)

#: Every experiment subcommand, in the order of ``tme --help``.
EXPERIMENTS = (
    Experiment(
        ("demo",),
        "the main job on simulated bracelet data: fit, save, load into the Rust "
        "core, time it (about half a minute on a 2-core machine)",
        (
            _option(
                "--out", default="tme-demo", help="output folder (default: tme-demo)"
            ),
            # type=int: run_demo itself refuses < 1, before any work, in one line
            _option(
                "--participants",
                type=int,
                default=3,
                help="virtual participants to simulate and fit (default: 3)",
            ),
            _SEED,
            _QUIET,
        ),
        _run_demo,
    ),
    Experiment(
        ("reproduce", "shapes"),
        "the 2-D shapes experiment of the TME paper: weight recovery by ME and TME "
        "(with --quick, about half a minute on a 2-core machine)",
        (
            _quick("size 32, 150 samples per expert, ranks 1-2, n_init 2"),
            _option(
                "--sweeps",
                action="store_true",
                help="also run the Figure 4-like sweeps (default: off)",
            ),
            _option(
                "--sweep-seeds",
                type=int_at_least(1),
                default=1,
                metavar="K",
                help="data sets per sweep point, seeds SEED .. SEED + K - 1 "
                "(default: 1)",
            ),
            _SEED,
            _JOBS,
            _SCHEDULER,
            _out("shapes.csv and the figures"),
            _option(
                "--quiet",
                action="store_true",
                help="no progress bar or per-fit lines (default: off)",
            ),
        ),
        _run_shapes,
    ),
    Experiment(
        ("reproduce", "tmg"),
        "the tactile-myography comparison of the TME paper on simulated "
        "participants (with --quick, about half a minute on a 2-core machine)",
        (
            _quick("2 participants, 10 Hz, fewer CV candidates, GP on 300 samples"),
            _option(
                "--participants",
                type=int_at_least(1),
                help="virtual participants (default: 9, or 2 with --quick)",
            ),
            _SEED,
            _JOBS,
            _SCHEDULER,
            _out("tmg.csv and the figure"),
            _SIMULATOR,
            _PARAMETERS,
            _option(
                "--split",
                choices=("paper", "repetition", "redonned"),
                default="paper",
                help="where the training plateaus and the test transitions come "
                "from: one recording (the paper's), a held-out repetition, or a "
                "re-donned session (default: paper)",
            ),
            _option(
                "--quiet",
                action="store_true",
                help="no progress bar or per-fit lines (default: off)",
            ),
        ),
        _run_tmg,
    ),
    Experiment(
        ("reproduce", "hdemg"),
        "the five regressors on a recorded HD-EMG contraction (openhdemg's test "
        "file, fetched from PyPI with pip; one subject: a smoke test; the fits "
        "take about 30 s on a 2-core machine)",
        (
            _option(
                "--cache",
                metavar="DIR",
                help="folder for the downloaded recording (default: "
                "$TME_DATA/openhdemg-0.1.2 or ~/.cache/tme/openhdemg-0.1.2)",
            ),
            _option(
                "--recording",
                metavar="FILE",
                help="your own OTBiolab+ .mat export (EMG columns in [uV] and a "
                "force column 'acquired data[ %%(MVC)]') instead of openhdemg's "
                "(default: none)",
            ),
            _SEED,
            _out("hdemg.csv"),
        ),
        _run_hdemg,
    ),
    Experiment(
        ("teleop",),
        "simulated teleoperation study: TME and RR in the paper's 8 tasks (with "
        "--quick, about 20 s on a 2-core machine)",
        (
            _option(
                "--participants",
                type=int_at_least(1),
                help="virtual participants (default: 9, or 1 with --quick)",
            ),
            _quick("1 participant, 40 s of simulated time per task, smaller models"),
            _SEED,
            _JOBS,
            _SCHEDULER,
            _out("teleop_trials.csv and the figure"),
            _SIMULATOR,
            _PARAMETERS,
            _option(
                "--shift",
                metavar="TAXELS",
                type=float,
                default=0.0,
                help="rotate the bracelet by this many taxels around the forearm "
                "between training and the tasks (default: 0.0)",
            ),
            _option(
                "--adapt",
                choices=("none", "calibrate", "online"),
                default="none",
                help="what the controllers do about the move: nothing, recalibrate "
                "from a 6.6 s recording before the tasks, or adapt online "
                "(default: none)",
            ),
            _QUIET,
        ),
        _run_teleop,
    ),
)

#: The help of each group of experiments.
_GROUPS = {
    "reproduce": "rerun an experiment of the paper: shapes or tmg (with --quick, "
    "about half a minute each on a 2-core machine), or the regressors on "
    "recorded HD-EMG (hdemg)"
}


def _runner(experiment: Experiment) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        # The experiments create their folder when they are done, after minutes of
        # work: a folder that cannot be created is reported before it starts.
        if args.out is not None:
            check_output_path(args.out, directory=True)
            args.out = Path(args.out)
        if hasattr(args, "simulator"):  # checked before a cluster is reached
            prog = "tme " + " ".join(experiment.words)
            args.simulator_parameters = _simulator(args, prog)
        jobs, scheduler = getattr(args, "jobs", None), getattr(args, "scheduler", None)
        with contextlib.ExitStack() as stack:
            try:
                stack.enter_context(workers(jobs, scheduler))
            except ImportError as err:  # main reads ImportError as a broken install
                raise CliError(str(err)) from None
            experiment.run(args)
        return 0

    return run


def add_experiment_commands(sub: Any) -> None:
    """Add every experiment of :data:`EXPERIMENTS` to the subparsers ``sub``; a
    two-word subcommand goes under its group (``reproduce``)."""
    groups: dict[str, Any] = {}
    for experiment in EXPERIMENTS:
        *group_words, name = experiment.words
        parent = sub
        if group_words:
            (group,) = group_words
            if group not in groups:
                parser = add_subcommand(sub, group, _GROUPS[group])
                groups[group] = parser.add_subparsers(
                    dest="experiment", required=True, metavar="EXPERIMENT"
                )
            parent = groups[group]
        parser = add_subcommand(parent, name, experiment.summary)
        for option in experiment.options:
            parser.add_argument(*option.flags, **option.keywords)
        parser.set_defaults(run=_runner(experiment))
