"""Hostile and edge inputs of the choices made on held-out samples: parameters of
the wrong type or range, tiny data, huge magnitudes, vector and order-3 inputs,
several outputs, constant targets, the scikit-learn contract, file round-trips,
reproducibility and the command line's ``--rank auto``."""

import argparse
import pickle
import warnings

import numpy as np
import pytest
import tme
from sklearn.base import clone
from sklearn.exceptions import ConvergenceWarning
from sklearn.model_selection import GridSearchCV
from sklearn.utils.estimator_checks import check_estimator
from tme.cli import main
from tme.cli.choices import candidate_bound

TME = tme.TensorMixtureOfExperts
QUIET = (ConvergenceWarning, tme.CollapsedExpertWarning)


def two_regimes(rng, n=80, shape=(3, 3)):
    X = rng.normal(size=(n, *shape))
    first = (0,) * len(shape)
    y = np.where(
        X[(slice(None), *first)] > 0,
        X[(slice(None), *(1 for _ in shape))],
        -X[(slice(None), *(2 if i == 0 else 0 for i in range(len(shape))))],
    )
    return X, y


@pytest.fixture
def data():
    return two_regimes(np.random.default_rng(0))


def fit_quietly(est, X, y, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QUIET)
        return est.fit(X, y, **kw)


def table_without_times(model):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in model.selection_]


# ----------------------------------------------------------------- bugs found


@pytest.mark.parametrize(
    "params",
    [
        {"expert_rank": "auto"},
        {"gate_rank": "auto"},
        {"n_init": 3, "expert_rank": "auto"},
        {"n_experts": "auto", "expert_rank": "auto", "max_experts": 3},
    ],
)
def test_init_used_names_the_start_when_ranks_are_chosen(data, params):
    # The truncated candidates are new EMStates that lose init_used, so the fitted
    # model said ", chosen on held-out samples, refitted on all" with no start.
    X, y = data
    model = fit_quietly(
        TME(**{"max_rank": 2, "max_iter": 10, "random_state": 0, **params}), X, y
    )
    start = model.init_used_.split(",")[0].split(" (")[0]
    assert start in tme.starts.STARTS, model.init_used_
    assert model.init_used_.endswith("chosen on held-out samples, refitted on all")
    if params.get("n_init", 1) > 1:
        assert "of 3)" in model.init_used_


def test_init_used_of_an_auto_rank_fit_survives_the_file(tmp_path, data):
    X, y = data
    model = fit_quietly(
        TME(expert_rank="auto", init="trr", max_rank=2, max_iter=10, random_state=0),
        X,
        y,
    )
    back = tme.load(model.save(tmp_path / "m.tme"))
    assert back.init_used_ == model.init_used_
    assert back.init_used_.startswith("trr"), back.init_used_


@pytest.mark.parametrize(
    ("experts", "rank", "gate_rank", "n_init", "max_experts"),
    [
        ("auto", 1, 1, 3, 2),
        ("auto", 1, 1, 1, 4),  # split starts from 3 experts on
        ("auto", 1, 1, 2, 4),
        ("auto", "auto", 1, 2, 2),
        ("auto", "auto", "auto", 1, 2),
        (2, "auto", "auto", 3, 2),
        (2, "auto", 1, 1, 2),
        (2, 1, 1, 3, 2),
    ],
)
def test_candidate_bound_is_an_upper_bound_of_the_rows(
    data, experts, rank, gate_rank, n_init, max_experts
):
    # The progress bar's total: with --experts auto and --n-init > 1 every number
    # of experts scores n_init starts and then one "experts" row, and the fit at
    # the largest ranks n_init starts and one "largest ranks" row; the bound
    # counted n_init for each, so the bar ran past its total (8 of 6).
    X, y = data
    ns = argparse.Namespace(
        experts=experts,
        rank=rank,
        gate_rank=gate_rank,
        n_init=n_init,
        max_rank=2,
        max_experts=max_experts,
    )
    model = fit_quietly(
        TME(
            experts,
            gate_rank,
            rank,
            n_init=n_init,
            max_rank=2,
            max_experts=max_experts,
            max_iter=5,
            random_state=0,
        ),
        X,
        y,
    )
    assert len(model.selection_) <= candidate_bound(ns)


