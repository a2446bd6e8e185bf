"""The 2-D shapes experiment of the TME paper: recovery of gate and expert weights.

Jaquier, Haschke and Calinon (arXiv 1902.11104) sample a data set from a mixture of
two experts on ``size x size`` inputs with i.i.d. N(0, 1) entries: the gate weight is
a cross, the expert weights are a disk and a T-shape (binary images from
:func:`tme.datasets.shape_image`), ``n_per_expert`` samples per expert, output noise
``noise`` times the standard deviation of the noise-free outputs, penalty
``alpha`` (lambda) on gate and experts. They fit the vector mixture of experts (ME)
and the tensor mixture of experts (TME) at gate and expert ranks 1..3, and compare
the recovered weight images with the truth (their Figures 3 and 4).

What this module does
---------------------
:func:`run_shapes`
    Draws the data with :func:`tme.datasets.make_tme_data` and fits

    * **ME**: :class:`tme.TensorMixtureOfExperts` on X flattened to (n, P) with
      ``input_shape=None``, the order-1 case (one mode, so rank 1 is a full weight
      vector);
    * **TME** at every (gate rank, expert rank) pair of ``ranks x ranks``,

    under two initialisation protocols, side by side:

    ``"true-assignments"``
        ``fit(X, y, init_labels=labels)`` with the **true** expert of every sample:
        the first M-step fits each expert, and the gate, to the true assignments.
        The authors' code leaks the truth the same way (the gate starts from the
        true assignments), so these numbers measure recovery *given* the correct
        partition, not the discovery of the partition.
    ``"data-driven"``
        No labels: ``init="kmeans"`` (k-means on the outputs, the default) or
        ``"random"``, with ``n_init`` restarts, keeping the start with the highest
        penalised log-likelihood (``init_used_`` is reported).

Metrics (per fitted model)
--------------------------
Matching
    The fitted experts are matched to the true ones before any comparison.
    ``matching="gate-mass"`` (default, as in ``benches/python/bench_fit.py``):
    true expert t is served by the fitted expert that receives the most gate
    probability on the training samples of label t (an assignment problem; it uses
    the true labels, never the true weights). ``matching="min-rmse"``: the
    permutation with the lowest pooled expert RMSE (optimistic).
Expert RMSE
    ``sqrt(mean((W_hat_t - W_t)**2))`` over the pixels, per true expert (disk, T),
    and pooled over both experts.
Gate RMSE
    The softmax gate is identifiable only through differences, so the gate is
    compared through ``V_hat_1 - V_hat_0`` (fitted classes in the matched order)
    against the true gate image. Sign convention of :func:`make_tme_data`: one
    gate tensor ``V`` means the logits ``(0, <V, X>)``, i.e. expert 1 (T-shape)
    wins where ``<cross, X> > 0``; hence ``V_1 - V_0`` should equal the cross. The
    cosine between the two images is reported as well (scale-free).
All-weights RMSE
    RMSE over the pooled pixels of both experts and the gate difference (close to
    the authors' single number, which pools expert and gate weights; their code
    compares the class-1 gate weights, not the difference, with the cross).
BIC, ``n_iter_``, convergence, fit time
    :meth:`TensorMixtureOfExperts.bic` on the training data, EM iterations of the
    kept start, and ``time.perf_counter`` around ``fit``. Warnings raised by a fit
    (e.g. :class:`sklearn.exceptions.ConvergenceWarning`) are recorded, not raised.

The authors' code has known defects that are **not** reproduced here (see
docs/sources.md, "The authors' public code"): the ME RMSE without its square root, the
TLR objective and gradient that disagree, and others; our numbers are therefore not
theirs. Rerun on this machine, their code gave (their metric, N = 1000, noise 10 %,
lambda 0.1): ME 0.302; TME (1, 1) 0.223, (2, 2) 0.117, (3, 3) 0.178.

Figures
-------
:func:`plot_weights` draws a Figure 3-like grid (truth, ME, every TME rank pair) and
:func:`plot_sweeps` a Figure 4-like plot from :func:`run_sweeps` (RMSE against the
sample size and against the noise level). They need matplotlib (the optional
``plots`` extra), imported lazily with the Agg backend; everything else works
without it.

Command line::

    python -m tme.experiments.shapes [--quick] [--sweeps] [--out DIR]
"""

from __future__ import annotations

