"""A hostile user's pass over the held-out groups, ``n_jobs``, ``tme.parallel``,
the command line's --jobs, --scheduler and --groups-key, and the order-1 mixture of
experts' fast M-step and stall rule.

The tests marked ``xfail(strict=True)`` are bugs found by this pass: each fails
today and says, in its reason, what happens and what should.
"""

from __future__ import annotations

import pickle
import warnings

import joblib
import numpy as np
import pytest
import tme
from sklearn.base import clone
from sklearn.exceptions import ConvergenceWarning
from sklearn.linear_model import Ridge
from sklearn.model_selection import GridSearchCV
from tme import em, vector_steps
from tme.cli import main
from tme.parallel import batch_size, iter_tasks, map_tasks, workers
from tme.selection import held_out_split
from tme.validation import check_groups

TME = tme.TensorMixtureOfExperts
QUIET = (ConvergenceWarning, tme.CollapsedExpertWarning)
EPS = np.finfo(np.float64).eps


def two_regimes(n=100, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, 3, 3))
    y = np.where(X[:, 0, 0] > 0, X[:, 1, 1], -X[:, 2, 0])
    return X, y + 0.05 * rng.normal(size=n)


def vector_regimes(n, p, j, seed=0):
    """Two linear regimes of 2-D X (the order-1, vector, mixture of experts)."""
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, p))
    w1, w2 = rng.normal(size=(p, j)), rng.normal(size=(p, j))
    Y = np.where((X[:, 0] > 0)[:, None], X @ w1, X @ w2 + 1.0)
    return X, Y + 0.05 * rng.normal(size=(n, j))


def rows_without_times(model):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in model.selection_]


def quiet_fit(model, X, y, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QUIET)
        return model.fit(X, y, **kwargs)


def same_partition(a, b):
    """Whether two labelings put the same samples together."""
    a, b = np.asarray(a), np.asarray(b)
    return np.array_equal(a[:, None] == a[None, :], b[:, None] == b[None, :])


# ------------------------------------------------------------------ groups

BASE = np.array([0, 0, 1, 1, 2, 2, 1, 0])


@pytest.mark.parametrize(
    "groups",
    [
        BASE,
        BASE - 7,  # negative ints
        BASE.astype(np.uint8),
        BASE * 0.5,  # floats
        np.array(["rep b", "rep b", "a", "a", "c", "c", "a", "rep b"]),
        np.array([b"k", b"k", b"a", b"a", b"z", b"z", b"a", b"k"]),  # bytes
        np.array([7, 7, 1, 1, 2, 2, 1, 7], dtype=object),
        BASE.tolist(),
        tuple(BASE.tolist()),
    ],
)
def test_every_kind_of_label_gives_the_same_groups(groups):
    index = check_groups(groups, len(BASE))
    assert index.shape == (len(BASE),) and index.dtype.kind in "iu"
    assert same_partition(index, BASE)
    assert sorted(set(index.tolist())) == list(range(3))  # 0 .. G - 1


def test_bool_groups_are_two_groups():
    flags = np.array([True, False] * 10)
    index = check_groups(flags, 20)
    assert same_partition(index, flags.astype(int))
    fit, held = held_out_split(20, 0.2, index, np.random.RandomState(0), 2, "x")
    # one of the two groups, whole, is held out
    assert len(set(flags[held].tolist())) == 1
    assert not set(flags[held].tolist()) & set(flags[fit].tolist())


@pytest.mark.parametrize(
    ("groups", "message"),
    [
        (np.array(["a", None, "b", "a", None, "b", "a", "b"], dtype=object), "None"),
        (np.array([1, "1", 1, "1", 2, 2, 1, 2], dtype=object), "sort"),
        (BASE + 0j, "numbers or strings"),
        (BASE.astype("datetime64[D]"), "numbers or strings"),
        (BASE[:, None], r"shape \(8,\)"),
        (BASE[:-1], r"shape \(8,\)"),
        (np.where(BASE == 1, np.inf, BASE), "finite"),
        (np.array(3), r"shape \(8,\)"),  # a scalar is not one group per sample
    ],
)
def test_groups_that_are_no_labels_say_what_was_expected(groups, message):
    with pytest.raises(ValueError, match=message):
        check_groups(groups, 8)