# ------------------------------------------------- parameters that must be refused


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"validation_fraction": float("nan")}, "validation_fraction must be a finite"),
        ({"validation_fraction": -0.1}, "validation_fraction must be a finite"),
        ({"validation_fraction": True}, "of type bool"),
        ({"validation_fraction": "0.2"}, "of type str"),
        ({"validation_fraction": 1.5}, r"must lie in \(0, 1\)"),
        ({"max_rank": 2.0}, "max_rank must be an integer >= 1; found 2.0"),
        ({"max_rank": "auto"}, "max_rank must be an integer"),
        ({"max_rank": True}, "max_rank must be an integer"),
        ({"max_experts": None, "n_experts": "auto"}, "max_experts must be an integer"),
        ({"max_experts": 0, "n_experts": "auto"}, "max_experts must be an integer"),
        ({"max_experts": 2.5, "n_experts": "auto"}, "max_experts must be an integer"),
        ({"n_experts": "AUTO"}, "n_experts must be an integer"),
        ({"expert_rank": [1, "auto"]}, "expert_rank must be an integer"),
        ({"gate_rank": (1, 2)}, "gate_rank must be an integer"),
        ({"n_experts": "auto", "max_experts": 1000}, "at most 256"),
    ],
)
def test_bad_choice_parameters_raise_a_clear_value_error(data, params, message):
    X, y = data
    with pytest.raises(ValueError, match=message):
        TME(**{"expert_rank": "auto", "max_iter": 3, **params}).fit(X, y)


def test_numpy_integers_and_strings_are_accepted(data):
    X, y = data
    model = fit_quietly(
        TME(
            np.str_("auto"),
            expert_rank=np.str_("auto"),
            max_experts=np.int64(3),
            max_rank=np.int32(2),
            max_iter=5,
            random_state=0,
        ),
        X,
        y,
    )
    assert 1 <= model.n_experts_ <= 3
    assert all(1 <= r <= 2 for r in model.expert_rank_)


@pytest.mark.parametrize(
    ("n", "params", "message"),
    [
        (5, {"expert_rank": "auto"}, "gives 1 held out and 4 fitted"),
        (2, {"n_experts": "auto"}, "needs at least 2 held-out"),
        (30, {"n_experts": "auto", "max_experts": 50}, "50 fitted samples"),
        (9, {"n_experts": "auto"}, "8 fitted samples"),
        (20, {"n_init": 2, "validation_fraction": 0.01}, "among the starts"),
    ],
)
def test_too_few_samples_for_the_choice_say_so(data, n, params, message):
    X, y = data
    with pytest.raises(ValueError, match=message):
        TME(**{"max_iter": 3, **params}).fit(X[:n], y[:n])


def test_tiny_data_that_suffice_are_fitted(data):
    X, y = data
    model = fit_quietly(
        TME(expert_rank="auto", max_rank=2, max_iter=5, random_state=0), X[:10], y[:10]
    )
    assert np.isfinite(model.predict(X)).all()
    assert len(model.expert_rank_) == 2
    small = fit_quietly(
        TME("auto", max_experts=20, max_iter=5, random_state=0), X[:30], y[:30]
    )
    # the search stops once two numbers in a row fail to improve
    assert small.n_experts_ < 20
    assert len(small.selection_) < 20


def test_init_labels_with_auto_experts_are_refused(data):
    X, y = data
    labels = (X[:, 0, 0] > 0).astype(int)
    with pytest.raises(ValueError, match="init_labels fix it"):
        TME("auto", max_iter=3).fit(X, y, init_labels=labels)
    with pytest.raises(ValueError, match="needs init_labels"):
        TME("auto", init="labels", max_iter=3).fit(X, y)


def test_labels_with_auto_ranks_and_a_label_absent_from_the_fitted_part(data):
    X, y = data
    labels = np.zeros(len(y), dtype=int)
    labels[:2] = 1  # likely all held out with validation_fraction=0.5
    for seed in range(3):
        model = fit_quietly(
            TME(
                2,
                expert_rank="auto",
                max_rank=2,
                max_iter=10,
                random_state=seed,
                validation_fraction=0.5,
            ),
            X,
            y,
            init_labels=labels,
        )
        assert np.isfinite(model.predict(X)).all()
        assert np.isfinite(model.covariances_).all()


# ------------------------------------------------------ the scikit-learn contract


