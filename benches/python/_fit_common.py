"""What the training benchmarks bench_fit.py and bench_scaling.py share.

The run header (command, machine, BLAS, git revision), the one-thread BLAS limit,
the synthetic tactile data of part (a), the timing loop around ``fit``, the cell
formatting of the report tables, and the options ``--repeat``, ``--quick`` and
``--out``.

Import this module only after pinning BLAS to one thread: it imports NumPy, so the
thread variables must be set before it is imported (each script does this first).
"""

from __future__ import annotations

import argparse
import os
import platform
import shlex
import subprocess
import sys
import time
import warnings
from collections.abc import Callable, Mapping
from contextlib import AbstractContextManager, nullcontext
from pathlib import Path
from typing import Any

import numpy as np
import scipy  # type: ignore[import-untyped]

try:
    import threadpoolctl  # type: ignore[import-untyped]
except ImportError:  # pragma: no cover - optional
    threadpoolctl = None

_PYTHON = str(Path(__file__).resolve().parents[2] / "python")
if _PYTHON not in sys.path:
    sys.path.insert(0, _PYTHON)

import tme  # noqa: E402

# -------------------------------------------------------------------- machine


def _cpuinfo() -> dict[str, str]:
    info: dict[str, str] = {}
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return info
    processors = 0
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key, value = key.strip(), value.strip()
        if key == "processor":
            processors += 1
        elif key in ("model name", "cpu cores", "flags") and key not in info:
            info[key] = value
    info["processors"] = str(processors)
    return info


def _blas_description() -> list[str]:
    lines = []
    if threadpoolctl is not None:
        for pool in threadpoolctl.threadpool_info():
            lines.append(
                f"threadpoolctl: {pool.get('internal_api')} {pool.get('version')} "
                f"({pool.get('user_api')}, architecture {pool.get('architecture')}, "
                f"num_threads={pool.get('num_threads')}, "
                f"{Path(str(pool.get('filepath'))).name})"
            )
        if not lines:
            lines.append("threadpoolctl: no thread pool found")
    else:
        lines.append("threadpoolctl: not installed")
        try:
            blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]
            lines.append(
                f"numpy BLAS: {blas.get('name')} {blas.get('version')} "
                f"({blas.get('openblas configuration', '')})"
            )
        except Exception as exc:  # pragma: no cover - old numpy
            lines.append(f"numpy BLAS: unknown ({exc})")
    return lines


def _git_revision() -> str:
    root = Path(__file__).resolve().parents[2]
    try:
        rev = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--", "python/tme"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "git revision: unknown"
    state = "with local changes in python/tme" if dirty else "python/tme clean"
    return f"git revision: {rev} ({state})"


def machine_description(env_before: Mapping[str, str | None]) -> list[str]:
    """The machine lines of the header; ``env_before`` maps each thread variable
    to its value before the script pinned it (None: unset)."""
    cpu = _cpuinfo()
    flags = set(cpu.get("flags", "").split())
    simd = [f for f in ("avx2", "fma", "avx512f") if f in flags]
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        affinity = os.cpu_count() or 0
    lines = [
        f"CPU: {cpu.get('model name', platform.processor() or 'unknown')} "
        f"({cpu.get('processors', '?')} logical processors, "
        f"{cpu.get('cpu cores', '?')} cores per socket, {affinity} usable; "
        f"SIMD: {', '.join(simd) or 'none of avx2/fma/avx512f'})",
        f"Python {platform.python_version()}, numpy {np.__version__}, "
        f"scipy {scipy.__version__}, tme {tme.__version__}",
        _git_revision(),
        "thread variables: "
        + ", ".join(f"{v}={os.environ[v]} (was {env_before[v]})" for v in env_before),
    ]
    return lines + _blas_description()


def one_thread() -> AbstractContextManager[Any]:
    if threadpoolctl is None:
        return nullcontext()
    return threadpoolctl.threadpool_limits(limits=1)


# ----------------------------------------------------------------------- data


