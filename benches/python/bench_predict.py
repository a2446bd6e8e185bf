#!/usr/bin/env python
"""Per-sample prediction latency of tme.Predictor against NumPy and ONNX Runtime.

The model is the tactile-sized TME: 8 x 40 inputs (P = 320), K = 6 experts, D_out = 6
outputs, gate and expert ranks 2, with an input mean; its factors are random and
written with tme's own file writer (``tme.io.model_bytes``), so no fit is needed.

In one run, each contender predicts the same samples (cycling through 64 distinct
C-contiguous float64 samples) and every call is timed alone with
``time.perf_counter_ns``; after a warm-up, rounds of each contender are interleaved
so that drift in the machine's state hits all of them alike. The garbage collector is
off while timing. Contenders:

- ``Predictor.predict_one(x, out=buf)``: the allocation-free fast path;
- ``Predictor.predict_one(x)``: a new output array per call;
- ``Predictor.predict(x)``: the general method on one sample;
- NumPy: the same folded model, one ``np.dot`` with the dense (P, K + K*D_out)
  weights into a preallocated buffer, softmax over the K gate logits and one
  (K,) @ (K, D_out) product for the mixing;
- the same in NumPy as usually written (new arrays every call), for context;
- ONNX Runtime (if ``onnx`` and ``onnxruntime`` import): the library's export of the
  same model file (``tme.export_onnx.model_to_onnx``, what ``est.to_onnx()`` and
  ``tme export --onnx`` write; float64, opset 13: Sub for the centring, MatMul + Add
  for the gate and for the experts, Softmax, Reshape + MatMul for the mixing), one
  intra-op thread, ``session.run`` (fetching ``y`` only) and with pre-bound inputs
  (IOBinding).

A last line times ``predict_one`` on a 1-input trr model: the binding's own cost.
Every contender's output is first checked against the Predictor's (1e-9 relative).
BLAS is pinned to one thread (environment variables set before NumPy is imported).
Targets (issue): predict_one(x, out=...) p50 <= 3 us and >= 7x faster than the NumPy
forward pass in the same run.

Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benches/python/bench_predict.py \
        [--calls N] [--warmup N] [--rounds N]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from functools import reduce  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import tme  # noqa: E402
from numpy.typing import NDArray  # noqa: E402
from tme.io import model_bytes, read_model  # noqa: E402

SHAPE = (8, 40)
K = 6
D_OUT = 6
RANK = 2
N_SAMPLES = 64  # distinct samples the contenders cycle through
FAST = "predict_one(x, out=buf)"


def synthetic_model(seed: int = 0) -> tuple[bytes, dict[str, NDArray[np.float64]]]:
    """The bytes of a rank-2 TME file, and its tensors."""
    rng = np.random.default_rng(seed)
    tensors: dict[str, NDArray[np.float64]] = {
        "input.mean": rng.normal(size=SHAPE),
        "gate.bias": rng.normal(size=K),
    }
    scale = 1.0 / np.sqrt(np.prod(SHAPE))
    for d, i_d in enumerate(SHAPE):
        tensors[f"gate.factor.{d}"] = rng.normal(size=(K, RANK, i_d)) * np.sqrt(scale)
    for k in range(K):
        tensors[f"expert.{k}.bias"] = rng.normal(size=D_OUT)
        for d, i_d in enumerate(SHAPE):
            tensors[f"expert.{k}.factor.{d}"] = rng.normal(
                size=(D_OUT, RANK, i_d)
            ) * np.sqrt(scale)
        a = rng.normal(size=(D_OUT, D_OUT))
        tensors[f"expert.{k}.covariance"] = a @ a.T / D_OUT + 0.1 * np.eye(D_OUT)
    metadata = {
        "format": "tme",
        "format_version": "1",
        "model": "tme",
        "input_shape": json.dumps(list(SHAPE)),
        "n_experts": str(K),
        "n_outputs": str(D_OUT),
        "producer": "benches/python/bench_predict.py",
    }
    return model_bytes(tensors, metadata), tensors


def tiny_model() -> bytes:
    """A trr file with one input and one output: predict_one on it costs the binding's
    overhead (argument checks, lock, call) and almost no arithmetic."""
    tensors = {
        "expert.0.bias": np.array([0.5]),
        "expert.0.factor.0": np.array([[[2.0]]]),
    }
    metadata = {
        "format": "tme",
        "format_version": "1",
        "model": "trr",
        "input_shape": "[1]",
        "n_experts": "1",
        "n_outputs": "1",
    }
    return model_bytes(tensors, metadata)


def folded(
    tensors: dict[str, NDArray[np.float64]],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Dense weights W (P, K + K*D_out), C order, and bias (input mean folded in):
    columns are the K gate logits, then expert k output j at K + k*D_out + j."""

    def dense(prefix: str, t: int) -> NDArray[np.float64]:
        fs = [tensors[f"{prefix}.factor.{d}"][t] for d in range(len(SHAPE))]
        terms = [reduce(np.kron, [f[r] for f in fs]) for r in range(RANK)]
        return np.asarray(np.sum(terms, axis=0), dtype=np.float64)

    cols = [dense("gate", k) for k in range(K)]
    bias = [tensors["gate.bias"]]
    for k in range(K):
        cols += [dense(f"expert.{k}", j) for j in range(D_OUT)]
        bias.append(tensors[f"expert.{k}.bias"])
    W = np.ascontiguousarray(np.stack(cols, axis=1))
    b = np.concatenate(bias) - tensors["input.mean"].reshape(-1) @ W
    return W, b