def test_clone_get_and_set_params_keep_auto():
    est = TME(
        "auto",
        "auto",
        "auto",
        max_rank=2,
        max_experts=3,
        validation_fraction=0.3,
    )
    twin = clone(est)
    assert twin.get_params() == est.get_params()
    assert twin.get_params()["n_experts"] == "auto"
    est.set_params(n_experts=2, expert_rank="auto")
    assert est.get_params()["n_experts"] == 2
    assert est.get_params()["expert_rank"] == "auto"


def test_grid_search_over_auto_experts_and_gate_rank(data):
    X, y = data
    grid = GridSearchCV(
        TME(max_iter=5, random_state=0, max_experts=3),
        {"n_experts": [1, "auto"], "gate_rank": [1, "auto"]},
        cv=2,
        error_score="raise",
    )
    fit_quietly(grid, X, y)
    scores = grid.cv_results_["mean_test_score"]
    assert len(scores) == 4 and np.isfinite(scores).all()
    assert grid.best_params_["n_experts"] in (1, "auto")
    assert hasattr(grid.best_estimator_, "n_experts_")


@pytest.mark.parametrize(
    "est",
    [
        TME(expert_rank="auto", max_rank=2, max_iter=10, random_state=0),
        TME(n_experts="auto", max_experts=3, max_iter=10, random_state=0),
        TME(n_experts="auto", max_iter=10, random_state=0),
    ],
    ids=["expert_rank_auto", "n_experts_auto", "n_experts_auto_default_max"],
)
def test_check_estimator_passes_with_auto_settings(est):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        results = check_estimator(est, on_fail=None)
    failed = [
        (r["check_name"], str(r["exception"])[:200])
        for r in results
        if r["status"] == "failed"
    ]
    assert failed == []


def test_auto_fit_round_trips_through_the_file_and_pickle(tmp_path, data):
    X, y = data
    model = fit_quietly(
        TME(
            "auto",
            "auto",
            "auto",
            max_rank=2,
            max_experts=3,
            max_iter=10,
            random_state=0,
        ),
        X,
        y,
    )
    assert model.selection_ and any(r["chosen"] for r in model.selection_)
    back = tme.load(model.save(tmp_path / "auto.tme"))
    assert (back.n_experts_, back.gate_rank_, back.expert_rank_) == (
        model.n_experts_,
        model.gate_rank_,
        model.expert_rank_,
    )
    np.testing.assert_array_equal(back.predict(X), model.predict(X))
    np.testing.assert_array_equal(back.log_likelihood_, model.log_likelihood_)
    assert back.predict(X).shape == (len(y),)
    again = pickle.loads(pickle.dumps(model))
    np.testing.assert_array_equal(again.predict(X), model.predict(X))
    assert again.selection_ == model.selection_


@pytest.mark.parametrize("params", [{"n_experts": "auto"}, {"n_init": 3}])
def test_same_seed_gives_the_same_auto_fit(data, params):
    X, y = data
    kw = {
        "gate_rank": "auto",
        "expert_rank": "auto",
        "max_rank": 2,
        "max_experts": 3,
        "max_iter": 10,
        "random_state": 3,
        **params,
    }
    a, b = fit_quietly(TME(**kw), X, y), fit_quietly(TME(**kw), X, y)
    np.testing.assert_array_equal(a.predict(X), b.predict(X))
    assert table_without_times(a) == table_without_times(b)
    kw["random_state"] = np.random.RandomState(3)
    c = fit_quietly(TME(**kw), X, y)
    kw["random_state"] = np.random.RandomState(3)
    d = fit_quietly(TME(**kw), X, y)
    np.testing.assert_array_equal(c.predict(X), d.predict(X))


def test_refit_without_choices_empties_the_table(data):
    X, y = data
    model = fit_quietly(
        TME(expert_rank="auto", max_rank=2, max_iter=5, random_state=0), X, y
    )
    assert model.selection_
    model.set_params(expert_rank=1)
    fit_quietly(model, X, y)
    assert model.selection_ == []
    assert model.expert_rank_ == (1, 1)


# -------------------------------------------------------------- shapes of input


