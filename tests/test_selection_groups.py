"""Held-out choices by whole groups (``fit(..., groups=...)``): the split holds
out whole groups, enough of them, and the estimator checks what it is given."""

import warnings

import numpy as np
import pytest
import tme
from sklearn.exceptions import ConvergenceWarning
from tme.selection import held_out_split

TME = tme.TensorMixtureOfExperts
QUIET = (ConvergenceWarning, tme.CollapsedExpertWarning)


def two_regimes(n=120, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, 3, 3))
    y = np.where(X[:, 0, 0] > 0, X[:, 1, 1], -X[:, 2, 0])
    return X, y


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("fraction", [0.05, 0.2, 0.5])
def test_split_holds_out_whole_groups_near_the_fraction(seed, fraction):
    rng = np.random.default_rng(seed)
    sizes = rng.integers(3, 30, size=7)
    groups = np.repeat(rng.permutation(7), sizes)
    fit, held = held_out_split(
        len(groups), fraction, groups, np.random.RandomState(seed), 2, "x"
    )
    assert np.array_equal(np.sort(np.concatenate([fit, held])), np.arange(len(groups)))
    held_groups = set(groups[held].tolist())
    assert not held_groups & set(groups[fit].tolist())  # no group is cut
    # as near the fraction as whole groups allow: within one group's size of it
    target = max(round(fraction * len(groups)), 2)
    assert len(held) >= 2
    assert abs(len(held) - target) < sizes.max()


def test_split_without_groups_holds_out_the_fraction():
    fit, held = held_out_split(50, 0.2, None, np.random.RandomState(0), 2, "x")
    assert len(held) == 10 and len(fit) == 40
    assert not set(fit.tolist()) & set(held.tolist())


def test_one_group_cannot_be_held_out():
    X, y = two_regimes()
    with pytest.raises(ValueError, match="at least 2 groups"):
        TME(expert_rank="auto", max_rank=2).fit(X, y, groups=np.zeros(len(y)))


def test_holding_out_every_group_is_refused():
    X, y = two_regimes()
    groups = np.repeat([0, 1], len(y) // 2)
    with pytest.raises(ValueError, match=r"0 fitted"):
        TME(expert_rank="auto", validation_fraction=0.9).fit(X, y, groups=groups)


@pytest.mark.parametrize(
    ("groups", "message"),
    [
        (np.zeros(5), r"shape \(120,\)"),
        (np.full(120, np.nan), "finite"),
        (np.zeros((120, 2)), r"shape \(120,\)"),
    ],
)
def test_bad_groups_say_what_was_expected(groups, message):
    X, y = two_regimes()
    with pytest.raises(ValueError, match=message):
        TME(expert_rank="auto").fit(X, y, groups=groups)


def test_groups_are_unused_when_nothing_is_chosen():
    X, y = two_regimes()
    labels = (X[:, 0, 0] > 0).astype(int)
    groups = np.arange(len(y)) // 10
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QUIET)
        a = TME(random_state=0, max_iter=10).fit(X, y, init_labels=labels)
        b = TME(random_state=0, max_iter=10).fit(
            X, y, init_labels=labels, groups=groups
        )
    assert np.array_equal(a.predict(X), b.predict(X))
    assert a.selection_ == b.selection_ == []


def test_string_groups_choose_as_their_indices_do():
    X, y = two_regimes()
    labels = (X[:, 0, 0] > 0).astype(int)
    index = np.arange(len(y)) // 30
    names = np.array(["rep-a", "rep-b", "rep-c", "rep-d"])[index]
    fits = []
    for groups in (index, names):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", QUIET)
            fits.append(
                TME(expert_rank="auto", max_rank=2, max_iter=10, random_state=0).fit(
                    X, y, init_labels=labels, groups=groups
                )
            )
    assert fits[0].expert_rank_ == fits[1].expert_rank_
    assert np.array_equal(fits[0].predict(X), fits[1].predict(X))
    assert len(fits[0].selection_) > 1


# ------------------------------------------------------------------ n_jobs


SEARCH = dict(
    n_experts="auto",
    max_experts=3,
    expert_rank="auto",
    max_rank=2,
    n_init=2,
    max_iter=15,
    random_state=0,
)


def rows_without_times(model):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in model.selection_]


def fitted(n_jobs, X, y):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", QUIET)
        return TME(**SEARCH, n_jobs=n_jobs).fit(X, y)


def test_parallel_choices_are_the_sequential_ones():
    X, y = two_regimes(n=160)
    seq, par = fitted(None, X, y), fitted(2, X, y)
    assert rows_without_times(seq) == rows_without_times(par)
    assert (seq.n_experts_, seq.expert_rank_) == (par.n_experts_, par.expert_rank_)
    assert np.array_equal(seq.predict(X), par.predict(X))


@pytest.mark.parametrize("n_jobs", [0, 1.5, "2", True])
def test_bad_n_jobs_say_what_was_expected(n_jobs):
    X, y = two_regimes()
    with pytest.raises(ValueError, match="n_jobs must be None or a non-zero"):
        TME(n_jobs=n_jobs).fit(X, y)


def test_a_dask_cluster_gives_the_sequential_choices():
    distributed = pytest.importorskip("distributed")
    import joblib

    X, y = two_regimes(n=160)
    seq = fitted(None, X, y)
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
        joblib.parallel_config(backend="dask"),
        distributed.get_task_stream(client) as stream,
    ):
        on_cluster = fitted(None, X, y)
    assert len(stream.data) > 0  # the candidates did run on the workers
    assert rows_without_times(seq) == rows_without_times(on_cluster)
    assert np.array_equal(seq.predict(X), on_cluster.predict(X))


# ------------------------------------------------------------ command line


def test_fit_command_holds_out_whole_groups(tmp_path, capsys):
    from tme.cli import main

    X, y = two_regimes()
    data = tmp_path / "data.npz"
    np.savez(data, X=X, y=y, rep=np.arange(len(y)) // 40)
    out = tmp_path / "m.tme"
    argv = ["fit", str(data), "-o", str(out), "--rank", "auto", "--max-rank", "2"]
    status = main([*argv, "--groups-key", "rep", "--jobs", "2", "--max-iter", "10"])
    assert status == 0, capsys.readouterr().err
    assert "expert 0 rank" in capsys.readouterr().out
    assert tme.load(out).n_experts_ == 2
    assert main([*argv, "--groups-key", "no-such-key"]) == 2
    assert "no-such-key" in capsys.readouterr().err
    status = main(
        ["fit", str(data), "-o", str(out), "--model", "trr", "--groups-key", "rep"]
    )
    assert status == 2
    assert (
        "--groups-key gives the held-out groups of --model tme"
        in capsys.readouterr().err
    )
