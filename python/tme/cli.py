"""The ``tme`` command line: fit, predict, inspect and benchmark model files.

Every failure caused by what the user passed (a bad file, a bad argument, an output
that cannot be written) is one line on stderr and exit status 2, never a traceback;
outputs are checked before any work starts, and written atomically, so a failure or
Ctrl-C (exit status 130) leaves no partial file.
"""

from __future__ import annotations

import argparse
import io as _io
import json
import os
import re
import sys
import time
import warnings
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import io
from .exceptions import ModelFormatError, TmeError
from .files import check_output_path, file_kind, write_atomic

__all__ = ["build_parser", "main"]

_KINDS = {
    "tme": "TensorMixtureOfExperts",
    "trr": "TensorRidge",
    "tlr": "TensorLogisticRegression",
}

#: What ``tme fit`` reads, for the messages about unreadable inputs.
_FIT_FORMATS = (
    "tme fit reads a .npz with arrays X and y (np.savez), or a .npy of X "
    "(np.save) with --targets naming a .npy of y"
)
_PREDICT_FORMATS = "tme predict reads a .npy of X, or a .npz with an array X"

_NPY_MAGIC = b"\x93NUMPY"
_ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")  # a .npz is a zip archive

_SEED_MAX = 2**32 - 1  # numpy.random.RandomState, which scikit-learn seeds


class CliError(Exception):
    """A problem to report as one line, with exit status 2."""


class _UsageError(CliError):
    """A bad command line, found by argparse; ``prog`` is the (sub)command."""

    def __init__(self, prog: str, message: str) -> None:
        super().__init__(message)
        self.prog = prog


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors that :func:`main` reports and returns 2 for.

    argparse prints the whole usage block and exits; a mistyped option should cost
    one line, and ``main()`` called from Python should return rather than exit.
    """

    def error(self, message: str) -> Any:  # type: ignore[override]
        # "argument --calls: must be ..." reads better as "--calls must be ..."
        found = re.match(r"argument (\S+): (must .*)", message, flags=re.S)
        if found:
            message = f"{found.group(1).split('/')[-1]} {found.group(2)}"
        raise _UsageError(self.prog, f"{message} (see: {self.prog} --help)")


# ------------------------------------------------------------------ option types


def _int_at_least(minimum: int) -> Callable[[str], int]:
    """An argparse ``type=`` for an integer option >= ``minimum``."""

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


def _seed(text: str) -> int:
    """An argparse ``type=`` for a random seed, as numpy accepts it."""
    try:
        value = int(text)
    except ValueError:
        value = None
    if value is None or not 0 <= value <= _SEED_MAX:
        raise argparse.ArgumentTypeError(
            f"must be an integer from 0 to {_SEED_MAX}; found {text!r}"
        )
    return value


def _non_negative_float(text: str) -> float:
    """An argparse ``type=`` for a finite number >= 0 (penalties, tolerances)."""
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not np.isfinite(value) or value < 0:
        raise argparse.ArgumentTypeError(
            f"must be a finite number >= 0; found {text!r}"
        )
    return value


def _shape(text: str) -> tuple[int, ...]:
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


# ------------------------------------------------------------------------ inputs


def _one_line(text: str, limit: int = 400) -> str:
    """The first non-empty line of a message, at most ``limit`` characters.

    Some messages of numpy and scikit-learn go on to print the whole array (one
    complex X gave 321 lines); the first line says what is wrong.
    """
    lines = [ln.strip() for ln in str(text).splitlines() if ln.strip()]
    line = lines[0] if lines else str(text)
    return line if len(line) <= limit else line[: limit - 3] + "..."


def _check_input_file(path: str, what: str) -> bytes:
    """The first bytes of the input file ``path``, after checking it is one.

    A FIFO or a device would block or never end; a folder fails with a message about
    ``[Errno 21]``: each is named for what it is.
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise CliError(f"{path}: no such file") from None
    except OSError as exc:
        raise CliError(f"{path}: cannot be read ({exc.strerror})") from None
    kind = file_kind(st.st_mode)
    if kind is not None:
        raise CliError(f"{path} is {kind}; expected {what}")
    try:
        with open(path, "rb") as fh:
            return fh.read(8)
    except OSError as exc:
        raise CliError(f"{path}: cannot be read ({exc.strerror})") from None


