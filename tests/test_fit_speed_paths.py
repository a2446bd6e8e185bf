"""The fast paths of the fitting core are the same fits: the order-1 expert solve
is the exact optimum of the expert M-step (eq. (E1)), the order-1 gate block never
lowers its objective, and the EM stall rule stops a creeping run but not a rising one.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from tme import TensorMixtureOfExperts, algebra, blocks, em, vector_steps

EPS = np.finfo(np.float64).eps


def _problem(n: int, p: int, j: int, seed: int):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, p)) @ np.diag(np.linspace(0.3, 2.0, p))
    Xc = X - X.mean(axis=0)
    W = rng.normal(size=(j, p))
    Y = Xc @ W.T + 0.3 * rng.normal(size=(n, j)) + 1.0
    h = rng.uniform(0.05, 1.0, size=n)
    a = rng.normal(size=(j, j))
    cov = a @ a.T + 0.5 * np.eye(j)  # full, so the outputs are coupled
    return Xc, Y, h, cov


def _expert_objective(Xc, Y, h, cov, alpha, W, b) -> float:
    """-1/2 sum_n h_n r_n^T S r_n - alpha/2 sum_j S_jj ||w_j||^2 (eq. (E1))."""
    prec = np.linalg.inv(cov)
    r = Y - Xc @ W.T - b
    fit = np.einsum("n,ni,ij,nj->", h, r, prec, r)
    return -0.5 * fit - 0.5 * alpha * float(np.diag(prec) @ np.sum(W * W, axis=1))


def _moments(Xc, Y, h):
    omega = h / h.sum()
    xs = (Xc - omega @ Xc) * np.sqrt(h)[:, None]
    ys = (Y - omega @ Y) * np.sqrt(h)[:, None]
    return xs.T @ xs, ys.T @ xs  # C (P, P), C_yx (J, P)


@pytest.mark.parametrize(("n", "p"), [(80, 6), (15, 40)])  # primal, dual
@pytest.mark.parametrize("alpha", [0.0, 0.7])
def test_vector_expert_solve_meets_the_sylvester_equation(n, p, alpha):
    if alpha == 0.0 and p > n:
        pytest.skip("no unique solution without a penalty when P > n")
    Xc, Y, h, cov = _problem(n, p, 3, seed=p)
    W, b = vector_steps.expert_weights(Xc, Y, h, cov, alpha)
    c, cyx = _moments(Xc, Y, h)
    d = np.diag(np.linalg.inv(cov))
    a = alpha * cov * d[None, :]  # alpha cov diag(S)
    residual = np.linalg.norm(W @ c + a @ W - cyx)
    # backward error of the eigen solve: eps times the operator's norm and the
    # condition of the similarity D^(-1/2) that symmetrises alpha cov diag(S)
    kappa_d = np.sqrt(d.max() / d.min())
    scale = (np.linalg.norm(c, 2) + np.linalg.norm(a, 2)) * np.linalg.norm(W)
    assert residual <= 100 * max(n, p) * EPS * kappa_d * scale
    # the bias is the weighted-mean one
    omega = h / h.sum()
    assert np.allclose(b, omega @ Y - W @ (omega @ Xc), rtol=0, atol=1e3 * EPS)


def test_vector_expert_solve_is_the_optimum_of_the_coupled_step():
    """Against the direct form (Gauss-Seidel over the outputs of eq. (E)): the
    closed form is its fixed point, and no sweep of it does better."""
    n, p, j = 200, 7, 3
    Xc, Y, h, cov = _problem(n, p, j, seed=1)
    alpha = 0.4
    W, b = vector_steps.expert_weights(Xc, Y, h, cov, alpha)
    best = _expert_objective(Xc, Y, h, cov, alpha, W, b)

    problem = em.EMProblem(
        Xc, algebra.unfoldings(Xc, (p,)), Y, (p,), 1, [1], 1.0, alpha, 1e-6
    )
    resp = h[:, None]

    def sweep(W0, b0):
        state = em.EMState(
            [np.zeros((1, 1, p))],
            np.zeros(1),
            [[W0[:, None, :].copy()]],
            b0[None].copy(),
            cov=cov[None].copy(),
        )
        problem.forward(state)
        ratio = np.linalg.inv(state.cov)
        ratio = ratio / np.diagonal(ratio, axis1=1, axis2=2)[:, :, None]
        ratio[:, np.arange(j), np.arange(j)] = 0.0
        feats = blocks.block_features_many(
            problem.unfolded[0], [problem._stacked(state, [0])], 0
        )[0]
        problem._expert_block_direct(state, resp, ratio, [0], 0, feats)
        return state.expert_factors[0][0][:, 0, :], state.expert_bias[0]

    # from the closed form, a sweep of the direct form moves by rounding only:
    # each of its ridge blocks has the condition of C + alpha I
    c, _ = _moments(Xc, Y, h)
    kappa = np.linalg.cond(c + alpha * np.eye(p))
    W1, _ = sweep(W, b)
    assert np.linalg.norm(W1 - W) <= 100 * p * j * EPS * kappa * np.linalg.norm(W)
    # from elsewhere, the direct form climbs towards the closed form's value
    Wg, bg = np.zeros((j, p)), np.zeros(j)
    for _ in range(30):
        Wg, bg = sweep(Wg, bg)
        value = _expert_objective(Xc, Y, h, cov, alpha, Wg, bg)
        assert value <= best + 100 * EPS * abs(best)
    assert value >= best - 1e-6 * abs(best)


def test_vector_gate_block_never_rises_the_loss():
    rng = np.random.default_rng(3)
    Xc = rng.normal(size=(150, 5))
    resp = rng.dirichlet(np.ones(3), size=150)
    coef0, bias0 = rng.normal(size=(3, 5)), rng.normal(size=3)

    def loss(c, b):
        value, _ = blocks.softmax_loss(Xc @ c.T + b, resp, np.ones(150))
        return value + 0.1 * float(np.sum(c * c))

    coef, bias = vector_steps.gate_weights(Xc, coef0, bias0, resp, 0.1, 50, 1e-8)
    assert loss(coef, bias) <= loss(coef0, bias0)
    # at the optimum of a strictly convex problem the gradient vanishes
    _, grad = blocks.softmax_loss(Xc @ coef.T + bias, resp, np.ones(150))
    g = grad.T @ Xc + 0.2 * coef
    assert np.linalg.norm(g) <= 1e-4 * np.linalg.norm(grad.T @ Xc + 0.2 * coef0)


@pytest.mark.parametrize(("gate_rank", "expert_rank"), [(1, 1), (2, 3)])
def test_vector_mixture_is_monotone_and_fits(gate_rank, expert_rank):
    rng = np.random.default_rng(0)
    n = 400
    X = rng.normal(size=(n, 12))
    side = (X[:, 0] > 0).astype(int)
    Y = np.where(side[:, None] == 1, X[:, 1:3] * 2.0, -X[:, 3:5]) + 0.05 * (
        rng.normal(size=(n, 2))
    )
    model = TensorMixtureOfExperts(
        n_experts=2, gate_rank=gate_rank, expert_rank=expert_rank, random_state=0
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.fit(X, Y, init_labels=side)
    ll = model.log_likelihood_
    assert np.all(np.diff(ll) >= -1e-9 * np.abs(ll[1:]))
    assert model.score(X, Y) > 0.95
    # a rank-R order-1 tensor is its dense weights split evenly over the slots
    f = model.expert_factors_[0][0]
    assert np.allclose(f, f[:, :1, :])


def test_stopping_rule_stops_a_creep_and_not_a_rise():
    tol = 1e-5
    w, factor = em.STALL_WINDOW, em.STALL_FACTOR
    start = -1000.0
    # a creep: (factor / 2) * tol relative per iteration, never below tol
    creep = [start * (1 - 0.5 * factor * tol) ** i for i in range(3 * w)]
    rules = [em.stopping_rule(creep[: i + 1], tol) for i in range(len(creep))]
    assert rules[w] == "stalled"
    assert set(rules[:w]) == {""}
    # a run rising by 2 * factor * tol relative per iteration is never stopped
    rise = [start * (1 - 2 * factor * tol) ** i for i in range(5 * w)]
    assert {em.stopping_rule(rise[: i + 1], tol) for i in range(len(rise))} == {""}
    # a single step below tol converges, as before
    assert em.stopping_rule([start, start * (1 - 0.5 * tol)], tol) == "converged"
    # tol = 0: only a run that stops rising stops
    assert {em.stopping_rule(creep[: i + 1], 0.0) for i in range(len(creep))} == {""}


class _Scripted(em.EMProblem):
    """An EMProblem whose E-step replays a given sequence of F values."""

    def __init__(self, values):
        self.values = iter(values)

    def e_step(self, s):
        return None, next(self.values)

    def _m_step(self, s, resp):
        pass


def test_run_em_reports_the_stall():
    tol = 1e-5
    creep = [-500.0 * (1 - 3 * tol) ** i for i in range(100)]
    state = em.EMState([], np.zeros(1), [], np.zeros((1, 1)), np.eye(1)[None])
    _Scripted(creep).run_em(state, 50, tol, 0)
    assert state.converged and state.stalled
    assert len(state.history) == em.STALL_WINDOW + 1
    state = em.EMState([], np.zeros(1), [], np.zeros((1, 1)), np.eye(1)[None])
    rise = [-500.0 * (1 - 30 * tol) ** i for i in range(100)]
    _Scripted(rise).run_em(state, 50, tol, 0)
    assert not state.converged and len(state.history) == 51


def test_gate_block_on_the_samples_is_the_block_on_the_features():
    """Both forms minimise one strictly convex block (alpha > 0): at L-BFGS's
    projected-gradient tolerance g, each is within sqrt(dim) g / (2 alpha) of the
    optimum."""
    rng = np.random.default_rng(5)
    n, shape, k, rank, alpha = 300, (6, 3), 4, 2, 0.05
    X = rng.normal(size=(n, *shape))
    Xc = (X - X.mean(axis=0)).reshape(n, -1)
    unfolded = algebra.unfoldings(Xc, shape)
    factors = [rng.normal(size=(k, rank, i)) for i in shape]
    resp = rng.dirichlet(np.ones(k), size=n)
    bias = np.zeros(k)
    weights = rng.uniform(0.5, 1.5, size=n)
    mode, tol = 1, 1e-9
    assert blocks.samples_form(unfolded[mode], k, rank)  # 8 > 6 columns
    args = (resp, weights, alpha, 500, tol)
    c1, b1, loss1, ok1, logits = blocks.softmax_block_samples(
        unfolded[mode], factors, mode, bias, *args
    )
    z = blocks.block_features(unfolded[mode], factors, mode)
    coef0 = np.swapaxes(factors[mode], 1, 2).reshape(k, -1)
    c2, b2, loss2, ok2 = blocks.softmax_block(z, coef0, bias, *args)
    assert ok1 and ok2
    bound = 2 * np.sqrt(c1.size + k) * tol / (2 * alpha)
    assert np.hypot(np.linalg.norm(c1 - c2), np.linalg.norm(b1 - b2)) <= bound
    assert min(loss1, loss2) >= 0.0 and abs(loss1 - loss2) <= 1e-6 * loss2
    # the logits returned are those of the returned coefficients
    expected = np.matmul(z, c1[:, :, None])[:, :, 0].T + b1
    assert np.allclose(
        logits, expected, rtol=0, atol=1e3 * EPS * np.abs(expected).max()
    )
