#!/usr/bin/env python
"""Per-step cost of the control loop's input-novelty guard and online adaptation,
beside the plain step, from Python and from Rust (docs/control.md, "Online
adaptation").

The model is a TME of the tactile size (8 x 40 inputs, K = 6 experts, D_out = 6
outputs, gate and expert ranks 2) fitted on simulated participant 0 of the bracelet
simulator, with the novelty score of its training inputs (q = 8 directions). Three
configurations run the same frames: plain (1 Hz filter, 20 Hz), with the novelty
guard, and with the online adaptation (which scores five shifts a step). In Python,
each ``Controller.step`` is timed alone with ``time.perf_counter_ns``, the
configurations interleaved in rounds so that drift in the machine's state hits all
alike, the garbage collector off. With ``--rust``, the same model and configurations
go to ``cargo run --release -p tme-bench -- control --rate 0`` (its own timing,
docs/control.md "Measured latencies"). BLAS is pinned to one thread.

Usage::

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benches/python/bench_adaptation.py \
        [--calls N] [--rounds N] [--rust] [--out DIR]
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import tme  # noqa: E402
from tme.control import Controller  # noqa: E402
from tme.datasets.tmg import preprocess, simulate_participant  # noqa: E402
from tme.novelty import with_novelty  # noqa: E402


def _config(extra: dict) -> dict:
    channel = {"threshold": 0.2, "gain": 0.5}
    return {
        "rate_hz": 20.0,
        "filter": {"cutoff_hz": 1.0},
        "arm": {
            "forward": {"output": 0, **channel},
            "backward": {"output": 1, **channel},
            "max_velocity": 1.0,
        },
        "hand": {
            "close": {"output": 2, **channel},
            "open": {"output": 3, **channel},
            "max_rate": 1.0,
        },
        **extra,
    }


CONFIGS = {
    "plain": _config({}),
    "novelty guard": _config({"novelty": {}}),
    "online adaptation": _config({"adaptation": {}}),
    "both": _config({"novelty": {}, "adaptation": {}}),
}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20_000, help="steps per round")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--rust", action="store_true", help="also run tme-bench")
    parser.add_argument("--out", help="folder for the model and configurations")
    args = parser.parse_args()

    rec = simulate_participant(0, 20.0, 0)
    frames = preprocess(rec, center=False)
    train = rec.phase != "transition"
    est = tme.TensorMixtureOfExperts(
        6, gate_rank=2, expert_rank=2, init="labels", random_state=0
    ).fit(frames[train], rec.stimulus[train], init_labels=rec.movement[train])
    model = with_novelty(est, frames[train])
    stream = np.ascontiguousarray(frames.reshape(len(frames), -1))

    controllers = {name: Controller(model, cfg) for name, cfg in CONFIGS.items()}
    times = {name: [] for name in controllers}
    for ctrl in controllers.values():  # warm up
        for x in stream[:2000]:
            ctrl.step(x)
    clock = time.perf_counter_ns
    gc.disable()
    try:
        for _ in range(args.rounds):
            for name, ctrl in controllers.items():
                t = times[name]
                for i in range(args.calls):
                    x = stream[i % len(stream)]
                    t0 = clock()
                    ctrl.step(x)
                    t.append(clock() - t0)
    finally:
        gc.enable()
    print(f"Python Controller.step, {args.rounds} x {args.calls} calls each (ns):")
    base = float(np.median(times["plain"]))
    for name, t in times.items():
        q = np.percentile(t, [50, 99])
        print(
            f"  {name:18s} p50 {q[0]:8.0f}  p99 {q[1]:8.0f}  "
            f"p50 / plain {q[0] / base:5.2f}"
        )
    shift = controllers["online adaptation"].shift
    print(f"  (the adaptation's estimate after the run: {shift})")

    if args.rust:
        folder = Path(args.out or tempfile.mkdtemp(prefix="tme-bench-adapt-"))
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "model.tme").write_bytes(model)
        print("tme-bench control --rate 0 --steps 1000000:")
        for name, cfg in CONFIGS.items():
            path = folder / f"{name.replace(' ', '-')}.json"
            path.write_text(json.dumps(cfg))
            cmd = [
                "cargo", "run", "-q", "--release", "-p", "tme-bench", "--",
                "control", "--rate", "0", "--steps", "1000000",
                "--model", str(folder / "model.tme"), "--config", str(path),
            ]  # fmt: skip
            done = subprocess.run(cmd, capture_output=True, text=True, check=True)
            lines = [ln for ln in done.stdout.splitlines() if ln.startswith("step ")]
            shown = " ".join(lines[0].split()[1:3]) if lines else done.stdout.strip()
            print(f"  {name:18s} p50, p99 (ns): {shown}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
