"""The settings of the 2-D shapes experiment, in one frozen dataclass, and the
shapes and protocols it knows."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ...validation import check_int

__all__ = [
    "DATA_DRIVEN_INITS",
    "EXPERT_SHAPES",
    "GATE_SHAPE",
    "MATCHINGS",
    "PROTOCOLS",
    "QUICK",
    "SWEEP_SIZES",
    "ShapesSettings",
]

#: Gate image of the experiment (the identifiable difference V_1 - V_0).
GATE_SHAPE = "cross"
#: Expert images, expert 0 then expert 1.
EXPERT_SHAPES = ("disk", "t_shape")
#: Initialisation protocols (docs/reproduction.md, "2-D shapes"): the true expert
#: of every sample (the authors' code), the TRR start (the paper), and the
#: data-driven default.
PROTOCOLS = ("true-assignments", "trr-start", "data-driven")
#: How fitted experts are matched to the true ones.
MATCHINGS = ("gate-mass", "min-rmse")
#: ``init`` of the data-driven protocol.
DATA_DRIVEN_INITS = ("auto", "subspace", "kmeans", "random")
#: Samples per expert of the sample-size sweep: dense around the number of CP
#: parameters of a rank-2 64 x 64 expert (2 * (64 + 64) = 256), where the error peaks.
SWEEP_SIZES = (50, 100, 200, 300, 400, 500, 750, 1000)


@dataclass(frozen=True)
class ShapesSettings:
    """Everything a run of the 2-D shapes experiment (and of its sweeps) depends on.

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
    ranks : tuple of int, default=(1, 2, 3)
        TME is fitted at every (gate rank, expert rank) in ``ranks x ranks``
        (unless ``rank_pairs`` is given).
    rank_pairs : tuple of (int, int), optional
        (gate rank, expert rank) pairs to fit instead of ``ranks x ranks``.
    include_me : bool, default=True
        Also fit the vector ME.
    protocols : tuple of {"true-assignments", "trr-start", "data-driven"}
        Initialisation protocols: ``"true-assignments"`` starts EM from the true
        expert of every sample, ``"trr-start"`` with ``init="trr"``,
        ``"data-driven"`` with ``init=data_driven_init``.
    n_init : int, default=5
        Starts of the trr-start and data-driven protocols, chosen on held-out
        samples (the true-assignments start is deterministic and runs once).
    data_driven_init : {"auto", "subspace", "kmeans", "random"}, default="auto"
        ``init`` of the data-driven protocol.
    matching : {"gate-mass", "min-rmse"}, default="gate-mass"
        How fitted experts are matched to the true ones.
    max_iter : int, default=100
        EM iterations per start.
    seed : int or None, default=0
        Seed of the data and of every fit.
    sweep_n_per_expert : tuple of int, default=SWEEP_SIZES
        Samples per expert of the sample-size sweep (at noise ``noise``).
    sweep_noise : tuple of float, default=(0.01, 0.05, 0.1, 0.2, 0.5)
        Noise levels of the noise sweep (at ``n_per_expert`` samples per expert).
    sweep_rank : (int, int), default=(2, 2)
        (gate rank, expert rank) of the TME in the sweeps.
    sweep_protocol : str, default="true-assignments"
        Protocol of the sweeps.
    sweep_seeds : tuple of int, default=(0,)
        One data set and fit per seed at every sweep point.

    Raises
    ------
    ValueError
        For a count below its minimum, an unknown protocol, matching or init, or
        nothing to fit.

    Examples
    --------
    >>> ShapesSettings(size=16, ranks=(1, 2)).rank_pairs_fitted
    ((1, 1), (1, 2), (2, 1), (2, 2))
    >>> ShapesSettings(protocols=("oracle",))  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: protocols must be among (...); found ('oracle',)
    """

    size: int = 64
    n_per_expert: int = 500
    noise: float = 0.1
    alpha: float = 0.1
    ranks: tuple[int, ...] = (1, 2, 3)
    rank_pairs: tuple[tuple[int, int], ...] | None = None
    include_me: bool = True
    protocols: tuple[str, ...] = PROTOCOLS
    n_init: int = 5
    data_driven_init: str = "auto"
    matching: str = "gate-mass"
    max_iter: int = 100
    seed: int | None = 0
    sweep_n_per_expert: tuple[int, ...] = SWEEP_SIZES
    sweep_noise: tuple[float, ...] = (0.01, 0.05, 0.1, 0.2, 0.5)
    sweep_rank: tuple[int, int] = (2, 2)
    sweep_protocol: str = "true-assignments"
    sweep_seeds: tuple[int, ...] = (0,)

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)  # frozen: set once, here

        put("size", check_int("size", self.size, 8))
        put("n_per_expert", check_int("n_per_expert", self.n_per_expert, 1))
        put("n_init", check_int("n_init", self.n_init, 1))
        put("ranks", tuple(check_int("rank", r, 1) for r in self.ranks))
        if self.rank_pairs is not None:
            put(
                "rank_pairs",
                tuple(
                    (check_int("gate rank", g, 1), check_int("expert rank", e, 1))
                    for g, e in self.rank_pairs
                ),
            )
        if not self.rank_pairs_fitted and not self.include_me:
            raise ValueError("nothing to fit: no rank pair and include_me=False")
        put("protocols", _check_protocols(self.protocols))
        if self.matching not in MATCHINGS:
            raise ValueError(
                f"matching must be one of {MATCHINGS}; found {self.matching!r}"
            )
        if self.data_driven_init not in DATA_DRIVEN_INITS:
            raise ValueError(
                f"data_driven_init must be one of {DATA_DRIVEN_INITS}; "
                f"found {self.data_driven_init!r}"
            )
        put("noise", float(self.noise))
        put("alpha", float(self.alpha))
        put("sweep_n_per_expert", tuple(int(v) for v in self.sweep_n_per_expert))
        put("sweep_noise", tuple(float(v) for v in self.sweep_noise))
        put("sweep_rank", tuple(check_int("rank", r, 1) for r in self.sweep_rank))
        _check_protocols((self.sweep_protocol,))
        put("sweep_seeds", tuple(int(s) for s in self.sweep_seeds))

    @property
    def rank_pairs_fitted(self) -> tuple[tuple[int, int], ...]:
        """The (gate rank, expert rank) pairs of the TME fits."""
        if self.rank_pairs is not None:
            return self.rank_pairs
        return tuple((g, e) for g in self.ranks for e in self.ranks)

    @property
    def n_fits(self) -> int:
        """Fits of one run: ME (if included) and every rank pair, per protocol."""
        per_protocol = int(self.include_me) + len(self.rank_pairs_fitted)
        return len(self.protocols) * per_protocol

    @property
    def n_sweep_fits(self) -> int:
        """Fits of the sweeps: ME and TME at every point and seed."""
        points = len(self.sweep_n_per_expert) + len(self.sweep_noise)
        return 2 * points * len(self.sweep_seeds)


def _check_protocols(protocols: tuple[str, ...]) -> tuple[str, ...]:
    protocols = tuple(protocols)
    if not protocols or any(p not in PROTOCOLS for p in protocols):
        raise ValueError(f"protocols must be among {PROTOCOLS}; found {protocols!r}")
    return protocols


#: The settings of ``--quick`` (the rest as in :class:`ShapesSettings`).
QUICK: dict[str, Any] = {
    "size": 32,
    "n_per_expert": 150,
    "ranks": (1, 2),
    "n_init": 2,
    "sweep_n_per_expert": (50, 100, 150),
}