def test_object_groups_with_nan_are_refused_as_float_ones_are():
    groups = np.array([1, np.nan, 2, 1, np.nan, 2, 1, 2], dtype=object)
    with pytest.raises(ValueError, match="finite"):
        check_groups(groups, 8)


def test_object_groups_of_mixed_numbers_are_one_group_per_label():
    """Without NaN, an object column of ints and floats sorts, and every label
    is one group (2.5 and 2 stay apart, 1 and 1.0 together)."""
    groups = np.array([1, 2.5, 2, 1.0, 2.5, 2, 1, 2], dtype=object)
    assert same_partition(check_groups(groups, 8), groups.astype(float))


@pytest.mark.parametrize("seed", range(4))
def test_every_sample_its_own_group_holds_out_the_fraction(seed):
    n = 57
    fit, held = held_out_split(
        n, 0.2, np.arange(n), np.random.RandomState(seed), 2, "x"
    )
    assert len(held) == round(0.2 * n) and len(fit) == n - round(0.2 * n)
    assert np.array_equal(np.sort(np.r_[fit, held]), np.arange(n))


def test_a_dominant_group_is_not_held_out_when_small_ones_suffice():
    groups = np.r_[np.zeros(100, int), np.arange(1, 41)]
    n = len(groups)
    for seed in range(10):
        _, held = held_out_split(n, 0.2, groups, np.random.RandomState(seed), 2, "x")
        assert len(held) <= n // 2, (seed, len(held))


def test_whether_a_grouped_split_fails_does_not_depend_on_the_seed():
    groups = np.r_[0, np.repeat([1, 2, 3, 4], 5)]
    for seed in range(12):
        _, held = held_out_split(
            len(groups), 0.05, groups, np.random.RandomState(seed), 2, "x"
        )
        assert len(held) >= 2


def test_one_group_is_fine_when_nothing_is_chosen():
    X, y = two_regimes()
    plain = quiet_fit(TME(max_iter=5, random_state=0), X, y)
    grouped = quiet_fit(
        TME(max_iter=5, random_state=0), X, y, groups=np.zeros(len(y), bool)
    )
    assert np.array_equal(plain.predict(X), grouped.predict(X))
    assert grouped.selection_ == []


# ------------------------------------------------------------------ n_jobs

SEARCH = dict(
    n_experts="auto",
    max_experts=3,
    expert_rank="auto",
    max_rank=2,
    n_init=2,
    max_iter=8,
    random_state=0,
)


@pytest.fixture(scope="module")
def grouped_search():
    X, y = two_regimes(n=120, seed=3)
    groups = np.repeat(np.arange(12), 10)
    seq = quiet_fit(TME(**SEARCH), X, y, groups=groups)
    return X, y, groups, seq


@pytest.mark.parametrize("n_jobs", [2, np.int64(2), -1, -2])
def test_any_n_jobs_gives_the_sequential_choices_with_groups(grouped_search, n_jobs):
    X, y, groups, seq = grouped_search
    par = quiet_fit(TME(**SEARCH, n_jobs=n_jobs), X, y, groups=groups)
    assert rows_without_times(par) == rows_without_times(seq)
    assert np.array_equal(par.predict(X), seq.predict(X))
    assert par.init_used_ == seq.init_used_