import argparse
import itertools
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from ..datasets.shapes import make_tme_data, shape_image
from ..mixture import TensorMixtureOfExperts
from ._report import markdown_table, progress_lines, pyplot, write_rows_csv

__all__ = [
    "EXPERT_SHAPES",
    "GATE_SHAPE",
    "PROTOCOLS",
    "TABLE_COLUMNS",
    "ModelFit",
    "ShapesResult",
    "SweepPoint",
    "SweepResult",
    "describe",
    "main",
    "plot_sweeps",
    "plot_weights",
    "results_table",
    "run_shapes",
    "run_sweeps",
    "table_rows",
    "write_csv",
]

#: Gate image of the experiment (the identifiable difference V_1 - V_0).
GATE_SHAPE = "cross"
#: Expert images, expert 0 then expert 1.
EXPERT_SHAPES = ("disk", "t_shape")
#: Initialisation protocols accepted by :func:`run_shapes`.
PROTOCOLS = ("true-assignments", "data-driven")
_MATCHINGS = ("gate-mass", "min-rmse")
_DATA_DRIVEN_INITS = ("kmeans", "random")
_EXPERT_LABELS = {"disk": "disk", "t_shape": "T"}

#: Columns of :func:`results_table`, :func:`table_rows` and :func:`write_csv`.
TABLE_COLUMNS = (
    "protocol",
    "model",
    "gate rank",
    "expert rank",
    "start used",
    "RMSE disk",
    "RMSE T",
    "expert RMSE (pooled)",
    "gate RMSE (V1-V0 vs cross)",
    "gate cosine",
    "all-weights RMSE",
    "BIC",
    "n_iter",
    "converged",
    "fit time (s)",
    "warnings",
)
#: Format of the numeric columns in the markdown table (CSV keeps full precision).
_FORMATS = {
    "RMSE disk": ".4f",
    "RMSE T": ".4f",
    "expert RMSE (pooled)": ".4f",
    "gate RMSE (V1-V0 vs cross)": ".4f",
    "gate cosine": ".3f",
    "all-weights RMSE": ".4f",
    "BIC": ".1f",
    "fit time (s)": ".2f",
}

Progress = Callable[[str], None]


# --------------------------------------------------------------------- results


@dataclass
class ModelFit:
    """One fitted model of the shapes experiment and its recovery metrics.

    Attributes
    ----------
    protocol : str
        ``"true-assignments"`` or ``"data-driven"``.
    model : str
        ``"ME"`` (vector mixture of experts) or ``"TME"``.
    gate_rank, expert_rank : int or None
        CP ranks of the TME; None for ME.
    init_used : str
        ``init_used_`` of the fitted model (the kept start).
    permutation : tuple of int
        ``permutation[t]`` is the fitted expert matched to true expert t.
    rmse_experts : tuple of float
        Expert RMSE per true expert (disk, T).
    rmse_experts_pooled : float
        Expert RMSE pooled over both experts.
    rmse_gate : float
        RMSE of the fitted ``V_1 - V_0`` (matched order) against the true gate.
    gate_cosine : float
        Cosine between the fitted ``V_1 - V_0`` and the true gate.
    rmse_all : float
        RMSE over the pooled pixels of both experts and the gate difference.
    bic : float
        BIC on the training data.
    log_likelihood : float
        Final penalised log-likelihood of EM.
    n_iter : int
        EM iterations of the kept start.
    converged : bool
    fit_time : float
        Seconds spent in ``fit`` (all restarts).
    warnings : tuple of str
        Warning categories raised during ``fit``.
    expert_images : ndarray of shape (2, size, size)
        Fitted dense expert weights in the matched order (disk, T).
    gate_image : ndarray of shape (size, size)
        Fitted ``V_1 - V_0`` in the matched order.
    """

    protocol: str
    model: str
    gate_rank: int | None
    expert_rank: int | None
    init_used: str
    permutation: tuple[int, ...]
    rmse_experts: tuple[float, ...]
    rmse_experts_pooled: float
    rmse_gate: float
    gate_cosine: float
    rmse_all: float
    bic: float
    log_likelihood: float
    n_iter: int
    converged: bool
    fit_time: float
    warnings: tuple[str, ...]
    expert_images: NDArray[np.float64] = field(repr=False)
    gate_image: NDArray[np.float64] = field(repr=False)

    @property
    def label(self) -> str:
        """Short name: ``"ME"`` or ``"TME (r_g, r_e)"``."""
        if self.model == "ME":
            return "ME"
        return f"TME ({self.gate_rank}, {self.expert_rank})"