def numpy_forward(
    W: NDArray[np.float64], b: NDArray[np.float64]
) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
    """The folded forward pass in NumPy, with every buffer preallocated."""
    z = np.empty(W.shape[1])
    g = np.empty(K)
    y = np.empty(D_OUT)
    logits, means = z[:K], z[K:].reshape(K, D_OUT)

    def forward(x: NDArray[np.float64]) -> NDArray[np.float64]:
        np.dot(x.reshape(-1), W, out=z)
        np.add(z, b, out=z)
        np.subtract(logits, logits.max(), out=g)
        np.exp(g, out=g)
        np.divide(g, g.sum(), out=g)
        np.dot(g, means, out=y)
        return y

    return forward


def numpy_forward_allocating(
    W: NDArray[np.float64], b: NDArray[np.float64]
) -> Callable[[NDArray[np.float64]], NDArray[np.float64]]:
    """The same forward pass as one usually writes it (new arrays in every call); for
    context only, the targets are checked against :func:`numpy_forward`."""

    def forward(x: NDArray[np.float64]) -> NDArray[np.float64]:
        z = x.reshape(-1) @ W + b
        a = z[:K]
        g = np.exp(a - a.max())
        g /= g.sum()
        return g @ z[K:].reshape(K, D_OUT)

    return forward


def onnx_contenders(
    data: bytes,
) -> tuple[dict[str, Callable[[NDArray[np.float64]], Any]], str]:
    """ONNX Runtime session.run and IOBinding on the library's export of the model
    file (float64), or a skip message."""
    try:
        import onnxruntime as ort  # type: ignore[import-untyped, import-not-found, unused-ignore]
        from tme.export_onnx import model_to_onnx, require_onnx

        onnx = require_onnx()
    except ImportError as exc:
        return {}, f"ONNX Runtime skipped: {exc}"

    model = model_to_onnx(read_model(data), dtype=np.float64)
    p = model.graph.input[0].type.tensor_type.shape.dim[1].dim_value
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    options.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    session = ort.InferenceSession(
        model.SerializeToString(), options, providers=["CPUExecutionProvider"]
    )

    def run(x: NDArray[np.float64]) -> Any:
        return session.run(["y"], {"X": x.reshape(1, p)})[0]

    binding = session.io_binding()
    y_out = ort.OrtValue.ortvalue_from_numpy(np.empty((1, D_OUT)))
    binding.bind_ortvalue_output("y", y_out)

    def bound(x: NDArray[np.float64]) -> Any:
        binding.bind_cpu_input("X", x.reshape(1, p))
        session.run_with_iobinding(binding)
        return y_out.numpy()

    return (
        {"onnxruntime run": run, "onnxruntime iobinding": bound},
        f"onnxruntime {ort.__version__}, onnx {onnx.__version__}",
    )


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def time_calls(
    fn: Callable[[NDArray[np.float64]], Any], xs: list[NDArray[np.float64]], n: int
) -> list[int]:
    """Nanoseconds of each of n calls, each timed alone."""
    clock = time.perf_counter_ns
    m = len(xs)
    out: list[int] = []
    append = out.append
    for i in range(n):
        x = xs[i % m]
        t0 = clock()
        fn(x)
        append(clock() - t0)
    return out


