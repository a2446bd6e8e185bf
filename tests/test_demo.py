"""`tme demo` runs end to end on a small setting and reports what it did."""

import io
import subprocess
import sys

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


def test_training_imports_neither_tqdm_nor_matplotlib():
    # Both are extras of the experiments: `import tme` must work without them.
    code = "import sys, tme; print('tqdm' in sys.modules, 'matplotlib' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert (done.returncode, done.stdout.strip()) == (0, "False False")


def test_progress_without_tqdm_is_plain_lines(monkeypatch, capsys):
    from tme.experiments.common import iterate, progress_lines

    monkeypatch.setitem(sys.modules, "tqdm", None)  # import tqdm now fails
    assert list(iterate(range(20), "frames")) == list(range(20))
    with progress_lines(2, "fits") as progress:
        progress("fit 1 done")
        progress("fit 2 done")
    captured = capsys.readouterr()
    assert captured.out.splitlines() == ["fit 1 done", "fit 2 done"]
    lines = captured.err.splitlines()
    assert lines[0] == "frames: 2/20" and "frames: 20/20" in lines
    assert len([ln for ln in lines if ln.startswith("frames")]) == 10
    assert lines[-2:] == ["fits: 1/2", "fits: 2/2"]