def test_threading_backend_gives_the_sequential_choices(grouped_search):
    X, y, groups, seq = grouped_search
    with joblib.parallel_config(backend="threading"):
        par = quiet_fit(TME(**SEARCH, n_jobs=2), X, y, groups=groups)
    with workers(n_jobs=2), joblib.parallel_config(backend="threading"):
        ctx = quiet_fit(TME(**SEARCH), X, y, groups=groups)  # n_jobs from context
    for other in (par, ctx):
        assert rows_without_times(other) == rows_without_times(seq)
        assert np.array_equal(other.predict(X), seq.predict(X))


@pytest.mark.parametrize("n_jobs", [False, np.float64(2.0), np.bool_(True), np.int8(0)])
def test_more_bad_n_jobs_are_refused_before_any_work(n_jobs):
    X, y = two_regimes()
    with pytest.raises(ValueError, match="n_jobs must be None or a non-zero"):
        TME(n_jobs=n_jobs).fit(X, y)


def test_n_jobs_survives_clone_set_params_and_pickle(grouped_search):
    X, y, groups, _ = grouped_search
    est = TME(max_iter=5, n_init=2, random_state=0, n_jobs=np.int64(2))
    assert est.get_params()["n_jobs"] == 2
    copy = clone(est)
    assert copy.n_jobs == 2 and copy.get_params() == est.get_params()
    assert copy.set_params(n_jobs=-1).n_jobs == -1 and est.n_jobs == 2
    fitted = quiet_fit(est, X, y, groups=groups)
    back = pickle.loads(pickle.dumps(fitted))
    assert back.n_jobs == 2
    assert np.array_equal(back.predict(X), fitted.predict(X))
    assert back.selection_ == fitted.selection_


def test_nested_grid_search_gives_the_sequential_search():
    X, y = two_regimes(n=80, seed=1)
    grid = {"expert_alpha": [1e-2, 10.0]}

    def search(outer, inner):
        est = TME(expert_rank="auto", max_rank=2, max_iter=5, random_state=0)
        gs = GridSearchCV(est.set_params(n_jobs=inner), grid, cv=2, n_jobs=outer)
        return quiet_fit(gs, X, y)

    seq, nested = search(None, None), search(2, 2)
    assert nested.best_params_ == seq.best_params_
    assert np.array_equal(
        nested.cv_results_["mean_test_score"], seq.cv_results_["mean_test_score"]
    )
    assert np.array_equal(nested.predict(X), seq.predict(X))


def test_warnings_of_a_parallel_fit_reach_the_caller():
    X, y = two_regimes()
    caught = {}
    for n_jobs in (None, 2):
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            TME(n_init=2, max_iter=1, random_state=0, n_jobs=n_jobs).fit(X, y)
        # tme's and sklearn's warnings (joblib may add its own, e.g. about
        # its worker processes, which are not the fit's)
        caught[n_jobs] = [
            (x.category, x.filename) for x in w if issubclass(x.category, QUIET)
        ]
    assert caught[2] == caught[None], caught
    assert (ConvergenceWarning, __file__) in caught[2]


def test_a_collapsed_expert_is_reported_from_a_parallel_fit():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(90, 3))
    y = np.full(90, 3.0)  # one regime for two experts
    for n_jobs in (None, 2):
        with pytest.warns(tme.CollapsedExpertWarning):
            model = TME(n_init=2, max_iter=10, random_state=0, n_jobs=n_jobs).fit(X, y)
        assert np.abs(model.predict(X) - 3.0).max() <= 1e3 * EPS * 3.0


def test_a_failing_candidate_raises_intact_and_leaves_the_fit_as_it_was(
    monkeypatch,
):
    import tme.selection as selection

    X, y = two_regimes()
    model = quiet_fit(TME(max_iter=5, random_state=0), X, y)
    before = dict(vars(model))
    calls = []
    original = selection.fitted_start

    def flaky(*args, **kwargs):
        calls.append(None)
        if len(calls) == 2:
            raise FloatingPointError("candidate 2 blew up: ü\nsecond line")
        return original(*args, **kwargs)

    monkeypatch.setattr(selection, "fitted_start", flaky)
    model.set_params(n_init=3, expert_rank="auto", max_rank=2, n_jobs=2)
    with (
        joblib.parallel_config(backend="threading"),
        pytest.raises(FloatingPointError) as info,
    ):
        model.fit(X, y)
    assert str(info.value) == "candidate 2 blew up: ü\nsecond line"
    assert vars(model).keys() == before.keys()
    for key, value in before.items():
        if isinstance(value, np.ndarray):
            assert vars(model)[key] is value
    assert model.n_jobs == 2  # the parameters set stay set


