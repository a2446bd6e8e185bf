"""The loops of independent fits through joblib (tme.parallel): the experiments give
the same results with one job and with two, and the command line's --jobs and
--scheduler options say what is wrong with what they are given."""

import sys

import numpy as np
import pytest
from tme.cli import main
from tme.experiments import teleop, tmg
from tme.parallel import iter_tasks, map_tasks, workers


def _square_and_seed(i, seed):
    return i * i, int(np.random.default_rng(seed).integers(1000))


@pytest.mark.parametrize("n_jobs", [None, 1, 2])
def test_map_and_iter_keep_the_order_of_the_tasks(n_jobs):
    tasks = [(i, 100 + i) for i in range(7)]
    expected = [_square_and_seed(*t) for t in tasks]
    assert map_tasks(_square_and_seed, tasks, n_jobs) == expected
    assert list(iter_tasks(_square_and_seed, tasks, n_jobs)) == expected


def test_tmg_participants_in_parallel_give_the_sequential_results():
    settings = tmg.TmgSettings(
        n_participants=2,
        methods=("RR", "TRR"),
        rate_hz=5.0,
        rr_alphas=(0.1, 10.0),
        trr_ranks=(1, 2),
        n_timing=5,
    )
    seq = tmg.run_tmg(settings)
    par = tmg.run_tmg(settings, n_jobs=2)
    key = [(f.participant, f.method, f.rmse, f.hyperparameters) for f in seq.fits]
    assert key == [
        (f.participant, f.method, f.rmse, f.hyperparameters) for f in par.fits
    ]
    assert seq.activation_rmse == par.activation_rmse
    # the fits are the same; a prediction may differ in its last bits, as a
    # worker's BLAS (limited to one thread by joblib) sums a product of length
    # P = 320 in another order than the parent's: bounded by P eps times the
    # largest term, here below P eps times the largest prediction's scale
    p = 8 * 40
    for m in settings.methods:
        a = seq.first_participant["predictions"][m]
        b = par.first_participant["predictions"][m]
        bound = p * np.finfo(np.float64).eps * np.abs(a).max()
        assert np.abs(a - b).max() <= bound


def test_teleop_participants_in_parallel_give_the_sequential_results():
    settings = teleop.TeleopSettings(
        n_participants=2,
        methods=("RR",),
        task_s=20.0,
        max_train=400,
        rr_alphas=(1.0,),
    )
    with workers(n_jobs=2):  # the command line's --jobs 2
        par = teleop.run_teleop(settings)
    seq = teleop.run_teleop(settings)

    def outcome(result):
        return [(t.participant, t.method, t.success, t.steps) for t in result.trials]

    assert outcome(seq) == outcome(par)
    assert [r["offline_rmse"] for r in seq.training] == [
        r["offline_rmse"] for r in par.training
    ]


def test_a_scheduler_that_does_not_answer_is_an_error_before_any_work(capsys, tmp_path):
    pytest.importorskip("distributed")
    out = tmp_path / "run"
    status = main(
        ["teleop", "--quick", "--scheduler", "tcp://127.0.0.1:9", "--out", str(out)]
    )
    assert status == 2
    assert (
        "no Dask scheduler answered at 'tcp://127.0.0.1:9'" in capsys.readouterr().err
    )
    assert not out.exists()


def test_a_scheduler_without_distributed_says_what_to_install(
    capsys, monkeypatch, tmp_path
):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import fails
    status = main(["teleop", "--quick", "--scheduler", "tcp://127.0.0.1:9"])
    assert status == 2
    assert "pip install 'tme[distributed]'" in capsys.readouterr().err


@pytest.mark.parametrize("jobs", ["0", "-1", "two"])
def test_jobs_must_be_a_positive_integer(capsys, jobs):
    assert main(["teleop", "--quick", "--jobs", jobs]) == 2
    assert "--jobs must be an integer >= 1" in capsys.readouterr().err


def test_shapes_fits_in_parallel_give_the_sequential_results():
    from tme.experiments.shapes import ShapesSettings, run_shapes

    settings = ShapesSettings(
        size=16,
        n_per_expert=40,
        ranks=(1, 2),
        protocols=("true-assignments", "trr-start"),
        max_iter=5,
    )
    seq, par = run_shapes(settings), run_shapes(settings, n_jobs=2)
    assert [(f.protocol, f.label, f.rmse_all) for f in seq.fits] == [
        (f.protocol, f.label, f.rmse_all) for f in par.fits
    ]