def time_predict_one_out(
    predictor: Any, buf: NDArray[np.float64], xs: list[NDArray[np.float64]], n: int
) -> list[int]:
    """:func:`time_calls` for ``predict_one(x, out=buf)``, called inline rather than
    through a lambda, whose extra Python frame would be timed too."""
    clock = time.perf_counter_ns
    predict_one = predictor.predict_one
    m = len(xs)
    out: list[int] = []
    append = out.append
    for i in range(n):
        x = xs[i % m]
        t0 = clock()
        predict_one(x, out=buf)
        append(clock() - t0)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--calls", type=int, default=20_000, help="timed calls each")
    parser.add_argument("--warmup", type=int, default=2_000, help="untimed calls each")
    parser.add_argument("--rounds", type=int, default=4, help="interleaved rounds")
    args = parser.parse_args()

    data, tensors = synthetic_model()
    predictor = tme.Predictor.from_bytes(data)
    W, b = folded(tensors)
    rng = np.random.default_rng(1)
    xs = [np.ascontiguousarray(x) for x in rng.normal(size=(N_SAMPLES, *SHAPE))]
    buf = np.empty(predictor.prediction_len)

    contenders: dict[str, Callable[[NDArray[np.float64]], Any]] = {
        FAST: lambda x: predictor.predict_one(x, out=buf),
        "predict_one(x)": predictor.predict_one,
        "predict(x)": predictor.predict,
        "numpy forward": numpy_forward(W, b),
        "numpy forward, allocating": numpy_forward_allocating(W, b),
    }
    onnx_fns, onnx_note = onnx_contenders(data)
    contenders.update(onnx_fns)

    # Same answers first: the contenders compute the same thing.
    expected = tme.reference_predict(data, np.stack(xs))
    for name, fn in contenders.items():
        for i in (0, 17, 63):
            got = np.asarray(fn(xs[i])).reshape(-1)
            if not np.allclose(got, expected[i], rtol=1e-9, atol=1e-12):
                print(f"{name}: wrong result for sample {i}: {got} vs {expected[i]}")
                return 1

    per_round = -(-args.calls // args.rounds)
    times: dict[str, list[int]] = {name: [] for name in contenders}

    def measure(name: str, n: int) -> list[int]:
        if name == FAST:
            return time_predict_one_out(predictor, buf, xs, n)
        return time_calls(contenders[name], xs, n)

    for name in contenders:
        measure(name, args.warmup)
    gc.collect()
    gc.disable()
    try:
        for _ in range(args.rounds):
            for name in contenders:
                times[name] += measure(name, per_round)
    finally:
        gc.enable()

    print("tme.Predictor per-sample latency (bench_predict.py)")
    print(
        f"model: tme, input {SHAPE[0]} x {SHAPE[1]} (P = {W.shape[0]}), K = {K}, "
        f"D_out = {D_OUT}, ranks {RANK}/{RANK}; dense weights {W.shape[0]} x "
        f"{W.shape[1]} ({W.nbytes / 1024:.0f} KiB)"
    )
    print(
        f"machine: {cpu_model()}, {os.cpu_count()} logical CPUs; Python "
        f"{platform.python_version()} ({sys.implementation.name}), NumPy "
        f"{np.__version__}, tme {tme.__version__}; {onnx_note}"
    )
    print(
        f"threads: BLAS 1 (OMP/OPENBLAS/MKL_NUM_THREADS=1), ONNX Runtime intra-op 1; "
        f"{per_round * args.rounds} timed calls each after {args.warmup} warm-up, "
        f"{args.rounds} interleaved rounds, gc off"
    )
    print()
    header = f"{'contender':<28}{'p50':>9}{'p99':>9}{'p99.9':>9}{'max':>10}  (us)"
    print(header)
    print("-" * len(header))
    p50 = {}
    for name, ns in times.items():
        q = np.percentile(np.asarray(ns) / 1000.0, [50, 99, 99.9])
        p50[name] = q[0]
        print(f"{name:<28}{q[0]:>9.2f}{q[1]:>9.2f}{q[2]:>9.2f}{max(ns) / 1000:>10.1f}")
    tiny = tme.Predictor.from_bytes(tiny_model())
    tiny_x, tiny_buf = [np.ones(1)], np.empty(1)
    time_predict_one_out(tiny, tiny_buf, tiny_x, args.warmup)
    gc.disable()
    try:
        tiny_ns = time_predict_one_out(tiny, tiny_buf, tiny_x, args.calls)
    finally:
        gc.enable()
    overhead = np.percentile(np.asarray(tiny_ns) / 1000.0, 50)
    print(
        f"binding overhead: predict_one(x, out=buf) on a 1-input trr model, "
        f"p50 {overhead:.2f} us (timer included)"
    )
    print()
    fast = p50[FAST]
    print("ratios of p50 (contender / predict_one(x, out=buf)):")
    for name, value in p50.items():
        if name != FAST:
            print(f"  {name:<26}{value / fast:>7.1f}x")
    print()
    ratio = p50["numpy forward"] / fast
    ok_latency = fast <= 3.0
    ok_ratio = ratio >= 7.0
    print(
        f"target p50 <= 3 us:            {fast:.2f} us  "
        f"{'PASS' if ok_latency else 'FAIL'}"
    )
    print(
        f"target >= 7x NumPy forward:    {ratio:.1f}x  {'PASS' if ok_ratio else 'FAIL'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