def _is_npy(head: bytes) -> bool:
    return head.startswith(_NPY_MAGIC)


def _is_npz(head: bytes) -> bool:
    return head.startswith(_ZIP_MAGIC)


def _read_input(path: str, key: str, formats: str) -> np.ndarray:
    """The array of a .npy file, or the array ``key`` of a .npz file.

    ``formats`` says which files the command reads, for the message about a file
    that is neither (a CSV table, a pickle).
    """
    head = _check_input_file(path, "a .npy or .npz file")
    if not (_is_npy(head) or _is_npz(head)):
        raise CliError(
            f"{path}: not a .npy or .npz file (it starts with {head[:6]!r}); {formats}"
        )
    try:
        data = np.load(path, allow_pickle=False)
    except ValueError as exc:
        if "allow_pickle" in str(exc):
            raise CliError(_pickled(path, key)) from None
        raise CliError(
            f"{path}: not a readable .npy file ({_one_line(str(exc))})"
        ) from None
    except (OSError, EOFError, zipfile.BadZipFile) as exc:
        raise CliError(f"{path}: not a readable .npy or .npz file ({exc})") from None
    if isinstance(data, np.ndarray):
        return data
    with data:
        if key not in data.files:
            raise CliError(
                f"{path}: expected an array named {key!r}, found {sorted(data.files)}"
            )
        try:
            return np.asarray(data[key])
        except ValueError as exc:
            if "allow_pickle" in str(exc):
                raise CliError(_pickled(path, key)) from None
            raise CliError(
                f"{path}: array {key!r} is not readable ({_one_line(str(exc))})"
            ) from None
        except (OSError, EOFError, zipfile.BadZipFile) as exc:
            raise CliError(f"{path}: array {key!r} is not readable ({exc})") from None


def _pickled(path: str, key: str) -> str:
    return (
        f"{path}: {key} is an array of Python objects (pickled), which tme does not "
        "load since unpickling can run code; save a numeric array instead"
    )


def _describe_dtype(dtype: np.dtype) -> str:
    kind = dtype.kind
    if kind in "US":
        return f"text (dtype {dtype})"
    if kind in "mM":
        return f"dates or times (dtype {dtype})"
    if kind == "V":
        return f"records (structured dtype {dtype})"
    return f"dtype {dtype}"


def _check_values(arr: np.ndarray, where: str) -> None:
    """Refuse what the fits cannot use, with the reason in the user's terms.

    Magnitudes are the estimators' to judge: they fit X of any finite magnitude
    (scaled by a power of two) and say when y is too large for the covariances.
    """
    kind = arr.dtype.kind
    if kind == "c":
        raise CliError(
            f"{where} holds complex numbers (dtype {arr.dtype}); tme fits real values"
        )
    if kind not in "biuf":
        raise CliError(
            f"{where} holds {_describe_dtype(arr.dtype)}; expected numbers (a float "
            "or integer array)"
        )
    if kind != "f" or arr.size == 0:
        return
    bad = ~np.isfinite(arr)
    if bad.any():
        n_nan = int(np.isnan(arr).sum())
        first = np.unravel_index(int(np.flatnonzero(bad)[0]), arr.shape)[0]
        raise CliError(
            f"{where} holds {n_nan} NaN and {int(bad.sum()) - n_nan} infinite "
            f"values (the first in sample {first}); tme fits finite values"
        )