@dataclass
class ShapesResult:
    """Settings, truth and fitted models of one :func:`run_shapes` call.

    Attributes
    ----------
    size, n_per_expert, noise, alpha, ranks, protocols, n_init, random_state
        The arguments of :func:`run_shapes`.
    data_driven_init : str
        ``init`` of the data-driven protocol.
    matching : str
        How fitted experts were matched to the truth.
    true_gate : ndarray of shape (size, size)
        The cross (the true ``V_1 - V_0``).
    true_experts : ndarray of shape (2, size, size)
        Disk and T-shape.
    fits : list of ModelFit
        One per (protocol, model), protocols in the given order, ME first.
    data_time, total_time : float
        Seconds spent drawing the data, and in the whole run.
    """

    size: int
    n_per_expert: int
    noise: float
    alpha: float
    ranks: tuple[int, ...]
    protocols: tuple[str, ...]
    n_init: int
    random_state: int | None
    data_driven_init: str
    matching: str
    true_gate: NDArray[np.float64] = field(repr=False)
    true_experts: NDArray[np.float64] = field(repr=False)
    fits: list[ModelFit] = field(default_factory=list)
    data_time: float = 0.0
    total_time: float = 0.0

    def get(
        self,
        protocol: str,
        model: str = "TME",
        gate_rank: int | None = None,
        expert_rank: int | None = None,
    ) -> ModelFit:
        """The fit of a protocol and model (ranks for TME).

        Raises
        ------
        KeyError
            When no such fit was run.
        """
        for f in self.fits:
            if (f.protocol, f.model) == (protocol, model) and (
                model == "ME"
                or (f.gate_rank, f.expert_rank) == (gate_rank, expert_rank)
            ):
                return f
        raise KeyError((protocol, model, gate_rank, expert_rank))


# --------------------------------------------------------------------- helpers


def _dense(factors: Sequence[NDArray]) -> NDArray[np.float64]:
    """Dense weights (G, I_1, ..., I_D) from CP factors [(G, R, I_d), ...]."""
    out = np.asarray(factors[0])
    for f in factors[1:]:
        g, r = f.shape[:2]
        out = out[..., None] * f.reshape(g, r, *([1] * (out.ndim - 2)), f.shape[2])
    return out.sum(axis=1)


def _rmse(a: NDArray, b: NDArray) -> float:
    return float(np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2)))


def _cosine(a: NDArray, b: NDArray) -> float:
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    return float(np.sum(a * b) / (na * nb)) if na > 0 and nb > 0 else 0.0


