"""The ``tme`` command line: fit, predict, inspect and benchmark model files.

Every failure (a bad file, a bad argument) is one line on stderr and a non-zero exit
status, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import io
from .exceptions import TmeError

__all__ = ["main"]

_KINDS = {
    "tme": "TensorMixtureOfExperts",
    "trr": "TensorRidge",
    "tlr": "TensorLogisticRegression",
}


class CliError(Exception):
    """A problem to report as one line, with exit status 2."""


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


def _read_input(path: str, key: str) -> np.ndarray:
    """The array of a .npy file, or the array ``key`` of a .npz file."""
    file = Path(path)
    if not file.is_file():
        raise CliError(f"{path}: no such file")
    try:
        data = np.load(file, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise CliError(f"{path}: not a .npy or .npz file ({exc})") from None
    if isinstance(data, np.ndarray):
        return data
    with data:
        if key not in data.files:
            raise CliError(
                f"{path}: expected an array named {key!r}, found {sorted(data.files)}"
            )
        return np.asarray(data[key])


def _cmd_fit(args: argparse.Namespace) -> int:
    from . import TensorLogisticRegression, TensorMixtureOfExperts, TensorRidge

    X = _read_input(args.data, args.x_key)
    y = _read_input(args.targets or args.data, args.y_key)
    labels = None
    if args.labels_key is not None:
        labels = _read_input(args.labels or args.data, args.labels_key)
    common: dict[str, Any] = {"random_state": args.seed}
    if args.input_shape is not None:
        common["input_shape"] = args.input_shape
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
            print(f"warning: {w.message}", file=sys.stderr)
    return 0


def _predictor(path: str) -> Any:
    from ._core import Predictor

    return Predictor.load(path)


def _cmd_predict(args: argparse.Namespace) -> int:
    X = _read_input(args.data, args.x_key)
    predictor = _predictor(args.model)
    out = predictor.predict(X)
    if args.output is None:
        np.savetxt(sys.stdout, np.atleast_2d(out), fmt="%.10g")
    else:
        np.save(args.output, out)
        if not args.quiet:
            print(f"wrote {args.output}: {out.shape[0]} predictions of {out.shape[1:]}")
    return 0


def _parameter_count(m: io.ModelFile) -> int:
    """Stored parameters: every factor entry, bias and covariance entry."""
    return int(sum(t.size for name, t in m.tensors.items() if name != "input.mean"))


def _cmd_inspect(args: argparse.Namespace) -> int:
    m = io.read_model(args.model)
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
    from .demo import run_demo

    run_demo(
        args.out, n_participants=args.participants, seed=args.seed, quiet=args.quiet
    )
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .experiments import shapes, tmg

    experiment = tmg if args.experiment == "tmg" else shapes
    return experiment.main(args.options)


def _cmd_teleop(args: argparse.Namespace) -> int:
    from .experiments.teleop import run_cli

    run_cli(args.participants, args.quick, args.seed, args.out, args.quiet)
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tme`` (exposed for the documentation and tests)."""
    parser = argparse.ArgumentParser(
        prog="tme",
        description="Tensor-variate mixture of experts: fit, predict and inspect "
        "model files.",
    )
    parser.add_argument("--version", action="version", version=io.package_version())
    sub = parser.add_subparsers(dest="command", required=True)

    demo = sub.add_parser(
        "demo", help="the main job on simulated bracelet data (about a minute)"
    )
    demo.add_argument("--out", default="tme-demo", help="output folder")
    demo.add_argument("--participants", type=int, default=3)
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--quiet", action="store_true")
    demo.set_defaults(run=_cmd_demo)

    reproduce = sub.add_parser(
        "reproduce", help="rerun an experiment of the paper (shapes, tmg)"
    )
    reproduce.add_argument("experiment", choices=["shapes", "tmg"])
    reproduce.add_argument(
        "options",
        nargs=argparse.REMAINDER,
        help="options of the experiment (see: tme reproduce shapes --help)",
    )
    reproduce.set_defaults(run=_cmd_reproduce)

    fit = sub.add_parser("fit", help="fit a model on .npy/.npz data and save it")
    fit.add_argument("data", help=".npz with arrays X and y (or a .npy of X)")
    fit.add_argument("-o", "--output", required=True, help="model file to write")
    fit.add_argument("--model", choices=sorted(_KINDS), default="tme")
    fit.add_argument("--targets", help=".npy of y when data is a .npy of X")
    fit.add_argument("--labels", help=".npy of init labels (tme)")
    fit.add_argument("--x-key", default="X")
    fit.add_argument("--y-key", default="y")
    fit.add_argument(
        "--labels-key", default=None, help="name of the init labels in the .npz"
    )
    fit.add_argument("--input-shape", type=_shape, help="sample shape, e.g. 8x40")
    fit.add_argument("--rank", type=int, default=1, help="(expert) rank")
    fit.add_argument("--gate-rank", type=int, default=1)
    fit.add_argument("--experts", type=int, default=2)
    fit.add_argument("--alpha", type=float, default=1e-2)
    fit.add_argument("--n-init", type=int, default=1)
    fit.add_argument("--seed", type=int, default=0)
    fit.add_argument("--quiet", action="store_true")
    fit.set_defaults(run=_cmd_fit)

    predict = sub.add_parser("predict", help="predict with a model file (Rust core)")
    predict.add_argument("model", help="model file")
    predict.add_argument("data", help=".npy of X, or .npz with an array X")
    predict.add_argument("-o", "--output", help=".npy to write (default: print)")
    predict.add_argument("--x-key", default="X")
    predict.add_argument("--quiet", action="store_true")
    predict.set_defaults(run=_cmd_predict)

    inspect = sub.add_parser("inspect", help="print a model file's kind and shapes")
    inspect.add_argument("model", help="model file")
    inspect.add_argument("--json", action="store_true", help="one JSON object")
    inspect.set_defaults(run=_cmd_inspect)

    bench = sub.add_parser("bench", help="per-sample latency of a model file")
    bench.add_argument("model", help="model file")
    bench.add_argument("--calls", type=int, default=20_000)
    bench.add_argument("--seed", type=int, default=0)
    bench.set_defaults(run=_cmd_bench)

    teleop = sub.add_parser(
        "teleop",
        help="simulated teleoperation study: TME and RR in the paper's 8 tasks "
        "(9 participants: about 2 minutes)",
    )
    teleop.add_argument(
        "--participants", type=int, help="virtual participants (default 9)"
    )
    teleop.add_argument(
        "--quick", action="store_true", help="1 participant, 40 s tasks (CI)"
    )
    teleop.add_argument("--seed", type=int, default=0)
    teleop.add_argument("--out", help="folder for teleop_trials.csv and the figure")
    teleop.add_argument("--quiet", action="store_true")
    teleop.set_defaults(run=_cmd_teleop)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``tme`` with ``argv`` (default: the process arguments); the exit status.

    Examples
    --------
    >>> main(["inspect", "no-such-file.tme"])
    2
    """
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args))
    except FileNotFoundError as exc:
        name = exc.filename or str(exc)
        print(f"tme {args.command}: error: {name}: no such file", file=sys.stderr)
    except (CliError, TmeError, ValueError, TypeError, OSError) as exc:
        print(f"tme {args.command}: error: {exc}", file=sys.stderr)
    except ImportError as exc:
        print(
            f"tme {args.command}: error: the compiled module is missing ({exc}); "
            "reinstall tme with pip",
            file=sys.stderr,
        )
    return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