def make_tactile(
    n: int, seed: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Synthetic bracelet data from a 6-expert model.

    Movement k has a rank-2 pressure pattern P_k (two smooth bumps, periodic
    around the 40 columns of the forearm torus). A sample of movement k with
    activation s ~ U(0, 1) is ``X = s P_k + 0.05 noise`` and its outputs are
    ``y = s e_k + 0.01 noise``: output k only, proportional to the activation.
    Returns X (n, 8, 40), Y (n, 6), labels (n,), patterns (6, 8, 40).
    """
    rng = np.random.default_rng(seed)
    rows, cols, k = 8, 40, 6
    i = np.arange(rows)
    j = np.arange(cols)
    patterns = np.zeros((k, rows, cols))
    for m in range(k):
        for _ in range(2):
            ci, cj = rng.uniform(0, rows), rng.uniform(0, cols)
            wi, wj = rng.uniform(1.0, 2.5), rng.uniform(2.0, 5.0)
            a = np.exp(-0.5 * ((i - ci) / wi) ** 2)
            dj = np.abs(j - cj)
            b = np.exp(-0.5 * (np.minimum(dj, cols - dj) / wj) ** 2)
            patterns[m] += rng.uniform(0.5, 1.5) * np.outer(a, b)
    labels = rng.permutation(np.arange(n) % k)
    s = rng.uniform(0.0, 1.0, size=n)
    X = s[:, None, None] * patterns[labels] + 0.05 * rng.standard_normal(
        (n, rows, cols)
    )
    Y = np.zeros((n, k))
    Y[np.arange(n), labels] = s
    Y += 0.01 * rng.standard_normal((n, k))
    return X, Y, labels, patterns


# ---------------------------------------------------------------- measurement


def time_fit(
    make: Callable[[], Any], fit: Callable[[Any], Any], repeat: int
) -> tuple[Any, list[float], list[str]]:
    times, caught = [], []
    model = None
    for _ in range(repeat):
        model = make()
        with warnings.catch_warnings(record=True) as record:
            warnings.simplefilter("always")
            with one_thread():
                t0 = time.perf_counter()
                fit(model)
                times.append(time.perf_counter() - t0)
        caught = [f"{w.category.__name__}" for w in record]
    return model, times, sorted(set(caught))


# -------------------------------------------------------------------- output


def fmt(value: Any, spec: str = "") -> str:
    if value is None or value == "":
        return "n/a"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return format(value, spec)


def run_header(
    title: str,
    env_before: Mapping[str, str | None],
    argv: list[str] | None,
    repeat: int,
) -> list[str]:
    """The report's first lines: title, command, machine, runs per fit."""
    command = " ".join(
        [f"{v}={env_before[v]}" for v in env_before if env_before[v] is not None]
        + ["python", shlex.join(sys.argv if argv is None else [sys.argv[0], *argv])]
    )
    header = [title, "", f"command: `{command}`", ""]
    header += [f"- {line}" for line in machine_description(env_before)]
    header += [
        f"- {repeat} run(s) per fit, time.perf_counter around fit, random_state=0",
        "",
    ]
    return header


def parser_with_common_options(
    description: str, quick_help: str
) -> argparse.ArgumentParser:
    """A parser with ``--repeat``, ``--quick`` (help: ``quick_help``) and ``--out``."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument(
        "--repeat", type=int, default=3, help="runs per fit (default 3)"
    )
    parser.add_argument("--quick", action="store_true", help=quick_help)
    parser.add_argument(
        "--out", type=Path, help="also write the report (markdown) here"
    )
    return parser


def runs_per_fit(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """1 with ``--quick``, else ``--repeat`` (an error unless >= 1)."""
    repeat = 1 if args.quick else args.repeat
    if repeat < 1:
        parser.error("--repeat must be >= 1")
    return repeat


def write_report(out: Path | None, text: str) -> None:
    """Write the report to ``--out`` when given."""
    if out is not None:
        out.write_text(text)
        print(f"\nwrote {out}")
