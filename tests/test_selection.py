"""Starts without labels and the choices made on held-out samples: init="trr" and
"subspace", restarts, automatic ranks and number of experts (issue 11)."""

import itertools
import re
import warnings

import numpy as np
import pytest
import tme
from _tolerance import gamma
from sklearn.exceptions import ConvergenceWarning
from sklearn.model_selection import GridSearchCV
from tme.datasets import make_cp_mixture
from tme.em import EMState
from tme.selection import FitData, one_standard_error_choice, truncated
from tme.starts import initial_responsibilities, regression_mixture, subspace_basis


def cp_mixture(rng, n, shape, gate_rank, expert_ranks, noise=0.05):
    return make_cp_mixture(n, shape, expert_ranks, gate_rank, noise, random_state=rng)


def agreement(a, b, k):
    """Share of samples on which two labelings agree, under the best relabelling."""
    from itertools import permutations

    return max(np.mean(np.asarray(p)[a] == b) for p in permutations(range(k)))


def small_problem(X, y, ranks):
    n = len(y)
    flat = X.reshape(n, -1)
    Y = y.reshape(n, -1)
    data = FitData(flat - flat.mean(0), Y, X.shape[1:], 0.01, 0.01, 1e-6, 1.0, 0)
    return data, data.problem(slice(None), 1, ranks)


@pytest.mark.parametrize("init", ["trr", "subspace"])
def test_starts_without_labels_find_two_separated_regimes(init):
    """Two experts far apart on a 6 x 6 input: both starts must end at the
    regimes (agreement with the true experts well above chance)."""
    rng = np.random.default_rng(0)
    X, y, labels = cp_mixture(rng, 800, (6, 6), 1, [1, 1])
    model = tme.TensorMixtureOfExperts(
        2, 1, 1, init=init, max_iter=200, random_state=0
    ).fit(X, y)
    assert model.init_used_ == init
    found = np.argmax(model.gate_probabilities(X), axis=1)
    assert agreement(found, labels, 2) > 0.9


