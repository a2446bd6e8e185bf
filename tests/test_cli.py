"""The tme command line: each subcommand works, every failure is one line and exit 2."""

import json
import shutil
import subprocess

import numpy as np
import pytest
import tme
from tme.cli import main


@pytest.fixture
def data(tmp_path):
    rng = np.random.default_rng(0)
    X = rng.normal(size=(150, 4, 5))
    labels = (X[:, 0, 0] > 0).astype(int)
    y = np.where(labels == 1, X[:, 1, 1] + X[:, 2, 3], -X[:, 2, 2])
    path = tmp_path / "data.npz"
    np.savez(path, X=X, y=y, labels=labels)
    return path, X, y, labels


@pytest.mark.parametrize("kind", ["tme", "trr", "tlr"])
def test_fit_inspect_predict_round_trip(tmp_path, data, capsys, kind):
    path, X = data[:2]
    model = tmp_path / "model.tme"
    args = ["fit", str(path), "-o", str(model), "--model", kind, "--seed", "3"]
    if kind == "tme":
        args += ["--labels-key", "labels"]
    if kind == "tlr":
        args += ["--y-key", "labels"]
    assert main(args) == 0
    assert f"wrote {model}" in capsys.readouterr().out
    est = tme.load(model)
    assert est.random_state == 3

    assert main(["inspect", str(model), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["kind"] == kind
    assert info["input_shape"] == [4, 5]
    m = tme.read_model(model)
    assert info["parameters"] == sum(
        t.size for n, t in m.tensors.items() if n != "input.mean"
    )

    out = tmp_path / "pred.npy"
    assert main(["predict", str(model), str(path), "-o", str(out)]) == 0
    expected = est.predict_proba(X) if kind == "tlr" else est.predict(X)
    np.testing.assert_allclose(
        np.load(out).reshape(expected.shape), expected, rtol=1e-12, atol=1e-12
    )


def test_bench_prints_percentiles(tmp_path, data, capsys):
    path = data[0]
    model = tmp_path / "m.tme"
    assert main(["fit", str(path), "-o", str(model), "--model", "trr", "--quiet"]) == 0
    assert main(["bench", str(model), "--calls", "500"]) == 0
    line = capsys.readouterr().out
    assert "over 500 calls" in line and "p50" in line and "p99.9" in line


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["inspect", "missing.tme"], "missing.tme: no such file"),
        (["predict", "missing.tme", "x.npy"], "no such file"),
        (["fit", "missing.npz", "-o", "m.tme"], "missing.npz: no such file"),
    ],
)
def test_missing_files_are_one_line(tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_bad_inputs_are_one_line(tmp_path, data, capsys):
    path = data[0]
    bad_model = tmp_path / "bad.tme"
    bad_model.write_bytes(b"not a model file at all")
    assert main(["inspect", str(bad_model)]) == 2
    assert "header" in capsys.readouterr().err
    assert main(["fit", str(path), "-o", str(tmp_path / "m"), "--y-key", "nope"]) == 2
    assert "expected an array named 'nope'" in capsys.readouterr().err
    assert main(["fit", str(path), "-o", str(tmp_path / "m"), "--rank", "0"]) == 2
    assert "rank must be an integer >= 1; found 0" in capsys.readouterr().err
    model = tmp_path / "m.tme"
    assert main(["fit", str(path), "-o", str(model), "--model", "trr", "--quiet"]) == 0
    wrong = tmp_path / "wrong.npy"
    np.save(wrong, np.zeros((3, 7)))
    assert main(["predict", str(model), str(wrong)]) == 2
    err = capsys.readouterr().err
    assert "expected" in err and err.count("\n") == 1


def test_console_script_is_installed():
    exe = shutil.which("tme")
    if exe is None:
        pytest.skip("tme console script not on PATH (package not installed)")
    done = subprocess.run([exe, "--version"], capture_output=True, text=True)
    assert done.returncode == 0
    assert done.stdout.strip() == tme.__version__
    done = subprocess.run(
        [exe, "inspect", "/no/such.tme"], capture_output=True, text=True
    )
    assert done.returncode == 2
    assert done.stderr.strip().endswith("no such file")


def test_reproduce_shapes_quick(tmp_path, capsys):
    argv = ["reproduce", "shapes", "--quick", "--quiet", "--out", str(tmp_path)]
    assert main(argv) == 0
    captured = capsys.readouterr()
    out = captured.out
    assert "true-assignments / ME:" not in out  # --quiet: no per-fit lines
    assert captured.err == ""  # and no progress bar
    assert "| true-assignments |" in out or "true-assign" in out
    assert (tmp_path / "shapes.csv").exists()
