"""Recalibration measured on re-donned sessions (tme.experiments.tmg.adaptation)."""

from __future__ import annotations

import numpy as np
import pytest
from tme.datasets.tmg import CALIBRATION_PROTOCOL
from tme.experiments.tmg import TmgSettings, run_tmg
from tme.experiments.tmg.adaptation import adaptation_table, run_adaptation

SETTINGS = TmgSettings(
    n_participants=2, rate_hz=5.0, rr_alphas=(1.0,), tme_ranks=((1, 1),)
)


@pytest.fixture(scope="module")
def rows():
    return run_adaptation(SETTINGS)


def test_same_session_is_the_papers_split(rows):
    # The same training samples, centring and scale as tme reproduce tmg.
    paper = run_tmg(TmgSettings(**{**SETTINGS.__dict__, "methods": ("RR", "TME")}))
    for method in ("RR", "TME"):
        mine = [r["same_session"] for r in rows if r["method"] == method]
        np.testing.assert_allclose(mine, paper.rmse(method), rtol=1e-9)


def test_rows_and_table(rows):
    assert [(r["participant"], r["method"]) for r in rows] == [
        (0, "RR"),
        (0, "TME"),
        (1, "RR"),
        (1, "TME"),
    ]
    for r in rows:
        assert all(
            np.isfinite(r[k]) and r[k] > 0
            for k in ("same_session", "redonned", "recalibrated")
        )
        n_cal = round(CALIBRATION_PROTOCOL.duration_s * SETTINGS.rate_hz)
        assert r["found"]["n_samples"] == n_cal
    table = adaptation_table(rows)
    assert table.count("\n") == 3 and "| RR |" in table and "| TME |" in table


def test_unknown_method_is_refused():
    with pytest.raises(ValueError, match="methods must be among"):
        run_adaptation(SETTINGS, methods=("GP",))