# ------------------------------------------------------------- tme.parallel


def _fails_at_three(i):
    if i == 3:
        raise ValueError(f"task {i} failed: ünïcode\nsecond line")
    return 10 * i


@pytest.mark.parametrize("n_jobs", [None, 2])
def test_a_task_error_reaches_the_caller_with_its_type_and_message(n_jobs):
    tasks = [(i,) for i in range(6)]
    with pytest.raises(ValueError) as mapped:
        map_tasks(_fails_at_three, tasks, n_jobs)
    assert str(mapped.value) == "task 3 failed: ünïcode\nsecond line"
    seen = []
    with pytest.raises(ValueError) as iterated:
        for result in iter_tasks(_fails_at_three, tasks, n_jobs):
            seen.append(result)
    assert str(iterated.value) == "task 3 failed: ünïcode\nsecond line"
    # the results yielded before it are in order; with workers, joblib stops
    # the generator when the error arrives, possibly before the results of the
    # tasks before it have been yielded
    assert seen == [0, 10, 20][: len(seen)]
    if n_jobs is None:
        assert seen == [0, 10, 20]


def test_nested_workers_restore_the_outer_setting():
    assert batch_size(None) == 1
    with workers(n_jobs=2):
        assert batch_size(None) == 2
        with workers(n_jobs=1):
            assert batch_size(None) == 1
        with workers():  # nothing asked: the outer setting stands
            assert batch_size(None) == 2
        assert batch_size(None) == 2
        assert map_tasks(pow, [(2, 2), (3, 2)], None) == [4, 9]
    assert batch_size(None) == 1


@pytest.mark.parametrize("address", ["not a url", "tcp://", "foo://bar:1"])
def test_a_garbage_scheduler_fails_fast_naming_what_is_wrong(address):
    pytest.importorskip("distributed")
    with pytest.raises((ValueError, OSError)) as info, workers(scheduler=address):
        pass  # pragma: no cover - never entered
    text = str(info.value)
    assert "port" in text or "scheme" in text


def test_an_unparsable_scheduler_address_is_named_in_the_error(capsys):
    pytest.importorskip("distributed")
    assert main(["teleop", "--quick", "--scheduler", "inproc://x"]) == 2
    assert "inproc://x" in capsys.readouterr().err


def test_the_command_line_refuses_a_garbage_scheduler_before_any_work(tmp_path, capsys):
    pytest.importorskip("distributed")
    out = tmp_path / "run"
    argv = ["reproduce", "tmg", "--quick", "--scheduler", "not a url"]
    assert main([*argv, "--out", str(out)]) == 2
    assert "'not a url'" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("command", [["reproduce", "shapes"], ["reproduce", "tmg"]])
@pytest.mark.parametrize("jobs", ["0", "-2", "1.5", "2e0"])
def test_reproduce_refuses_jobs_that_are_no_count(capsys, command, jobs):
    assert main([*command, "--quick", "--jobs", jobs]) == 2
    assert "--jobs must be an integer >= 1" in capsys.readouterr().err