def _check_int(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer >= {low}; found {value!r}")
    if value < low:
        raise ValueError(f"{name} must be an integer >= {low}; found {value!r}")
    return int(value)


def _truth(size: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    gate = shape_image(GATE_SHAPE, size)
    experts = np.stack([shape_image(s, size) for s in EXPERT_SHAPES])
    return gate, experts


def _match(
    model: TensorMixtureOfExperts,
    X: NDArray,
    labels: NDArray,
    experts_hat: NDArray,
    experts_true: NDArray,
    matching: str,
) -> NDArray[np.intp]:
    """perm[t] = fitted expert matched to true expert t."""
    k = experts_true.shape[0]
    if matching == "gate-mass":
        gate = model.gate_probabilities(X)
        mass = np.stack([gate[labels == t].sum(axis=0) for t in range(k)])
        _, perm = linear_sum_assignment(-mass)
        return np.asarray(perm, dtype=np.intp)
    best = min(
        itertools.permutations(range(k)),
        key=lambda p: _rmse(experts_hat[list(p)], experts_true),
    )
    return np.asarray(best, dtype=np.intp)


def _fit_one(
    X: NDArray,
    y: NDArray,
    labels: NDArray,
    *,
    model: str,
    gate_rank: int | None,
    expert_rank: int | None,
    protocol: str,
    alpha: float,
    n_init: int,
    data_driven_init: str,
    max_iter: int,
    random_state: int | None,
    true_gate: NDArray,
    true_experts: NDArray,
    matching: str,
) -> ModelFit:
    """Fit one ME or TME and measure its recovery of the true weights."""
    n = X.shape[0]
    shape = true_gate.shape
    Xfit = X.reshape(n, -1) if model == "ME" else X
    est = TensorMixtureOfExperts(
        n_experts=true_experts.shape[0],
        gate_rank=1 if gate_rank is None else gate_rank,
        expert_rank=1 if expert_rank is None else expert_rank,
        gate_alpha=alpha,
        expert_alpha=alpha,
        input_shape=None,
        max_iter=max_iter,
        init="labels" if protocol == "true-assignments" else data_driven_init,
        n_init=n_init,
        random_state=random_state,
    )
    init_labels = labels if protocol == "true-assignments" else None
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        t0 = time.perf_counter()
        est.fit(Xfit, y, init_labels=init_labels)
        fit_time = time.perf_counter() - t0
        bic = float(est.bic(Xfit, y))
    caught = tuple(sorted({w.category.__name__ for w in record}))
    experts_hat = np.stack([_dense(f)[0] for f in est.expert_factors_]).reshape(
        -1, *shape
    )
    perm = _match(est, Xfit, labels, experts_hat, true_experts, matching)
    experts_hat = experts_hat[perm]
    gate_hat = _dense(est.gate_factors_).reshape(-1, *shape)[perm]
    gate_diff = gate_hat[1] - gate_hat[0]
    pooled_hat = np.concatenate([experts_hat.ravel(), gate_diff.ravel()])
    pooled_true = np.concatenate([true_experts.ravel(), true_gate.ravel()])
    return ModelFit(
        protocol=protocol,
        model=model,
        gate_rank=gate_rank,
        expert_rank=expert_rank,
        init_used=str(est.init_used_),
        permutation=tuple(int(p) for p in perm),
        rmse_experts=tuple(
            _rmse(experts_hat[t], true_experts[t]) for t in range(len(true_experts))
        ),
        rmse_experts_pooled=_rmse(experts_hat, true_experts),
        rmse_gate=_rmse(gate_diff, true_gate),
        gate_cosine=_cosine(gate_diff, true_gate),
        rmse_all=_rmse(pooled_hat, pooled_true),
        bic=bic,
        log_likelihood=float(est.log_likelihood_[-1]),
        n_iter=int(est.n_iter_),
        converged=bool(est.converged_),
        fit_time=fit_time,
        warnings=caught,
        expert_images=experts_hat,
        gate_image=gate_diff,
    )


def _check_common(
    protocols: Sequence[str], matching: str, data_driven_init: str
) -> tuple[str, ...]:
    protocols = tuple(protocols)
    if not protocols or any(p not in PROTOCOLS for p in protocols):
        raise ValueError(f"protocols must be among {PROTOCOLS}; found {protocols!r}")
    if matching not in _MATCHINGS:
        raise ValueError(f"matching must be one of {_MATCHINGS}; found {matching!r}")
    if data_driven_init not in _DATA_DRIVEN_INITS:
        raise ValueError(
            f"data_driven_init must be one of {_DATA_DRIVEN_INITS}; "
            f"found {data_driven_init!r}"
        )
    return protocols


# ------------------------------------------------------------------ experiment


def run_shapes(
    size: int = 64,
    n_per_expert: int = 500,
    noise: float = 0.1,
    alpha: float = 0.1,
    ranks: Sequence[int] = (1, 2, 3),
    protocols: Sequence[str] = PROTOCOLS,
    n_init: int = 5,
    random_state: int | None = 0,
    progress: Progress | None = None,
    *,
    data_driven_init: str = "kmeans",
    matching: str = "gate-mass",
    max_iter: int = 100,
    include_me: bool = True,
    rank_pairs: Sequence[tuple[int, int]] | None = None,
) -> ShapesResult:
    """Run the 2-D shapes experiment: ME and TME at every rank pair, two protocols.

    Parameters
    ----------
    size : int, default=64
        Side of the input images (at least 8).
    n_per_expert : int, default=500
        Training samples per expert (N = 2 * n_per_expert).
    noise : float, default=0.1
        Output noise relative to the standard deviation of the noise-free outputs.
    alpha : float, default=0.1
        Penalty (lambda) of the gate and of the experts.
    ranks : sequence of int, default=(1, 2, 3)
        TME is fitted at every (gate rank, expert rank) in ``ranks x ranks``
        (unless ``rank_pairs`` is given).
    protocols : sequence of {"true-assignments", "data-driven"}
        Initialisation protocols (see the module docstring); ``"true-assignments"``
        starts EM from the true expert of every sample.
    n_init : int, default=5
        Restarts of the data-driven protocol (the true-assignments start is
        deterministic and runs once).
    random_state : int or None, default=0
        Seed of the data and of every fit.
    progress : callable, optional
        Called with a one-line message after each fit.
    data_driven_init : {"kmeans", "random"}, default="kmeans"
        ``init`` of the data-driven protocol.
    matching : {"gate-mass", "min-rmse"}, default="gate-mass"
        How fitted experts are matched to the true ones.
    max_iter : int, default=100
        EM iterations per start.
    include_me : bool, default=True
        Also fit the vector ME.
    rank_pairs : sequence of (int, int), optional
        (gate rank, expert rank) pairs to fit instead of ``ranks x ranks``.

    Returns
    -------
    ShapesResult
        Settings, truth, and one :class:`ModelFit` per (protocol, model).

    Examples
    --------
    >>> from tme.experiments.shapes import results_table, run_shapes
    >>> res = run_shapes(size=16, n_per_expert=40, ranks=(1,),
    ...                  protocols=("true-assignments",), max_iter=5)
    >>> [f.label for f in res.fits]
    ['ME', 'TME (1, 1)']
    """
    t_start = time.perf_counter()
    size = _check_int("size", size, 8)
    n_per_expert = _check_int("n_per_expert", n_per_expert, 1)
    n_init = _check_int("n_init", n_init, 1)
    ranks = tuple(_check_int("rank", r, 1) for r in ranks)
    if rank_pairs is None:
        pairs = [(g, e) for g in ranks for e in ranks]
    else:
        pairs = [
            (_check_int("gate rank", g, 1), _check_int("expert rank", e, 1))
            for g, e in rank_pairs
        ]
    if not pairs and not include_me:
        raise ValueError("nothing to fit: no rank pair and include_me=False")
    protocols = _check_common(protocols, matching, data_driven_init)
    true_gate, true_experts = _truth(size)
    t0 = time.perf_counter()
    X, y, labels = make_tme_data(
        true_gate, true_experts, n_per_expert, noise, random_state=random_state
    )
    data_time = time.perf_counter() - t0
    result = ShapesResult(
        size=size,
        n_per_expert=n_per_expert,
        noise=float(noise),
        alpha=float(alpha),
        ranks=ranks,
        protocols=protocols,
        n_init=n_init,
        random_state=random_state,
        data_driven_init=data_driven_init,
        matching=matching,
        true_gate=true_gate,
        true_experts=true_experts,
        data_time=data_time,
    )
    jobs: list[tuple[str, int | None, int | None]] = []
    if include_me:
        jobs.append(("ME", None, None))
    jobs += [("TME", g, e) for g, e in pairs]
    for protocol in protocols:
        for model, g, e in jobs:
            fit = _fit_one(
                X,
                y,
                labels,
                model=model,
                gate_rank=g,
                expert_rank=e,
                protocol=protocol,
                alpha=float(alpha),
                n_init=n_init,
                data_driven_init=data_driven_init,
                max_iter=max_iter,
                random_state=random_state,
                true_gate=true_gate,
                true_experts=true_experts,
                matching=matching,
            )
            result.fits.append(fit)
            if progress is not None:
                progress(
                    f"{protocol} / {fit.label}: expert RMSE "
                    f"{fit.rmse_experts_pooled:.4f}, gate RMSE {fit.rmse_gate:.4f}, "
                    f"{fit.fit_time:.2f} s"
                )
    result.total_time = time.perf_counter() - t_start
    return result


# ---------------------------------------------------------------------- tables


def table_rows(result: ShapesResult) -> list[dict[str, Any]]:
    """One dict per fit, keyed by :data:`TABLE_COLUMNS`, with unformatted values.

    Ranks are ``""`` for ME; warnings are joined with ``"; "`` (``""`` if none).
    """
    rows = []
    for f in result.fits:
        rows.append(
            {
                "protocol": f.protocol,
                "model": f.model,
                "gate rank": "" if f.gate_rank is None else f.gate_rank,
                "expert rank": "" if f.expert_rank is None else f.expert_rank,
                "start used": f.init_used,
                "RMSE disk": f.rmse_experts[0],
                "RMSE T": f.rmse_experts[1],
                "expert RMSE (pooled)": f.rmse_experts_pooled,
                "gate RMSE (V1-V0 vs cross)": f.rmse_gate,
                "gate cosine": f.gate_cosine,
                "all-weights RMSE": f.rmse_all,
                "BIC": f.bic,
                "n_iter": f.n_iter,
                "converged": f.converged,
                "fit time (s)": f.fit_time,
                "warnings": "; ".join(f.warnings),
            }
        )
    return rows


def _cell(column: str, value: Any) -> str:
    if column in _FORMATS:
        return format(value, _FORMATS[column])
    if isinstance(value, bool):
        return "yes" if value else "no"
    return str(value)


def results_table(result: ShapesResult) -> str:
    """Markdown table of a :func:`run_shapes` result, one row per fit.

    Parameters
    ----------
    result : ShapesResult

    Returns
    -------
    str
        A header line, a separator line and one line per (protocol, model);
        columns :data:`TABLE_COLUMNS`, RMSE to 4 decimals.
    """
    rows = [
        [_cell(c, row[c]).replace("|", "/") or "-" for c in TABLE_COLUMNS]
        for row in table_rows(result)
    ]
    return markdown_table(TABLE_COLUMNS, rows)


def describe(result: ShapesResult) -> str:
    """The settings and conventions of a result, as a few markdown lines."""
    return "\n".join(
        [
            f"2-D shapes: {result.size} x {result.size} inputs, "
            f"N = {2 * result.n_per_expert} ({result.n_per_expert} per expert), "
            f"noise {result.noise:g}, alpha {result.alpha:g}, "
            f"seed {result.random_state}; gate = cross, experts = disk, T-shape.",
            "Protocol true-assignments: EM started from the TRUE expert of every "
            "sample (init_labels), as the authors' code does. Protocol data-driven: "
            f"init={result.data_driven_init!r}, n_init={result.n_init}.",
            f"Experts matched to the truth by {result.matching}; gate compared "
            "through V1 - V0 (data logits (0, <cross, X>), so V1 - V0 should be "
            "the cross). RMSE per pixel.",
            f"Total time {result.total_time:.1f} s "
            f"(data {result.data_time:.2f} s, fits "
            f"{sum(f.fit_time for f in result.fits):.1f} s).",
        ]
    )


def write_csv(result: ShapesResult, path: str | Path) -> Path:
    """Write :func:`table_rows` as CSV (header :data:`TABLE_COLUMNS`).

    Floats are written with ``repr`` (full precision), booleans as ``True`` /
    ``False``, missing ranks as empty fields.

    Parameters
    ----------
    result : ShapesResult
    path : str or path-like

    Returns
    -------
    pathlib.Path
        The path written.
    """
    return write_rows_csv(table_rows(result), TABLE_COLUMNS, path)


# --------------------------------------------------------------------- sweeps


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

    size: int
    n_per_expert: int
    noise: float
    alpha: float
    rank: tuple[int, int]
    protocol: str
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


#: Samples per expert of the sample-size sweep: dense around the number of CP
#: parameters of a rank-2 64 x 64 expert (2 * (64 + 64) = 256), where the error peaks.
SWEEP_SIZES = (50, 100, 200, 300, 400, 500, 750, 1000)


def run_sweeps(
    size: int = 64,
    n_per_expert_values: Sequence[int] = SWEEP_SIZES,
    noise_values: Sequence[float] = (0.01, 0.05, 0.1, 0.2, 0.5),
    n_per_expert: int = 500,
    noise: float = 0.1,
    alpha: float = 0.1,
    rank: tuple[int, int] = (2, 2),
    protocol: str = "true-assignments",
    n_init: int = 5,
    seeds: Sequence[int] = (0,),
    progress: Progress | None = None,
    *,
    data_driven_init: str = "kmeans",
    matching: str = "gate-mass",
    max_iter: int = 100,
) -> SweepResult:
    """Figure 4-like sweeps: RMSE against the sample size and the noise level.

    For each ``n`` in ``n_per_expert_values`` (at noise ``noise``) and each level
    in ``noise_values`` (at ``n_per_expert`` samples per expert), and each seed,
    fits ME and TME at ``rank`` = (gate rank, expert rank) with one protocol.

    Parameters
    ----------
    size : int, default=64
    n_per_expert_values : sequence of int, default=SWEEP_SIZES
        Samples per expert of the sample-size sweep (50 to 1000).
    noise_values : sequence of float, default=(0.01, 0.05, 0.1, 0.2, 0.5)
    n_per_expert : int, default=500
        Samples per expert of the noise sweep.
    noise : float, default=0.1
        Noise of the sample-size sweep.
    alpha : float, default=0.1
    rank : (int, int), default=(2, 2)
    protocol : {"true-assignments", "data-driven"}, default="true-assignments"
    n_init : int, default=5
    seeds : sequence of int, default=(0,)
        One data set and fit per seed; :meth:`SweepResult.curve` averages them.
    progress : callable, optional
        Called with a message after each point.
    data_driven_init, matching, max_iter
        As in :func:`run_shapes`.

    Returns
    -------
    SweepResult
    """
    t_start = time.perf_counter()
    _check_common((protocol,), matching, data_driven_init)
    g, e = (_check_int("rank", r, 1) for r in rank)
    result = SweepResult(
        size=size,
        n_per_expert=n_per_expert,
        noise=float(noise),
        alpha=float(alpha),
        rank=(g, e),
        protocol=protocol,
    )
    settings = [("n_per_expert", int(v), float(noise)) for v in n_per_expert_values]
    settings += [("noise", int(n_per_expert), float(v)) for v in noise_values]
    for variable, n_pe, lvl in settings:
        for seed in seeds:
            res = run_shapes(
                size=size,
                n_per_expert=n_pe,
                noise=lvl,
                alpha=alpha,
                protocols=(protocol,),
                n_init=n_init,
                random_state=seed,
                data_driven_init=data_driven_init,
                matching=matching,
                max_iter=max_iter,
                rank_pairs=((g, e),),
            )
            for f in res.fits:
                result.points.append(
                    SweepPoint(
                        variable=variable,
                        value=float(n_pe if variable == "n_per_expert" else lvl),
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
                        f"sweep {variable}: n_per_expert={n_pe}, noise={lvl:g}, "
                        f"seed {seed}, {f.label}: expert RMSE "
                        f"{f.rmse_experts_pooled:.4f} ({f.fit_time:.2f} s)"
                    )
    result.total_time = time.perf_counter() - t_start
    return result


# -------------------------------------------------------------------- figures


def plot_weights(
    result: ShapesResult, path: str | Path, protocol: str | None = None
) -> Path:
    """Figure 3-like grid of true and recovered weight images, written as PNG.

    Rows: gate (``V_1 - V_0``), disk expert, T-shape expert. Columns: the truth,
    ME, then every TME rank pair of ``result``. Each row shares one colour scale
    (the truth's range, widened to the 1st-99th percentiles of the recovered
    images).

    Parameters
    ----------
    result : ShapesResult
    path : str or path-like
        Output PNG file.
    protocol : str, optional
        The protocol shown; default ``"true-assignments"`` when it was run, else
        the first protocol of ``result``.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    plt = pyplot()
    if protocol is None:
        protocol = (
            "true-assignments"
            if "true-assignments" in result.protocols
            else result.protocols[0]
        )
    fits = [f for f in result.fits if f.protocol == protocol]
    if not fits:
        raise ValueError(f"result has no fit for protocol {protocol!r}")
    columns = [("truth", result.true_gate, result.true_experts)]
    columns += [(f.label, f.gate_image, f.expert_images) for f in fits]
    row_names = ["gate V1 - V0", "disk", "T-shape"]
    ncol = len(columns)
    fig, axes = plt.subplots(
        3, ncol, figsize=(1.5 * ncol + 0.6, 4.9), squeeze=False, layout="constrained"
    )
    for r in range(3):
        images = [c[1] if r == 0 else c[2][r - 1] for c in columns]
        rec = np.concatenate([im.ravel() for im in images[1:]])
        lo = min(float(images[0].min()), float(np.percentile(rec, 1)))
        hi = max(float(images[0].max()), float(np.percentile(rec, 99)))
        for c, image in enumerate(images):
            ax = axes[r, c]
            shown = ax.imshow(image, cmap="viridis", vmin=lo, vmax=hi)
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(columns[c][0], fontsize=9)
            if c == 0:
                ax.set_ylabel(row_names[r], fontsize=9)
        fig.colorbar(shown, ax=axes[r, :].tolist(), shrink=0.8)
    fig.suptitle(
        f"2-D shapes, {result.size} x {result.size}, N = {2 * result.n_per_expert}, "
        f"noise {result.noise:g}, protocol {protocol}",
        fontsize=10,
    )
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_sweeps(
    result: SweepResult, path: str | Path, metric: str = "rmse_experts_pooled"
) -> Path:
    """Figure 4-like plot of :func:`run_sweeps`: RMSE against N and noise, as PNG.

    Parameters
    ----------
    result : SweepResult
    path : str or path-like
        Output PNG file.
    metric : {"rmse_experts_pooled", "rmse_gate", "rmse_all"}
        The RMSE plotted; error bars are the standard deviation over seeds.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    if metric not in ("rmse_experts_pooled", "rmse_gate", "rmse_all"):
        raise ValueError(f"unknown metric {metric!r}")
    plt = pyplot()
    labels = sorted({p.label for p in result.points}, key=lambda s: (s != "ME", s))
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6), layout="constrained")
    for ax, variable, xlabel in (
        (axes[0], "n_per_expert", "samples per expert"),
        (axes[1], "noise", "noise (fraction of output std)"),
    ):
        ticks: set[float] = set()
        for label in labels:
            x, mean, std = result.curve(variable, label, metric)
            if x.size:
                ax.errorbar(x, mean, yerr=std, marker="o", capsize=3, label=label)
                ticks.update(x.tolist())
        ax.set_xscale("log")
        ax.minorticks_off()
        ax.set_xticks(sorted(ticks), [f"{t:g}" for t in sorted(ticks)])
        ax.set_xlabel(xlabel)
        ax.set_ylabel(metric.replace("_", " "))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title(f"noise {result.noise:g}", fontsize=9)
    axes[1].set_title(f"{result.n_per_expert} samples per expert", fontsize=9)
    fig.suptitle(
        f"2-D shapes {result.size} x {result.size}, protocol {result.protocol}",
        fontsize=10,
    )
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------ CLI


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: run the experiment, print the table, write CSV and figures."""
    parser = argparse.ArgumentParser(
        prog="tme reproduce shapes",
        description="The 2-D shapes experiment of the TME paper.",
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="size 32, 150 samples per expert, ranks 1-2, n_init 2",
    )
    parser.add_argument("--sweeps", action="store_true", help="also run the sweeps")
    parser.add_argument(
        "--sweep-seeds",
        type=int,
        default=1,
        metavar="K",
        help="data sets per sweep point (seeds SEED .. SEED + K - 1; default 1)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, help="directory for CSV and figures")
    parser.add_argument(
        "--quiet", action="store_true", help="no progress bar or per-fit lines"
    )
    args = parser.parse_args(argv)
    if args.sweep_seeds < 1:
        parser.error(f"--sweep-seeds must be >= 1; found {args.sweep_seeds}")
    ranks = (1, 2) if args.quick else (1, 2, 3)
    kwargs: dict[str, Any] = {"random_state": args.seed, "ranks": ranks}
    if args.quick:
        kwargs.update(size=32, n_per_expert=150, n_init=2)
    n_fits = len(PROTOCOLS) * (1 + len(ranks) ** 2)
    with progress_lines(n_fits, "shapes fits", args.quiet) as progress:
        result = run_shapes(progress=progress, **kwargs)
    print()
    print(describe(result))
    print()
    print(results_table(result))
    sweeps = None
    if args.sweeps:
        skw: dict[str, Any] = {
            "seeds": tuple(range(args.seed, args.seed + args.sweep_seeds)),
            "n_per_expert_values": SWEEP_SIZES,
            "noise_values": (0.01, 0.05, 0.1, 0.2, 0.5),
        }
        if args.quick:
            skw.update(
                size=32,
                n_per_expert_values=(50, 100, 150),
                n_per_expert=150,
                n_init=2,
            )
        n_points = len(skw["n_per_expert_values"]) + len(skw["noise_values"])
        n_sweep_fits = 2 * n_points * len(skw["seeds"])
        with progress_lines(n_sweep_fits, "sweep fits", args.quiet) as progress:
            sweeps = run_sweeps(progress=progress, **skw)
        print(f"sweeps: {sweeps.total_time:.1f} s")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        print("wrote", write_csv(result, args.out / "shapes.csv"))
        try:
            print("wrote", plot_weights(result, args.out / "shapes_weights.png"))
            if sweeps is not None:
                print("wrote", plot_sweeps(sweeps, args.out / "shapes_sweeps.png"))
        except ImportError as exc:
            print(f"figures skipped: {exc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