def _check_fit_data(
    args: argparse.Namespace, X: np.ndarray, y: np.ndarray, labels: np.ndarray | None
) -> np.ndarray | None:
    """Check X, y and the init labels before fitting; the labels as integers."""
    x_where = f"{args.data}: {args.x_key}"
    y_where = f"{args.targets or args.data}: {args.y_key}"
    _check_values(X, x_where)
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
        _check_values(y, y_where)
    if labels is None:
        return None
    l_where = f"{args.labels or args.data}: {args.labels_key or 'labels'}"
    _check_values(labels, l_where)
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
    if top >= args.experts:
        raise CliError(
            f"{l_where} go from 0 to {top} ({len(np.unique(labels))} distinct "
            f"values), but --experts is {args.experts}; each init label is an "
            f"expert: pass --experts {top + 1}"
        )
    return labels


def _cmd_fit(args: argparse.Namespace) -> int:
    inputs = [p for p in (args.data, args.targets, args.labels) if p]
    check_output_path(args.output, inputs=inputs)
    head = _check_input_file(args.data, "a .npy or .npz file")
    if _is_npy(head) and args.targets is None:
        raise CliError(
            f"{args.data} is a .npy file, which holds X only; pass the targets with "
            "--targets y.npy, or give a .npz with arrays X and y"
        )
    if args.model != "tme" and (args.labels or args.labels_key):
        raise CliError(
            f"--labels and --labels-key give the init labels of --model tme; "
            f"found --model {args.model}"
        )
    X = _read_input(args.data, args.x_key, _FIT_FORMATS)
    y = _read_input(args.targets or args.data, args.y_key, _FIT_FORMATS)
    labels = None
    if args.labels or args.labels_key:
        key = args.labels_key or "labels"
        labels = _read_input(args.labels or args.data, key, _FIT_FORMATS)
    labels = _check_fit_data(args, X, y, labels)

    from . import TensorLogisticRegression, TensorMixtureOfExperts, TensorRidge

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
            **common,
        )
        fit_kwargs = {"init_labels": labels}
    else:
        cls = TensorRidge if args.model == "trr" else TensorLogisticRegression
        est = cls(rank=args.rank, alpha=args.alpha, **common)
        fit_kwargs = {}
    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        est.fit(X, y, **fit_kwargs)
    seconds = time.perf_counter() - start
    path = est.save(args.output)
    if not args.quiet:
        print(
            f"fitted {_KINDS[args.model]} on {len(X)} samples of shape "
            f"{tuple(est.input_shape_)} in {seconds:.2f} s "
            f"({est.n_iter_} iterations); wrote {path}"
        )
        for w in caught:
            text = _one_line(str(w.message))
            if "max_iter" in text:  # the estimator's words; these are the CLI's
                text += " (options --max-iter and --tol)"
            print(f"warning: {text}", file=sys.stderr)
    return 0


def _read_model_bytes(path: str) -> bytes:
    """The bytes of the model file ``path``, refusing what is plainly not one."""
    head = _check_input_file(path, "a tme model file")
    for test, what in ((_is_npy, ".npy array"), (_is_npz, ".npz (zip) archive")):
        if test(head):
            raise CliError(
                f"{path} is not a tme model file (it is a NumPy {what}; the model "
                "files are what tme fit -o writes)"
            )
    try:
        return Path(path).read_bytes()
    except OSError as exc:
        raise CliError(f"{path}: cannot be read ({exc.strerror})") from None


def _invalid_model(path: str, exc: Exception) -> CliError:
    text = re.sub(r"^invalid model file: ", "", _one_line(str(exc)))
    return CliError(f"{path} is not a valid tme model file ({text})")


def _predictor(path: str) -> Any:
    from ._core import Predictor

    data = _read_model_bytes(path)
    try:
        return Predictor.from_bytes(data)
    except ModelFormatError as exc:
        raise _invalid_model(path, exc) from None