def test_a_failing_participant_reaches_the_caller_and_writes_nothing(
    monkeypatch, tmp_path
):
    import tme.experiments.tmg.study as study

    def failing(p, settings):
        raise RuntimeError(f"participant {p}: simulated failure ✗")

    monkeypatch.setattr(study, "_run_participant", failing)
    out = tmp_path / "run"
    argv = ["reproduce", "tmg", "--quick", "--participants", "2", "--jobs", "2"]
    with (
        joblib.parallel_config(backend="threading"),
        pytest.raises(RuntimeError, match=r"^participant \d: simulated failure ✗$"),
    ):
        main([*argv, "--quiet", "--out", str(out)])
    assert not out.exists()


def test_sweep_points_in_parallel_are_the_sequential_ones_in_order():
    from tme.experiments.shapes import ShapesSettings
    from tme.experiments.shapes.sweeps import run_sweeps

    settings = ShapesSettings(
        size=16,
        n_per_expert=30,
        sweep_n_per_expert=(20, 30),
        sweep_noise=(0.1,),
        sweep_seeds=(0, 1),
        max_iter=5,
    )
    runs = {}
    for n_jobs in (None, 2):
        messages = []
        result = run_sweeps(settings, messages.append, n_jobs=n_jobs)
        points = [
            (p.variable, p.value, p.seed, p.label, p.rmse_all) for p in result.points
        ]
        # the progress messages, without the seconds each fit took
        runs[n_jobs] = points, [m.rsplit(" (", 1)[0] for m in messages]
    assert runs[2] == runs[None]
    assert len(runs[None][0]) == len(runs[None][1]) > 0


# ---------------------------------------------------------- tme fit --groups-key


@pytest.fixture
def fit_files(tmp_path):
    X, y = two_regimes(n=80)
    groups = np.arange(80) // 10
    data = tmp_path / "data.npz"
    np.savez(
        data,
        X=X,
        y=y,
        rep=groups,
        short=groups[:10],
        names=np.array([f"rep{g}" for g in groups]),
    )
    np.save(tmp_path / "X.npy", X)
    np.save(tmp_path / "y.npy", y)
    out = tmp_path / "m.tme"
    argv = ["--rank", "auto", "--max-rank", "2", "--max-iter", "5", "--quiet"]
    return tmp_path, data, out, ["-o", str(out), *argv]


@pytest.mark.parametrize("jobs", ["0", "-1", "x"])
def test_fit_refuses_jobs_that_are_no_count(fit_files, capsys, jobs):
    _, data, out, argv = fit_files
    assert main(["fit", str(data), *argv, "--jobs", jobs]) == 2
    assert "--jobs must be an integer >= 1" in capsys.readouterr().err
    assert not out.exists()


def test_fit_refuses_groups_of_the_wrong_length_and_writes_nothing(fit_files, capsys):
    _, data, out, argv = fit_files
    assert main(["fit", str(data), *argv, "--groups-key", "short"]) == 2
    err = capsys.readouterr().err
    assert "(80,)" in err and "(10,)" in err
    assert not out.exists()


def test_fit_takes_string_groups_as_the_library_does(fit_files, capsys):
    _, data, out, argv = fit_files
    assert main(["fit", str(data), *argv, "--groups-key", "names"]) == 0, (
        capsys.readouterr().err
    )
    assert out.exists()


def test_groups_key_with_npy_data_says_it_needs_an_npz(fit_files, capsys):
    tmp_path, _, out, argv = fit_files
    x, y = str(tmp_path / "X.npy"), str(tmp_path / "y.npy")
    assert main(["fit", x, "--targets", y, *argv, "--groups-key", "rep"]) == 2
    err = capsys.readouterr().err
    assert "--groups-key" in err or ".npz" in err
    assert not out.exists()


# ------------------------------------------------------ labels, ranks chosen


