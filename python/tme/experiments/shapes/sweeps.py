"""The Figure 4-like sweeps of the 2-D shapes experiment: weight recovery against
the sample size and against the noise level."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ...parallel import iter_tasks
from ..common import Progress
from .recovery import run_shapes
from .settings import ShapesSettings

__all__ = ["SweepPoint", "SweepResult", "run_sweeps"]


@dataclass
class SweepPoint:
    """One fit of a sweep: the swept variable, its value, the model and metrics."""

    variable: str
    value: float
    seed: int
    label: str
    rmse_experts_pooled: float
    rmse_gate: float
    rmse_all: float
    fit_time: float


@dataclass
class SweepResult:
    """Points of :func:`run_sweeps` and its settings."""

    settings: ShapesSettings
    points: list[SweepPoint] = field(default_factory=list)
    total_time: float = 0.0

    def curve(
        self, variable: str, label: str, metric: str = "rmse_experts_pooled"
    ) -> tuple[NDArray, NDArray, NDArray]:
        """Values, mean and standard deviation (over seeds) of one curve."""
        pts = [p for p in self.points if p.variable == variable and p.label == label]
        values = np.array(sorted({p.value for p in pts}))
        per = [[getattr(p, metric) for p in pts if p.value == v] for v in values]
        return (
            values,
            np.array([np.mean(m) for m in per]),
            np.array([np.std(m) for m in per]),
        )


def run_sweeps(
    settings: ShapesSettings | None = None,
    progress: Progress | None = None,
    n_jobs: int | None = None,
) -> SweepResult:
    """Figure 4-like sweeps: RMSE against the sample size and the noise level.

    For each ``n`` of ``settings.sweep_n_per_expert`` (at noise ``settings.noise``)
    and each level of ``settings.sweep_noise`` (at ``settings.n_per_expert``
    samples per expert), and each of ``settings.sweep_seeds``, fits ME and TME at
    ``settings.sweep_rank`` with the protocol ``settings.sweep_protocol``.

    Parameters
    ----------
    settings : ShapesSettings, optional
        Default: ``ShapesSettings()``.
    progress : callable, optional
        Called with a message after each point.
    n_jobs : int or None, default=None
        Points (data sets) run at once, through joblib (:mod:`tme.parallel`).

    Returns
    -------
    SweepResult
    """
    t_start = time.perf_counter()
    settings = ShapesSettings() if settings is None else settings
    result = SweepResult(settings)
    points = [("n_per_expert", n, settings.noise) for n in settings.sweep_n_per_expert]
    points += [("noise", settings.n_per_expert, v) for v in settings.sweep_noise]
    runs = [
        (variable, n_per_expert, noise, seed)
        for variable, n_per_expert, noise in points
        for seed in settings.sweep_seeds
    ]
    ones = [
        dataclasses.replace(
            settings,
            n_per_expert=n_per_expert,
            noise=noise,
            protocols=(settings.sweep_protocol,),
            seed=seed,
            rank_pairs=(settings.sweep_rank,),
            include_me=True,
        )
        for _, n_per_expert, noise, seed in runs
    ]
    done = iter_tasks(run_shapes, [(one,) for one in ones], n_jobs)
    for (variable, n_per_expert, noise, seed), shapes in zip(runs, done, strict=True):
        for f in shapes.fits:
            result.points.append(
                SweepPoint(
                    variable=variable,
                    value=float(n_per_expert if variable == "n_per_expert" else noise),
                    seed=int(seed),
                    label=f.label,
                    rmse_experts_pooled=f.rmse_experts_pooled,
                    rmse_gate=f.rmse_gate,
                    rmse_all=f.rmse_all,
                    fit_time=f.fit_time,
                )
            )
            if progress is not None:
                progress(
                    f"sweep {variable}: n_per_expert={n_per_expert}, "
                    f"noise={noise:g}, seed {seed}, {f.label}: expert RMSE "
                    f"{f.rmse_experts_pooled:.4f} ({f.fit_time:.2f} s)"
                )
    result.total_time = time.perf_counter() - t_start
    return result