@pytest.mark.parametrize("init", ["auto", "subspace", "trr", "kmeans", "random"])
def test_vector_inputs_with_auto_settings(init):
    rng = np.random.default_rng(1)
    X = rng.normal(size=(100, 5))
    y = np.where(X[:, 0] > 0, 2 * X[:, 1], -2 * X[:, 2])
    model = fit_quietly(
        TME(
            "auto",
            "auto",
            "auto",
            init=init,
            max_rank=2,
            max_experts=3,
            max_iter=20,
            random_state=0,
        ),
        X,
        y,
    )
    assert model.input_shape_ == (5,)
    assert model.predict(X).shape == (100,)
    assert model.gate_probabilities(X).shape == (100, model.n_experts_)
    assert model.score(X, y) > 0.9


@pytest.mark.parametrize("init", ["subspace", "trr"])
def test_several_outputs_with_data_driven_starts(data, init):
    X, y = data
    Y = np.stack([y, 2 * y + 1, -y], axis=1)
    model = fit_quietly(
        TME(
            2,
            expert_rank="auto",
            init=init,
            n_init=2,
            max_rank=2,
            max_iter=20,
            random_state=0,
        ),
        X,
        Y,
    )
    assert model.predict(X).shape == (80, 3)
    assert model.predict_covariance(X[:4]).shape == (4, 3, 3)
    assert model.expert_factors_[0][0].shape[0] == 3
    assert np.isfinite(model.predict(X)).all()
    column = fit_quietly(TME(2, init=init, max_iter=20, random_state=0), X, y[:, None])
    assert column.predict(X).shape == (80, 1)


def test_order_three_inputs_with_the_subspace_start():
    X, y = two_regimes(np.random.default_rng(2), 90, (3, 2, 4))
    model = fit_quietly(
        TME(
            2,
            gate_rank="auto",
            expert_rank="auto",
            init="subspace",
            max_rank=2,
            max_iter=20,
            random_state=0,
        ),
        X,
        y,
    )
    assert model.gate_factors_[2].shape == (2, model.gate_rank_, 4)
    assert model.score(X, y) > 0.95
    flat = fit_quietly(
        TME(
            2,
            gate_rank="auto",
            expert_rank="auto",
            init="subspace",
            input_shape=(3, 2, 4),
            max_rank=2,
            max_iter=20,
            random_state=0,
        ),
        X.reshape(90, -1),
        y,
    )
    np.testing.assert_allclose(flat.predict(X), model.predict(X), atol=1e-8)
    k = fit_quietly(
        TME("auto", init="subspace", max_experts=3, max_iter=20, random_state=0), X, y
    )
    assert k.n_experts_ == 2


@pytest.mark.parametrize("init", ["subspace", "trr", "kmeans", "random"])
def test_constant_targets(data, init):
    X, _ = data
    y = np.full(len(X), 3.0)
    model = fit_quietly(
        TME(2, expert_rank="auto", init=init, max_rank=2, max_iter=10, random_state=0),
        X,
        y,
    )
    np.testing.assert_allclose(model.predict(X), 3.0, rtol=1e-9)
    assert np.isfinite(model.covariances_).all()
    assert np.isfinite(model.log_likelihood_).all()
    k = fit_quietly(
        TME("auto", init=init, max_experts=3, max_iter=10, random_state=0), X, y
    )
    assert k.n_experts_ == 1


# -------------------------------------------------------------- huge magnitudes


def auto_rank_params(init):
    """Small fits with automatic expert ranks from the start ``init``."""
    return {
        "expert_rank": "auto",
        "init": init,
        "max_rank": 2,
        "max_iter": 15,
        "random_state": 0,
    }


@pytest.mark.parametrize("init", ["subspace", "trr"])
def test_huge_inputs_and_outputs_with_auto_ranks(data, init):
    X, y = data
    kw = auto_rank_params(init)
    big_x = fit_quietly(TME(**kw), X * 1e200, np.c_[y, 2 * y])
    assert np.isfinite(big_x.predict(X * 1e200)).all()
    assert np.isfinite([r["held_out"] for r in big_x.selection_]).all()
    big_y = fit_quietly(TME(**kw), X, y * 1e150)
    assert np.isfinite(big_y.predict(X)).all()
    assert np.isfinite(big_y.covariances_).all()
    with pytest.raises(ValueError, match="covariances_ overflow float64"):
        fit_quietly(TME(**kw), X, y * 1e200)