def _cmd_predict(args: argparse.Namespace) -> int:
    if args.output is not None:
        check_output_path(args.output, inputs=[args.model, args.data])
    predictor = _predictor(args.model)
    X = _read_input(args.data, args.x_key, _PREDICT_FORMATS)
    try:
        out = predictor.predict(X)
    except TmeError as exc:
        raise CliError(f"{args.data}: {_one_line(str(exc))}") from None
    if args.output is None:
        np.savetxt(sys.stdout, np.atleast_2d(out), fmt="%.10g")
    else:
        # np.save(path) would append ".npy" to any other name; the bytes of
        # np.save go to exactly the path given, atomically.
        buffer = _io.BytesIO()
        np.save(buffer, out)
        path = write_atomic(args.output, buffer.getvalue())
        if not args.quiet:
            print(f"wrote {path}: {out.shape[0]} predictions of {out.shape[1:]}")
    return 0


def _parameter_count(m: io.ModelFile) -> int:
    """Stored parameters: every factor entry, bias and covariance entry."""
    return int(sum(t.size for name, t in m.tensors.items() if name != "input.mean"))


def _cmd_inspect(args: argparse.Namespace) -> int:
    data = _read_model_bytes(args.model)
    try:
        m = io.read_model(data)
    except ModelFormatError as exc:
        raise _invalid_model(args.model, exc) from None
    ranks: dict[str, Any] = {}
    if m.kind in ("tme", "tlr"):
        ranks["gate"] = int(m.tensors["gate.factor.0"].shape[1])
    if m.kind in ("tme", "trr"):
        ranks["experts"] = [
            int(m.tensors[f"expert.{k}.factor.0"].shape[1]) for k in range(m.n_experts)
        ]
    p = int(np.prod(m.input_shape))
    columns = (m.n_experts if m.kind != "trr" else 0) + m.n_experts * m.n_outputs
    info = {
        "file": str(args.model),
        "kind": m.kind,
        "format_version": m.metadata.get("format_version"),
        "producer": m.metadata.get("producer", "unknown"),
        "input_shape": list(m.input_shape),
        "n_experts" if m.kind != "tlr" else "n_classes": m.n_experts,
        "n_outputs": m.n_outputs,
        "ranks": ranks,
        "parameters": _parameter_count(m),
        "dense_weights": [p, columns],
        "centred": "input.mean" in m.tensors,
    }
    if args.json:
        print(json.dumps(info))
    else:
        for key, value in info.items():
            print(f"{key:>15}: {value}")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    predictor = _predictor(args.model)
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


def _cmd_demo(args: argparse.Namespace) -> int:
    check_output_path(args.out, directory=True)
    from .demo import run_demo

    run_demo(
        args.out, n_participants=args.participants, seed=args.seed, quiet=args.quiet
    )
    return 0


def _reproduce_precheck(experiment: str, options: Sequence[str]) -> None:
    """Check the experiment's output folder and integer options before it starts.

    The experiments parse their own options (``tme reproduce shapes --help``) and
    create ``--out`` only when they are done, after minutes of fitting; a folder
    that cannot be created must be reported at once. ``allow_abbrev=False``: a
    prefix such as ``--sweep`` is the experiment's to resolve, not guessed here.
    """
    pre = _Parser(
        prog=f"tme reproduce {experiment}", add_help=False, allow_abbrev=False
    )
    pre.add_argument("--out")
    pre.add_argument("--seed", type=_seed)
    if experiment == "tmg":
        pre.add_argument("--participants", type=_int_at_least(1))
    else:
        pre.add_argument("--sweep-seeds", type=_int_at_least(1))
    known, _ = pre.parse_known_args(list(options))
    if known.out is not None:
        check_output_path(known.out, directory=True)


def _cmd_reproduce(args: argparse.Namespace) -> int:
    _reproduce_precheck(args.experiment, args.options)
    from .experiments import shapes, tmg

    experiment = tmg if args.experiment == "tmg" else shapes
    return experiment.main(args.options)


def _cmd_teleop(args: argparse.Namespace) -> int:
    if args.out is not None:
        check_output_path(args.out, directory=True)
    from .experiments.teleop import run_cli

    run_cli(args.participants, args.quick, args.seed, args.out, args.quiet)
    return 0


# ------------------------------------------------------------------------ parser


