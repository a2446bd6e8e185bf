"""The model-file subcommands of ``tme``: fit a model on .npy/.npz data, predict with
it through the Rust core, show what a file stores (``model_card``), and time it."""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from collections.abc import Callable
from io import BytesIO
from typing import Any

import numpy as np

from .. import io
from ..exceptions import ModelFormatError, TmeError
from ..files import check_output_path, write_atomic
from .choices import candidate_bound, candidate_table, showing_candidates
from .inputs import (
    check_input_file,
    check_values,
    invalid_model,
    is_npy,
    load_predictor,
    read_input,
    read_model_bytes,
)
from .model_card import format_card, model_card
from .parsing import (
    SEED_HELP,
    CliError,
    add_subcommand,
    fraction,
    int_at_least,
    int_at_least_or_auto,
    non_negative_float,
    one_line,
    random_seed,
    sample_shape,
)

__all__ = [
    "KINDS",
    "add_model_commands",
    "bench_command",
    "check_fit_data",
    "fit_command",
    "inspect_command",
    "predict_command",
]

#: The model kinds of ``tme fit --model``.
KINDS = {
    "tme": "TensorMixtureOfExperts",
    "trr": "TensorRidge",
    "tlr": "TensorLogisticRegression",
}

#: What ``tme fit`` reads, for the messages about unreadable inputs.
FIT_FORMATS = (
    "tme fit reads a .npz with arrays X and y (np.savez), or a .npy of X "
    "(np.save) with --targets naming a .npy of y"
)
PREDICT_FORMATS = "tme predict reads a .npy of X, or a .npz with an array X"


def check_fit_data(
    args: argparse.Namespace, X: np.ndarray, y: np.ndarray, labels: np.ndarray | None
) -> np.ndarray | None:
    """Check X, y and the init labels before fitting; the labels as integers."""
    x_where = f"{args.data}: {args.x_key}"
    y_where = f"{args.targets or args.data}: {args.y_key}"
    check_values(X, x_where)
    if X.ndim < 2:
        raise CliError(
            f"{x_where} has shape {X.shape}; expected one sample per row, of shape "
            "(samples, features) or (samples, d1, d2, ...)"
        )
    n = len(X)
    if n == 0:
        raise CliError(f"{x_where} has 0 samples")
    if y.ndim == 0 or len(y) != n:
        found = "a single value" if y.ndim == 0 else f"{len(y)} samples"
        x_name = args.x_key if args.targets is None else x_where
        raise CliError(
            f"{y_where} has {found} but {x_name} has {n}; expected one target per "
            "sample"
        )
    if args.model != "tlr":  # class labels may be text; the classifier encodes them
        check_values(y, y_where)
    if labels is None:
        return None
    l_where = f"{args.labels or args.data}: {args.labels_key or 'labels'}"
    check_values(labels, l_where)
    if labels.shape != (n,):
        raise CliError(
            f"{l_where} has shape {labels.shape}; expected one init label per "
            f"sample, shape ({n},)"
        )
    if labels.dtype.kind == "f" and not np.array_equal(labels, np.round(labels)):
        raise CliError(f"{l_where} holds non-integer values; expected expert numbers")
    labels = labels.astype(np.int64)
    if labels.min() < 0:
        raise CliError(
            f"{l_where} holds {labels.min()}; expected expert numbers 0, 1, ..."
        )
    top = int(labels.max())
    if args.experts != "auto" and top >= args.experts:
        raise CliError(
            f"{l_where} go from 0 to {top} ({len(np.unique(labels))} distinct "
            f"values), but --experts is {args.experts}; each init label is an "
            f"expert: pass --experts {top + 1}"
        )
    return labels


