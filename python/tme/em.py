"""The EM engine of the tensor mixture of experts: the training problem, the state
of one run, the E-step and the M-step (docs/equations.md, TME).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.special import log_softmax, logsumexp

from . import algebra, blocks, vector_steps
from .logistic import fit_softmax_factors, start_factors
from .ridge import fit_ridge_factors

__all__ = [
    "COLLAPSE_MASS",
    "EMProblem",
    "EMState",
    "linear_parts",
    "log_gaussians",
    "n_free_parameters",
    "output_scale",
    "sample_log_likelihoods",
    "stopping_rule",
]

#: ALS sweeps of the experts in the first M-step (from the initial responsibilities):
#: free once the moments are built, a pass over the data each in the direct form.
_START_SWEEPS_MOMENTS = 50
_START_SWEEPS_DIRECT = 10
#: Gate sweeps, and L-BFGS iterations per block, in the first M-step.
_START_GATE_SWEEPS = 5
_START_GATE_MAXITER = 50
#: L-BFGS iterations per gate block in each EM iteration (warm-started).
_GATE_BLOCK_MAXITER = 10
#: The stall rule of :func:`stopping_rule`: EM also stops when the last
#: STALL_WINDOW iterations raised F by at most STALL_FACTOR * tol * |F| each on
#: average. Chosen on a weakly identified tactile TME
#: (benches/python/bench_scaling.py, part f), which rose 6 to 9 tol per iteration
#: for 70 iterations.
STALL_WINDOW = 10
STALL_FACTOR = 10.0
#: Responsibility mass (in samples) below which an expert counts as collapsed.
COLLAPSE_MASS = 1.0


def n_free_parameters(
    shape: tuple[int, ...], gate_rank: int, expert_ranks: list[int], n_outputs: int
) -> int:
    """Free parameters of a TME (docs/equations.md, BIC): each CP tensor of rank R
    counts ``R * (sum_d I_d - D + 1)``; the gate K - 1 tensors and biases; each
    expert its n_outputs tensors and biases and a symmetric covariance."""
    per_rank = sum(shape) - len(shape) + 1
    k, j = len(expert_ranks), n_outputs
    gate = (k - 1) * (gate_rank * per_rank + 1)
    experts = sum(j * (r * per_rank + 1) for r in expert_ranks)
    return int(gate + experts + k * j * (j + 1) // 2)


def output_scale(Y: NDArray) -> float:
    scale = float(np.mean(np.var(Y, axis=0)))
    return scale if scale > 0 else 1.0


def log_gaussians(Y: NDArray, mu: NDArray, cov: NDArray) -> NDArray:
    """log N(y_n | mu_kn, Sigma_k) for all n, k: (n, K). ``mu`` is (K, n, J)."""
    k, n, j = mu.shape
    out = np.empty((n, k))
    for e in range(k):
        chol = np.linalg.cholesky(cov[e])
        r = np.linalg.solve(chol, (Y - mu[e]).T)
        out[:, e] = -0.5 * (
            np.sum(r * r, axis=0)
            + 2.0 * np.sum(np.log(np.diag(chol)))
            + j * np.log(2.0 * np.pi)
        )
    return out


def stopping_rule(history: list[float], tol: float) -> str:
    """Whether EM stops after the last value of ``history`` (F after the start and
    after each iteration so far): ``"converged"``, ``"stalled"`` or ``""``.

    Converged: the last iteration raised F by at most ``tol * |F|``. Stalled: the
    last ``STALL_WINDOW`` iterations together raised F by at most
    ``STALL_WINDOW * STALL_FACTOR * tol * |F|``, i.e. by at most
    ``STALL_FACTOR * tol`` relative per iteration on average: a weakly identified
    fit creeping up a nearly flat ridge (the gate sharpening, say) a few ``tol``
    at a time, which the first rule would let run to ``max_iter``
    (docs/equations.md, "Stop"). ``tol = 0`` stops only when F stops rising.

    Examples
    --------
    >>> stopping_rule([-100.0, -50.0], 1e-5)
    ''
    >>> stopping_rule([-100.0, -50.0, -50.0], 1e-5)
    'converged'
    >>> creep = [-1000.0 + 0.05 * i for i in range(12)]  # 5e-5 relative a step
    >>> stopping_rule(creep[:10], 1e-5), stopping_rule(creep, 1e-5)
    ('', 'stalled')
    """
    value = history[-1]
    if len(history) >= 2 and history[-1] - history[-2] <= tol * abs(value):
        return "converged"
    w = STALL_WINDOW
    if len(history) > w and value - history[-1 - w] <= w * STALL_FACTOR * tol * abs(
        value
    ):
        return "stalled"
    return ""


def linear_parts(s: EMState, Xc: NDArray) -> tuple[NDArray, NDArray]:
    """Gate logits (n, K) and expert means (K, n, J) of samples ``Xc`` (centred and
    scaled as the training samples), in one GEMM."""
    k, j = s.expert_bias.shape
    dense = np.concatenate(
        [algebra.dense_weights(s.gate_factors)]
        + [algebra.dense_weights(f) for f in s.expert_factors]
    )
    out = Xc @ dense.T
    mu = out[:, k:].reshape(len(Xc), k, j).transpose(1, 0, 2)
    return out[:, :k] + s.gate_bias, mu + s.expert_bias[:, None, :]


def sample_log_likelihoods(
    logits: NDArray, mu: NDArray, cov: NDArray, Y: NDArray
) -> NDArray:
    """``log p(y_n | X_n)`` of every sample (n,) from the gate logits (n, K), the
    expert means (K, n, J) and covariances (K, J, J) of :func:`linear_parts`, no
    penalty: the held-out score of a fit."""
    log_joint = log_softmax(logits, axis=1) + log_gaussians(Y, mu, cov)
    return logsumexp(log_joint, axis=1)


@dataclass
class EMState:
    """Parameters of one EM run, in the model file's layout, and what the E-step
    needs of them on the training set."""

    gate_factors: list[NDArray]
    gate_bias: NDArray
    expert_factors: list[list[NDArray]]
    expert_bias: NDArray
    cov: NDArray
    #: (K, n, J) expert means and (n, K) gate logits on the training set, set by
    #: :meth:`EMProblem.forward` before any E-step.
    mu: NDArray = field(init=False, repr=False)
    gate_logits: NDArray = field(init=False, repr=False)
    history: list[float] = field(default_factory=list)
    converged: bool = False
    #: True when EM stopped on the stall rule (see :func:`stopping_rule`).
    stalled: bool = False
    collapsed: set[int] = field(default_factory=set)
    init_used: str = ""


class EMProblem:
    """Training data and settings shared by the starts of one fit."""

    def __init__(
        self,
        Xc: NDArray,
        unfolded: list[NDArray],
        Y: NDArray,
        shape: tuple[int, ...],
        gate_rank: int,
        ranks: list[int],
        gate_alpha: float,
        expert_alpha: float,
        eps: float,
        log_offset: float = 0.0,
    ) -> None:
        self.Xc, self.unfolded, self.Y, self.shape = Xc, unfolded, Y, shape
        self.gate_rank, self.ranks = gate_rank, ranks
        self.gate_alpha, self.expert_alpha, self.eps = gate_alpha, expert_alpha, eps
        # added to every penalised log-likelihood: it is then in the caller's units
        # when Y was rescaled, as are the history and the stopping rule
        self.log_offset = log_offset
        self.n, self.j = Y.shape
        self.k = len(ranks)
        # Experts of equal rank are updated together, as one batch.
        self.groups = [
            [e for e in range(self.k) if ranks[e] == r] for r in sorted(set(ranks))
        ]
        self.use_moments = blocks.use_moments(shape, max(ranks), self.j)
        # Order 1 (vector inputs): closed-form expert solves and a plain
        # multinomial gate on the samples (tme.vector_steps), no ALS.
        self.vector = len(shape) == 1

    # The first M-step: experts and gate fitted to the initial responsibilities.
    def start(self, resp: NDArray, rng: np.random.Generator) -> EMState:
        ones = np.ones(self.n)
        gate_factors, gate_bias = start_factors(
            self.Xc, resp, ones, self.shape, self.gate_rank, rng
        )
        if self.vector:
            return self._start_vector(resp, gate_factors, gate_bias)
        gate_factors, gate_bias, *_ = fit_softmax_factors(
            self.unfolded,
            resp,
            ones,
            gate_factors,
            gate_bias,
            self.gate_alpha,
            _START_GATE_SWEEPS,
            1e-6,
            _START_GATE_MAXITER,
        )
        expert_factors: list[list[NDArray]] = [[] for _ in range(self.k)]
        expert_bias = np.zeros((self.k, self.j))
        moments = (
            blocks.Moments(self.Xc, self.Y, resp.T, self.shape)
            if self.use_moments
            else None
        )
        for group in self.groups:
            # every (expert, output) pair of the group is one weighted CP ridge
            w = np.repeat(resp[:, group].T, self.j, axis=0)  # (G * J, n)
            targets = np.tile(self.Y.T, (len(group), 1))
            factors = blocks.cross_moment_start(
                self.Xc, targets, w, self.shape, self.ranks[group[0]], rng
            )
            factors, bias, _, _ = fit_ridge_factors(
                self.unfolded,
                targets,
                w,
                factors,
                self.expert_alpha,
                _START_SWEEPS_MOMENTS if moments is not None else _START_SWEEPS_DIRECT,
                1e-6,
                moments=moments,
                moment_sets=np.repeat(np.asarray(group), self.j),
            )
            for i, e in enumerate(group):
                rows = slice(i * self.j, (i + 1) * self.j)
                expert_factors[e] = [f[rows].copy() for f in factors]
                expert_bias[e] = bias[rows]
        s = EMState(
            gate_factors,
            gate_bias,
            expert_factors,
            expert_bias,
            cov=np.stack([np.eye(self.j)] * self.k),
        )
        self.forward(s)
        self._update_covariances(s, resp, moments)
        return s

    def _start_vector(
        self, resp: NDArray, gate_factors: list[NDArray], gate_bias: NDArray
    ) -> EMState:
        """The first M-step at order 1: the same optima as the ALS of
        :meth:`start` (one mode is solved exactly in one step), in closed form."""
        s = EMState(
            gate_factors,
            gate_bias,
            [[] for _ in range(self.k)],  # set by _experts_vector
            np.zeros((self.k, self.j)),
            cov=np.stack([np.eye(self.j)] * self.k),
        )
        self._gate_vector(s, resp, _START_GATE_MAXITER)
        self._experts_vector(s, resp)
        self.forward(s)
        self._update_covariances(s, resp, None)
        return s

    def _gate_vector(self, s: EMState, resp: NDArray, maxiter: int) -> None:
        """Gate block at order 1. A rank-R order-1 gate is its dense weights
        split evenly over the R slots (tme.vector_steps.spread_over_rank), so the
        penalty on the dense weights is gate_alpha / R; the warm start from the
        summed slots is no worse than the current factors, so F cannot fall."""
        rank = self.gate_rank
        coef, s.gate_bias = vector_steps.gate_weights(
            self.Xc,
            s.gate_factors[0].sum(axis=1),
            s.gate_bias,
            resp,
            self.gate_alpha / rank,
            maxiter,
            1e-6,
        )
        s.gate_factors[0] = vector_steps.spread_over_rank(coef, rank)

    def _experts_vector(self, s: EMState, resp: NDArray) -> None:
        """Exact expert M-step at order 1, every output at once (eq. (E1))."""
        for e in range(self.k):
            rank = self.ranks[e]
            weights, s.expert_bias[e] = vector_steps.expert_weights(
                self.Xc, self.Y, resp[:, e], s.cov[e], self.expert_alpha / rank
            )
            s.expert_factors[e] = [vector_steps.spread_over_rank(weights, rank)]

    def run_em(self, s: EMState, max_iter: int, tol: float, verbose: int) -> None:
        """EM iterations from ``s`` until :func:`stopping_rule` stops them or
        ``max_iter`` have run; ``s.history`` gets F after the start and after
        each iteration, ``s.converged`` and ``s.stalled`` say which rule fired."""
        resp, value = self.e_step(s)
        s.history = [value]
        for it in range(1, max_iter + 1):
            self._m_step(s, resp)
            resp, value = self.e_step(s)
            s.history.append(value)
            if verbose:
                print(f"EM iteration {it}: penalised log-likelihood {value:.6f}")
            rule = stopping_rule(s.history, tol)
            if rule:
                s.converged, s.stalled = True, rule == "stalled"
                return

    def forward(self, s: EMState) -> None:
        """Gate logits and expert means on the training set, in one GEMM."""
        s.gate_logits, s.mu = linear_parts(s, self.Xc)

    def e_step(self, s: EMState) -> tuple[NDArray, float]:
        """Responsibilities (n, K) and the penalised log-likelihood of ``s``."""
        log_gate = log_softmax(s.gate_logits, axis=1)
        log_joint = log_gate + log_gaussians(self.Y, s.mu, s.cov)
        log_norm = logsumexp(log_joint, axis=1)
        resp = np.exp(log_joint - log_norm[:, None])
        return resp, float(np.sum(log_norm)) - self._penalty(s) + self.log_offset

    def _penalty(self, s: EMState) -> float:
        gate = self.gate_alpha * float(np.sum(algebra.factor_norms_sq(s.gate_factors)))
        experts = 0.0
        for e in range(self.k):
            prec = np.linalg.inv(s.cov[e])
            norms = algebra.factor_norms_sq(s.expert_factors[e])  # (J,)
            experts += 0.5 * self.expert_alpha * float(np.diag(prec) @ norms)
            experts += 0.5 * self.eps * float(np.trace(prec))
        return gate + experts

    def _m_step(self, s: EMState, resp: NDArray) -> None:
        """One sweep over the modes. Per mode, one pass over the data gives the
        features of the gate and (direct form) of every expert and output; the
        gate block, then the expert blocks, are updated from them."""
        ones = np.ones(self.n)
        mass = resp.sum(axis=0)
        s.collapsed.update(int(e) for e in np.flatnonzero(mass < COLLAPSE_MASS))
        if self.vector:
            self._gate_vector(s, resp, _GATE_BLOCK_MAXITER)
            self._experts_vector(s, resp)
            self.forward(s)
            self._update_covariances(s, resp, None)
            return
        prec = np.linalg.inv(s.cov)  # (K, J, J)
        # ratio[k, j, l] = S_jl / S_jj off the diagonal: the precision correction
        # of the targets in eq. (E)
        ratio = prec / np.diagonal(prec, axis1=1, axis2=2)[:, :, None]
        ratio[:, np.arange(self.j), np.arange(self.j)] = 0.0
        moments = None
        if self.use_moments:
            moments = blocks.Moments(self.Xc, self.Y, resp.T, self.shape)
        gate_args = (resp, ones, self.gate_alpha, _GATE_BLOCK_MAXITER, 1e-6)
        for d in range(len(self.shape)):
            # the gate reads the samples where its features would be larger
            on_samples = blocks.samples_form(self.unfolded[d], self.k, self.gate_rank)
            sets = [] if on_samples else [s.gate_factors]
            if moments is None:
                sets += [self._stacked(s, group) for group in self.groups]
            feats = []
            if sets:
                feats = blocks.block_features_many(self.unfolded[d], sets, d)
            if on_samples:
                coef, s.gate_bias, _, _, s.gate_logits = blocks.softmax_block_samples(
                    self.unfolded[d], s.gate_factors, d, s.gate_bias, *gate_args
                )
            else:
                z = feats.pop(0)
                coef = np.swapaxes(s.gate_factors[d], 1, 2).reshape(self.k, -1)
                coef, s.gate_bias, _, _ = blocks.softmax_block(
                    z, coef, s.gate_bias, *gate_args
                )
                s.gate_logits = np.matmul(z, coef[:, :, None])[:, :, 0].T + s.gate_bias
            s.gate_factors[d] = np.swapaxes(
                coef.reshape(self.k, -1, self.gate_rank), 1, 2
            ).copy()
            for i, group in enumerate(self.groups):
                if moments is None:
                    self._expert_block_direct(s, resp, ratio, group, d, feats[i])
                else:
                    self._expert_block_moments(s, moments, ratio, group, d)
        algebra.rebalance(s.gate_factors)  # same gate, smaller penalty
        for factors in s.expert_factors:
            algebra.rebalance(factors)  # same means, smaller penalty
        if moments is not None:
            self.forward(s)
        self._update_covariances(s, resp, moments)

    def _stacked(self, s: EMState, group: list[int]) -> list[NDArray]:
        """Factors of every (expert, output) pair of ``group``: (G * J, R, I_d)."""
        return [
            np.concatenate([s.expert_factors[e][m] for e in group])
            for m in range(len(self.shape))
        ]

    def _store(
        self, s: EMState, group: list[int], j: int, d: int, coef: NDArray, bias: NDArray
    ) -> None:
        rank = self.ranks[group[0]]
        new = np.swapaxes(coef.reshape(len(group), -1, rank), 1, 2)
        for i, e in enumerate(group):
            s.expert_factors[e][d][j] = new[i]
            s.expert_bias[e, j] = bias[i]

    def _expert_block_direct(
        self,
        s: EMState,
        resp: NDArray,
        ratio: NDArray,
        group: list[int],
        d: int,
        z_all: NDArray,
    ) -> None:
        """Exact update of mode d of every output for the experts in ``group``: a
        weighted ridge on targets corrected for the other outputs through the
        precision (docs/equations.md, eq. (E)). Outputs in turn (Gauss-Seidel)."""
        g = np.asarray(group)
        # z_all holds the mode-d features of every (expert, output) pair: output
        # j's mode-d features do not depend on any output's mode-d factor
        for j in range(self.j):
            rows = np.arange(len(group)) * self.j + j
            z = z_all[rows]
            resid = self.Y[None] - s.mu[g]  # (G, n, J)
            target = self.Y[:, j][None] + np.einsum("gnl,gl->gn", resid, ratio[g, j])
            coef, bias = blocks.ridge_block(z, resp[:, g].T, target, self.expert_alpha)
            self._store(s, group, j, d, coef, bias)
            s.mu[g, :, j] = np.matmul(z, coef[:, :, None])[:, :, 0] + bias[:, None]

    def _expert_block_moments(
        self,
        s: EMState,
        moments: blocks.Moments,
        ratio: NDArray,
        group: list[int],
        d: int,
    ) -> None:
        """Eq. (E) from the responsibility-weighted moments: no pass over the data."""
        g = np.asarray(group)
        dense = np.stack([algebra.dense_weights(s.expert_factors[e]) for e in group])
        for j in range(self.j):
            a = ratio[g, j]  # (G, J)
            u = a.copy()
            u[:, j] = 1.0
            v = np.einsum("gl,glp->gp", a, dense)
            c = -np.einsum("gl,gl->g", a, s.expert_bias[g])
            stacked = [
                np.stack([s.expert_factors[e][m][j] for e in group])
                for m in range(len(self.shape))
            ]
            coef, bias, _ = moments.ridge_block(
                g,
                stacked,
                d,
                output_mix=u,
                input_offset=v,
                target_offset=c,
                alpha=self.expert_alpha,
            )
            self._store(s, group, j, d, coef, bias)
            for i, e in enumerate(group):
                dense[i, j] = algebra.dense_weights(
                    [f[j : j + 1] for f in s.expert_factors[e]]
                )[0]

    def _update_covariances(
        self, s: EMState, resp: NDArray, moments: blocks.Moments | None
    ) -> None:
        mass = np.maximum(resp.sum(axis=0), 1e-12 * self.n)
        for e in range(self.k):
            if moments is not None:
                dense = algebra.dense_weights(s.expert_factors[e])
                scatter = moments.residual_scatter(e, dense, s.expert_bias[e])
            else:
                r = self.Y - s.mu[e]
                scatter = (r * resp[:, e : e + 1]).T @ r
            norms = algebra.factor_norms_sq(s.expert_factors[e])
            cov = scatter + np.diag(self.expert_alpha * norms + self.eps)
            s.cov[e] = 0.5 * (cov + cov.T) / mass[e]