def test_labels_refit_is_the_labels_fit_at_the_chosen_ranks():
    X, y = two_regimes(n=120, seed=5)
    labels = (X[:, 0, 0] > 0).astype(int)
    groups = np.arange(120) // 12
    chosen = quiet_fit(
        TME(expert_rank="auto", max_rank=2, max_iter=10, random_state=0),
        X,
        y,
        init_labels=labels,
        groups=groups,
    )
    assert chosen.init_used_.startswith("labels")
    direct = quiet_fit(
        TME(
            expert_rank=list(chosen.expert_rank_),
            gate_rank=chosen.gate_rank_,
            max_iter=10,
            random_state=1,
        ),
        X,
        y,
        init_labels=labels,
    )
    assert np.array_equal(chosen.predict(X), direct.predict(X))
    assert np.array_equal(chosen.log_likelihood_, direct.log_likelihood_)


# ------------------------------------------------- the order-1 fast M-step


def _expert_gradient(Xc, Y, h, cov, alpha, W, b):
    """Gradient of -1/2 sum_n h_n r^T S r - alpha/2 sum_j S_jj ||w_j||^2 in
    (W, b), and the scale of its terms (for a rounding bound)."""
    S = np.linalg.inv(cov)
    R = Y - Xc @ W.T - b
    gW = S @ (R * h[:, None]).T @ Xc - alpha * np.diag(S)[:, None] * W
    gb = S @ (R * h[:, None]).sum(axis=0)
    terms = np.abs(S) @ (np.abs(Y) * h[:, None]).T @ np.abs(Xc)
    return max(np.abs(gW).max(), np.abs(gb).max()), terms.max()


@pytest.mark.parametrize(
    ("n", "p", "j", "alpha"),
    [
        (40, 3, 7, 0.5),  # more outputs than features
        (6, 40, 3, 0.0),  # dual form without a penalty: a minimum-norm solution
        (6, 40, 1, 2.0),
        (50, 4, 1, 0.0),
    ],
)
def test_vector_expert_solve_is_stationary_in_corner_shapes(n, p, j, alpha):
    rng = np.random.default_rng(n + p + j)
    Xc = rng.normal(size=(n, p))
    Xc -= Xc.mean(axis=0)
    Y = 3.0 * rng.normal(size=(n, j))
    h = rng.uniform(0.05, 1.0, size=n)
    a = rng.normal(size=(j, j))
    cov = a @ a.T + 0.1 * np.eye(j)
    W, b = vector_steps.expert_weights(Xc.copy(), Y, h, cov, alpha)
    grad, scale = _expert_gradient(Xc, Y, h, cov, alpha, W, b)
    # rounding of sums of n terms, times the condition of the output rotation
    kappa = np.linalg.cond(cov)
    assert grad <= 100 * n * EPS * kappa * scale


@pytest.mark.parametrize(("n", "p"), [(30, 4), (5, 30)])
def test_vector_expert_solve_of_an_expert_without_responsibility_is_zero(n, p):
    rng = np.random.default_rng(0)
    W, b = vector_steps.expert_weights(
        rng.normal(size=(n, p)), rng.normal(size=(n, 2)), np.zeros(n), np.eye(2), 1.0
    )
    assert np.array_equal(W, np.zeros((2, p))) and np.array_equal(b, np.zeros(2))


@pytest.mark.parametrize(("n", "p"), [(80, 5), (30, 60)])  # primal, dual
@pytest.mark.parametrize("alpha", [1e-2, 3.0])
def test_one_vector_expert_with_one_output_is_ridge_regression(n, p, alpha):
    rng = np.random.default_rng(p)
    X = rng.normal(size=(n, p))
    y = X @ rng.normal(size=p) + 0.1 * rng.normal(size=n) + 2.0
    model = TME(n_experts=1, expert_alpha=alpha, max_iter=20, random_state=0)
    got = quiet_fit(model, X, y).predict(X)
    want = Ridge(alpha=alpha).fit(X, y).predict(X)
    # two direct solves of one well-posed ridge: they agree to the rounding of
    # the normal equations, eps times their condition, in units of |y|
    gram = X.T @ X if p <= n else X @ X.T
    kappa = np.linalg.cond(gram + alpha * np.eye(len(gram)))
    assert np.abs(got - want).max() <= 100 * EPS * kappa * np.abs(y).max()