def fit_command(args: argparse.Namespace) -> int:
    inputs = [p for p in (args.data, args.targets, args.labels) if p]
    check_output_path(args.output, inputs=inputs)
    head = check_input_file(args.data, "a .npy or .npz file")
    if is_npy(head) and args.targets is None:
        raise CliError(
            f"{args.data} is a .npy file, which holds X only; pass the targets with "
            "--targets y.npy, or give a .npz with arrays X and y"
        )
    if args.model != "tme" and (args.labels or args.labels_key):
        raise CliError(
            f"--labels and --labels-key give the init labels of --model tme; "
            f"found --model {args.model}"
        )
    if args.model != "tme" and "auto" in (args.rank, args.gate_rank, args.experts):
        raise CliError(
            "--rank, --gate-rank and --experts auto are choices of --model tme; "
            f"found --model {args.model}: pass an integer --rank"
        )
    if args.experts == "auto" and (args.labels or args.labels_key):
        raise CliError(
            "--experts auto chooses the number of experts and init labels fix it; "
            "pass --experts N (one per label) or no labels"
        )
    X = read_input(args.data, args.x_key, FIT_FORMATS)
    y = read_input(args.targets or args.data, args.y_key, FIT_FORMATS)
    labels = None
    if args.labels or args.labels_key:
        key = args.labels_key or "labels"
        labels = read_input(args.labels or args.data, key, FIT_FORMATS)
    labels = check_fit_data(args, X, y, labels)
    groups = None
    if args.groups_key is not None:
        if args.model != "tme":
            raise CliError(
                f"--groups-key gives the held-out groups of --model tme; found "
                f"--model {args.model}"
            )
        if is_npy(head):
            raise CliError(
                f"--groups-key names an array of a .npz; {args.data} is a .npy file "
                "(X only): save X, y and the groups in one .npz"
            )
        # any labels (numbers or text): the estimator checks them
        groups = read_input(args.data, args.groups_key, FIT_FORMATS)

    from .. import TensorLogisticRegression, TensorMixtureOfExperts, TensorRidge

    common: dict[str, Any] = {"random_state": args.seed}
    if args.input_shape is not None:
        common["input_shape"] = args.input_shape
    if args.max_iter is not None:
        common["max_iter"] = args.max_iter
    if args.tol is not None:
        common["tol"] = args.tol
    if args.model == "tme":
        est: Any = TensorMixtureOfExperts(
            n_experts=args.experts,
            gate_rank=args.gate_rank,
            expert_rank=args.rank,
            gate_alpha=args.alpha,
            expert_alpha=args.alpha,
            n_init=args.n_init,
            max_rank=args.max_rank,
            max_experts=args.max_experts,
            validation_fraction=args.validation_fraction,
            n_jobs=args.jobs,
            **common,
        )
        fit_kwargs = {"init_labels": labels, "groups": groups}
    else:
        cls = TensorRidge if args.model == "trr" else TensorLogisticRegression
        est = cls(rank=args.rank, alpha=args.alpha, **common)
        fit_kwargs = {}
    start = time.perf_counter()
    bound = candidate_bound(args) if args.model == "tme" else 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        if bound:
            with showing_candidates(bound, args.quiet):
                est.fit(X, y, **fit_kwargs)
        else:
            est.fit(X, y, **fit_kwargs)
    seconds = time.perf_counter() - start
    path = est.save(args.output)
    if not args.quiet and getattr(est, "selection_", None):
        print(candidate_table(est.selection_))
        print(
            f"chosen: {est.n_experts_} expert(s), gate rank {est.gate_rank_}, "
            f"expert ranks {list(est.expert_rank_)} (refitted on all samples)"
        )
    if not args.quiet:
        print(
            f"fitted {KINDS[args.model]} on {len(X)} samples of shape "
            f"{tuple(est.input_shape_)} in {seconds:.2f} s "
            f"({est.n_iter_} iterations); wrote {path}"
        )
        for w in caught:
            text = one_line(str(w.message))
            if "max_iter" in text:  # the estimator's words; these are the CLI's
                text += " (options --max-iter and --tol)"
            print(f"warning: {text}", file=sys.stderr)
    return 0