def _subparser(sub: Any, name: str, summary: str, details: str = "") -> Any:
    return sub.add_parser(
        name,
        help=summary,
        description=summary[0].upper() + summary[1:] + "." + details,
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tme`` (exposed for the documentation and tests).

    Returns
    -------
    argparse.ArgumentParser
        Its ``error`` raises instead of exiting, for :func:`main` to report in one
        line; every option's help states its default.
    """
    parser = _Parser(
        prog="tme",
        description="Tensor-variate mixture of experts: fit, predict and inspect "
        "model files, and rerun the paper's experiments on simulated data.",
    )
    parser.add_argument("--version", action="version", version=io.package_version())
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    quiet_help = "no progress bars and no report (default: off)"
    seed_help = "random seed: the same seed gives the same run (default: 0)"

    demo = _subparser(
        sub,
        "demo",
        "the main job on simulated bracelet data: fit, save, load into the Rust "
        "core, time it (about half a minute on a 2-core machine)",
    )
    demo.add_argument(
        "--out", default="tme-demo", help="output folder (default: tme-demo)"
    )
    # type=int: run_demo itself refuses < 1, before any work, in one line
    demo.add_argument(
        "--participants",
        type=int,
        default=3,
        help="virtual participants to simulate and fit (default: 3)",
    )
    demo.add_argument("--seed", type=_seed, default=0, help=seed_help)
    demo.add_argument("--quiet", action="store_true", help=quiet_help)
    demo.set_defaults(run=_cmd_demo)

    reproduce = _subparser(
        sub,
        "reproduce",
        "rerun an experiment of the paper: shapes or tmg (with --quick, about half "
        "a minute and 2 minutes on a 2-core machine)",
    )
    reproduce.add_argument("experiment", choices=["shapes", "tmg"])
    reproduce.add_argument(
        "options",
        nargs=argparse.REMAINDER,
        help="options of the experiment (see: tme reproduce shapes --help)",
    )
    reproduce.set_defaults(run=_cmd_reproduce)

    fit = _subparser(sub, "fit", "fit a model on .npy/.npz data and save it")
    fit.add_argument("data", help=".npz with arrays X and y (or a .npy of X)")
    fit.add_argument(
        "-o", "--output", required=True, help="model file to write (required)"
    )
    fit.add_argument(
        "--model",
        choices=sorted(_KINDS),
        default="tme",
        help="tme: mixture of experts, trr: tensor ridge regression, tlr: tensor "
        "logistic regression (default: tme)",
    )
    fit.add_argument(
        "--targets", help=".npy of y, needed when data is a .npy of X (default: none)"
    )
    fit.add_argument(
        "--labels",
        help=".npy of init labels, one expert number per sample (tme; "
        "default: none, k-means initialisation)",
    )
    fit.add_argument("--x-key", default="X", help="name of X in the .npz (default: X)")
    fit.add_argument(
        "--y-key", default="y", help="name of y in the .npz or --targets (default: y)"
    )
    fit.add_argument(
        "--labels-key",
        default=None,
        help="name of the init labels in the .npz or --labels (tme; default: "
        "none, or 'labels' with --labels)",
    )
    fit.add_argument(
        "--input-shape",
        type=_shape,
        help="sample shape, e.g. 8x40, for X given as (samples, features) "
        "(default: the shape of X's samples)",
    )
    positive = _int_at_least(1)
    fit.add_argument(
        "--rank", type=positive, default=1, help="rank of the experts (default: 1)"
    )
    fit.add_argument(
        "--gate-rank",
        type=positive,
        default=1,
        help="rank of the gate (tme; default: 1)",
    )
    fit.add_argument(
        "--experts",
        type=positive,
        default=2,
        help="number of experts (tme; default: 2); with init labels, one per label",
    )
    fit.add_argument(
        "--alpha",
        type=_non_negative_float,
        default=1e-2,
        help="ridge penalty of the gate and the experts (default: 0.01)",
    )
    fit.add_argument(
        "--n-init",
        type=positive,
        default=1,
        help="EM restarts, the best kept (tme; default: 1)",
    )
    fit.add_argument(
        "--max-iter",
        type=positive,
        default=None,
        help="most EM iterations (tme), ALS sweeps (trr) or L-BFGS iterations "
        "(tlr) (default: 100 for tme, 200 for trr and tlr)",
    )
    fit.add_argument(
        "--tol",
        type=_non_negative_float,
        default=None,
        help="stop when an iteration improves the objective by less than tol "
        "times its value (tme, trr), or at this gradient per unit of sample weight "
        "(tlr) (default: 1e-05 for tme, 1e-06 for trr and tlr)",
    )
    fit.add_argument("--seed", type=_seed, default=0, help=seed_help)
    fit.add_argument(
        "--quiet", action="store_true", help="print nothing on success (default: off)"
    )
    fit.set_defaults(run=_cmd_fit)

    predict = _subparser(sub, "predict", "predict with a model file (Rust core)")
    predict.add_argument("model", help="model file")
    predict.add_argument("data", help=".npy of X, or .npz with an array X")
    predict.add_argument(
        "-o",
        "--output",
        help=".npy file to write, exactly this name (default: print to stdout)",
    )
    predict.add_argument(
        "--x-key", default="X", help="name of X in the .npz (default: X)"
    )
    predict.add_argument(
        "--quiet", action="store_true", help="no 'wrote' line (default: off)"
    )
    predict.set_defaults(run=_cmd_predict)

    inspect = _subparser(sub, "inspect", "print a model file's kind and shapes")
    inspect.add_argument("model", help="model file")
    inspect.add_argument(
        "--json",
        action="store_true",
        help="one JSON object instead of a table (default: off)",
    )
    inspect.set_defaults(run=_cmd_inspect)

    bench = _subparser(sub, "bench", "per-sample latency of a model file")
    bench.add_argument("model", help="model file")
    bench.add_argument(
        "--calls",
        type=positive,
        default=20_000,
        help="timed predict_one calls (default: 20000)",
    )
    bench.add_argument(
        "--seed", type=_seed, default=0, help="seed of the random samples (default: 0)"
    )
    bench.set_defaults(run=_cmd_bench)

    teleop = _subparser(
        sub,
        "teleop",
        "simulated teleoperation study: TME and RR in the paper's 8 tasks (with "
        "--quick, about 10 s on a 2-core machine)",
    )
    # type=int: run_cli itself refuses < 1, before any work, in one line
    teleop.add_argument(
        "--participants",
        type=int,
        help="virtual participants (default: 9, or 1 with --quick)",
    )
    teleop.add_argument(
        "--quick",
        action="store_true",
        help="1 participant, 40 s of simulated time per task, smaller models "
        "(default: off)",
    )
    teleop.add_argument("--seed", type=_seed, default=0, help=seed_help)
    teleop.add_argument(
        "--out",
        help="folder for teleop_trials.csv and the figure (default: none, "
        "nothing written)",
    )
    teleop.add_argument("--quiet", action="store_true", help=quiet_help)
    teleop.set_defaults(run=_cmd_teleop)
    return parser


# -------------------------------------------------------------------------- main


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
    stderr; 130 after Ctrl-C (SIGINT); 141 when stdout is a pipe closed early
    (128 + SIGPIPE, what the shell reports for other programs in that case).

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
    except _UsageError as exc:
        print(f"{exc.prog}: error: {exc}", file=sys.stderr)
    except FileNotFoundError as exc:
        name = exc.filename or str(exc)
        print(f"{prog}: error: {name}: no such file", file=sys.stderr)
    except (CliError, TmeError, ValueError, TypeError, OSError) as exc:
        print(f"{prog}: error: {_one_line(str(exc))}", file=sys.stderr)
    except MemoryError as exc:
        print(f"{prog}: error: not enough memory ({exc})", file=sys.stderr)
    except ImportError as exc:
        print(
            f"{prog}: error: the compiled module is missing ({exc}); "
            "reinstall tme with pip",
            file=sys.stderr,
        )
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