def test_trr_start_breaks_the_symmetry():
    """Identical experts would give identical responsibilities; the TRR start
    moves each along its own direction, so the columns differ."""
    rng = np.random.default_rng(1)
    X, y, _ = cp_mixture(rng, 300, (5, 4), 1, [1, 1, 1])
    _, problem = small_problem(X, y, [1, 1, 1])
    resp = initial_responsibilities("trr", problem, None, np.random.default_rng(0))
    assert resp.shape == (300, 3)
    np.testing.assert_allclose(resp.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    for a in range(3):
        for b in range(a):
            assert np.abs(resp[:, a] - resp[:, b]).max() > 0.1


def test_subspace_basis_is_orthonormal_and_capped():
    rng = np.random.default_rng(2)
    factors = [rng.normal(size=(3, 4, 20)), rng.normal(size=(3, 4, 30))]
    bases = subspace_basis(factors)
    for b in bases:
        np.testing.assert_allclose(b.T @ b, np.eye(b.shape[1]), atol=1e-12)
    assert np.prod([b.shape[1] for b in bases]) <= 64
    # the span of a single rank-one factor is one direction
    one = subspace_basis([np.ones((1, 1, 5)), np.arange(6.0).reshape(1, 1, 6)])
    assert [b.shape[1] for b in one] == [1, 1]


def test_regression_mixture_never_decreases_its_likelihood():
    """Each step is an exact or a checked (halved Newton) M-step: with more
    iterations from the same start the log-likelihood cannot be lower."""
    rng = np.random.default_rng(3)
    Z = rng.normal(size=(300, 3))
    y = np.where(Z[:, 0] > 0, Z @ [1.0, 2, 0], Z @ [0.0, -1, 3])[:, None]
    start = rng.dirichlet([1, 1], 300)
    values = [
        regression_mixture(Z, y, start, 1e-2, 1e-6, it, tol=0)[1]
        for it in (1, 3, 10, 30)
    ]
    # each value is a sum over n samples of terms built from sums of a few dozen
    # products: two of them may differ by rounding of about gamma(n * 8) each
    slack = 2 * gamma(300 * 8)
    assert all(b >= a - slack * abs(a) for a, b in itertools.pairwise(values))


def test_one_standard_error_rule_prefers_the_simpler_candidate():
    rng = np.random.default_rng(4)
    base = rng.normal(size=400)
    se = base.std(ddof=1) / np.sqrt(base.size)
    # within one standard error of the best: the first (simplest) is chosen
    assert one_standard_error_choice([base - 0.5 * se, base, base - 3 * se]) == 0
    # beyond it: the best
    assert one_standard_error_choice([base - 2 * se, base, base - 3 * se]) == 1


def test_truncation_keeps_the_strongest_components():
    f0 = np.zeros((1, 3, 4))
    f1 = np.zeros((1, 3, 5))
    for r, scale in enumerate([1.0, 5.0, 2.0]):
        f0[0, r, r] = scale
        f1[0, r, r] = 1.0
    state = EMState(
        [f0.copy(), f1.copy()],
        np.zeros(1),
        [[f0, f1]],
        np.zeros((1, 1)),
        np.ones((1, 1, 1)),
    )
    cut = truncated(state, expert=(0, 2))
    kept = cut.expert_factors[0][0][0]
    assert kept.shape == (2, 4)
    np.testing.assert_array_equal(np.sort(np.abs(kept).max(axis=1)), [2.0, 5.0])
    gate = truncated(state, gate_rank=1).gate_factors[0]
    assert gate.shape == (1, 1, 4) and gate[0, 0, 1] == 5.0
    # the original is untouched
    assert state.expert_factors[0][0].shape == (1, 3, 4)


def test_several_starts_are_chosen_on_held_out_samples_and_refitted():
    rng = np.random.default_rng(5)
    X, y, _ = cp_mixture(rng, 400, (5, 5), 1, [1, 2])
    model = tme.TensorMixtureOfExperts(2, 1, 2, n_init=3, max_iter=40, random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit(X, y)
    rows = model.selection_
    assert [r["step"] for r in rows] == [
        "start 1 (subspace)",
        "start 2 (kmeans)",
        "start 3 (trr)",
    ]
    chosen = [r for r in rows if r["chosen"]]
    assert len(chosen) == 1
    assert chosen[0]["held_out"] == max(r["held_out"] for r in rows)
    assert re.match(
        r"\w+ \(start \d of 3\), chosen on held-out samples", model.init_used_
    )
    assert model.n_iter_ == len(model.log_likelihood_) - 1


def test_automatic_ranks_recover_the_true_ranks():
    """Expert ranks 1 and 2 and a rank-1 gate, strong signal, labels as start:
    the held-out choice must find them, and the fitted model has them."""
    rng = np.random.default_rng(6)
    X, y, labels = cp_mixture(rng, 1500, (8, 8), 1, [1, 2], noise=0.05)
    model = tme.TensorMixtureOfExperts(
        2, "auto", "auto", max_rank=3, max_iter=60, random_state=0
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit(X, y, init_labels=labels)
    assert model.expert_rank_ == (1, 2)
    assert model.gate_rank_ == 1
    assert model.gate_factors_[0].shape[1] == 1
    assert [f[0].shape[1] for f in model.expert_factors_] == [1, 2]
    steps = {r["step"] for r in model.selection_}
    assert {"largest ranks", "gate rank", "expert 0 rank", "expert 1 rank"} <= steps


def test_automatic_number_of_experts_recovers_three():
    rng = np.random.default_rng(7)
    X, y, _ = cp_mixture(rng, 1500, (6, 6), 1, [1, 1, 1], noise=0.02)
    model = tme.TensorMixtureOfExperts(
        "auto", 1, 1, max_experts=6, n_init=2, max_iter=80, random_state=0
    )
    with warnings.catch_warnings():
        warnings.simplefilter(
            "ignore", (ConvergenceWarning, tme.CollapsedExpertWarning)
        )
        model.fit(X, y)
    assert model.n_experts_ == 3
    tried = sorted({r["n_experts"] for r in model.selection_ if r["step"] == "experts"})
    assert tried[:4] == [1, 2, 3, 4]


def test_auto_settings_round_trip_through_the_file(tmp_path):
    rng = np.random.default_rng(8)
    X, y, labels = cp_mixture(rng, 300, (4, 4), 1, [1, 1])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model = tme.TensorMixtureOfExperts(
            2, "auto", "auto", max_rank=2, max_iter=20, random_state=0
        ).fit(X, y, init_labels=labels)
    path = model.save(tmp_path / "auto.tme")
    back = tme.load(path)
    assert back.expert_rank_ == model.expert_rank_
    assert back.gate_rank_ == model.gate_rank_
    assert back.n_experts_ == 2
    assert back.selection_ == []
    np.testing.assert_array_equal(back.predict(X), model.predict(X))


def test_auto_works_inside_grid_search():
    rng = np.random.default_rng(9)
    X, y, _ = cp_mixture(rng, 240, (4, 4), 1, [1, 1])
    grid = GridSearchCV(
        tme.TensorMixtureOfExperts(2, max_iter=10, random_state=0),
        {"expert_rank": [1, "auto"]},
        cv=2,
    )
    with warnings.catch_warnings():
        warnings.simplefilter(
            "ignore", (ConvergenceWarning, tme.CollapsedExpertWarning)
        )
        grid.fit(X, y)
    assert grid.best_params_["expert_rank"] in (1, "auto")
    assert len(grid.cv_results_["mean_test_score"]) == 2


@pytest.mark.parametrize(
    ("params", "fit_kw", "message"),
    [
        (
            {"validation_fraction": 0.0},
            {},
            r"validation_fraction must be a finite number > 0",
        ),
        ({"validation_fraction": 1.0}, {}, r"validation_fraction must lie in \(0, 1\)"),
        ({"n_experts": "auto"}, {"init_labels": True}, r"init_labels fix it"),
        (
            {"expert_rank": "auto", "validation_fraction": 0.01},
            {},
            r"needs at least 2 held-out",
        ),
        ({"n_experts": "two"}, {}, r"n_experts"),
        (
            {"n_experts": "auto", "expert_rank": (1, 2)},
            {},
            r"expert_rank must be an integer",
        ),
        ({"max_rank": 0, "gate_rank": "auto"}, {}, r"max_rank"),
        ({"init": "pca"}, {}, r"init must be one of"),
    ],
)
def test_bad_selection_settings_say_what_was_expected(params, fit_kw, message):
    rng = np.random.default_rng(10)
    X, y, labels = cp_mixture(rng, 60, (3, 3), 1, [1, 1])
    if fit_kw.get("init_labels") is True:
        fit_kw = {"init_labels": labels}
    with pytest.raises(ValueError, match=message):
        tme.TensorMixtureOfExperts(**{"max_iter": 3, **params}).fit(X, y, **fit_kw)


def test_split_start_grows_a_merged_expert_back_into_two():
    """Greedy growth: a two-expert fit that merged two of three regimes is split
    where it explains its samples worst, and EM from there finds the three."""
    from tme.candidates import EMSettings, fitted_start, split_start
    from tme.starts import split_responsibilities, widest_expert

    rng = np.random.default_rng(3)
    X, y, labels = cp_mixture(rng, 1500, (6, 6), 1, [1, 1, 1], noise=0.02)
    data, _ = small_problem(X, y, [1, 1])
    rows = np.arange(len(y))
    em = EMSettings(max_iter=100, tol=1e-6, verbose=0)
    merged = np.where(labels == 2, 1, labels)  # regimes 1 and 2 as one expert
    previous, _ = fitted_start(data, rows, (1, [1, 1]), "labels", merged, 0, em)
    split = ((rows, rows), "start 2 (split)")
    state, scores = split_start(
        data, rows, (1, [1, 1, 1]), previous, "subspace", 0, em, split
    )
    assert state.init_used == "split" and len(state.expert_factors) == 3
    assert scores.row.step == "start 2 (split)" and scores.row.n_experts == 3
    problem = data.problem(rows, 1, [1, 1, 1])
    problem.forward(state)
    found = problem.e_step(state)[0].argmax(axis=1)
    assert agreement(found, labels, 3) > 0.9
    # ``previous`` is left as it was (its own forward pass, its two experts)
    assert len(previous.expert_factors) == 2 and previous.mu.shape[0] == 2
    # the pieces: the worst expert is the merged one, and a split keeps the mass
    before = data.problem(rows, 1, [1, 1])
    before.forward(previous)
    resp = before.e_step(previous)[0]
    assert widest_expert(resp, previous.cov) == 1
    share = rng.uniform(size=len(y))
    grown = split_responsibilities(resp, 1, share)
    np.testing.assert_allclose(grown.sum(axis=1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(
        grown[:, 1] + grown[:, 2], 0.9 * resp[:, 1] + 0.2 / 3, rtol=1e-12
    )