def predict_command(args: argparse.Namespace) -> int:
    if args.output is not None:
        check_output_path(args.output, inputs=[args.model, args.data])
    predictor = load_predictor(args.model)
    X = read_input(args.data, args.x_key, PREDICT_FORMATS)
    try:
        out = predictor.predict(X)
    except TmeError as exc:
        raise CliError(f"{args.data}: {one_line(str(exc))}") from None
    if args.output is None:
        np.savetxt(sys.stdout, np.atleast_2d(out), fmt="%.10g")
    else:
        # np.save(path) would append ".npy" to any other name; the bytes of
        # np.save go to exactly the path given, atomically.
        buffer = BytesIO()
        np.save(buffer, out)
        path = write_atomic(args.output, buffer.getvalue())
        if not args.quiet:
            print(f"wrote {path}: {out.shape[0]} predictions of {out.shape[1:]}")
    return 0


def inspect_command(args: argparse.Namespace) -> int:
    data = read_model_bytes(args.model)
    try:
        m = io.read_model(data)
    except ModelFormatError as exc:
        raise invalid_model(args.model, exc) from None
    card = model_card(m, str(args.model), len(data))
    print(json.dumps(card) if args.json else format_card(card))
    return 0


def bench_command(args: argparse.Namespace) -> int:
    predictor = load_predictor(args.model)
    rng = np.random.default_rng(args.seed)
    xs = rng.normal(size=(64, predictor.n_inputs))
    out = np.empty(predictor.prediction_len)
    for x in xs:  # warm up
        predictor.predict_one(x, out=out)
    times = np.empty(args.calls)
    clock = time.perf_counter_ns
    for i in range(args.calls):
        x = xs[i % 64]
        t0 = clock()
        predictor.predict_one(x, out=out)
        times[i] = clock() - t0
    q = np.percentile(times, [50, 99, 99.9]) / 1000.0
    print(
        f"{args.model}: predict_one(x, out=...) over {args.calls} calls: "
        f"p50 {q[0]:.2f} us, p99 {q[1]:.2f} us, p99.9 {q[2]:.2f} us, "
        f"max {times.max() / 1000.0:.1f} us (timer included)"
    )
    return 0


def _model_subcommand(
    sub: Any, name: str, summary: str, run: Callable[[argparse.Namespace], int]
) -> Any:
    """A subcommand that reads a model file, its first argument, and runs ``run``."""
    parser = add_subcommand(sub, name, summary)
    parser.add_argument("model", help="model file")
    parser.set_defaults(run=run)
    return parser


