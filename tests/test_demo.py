"""`tme demo` runs end to end on a small setting and reports what it did."""

import io

import numpy as np
import pytest
import tme
from tme.cli import main
from tme.demo import run_demo


def test_demo_end_to_end(tmp_path):
    report = io.StringIO()
    result = run_demo(tmp_path / "out", n_participants=1, seed=1, stream=report)
    text = report.getvalue()
    assert "participant 0: test RMSE" in text and "per-sample latency p50" in text
    assert str((tmp_path / "out").resolve()) in text
    assert result["model_path"].exists()
    # the saved model is the one that was scored, and the core agrees with it
    assert result["max_parity_error"] < 1e-10
    assert tme.load(result["model_path"]).n_experts == 6
    assert np.isfinite(result["rmse"]["TME"][0]) and result["rmse"]["TME"][0] > 0
    lat = result["latency_us"]
    assert 0 < lat["p50"] <= lat["p99"] <= lat["p99.9"] <= lat["max"]
    pytest.importorskip("matplotlib")
    assert [p.name for p in result["plots"]] == ["activations.png", "latency.png"]
    assert all(p.stat().st_size > 1000 for p in result["plots"])


def test_demo_is_reproducible_and_quiet(tmp_path, capsys):
    a = run_demo(tmp_path / "a", n_participants=1, seed=3, quiet=True)
    b = run_demo(tmp_path / "b", n_participants=1, seed=3, quiet=True)
    assert capsys.readouterr().out == ""
    assert a["rmse"] == b["rmse"]
    assert a["model_path"].read_bytes() == b["model_path"].read_bytes()


def test_demo_command_line(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path / "d"), "--participants", "0"]) == 2
    assert "n_participants must be >= 1; found 0" in capsys.readouterr().err
