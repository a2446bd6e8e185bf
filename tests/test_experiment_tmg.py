"""Tests of the tactile-myography comparison (tme.experiments.tmg)."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from tme.datasets.tmg import (
    CALIBRATED,
    MECHANISM_GROUPS,
    SIMULATORS,
    TMGParameters,
    simulate_participant,
)
from tme.experiments import tmg

METHODS = ("RR", "GP", "TRR", "TME")
RR_ALPHAS = (1e-1, 10.0)
TRR_RANKS = (1, 2)
TME_RANKS = ((1, 1), (2, 2))


@pytest.fixture(scope="module")
def result() -> tmg.TmgResult:
    """A tiny run: 2 participants at 5 Hz, GP on 150 samples."""
    settings = tmg.TmgSettings(
        n_participants=2,
        methods=METHODS,
        rate_hz=5.0,
        cv_folds=3,
        trr_ranks=TRR_RANKS,
        tme_ranks=TME_RANKS,
        seed=0,
        rr_alphas=RR_ALPHAS,
        max_train_gp=150,
        n_timing=50,
    )
    return tmg.run_tmg(settings)


def _table_body(table: str) -> list[list[str]]:
    lines = table.splitlines()
    assert lines[1].startswith("| ---")
    return [[c.strip() for c in line.strip("|").split("|")] for line in lines[2:]]


def test_tables_have_one_row_per_method(result: tmg.TmgResult) -> None:
    for table in (tmg.table_rmse(result), tmg.table_times(result)):
        body = _table_body(table)
        assert [row[0] for row in body] == list(METHODS)
    assert len(result.fits) == 2 * len(METHODS)


def test_rmse_plausible_and_wins_sum(result: tmg.TmgResult) -> None:
    for f in result.fits:
        assert math.isfinite(f.rmse) and 0 < f.rmse < 1, (f.method, f.rmse)
    wins = result.wins()
    assert sum(wins.values()) == result.settings.n_participants == 2
    body = _table_body(tmg.table_rmse(result))
    assert sum(int(row[2]) for row in body) == 2
    # The mean in Table I is the mean of the per-participant RMSE.
    for row in body:
        mean = float(row[1].split("+-")[0])
        assert mean == pytest.approx(result.rmse(row[0]).mean(), abs=1e-4)


def _linear_residual(parameters: TMGParameters) -> float:
    """RMSE of the best affine map from noise-free frames back to the activations,
    over random mixtures of the six movements (more mixtures than taxels)."""
    from tme.datasets.tmg import MOVEMENTS, N_TAXELS, Anatomy

    anatomy = Anatomy.draw(0, random_state=0, parameters=parameters)
    act = np.random.default_rng(1).uniform(0, 1, (3 * N_TAXELS, len(MOVEMENTS)))
    frames = anatomy.frames(act).reshape(len(act), -1)
    design = np.column_stack([frames, np.ones(len(act))])
    coef, *_ = np.linalg.lstsq(design, act, rcond=None)
    return float(np.sqrt(np.mean((design @ coef - act) ** 2)))


def test_simulator_is_not_linear_in_the_activation() -> None:
    # What the comparison rests on, as a property of the simulator and not an
    # ordering of methods: with saturation no affine map of the frames recovers
    # the activation; without it (and no mechanism on) one does, up to the
    # 12-bit rounding (half a count against patterns of about 1200 counts).
    assert _linear_residual(TMGParameters()) > 0.05
    assert _linear_residual(TMGParameters(saturation=0.0)) < 0.01


def test_hyperparameters_from_grids(result: tmg.TmgResult) -> None:
    for f in result.fits:
        hp = f.hyperparameters
        if f.method == "RR":
            assert hp["alpha"] in RR_ALPHAS
        elif f.method == "TRR":
            assert hp["rank"] in TRR_RANKS
        elif f.method == "TME":
            assert (hp["gate_rank"], hp["expert_rank"]) in TME_RANKS
        else:
            assert "RBF" in hp["kernel"]
            assert f.n_train_used <= 150 < f.n_train
        if f.method != "GP":
            assert f.cv.startswith("GroupKFold(3) by repetition")
            assert f.n_train_used == f.n_train


def test_times_and_predictor_flag(result: tmg.TmgResult) -> None:
    for f in result.fits:
        assert f.train_time > 0 and f.test_time_ms > 0
        assert f.timed_with_predictor == (f.method in ("TRR", "TME"))


def test_csv_round_trip(result: tmg.TmgResult, tmp_path: Path) -> None:
    path = tmg.write_csv(result, tmp_path / "tmg.csv")
    rows = tmg.read_csv(path)
    assert rows == tmg.table_rows(result)
    assert json.loads(rows[0]["hyperparameters"]) == result.fits[0].hyperparameters


def test_groups_follow_repetitions() -> None:
    stamps = np.array([0.0, 19.9, 20.0, 119.9, 120.0, 359.0])
    assert tmg.cv_groups(stamps, 3).tolist() == [0, 0, 0, 0, 1, 2]
    assert tmg.cv_groups(stamps, 5).tolist() == [0, 0, 1, 5, 6, 17]


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="methods"):
        tmg.TmgSettings(n_participants=1, methods=("SVM",))
    with pytest.raises(ValueError, match="empty"):
        tmg.TmgSettings(n_participants=1, methods=("TRR",), trr_ranks=())


def test_figure_written(result: tmg.TmgResult, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    path = tmg.plot_predictions(result, tmp_path / "fig6.png")
    assert path.stat().st_size > 10_000
    with pytest.raises(ValueError, match="none of"):
        tmg.plot_predictions(result, tmp_path / "x.png", methods=("ME",))


def test_parameters_option_parses_and_validates(capsys) -> None:
    p = tmg.parameters_from_json('{"noise_counts": 32, "session_shift": 1}')
    assert (p.noise_counts, p.session_shift) == (32.0, 1.0)
    assert p.supination_taxels == CALIBRATED.supination_taxels  # the rest kept
    for text, message in [
        ('{"noise": 3}', "unknown simulator parameters \\['noise'\\]"),
        ("[1, 2]", "expected a JSON object"),
        ("{noise}", "not JSON"),
        ('{"lag_s": "1"}', "every value must be a number"),
        ('{"lag_s": -1}', "lag_s must be finite and >= 0"),
    ]:
        with pytest.raises(ValueError, match=message):
            tmg.parameters_from_json(text)
    # ... and the command line says so in one line, before any work.
    from tme.cli import main

    assert main(["reproduce", "tmg", "--parameters", '{"noise": 3}']) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith(
        "tme reproduce tmg: error: argument --parameters: unknown simulator "
        "parameters ['noise']"
    )


def test_run_uses_the_given_simulator_parameters() -> None:
    def rr(parameters: TMGParameters | None) -> tmg.TmgResult:
        settings = tmg.TmgSettings(
            n_participants=1,
            methods=("RR",),
            rate_hz=5.0,
            rr_alphas=(1.0,),
            n_timing=5,
            seed=0,
            parameters=parameters,
        )
        return tmg.run_tmg(settings)

    default = rr(None)
    noisy = rr(replace(CALIBRATED, noise_counts=200.0))
    assert default.settings.parameters == CALIBRATED  # the studies' default
    assert "Simulator: the calibrated parameter set." in tmg.describe(default)
    assert 'calibrated parameter set, changed: {"noise_counts": 200.0}' in (
        tmg.describe(noisy)
    )
    assert noisy.rmse("RR")[0] > default.rmse("RR")[0]
    original = tmg.describe(rr(TMGParameters()))
    assert "Simulator: the original parameter set." in original


def test_calibrated_set_is_the_third_search_best() -> None:
    # Written out in the package; made by the search file's knobs.
    from tme.experiments.tmg.calibration import build_parameters

    root = Path(__file__).resolve().parents[1]
    search = json.loads((root / "docs/calibration/search-3.json").read_text())
    assert build_parameters(search["best"]) == CALIBRATED
    assert all(CALIBRATED.uses(group) for group in MECHANISM_GROUPS)
    assert not any(TMGParameters().uses(group) for group in MECHANISM_GROUPS)
    assert tmg.TmgSettings().parameters == CALIBRATED
    assert tmg.TmgSettings(parameters=None).parameters == CALIBRATED


def test_simulator_option_names_the_sets(capsys) -> None:
    from tme.cli import experiments as cli_experiments

    assert cli_experiments._SIMULATORS == tuple(SIMULATORS)
    p = tmg.simulator_parameters("original", {"noise_counts": 32.0})
    assert p == replace(TMGParameters(), noise_counts=32.0)
    with pytest.raises(ValueError, match="simulator must be one of"):
        tmg.simulator_parameters("closest")
    for changes in ({"noise": 1.0}, {"lag_s": "1"}):  # said, not a TypeError
        with pytest.raises(ValueError, match=r"unknown simulator|must be a number"):
            tmg.simulator_parameters("original", changes)  # type: ignore[arg-type]
    # a change that the chosen set refuses (valid in the original set): one line,
    # exit 2, before any work, and before a cluster is reached
    from tme.cli import main

    for command in (["reproduce", "tmg"], ["teleop"]):
        argv = [*command, "--scheduler", "tcp://127.0.0.1:9"]
        argv += ["--parameters", '{"dead_taxels": 0.999}']
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1
        assert err.startswith(
            f"tme {' '.join(command)}: error: argument --parameters: in the "
            "calibrated set, dead_taxels + stuck_taxels must be <= 1"
        )
    tmg.simulator_parameters("original", {"dead_taxels": 0.999})


def test_activation_floor_is_the_recording_s_own_activation() -> None:
    # With the effort mechanisms the activation is not the cue's lagged response:
    # the floor is scored on the activation the frames were made from.
    rec = simulate_participant(0, rate_hz=10.0, random_state=0, parameters=CALIBRATED)
    assert rec.activation is not None and CALIBRATED.uses("effort")
    test = rec.phase == "transition"
    own = tmg.activation_rmse(rec)
    from tme.datasets.tmg import lowpass

    expected = math.sqrt(
        np.mean((lowpass(rec.activation, 10.0)[test] - rec.stimulus[test]) ** 2)
    )
    assert own == pytest.approx(expected, rel=1e-12)
    lagged = tmg.activation_rmse(replace(rec, activation=None), CALIBRATED)
    assert abs(own - lagged) > 1e-3  # the gains and onsets per cycle count
    plain = simulate_participant(0, rate_hz=10.0, random_state=0)
    assert tmg.activation_rmse(plain) == pytest.approx(
        tmg.activation_rmse(replace(plain, activation=None)), rel=1e-12
    )


def test_activation_rmse_is_the_lag_of_participant_and_filter(
    result: tmg.TmgResult,
) -> None:
    rec = simulate_participant(0, rate_hz=20.0, random_state=0)
    default = tmg.activation_rmse(rec)
    prompt = TMGParameters(lag_s=0.0, response_tau_s=0.0)
    rec0 = simulate_participant(0, rate_hz=20.0, random_state=0, parameters=prompt)
    no_lag = tmg.activation_rmse(rec0, prompt)
    # Only the 1 Hz filter remains: smaller, but not zero.
    assert 0.0 < no_lag < default < 0.25
    assert len(result.activation_rmse) == result.settings.n_participants
    assert "Reference: the participants' own activation" in tmg.describe(result)
    # The decoders cannot beat the activation by much: they see only its frames.
    assert result.rmse("TME").mean() > 0.9 * np.mean(result.activation_rmse)


def test_a_spread_that_overflows_is_said_in_one_line() -> None:
    import warnings

    wide = replace(CALIBRATED, participant_spread=1e6)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow warning before the error
        with pytest.raises(ValueError, match="drew a participant factor of"):
            wide.for_participant(np.random.default_rng(0))


def test_adaptation_takes_knobs_or_a_simulator_not_both(capsys) -> None:
    from tme.experiments.tmg import adaptation

    with pytest.raises(SystemExit) as exc:
        adaptation.main(["--knobs", "x.json", "--simulator", "original"])
    assert exc.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err