def test_vector_path_reaches_at_least_the_tensor_path_of_the_same_model():
    """One expert, three coupled outputs: at order 1 a rank-1 expert on (P,) and
    on (P, 1) is the same model with the same penalty; the exact M-step of the
    vector path must end at least as high as the ALS of the tensor path."""
    rng = np.random.default_rng(3)
    n, p, j = 150, 4, 3
    X = rng.normal(size=(n, p))
    noise = rng.normal(size=(n, j)) @ rng.normal(size=(j, j))
    Y = X @ rng.normal(size=(p, j)) + noise
    kw = dict(n_experts=1, expert_alpha=2.0, max_iter=60, tol=1e-10, random_state=0)
    vec = quiet_fit(TME(**kw), X, Y)
    ten = quiet_fit(TME(**kw), X.reshape(n, p, 1), Y)
    top = abs(vec.log_likelihood_[-1])
    assert vec.log_likelihood_[-1] >= ten.log_likelihood_[-1] - 1e-8 * top


@pytest.mark.parametrize(
    ("n", "p", "j"), [(200, 4, 1), (200, 3, 6), (30, 60, 2), (40, 2, 5)]
)
@pytest.mark.parametrize("k", [1, 2, 3])
@pytest.mark.parametrize("tol", [1e-5, 0.0])
def test_vector_mixture_log_likelihood_never_falls(n, p, j, k, tol):
    X, Y = vector_regimes(n, p, j, seed=k)
    model = quiet_fit(TME(n_experts=k, max_iter=15, tol=tol, random_state=0), X, Y)
    ll = model.log_likelihood_
    assert len(ll) == model.n_iter_ + 1 and np.all(np.isfinite(ll))
    # F sums n per-sample log-densities, each holding J / 2 log(2 pi) and a
    # log-determinant, so terms of magnitude about J each cancel into F: its
    # rounding is n eps times (|F| + n J)
    assert np.diff(ll).min() >= -n * EPS * (np.abs(ll).max() + n * j)
    if tol == 0.0 and model.converged_:
        # converged with tol = 0: the last iteration did not raise F, or ten
        # iterations together did not
        assert ll[-1] - ll[-2] <= 0.0 or ll[-1] - ll[-11] <= 0.0


def test_vector_mixture_with_max_iter_one_runs_one_iteration():
    X, Y = vector_regimes(100, 3, 2)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        model = TME(max_iter=1, random_state=0).fit(X, Y)
    assert model.n_iter_ == 1 and len(model.log_likelihood_) == 2
    warned = any(issubclass(x.category, ConvergenceWarning) for x in w)
    assert warned != model.converged_


@pytest.mark.parametrize("value", [3.0, -1e10, 0.0])
def test_vector_mixture_of_constant_outputs_predicts_the_constant(value):
    rng = np.random.default_rng(0)
    X = rng.normal(size=(120, 3))
    Y = np.full((120, 2), value)
    model = quiet_fit(TME(max_iter=10, random_state=0), X, Y)
    assert np.all(np.isfinite(model.covariances_))
    # the expert means are the constant up to the rounding of a weighted mean
    assert np.abs(model.predict(X) - value).max() <= 1e3 * EPS * max(abs(value), 1)


@pytest.fixture(scope="module")
def unit_vector_fit():
    X, Y = vector_regimes(150, 3, 2)
    return X, Y, quiet_fit(TME(max_iter=20, random_state=0), X, Y)