def add_model_commands(sub: Any) -> None:
    """Add ``fit``, ``predict``, ``inspect`` and ``bench`` to the subparsers ``sub``."""
    fit_parser = add_subcommand(sub, "fit", "fit a model on .npy/.npz data and save it")
    fit_parser.add_argument("data", help=".npz with arrays X and y (or a .npy of X)")
    fit_parser.add_argument(
        "-o", "--output", required=True, help="model file to write (required)"
    )
    fit_parser.add_argument(
        "--model",
        choices=sorted(KINDS),
        default="tme",
        help="tme: mixture of experts, trr: tensor ridge regression, tlr: tensor "
        "logistic regression (default: tme)",
    )
    fit_parser.add_argument(
        "--targets", help=".npy of y, needed when data is a .npy of X (default: none)"
    )
    fit_parser.add_argument(
        "--labels",
        help=".npy of init labels, one expert number per sample (tme; "
        "default: none, k-means initialisation)",
    )
    fit_parser.add_argument(
        "--x-key", default="X", help="name of X in the .npz (default: X)"
    )
    fit_parser.add_argument(
        "--y-key", default="y", help="name of y in the .npz or --targets (default: y)"
    )
    fit_parser.add_argument(
        "--labels-key",
        default=None,
        help="name of the init labels in the .npz or --labels (tme; default: "
        "none, or 'labels' with --labels)",
    )
    fit_parser.add_argument(
        "--input-shape",
        type=sample_shape,
        help="sample shape, e.g. 8x40, for X given as (samples, features) "
        "(default: the shape of X's samples)",
    )
    positive = int_at_least(1)
    positive_or_auto = int_at_least_or_auto(1)
    fit_parser.add_argument(
        "--rank",
        type=positive_or_auto,
        default=1,
        help="rank of the experts, or auto: one per expert chosen on held-out "
        "samples (auto for tme only; default: 1)",
    )
    fit_parser.add_argument(
        "--gate-rank",
        type=positive_or_auto,
        default=1,
        help="rank of the gate, or auto (tme; default: 1)",
    )
    fit_parser.add_argument(
        "--experts",
        type=positive_or_auto,
        default=2,
        help="number of experts, or auto: chosen on held-out samples (tme; "
        "default: 2); with init labels, one per label",
    )
    fit_parser.add_argument(
        "--max-rank",
        type=positive,
        default=3,
        help="largest rank an auto rank may take (tme; default: 3)",
    )
    fit_parser.add_argument(
        "--max-experts",
        type=positive,
        default=8,
        help="largest number of experts --experts auto may take (tme; default: 8)",
    )
    fit_parser.add_argument(
        "--validation-fraction",
        type=fraction,
        default=0.2,
        help="share of the samples held out to choose starts, ranks and experts "
        "(tme; default: 0.2)",
    )
    fit_parser.add_argument(
        "--groups-key",
        default=None,
        metavar="KEY",
        help="name of an array in the .npz with the group of each sample (e.g. its "
        "repetition): held-out choices then hold out whole groups (tme; default: "
        "none, random samples)",
    )
    fit_parser.add_argument(
        "--jobs",
        type=positive,
        default=None,
        metavar="N",
        help="candidates of a held-out choice fitted at once (tme; default: 1)",
    )
    fit_parser.add_argument(
        "--alpha",
        type=non_negative_float,
        default=1e-2,
        help="ridge penalty of the gate and the experts (default: 0.01)",
    )
    fit_parser.add_argument(
        "--n-init",
        type=positive,
        default=1,
        help="EM starts; with more than one, the best on held-out samples is "
        "kept and refitted on all (tme; default: 1)",
    )
    fit_parser.add_argument(
        "--max-iter",
        type=positive,
        default=None,
        help="most EM iterations (tme), ALS sweeps (trr) or L-BFGS iterations "
        "(tlr) (default: 100 for tme, 200 for trr and tlr)",
    )
    fit_parser.add_argument(
        "--tol",
        type=non_negative_float,
        default=None,
        help="stop when an iteration improves the objective by less than tol "
        "times its value (tme, trr), or at this gradient per unit of sample weight "
        "(tlr) (default: 1e-05 for tme, 1e-06 for trr and tlr)",
    )
    fit_parser.add_argument("--seed", type=random_seed, default=0, help=SEED_HELP)
    fit_parser.add_argument(
        "--quiet", action="store_true", help="print nothing on success (default: off)"
    )
    fit_parser.set_defaults(run=fit_command)

    predict_parser = _model_subcommand(
        sub, "predict", "predict with a model file (Rust core)", predict_command
    )
    predict_parser.add_argument("data", help=".npy of X, or .npz with an array X")
    predict_parser.add_argument(
        "-o",
        "--output",
        help=".npy file to write, exactly this name (default: print to stdout)",
    )
    predict_parser.add_argument(
        "--x-key", default="X", help="name of X in the .npz (default: X)"
    )
    predict_parser.add_argument(
        "--quiet", action="store_true", help="no 'wrote' line (default: off)"
    )

    inspect_parser = _model_subcommand(
        sub,
        "inspect",
        "print what a model file stores: kind, shapes, ranks, the fit's "
        "parameters, iterations and convergence, classes, digest",
        inspect_command,
    )
    inspect_parser.add_argument(
        "--json",
        action="store_true",
        help="one JSON object instead of a table (default: off)",
    )

    bench_parser = _model_subcommand(
        sub, "bench", "per-sample latency of a model file", bench_command
    )
    bench_parser.add_argument(
        "--calls",
        type=positive,
        default=20_000,
        help="timed predict_one calls (default: 20000)",
    )
    bench_parser.add_argument(
        "--seed",
        type=random_seed,
        default=0,
        help="seed of the random samples (default: 0)",
    )