@pytest.mark.parametrize("init", ["subspace", "trr"])
def test_power_of_two_rescaling_is_exact_for_the_choices(data, init):
    # Data past the safe range are divided by a power of two, to a largest
    # magnitude in [1, 2): data already there fit the same numbers, and the
    # held-out scores are in the caller's units (shifted by log 2**300).
    X, y = data
    X = np.ldexp(X, 1 - np.frexp(np.abs(X).max())[1])  # max |X| in [1, 2)
    y = np.ldexp(y, 1 - np.frexp(np.abs(y).max())[1])
    kw = {
        **auto_rank_params(init),
        "gate_alpha": 0.0,
        "expert_alpha": 0.0,
        # the relative tol applies to the log-likelihood in the caller's units,
        # which the rescaling of y shifts: run every iteration in both fits
        "tol": 0.0,
    }
    base = fit_quietly(TME(**kw), X, y)
    huge_x = fit_quietly(TME(**kw), X * 2.0**700, y)
    assert table_without_times(base) == table_without_times(huge_x)
    np.testing.assert_allclose(
        base.predict(X), huge_x.predict(X * 2.0**700), rtol=1e-12, atol=1e-12
    )
    huge_y = fit_quietly(TME(**kw), X, y * 2.0**300)
    assert huge_y.expert_rank_ == base.expert_rank_
    np.testing.assert_allclose(
        [r["held_out"] + 300 * np.log(2.0) for r in huge_y.selection_],
        [r["held_out"] for r in base.selection_],
        rtol=1e-9,
    )
    np.testing.assert_allclose(
        huge_y.predict(X) / 2.0**300, base.predict(X), rtol=1e-12, atol=1e-12
    )


# ------------------------------------------------------------- the command line


def npy_fit_args(tmp_path, data, model):
    """``tme fit`` arguments for X and y saved as .npy files, writing ``model``."""
    X, y = data
    np.save(tmp_path / "X.npy", X)
    np.save(tmp_path / "y.npy", y)
    args = ["fit", str(tmp_path / "X.npy"), "--targets", str(tmp_path / "y.npy")]
    return [*args, "-o", str(model), "--model", "tme"]


def test_cli_auto_rank_on_npy_with_targets(tmp_path, data, capsys):
    model = tmp_path / "m.tme"
    args = [*npy_fit_args(tmp_path, data, model), "--rank", "auto", "--max-rank", "2"]
    assert main([*args, "--max-iter", "10", "--seed", "0"]) == 0
    out = capsys.readouterr().out
    fitted = tme.load(model)
    assert f"expert ranks {list(fitted.expert_rank_)}" in out
    assert "| largest ranks |" in out
    assert all(1 <= r <= 2 for r in fitted.expert_rank_)


def test_cli_quiet_auto_fit_prints_nothing(tmp_path, data, capsys):
    model = tmp_path / "q.tme"
    args = npy_fit_args(tmp_path, data, model)
    args += ["--rank", "auto", "--experts"]
    args += ["auto", "--gate-rank", "auto", "--max-rank", "2", "--max-experts", "3"]
    assert main([*args, "--max-iter", "5", "--seed", "0", "--quiet"]) == 0
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""
    assert model.exists()


@pytest.mark.parametrize(
    ("extra", "msg"),
    [
        (["--validation-fraction", "nan"], "--validation-fraction must be"),
        (["--validation-fraction", "-1"], "--validation-fraction must be"),
        (["--max-rank", "2.5"], "--max-rank must be an integer"),
        (["--max-experts", "0"], "--max-experts must be an integer"),
        (["--rank", "AUTO"], "or 'auto'"),
        (["--validation-fraction", "0.01"], "needs at least 2 held-out"),
    ],
)
def test_cli_bad_choice_options_fail_with_one_line(tmp_path, data, capsys, extra, msg):
    X, y = data
    path = tmp_path / "d.npz"
    np.savez(path, X=X, y=y)
    args = ["fit", str(path), "-o", str(tmp_path / "x.tme"), "--model", "tme"]
    args += ["--rank", "auto", "--max-iter", "3", *extra]
    try:
        code = main(args)
    except SystemExit as exc:
        code = exc.code
    assert code != 0
    err = capsys.readouterr().err
    assert msg in err
    assert "Traceback" not in err