@pytest.mark.parametrize("exponent", [-300, -10, 10, 300, 500])
def test_vector_mixture_is_equivariant_in_the_scale_of_y(unit_vector_fit, exponent):
    """The model is invariant to the units of y (the penalties weigh the expert
    weights by the precisions, the floor is relative to var(y)); a power of two
    is exact, so the fit is the same up to rounding."""
    X, Y, unit = unit_vector_fit
    scale = 2.0**exponent
    scaled = quiet_fit(TME(max_iter=20, random_state=0), X, Y * scale)
    assert scaled.n_iter_ == unit.n_iter_
    err = np.abs(scaled.predict(X) / scale - unit.predict(X)).max()
    assert err <= 1e-9 * np.abs(Y).max()


@pytest.mark.xfail(
    strict=True,
    reason="y of magnitude 2**-600 (about 1e-181): the squares underflow, an "
    "expert collapses (CollapsedExpertWarning) and the predictions differ from "
    "the fit of y by 2x its scale, though the model is invariant to the units of "
    "y; validation.scale_exponent scales large data down but never small data "
    "up (its docstring's reason, the penalties, concerns X, not y)",
)
def test_tiny_outputs_are_fitted_as_their_scaled_up_copy(unit_vector_fit):
    X, Y, unit = unit_vector_fit
    scale = 2.0**-600
    with warnings.catch_warnings():
        warnings.simplefilter("error", tme.CollapsedExpertWarning)
        warnings.simplefilter("ignore", ConvergenceWarning)
        scaled = TME(max_iter=20, random_state=0).fit(X, Y * scale)
    err = np.abs(scaled.predict(X) / scale - unit.predict(X)).max()
    assert err <= 1e-9 * np.abs(Y).max()


@pytest.mark.parametrize("seed", [0, 1])
def test_one_linear_regime_of_vectors_is_one_expert(seed):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(200, 4))
    y = X @ rng.normal(size=4) + 0.1 * rng.normal(size=200)
    model = quiet_fit(
        TME(n_experts="auto", max_experts=4, max_iter=15, random_state=seed), X, y
    )
    assert model.n_experts_ == 1
    # the rows of the number search: one chosen (the best start of each number
    # tried with several starts, the split one among them, is marked as well)
    numbers = [r for r in model.selection_ if r["step"] == "experts"]
    assert [r["n_experts"] for r in numbers if r["chosen"]] == [1]


# ------------------------------------------------------------ the stall rule


def test_tol_zero_stops_on_a_flat_run_and_never_on_a_rise():
    flat = [-50.0] * 12
    assert em.stopping_rule(flat, 0.0) == "converged"
    rising = [-1000.0 + 1e-9 * i for i in range(40)]
    assert all(em.stopping_rule(rising[: i + 1], 0.0) == "" for i in range(40))
    falling = [-50.0, -50.0 - 1e-12]
    assert em.stopping_rule(falling, 0.0) == "converged"


def test_stall_needs_a_full_window_and_a_zero_value_is_handled():
    w = em.STALL_WINDOW
    creep = [-1000.0 + 0.05 * i for i in range(w + 1)]  # 5e-5 relative a step
    assert em.stopping_rule(creep[:w], 1e-5) == ""  # window not yet full
    assert em.stopping_rule(creep, 1e-5) == "stalled"
    assert em.stopping_rule(creep, 1e-6) == ""  # 50 tol a step: a rise
    # F crossing zero: |F| = 0 makes both bounds 0, the rule stops only on no rise
    assert em.stopping_rule([-1.0, 0.0], 1e-5) == ""
    assert em.stopping_rule([0.0, 0.0], 1e-5) == "converged"


def test_run_em_says_which_rule_stopped_it():
    X, Y = vector_regimes(120, 3, 2, seed=4)
    for tol in (1e-2, 1e-5, 0.0):
        model = quiet_fit(TME(max_iter=20, tol=tol, random_state=0), X, Y)
        ll = list(model.log_likelihood_)
        if model.converged_:
            assert em.stopping_rule(ll, tol) in ("converged", "stalled")
            # and no earlier prefix would have stopped it
            assert all(em.stopping_rule(ll[:i], tol) == "" for i in range(2, len(ll)))
        else:
            assert len(ll) == 21
