"""The tme command line: each subcommand works, every failure is one line and exit 2."""

import json
import os
import re
import shutil
import signal
import stat
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tme
import tme.cli
from _tolerance import forward_bounds
from tme.cli import main

needs_proc = pytest.mark.skipif(
    not Path("/proc/self").is_dir(), reason="needs Linux /proc"
)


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
    # the Rust core against NumPy: two orders of the same sums (forward_bounds)
    bound = forward_bounds(model, X)["prediction"].reshape(expected.shape)
    assert np.all(np.abs(np.load(out).reshape(expected.shape) - expected) <= bound)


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
    assert (
        "rank must be an integer >= 1 or 'auto'; found '0'" in capsys.readouterr().err
    )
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


# ---------------------------------------------------------------- issue 9, part 4


def _err_line(capsys) -> str:
    """The one line on stderr (and nothing on stdout), without its newline."""
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1 and "Traceback" not in captured.err
    return captured.err.rstrip("\n")


@pytest.fixture
def no_work(monkeypatch):
    """Make any fit or experiment fail loudly: the command must stop before."""

    def boom(*args, **kwargs):
        raise AssertionError("the work started")

    for cls in (tme.TensorMixtureOfExperts, tme.TensorRidge):
        monkeypatch.setattr(cls, "fit", boom)
    from tme import demo
    from tme.experiments import shapes, teleop, tmg

    monkeypatch.setattr(demo, "run_demo", boom)
    for experiment in (shapes, tmg, teleop):
        monkeypatch.setattr(experiment, "reproduce", boom)


@pytest.fixture
def ridge_model(tmp_path, data):
    model = tmp_path / "m.tme"
    assert (
        main(["fit", str(data[0]), "-o", str(model), "--model", "trr", "--quiet"]) == 0
    )
    return model


# 1. never replace a device, FIFO or directory


def test_fit_refuses_a_fifo_output(tmp_path, data, capsys, no_work):
    fifo = tmp_path / "out.tme"
    os.mkfifo(fifo)
    assert main(["fit", str(data[0]), "-o", str(fifo)]) == 2
    assert _err_line(capsys) == (
        f"tme fit: error: {fifo} is a FIFO (named pipe); expected a regular file or "
        "a new name (tme replaces only regular files)"
    )
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


def test_predict_refuses_a_fifo_output(tmp_path, data, ridge_model, capsys):
    fifo = tmp_path / "pred.npy"
    os.mkfifo(fifo)
    assert main(["predict", str(ridge_model), str(data[0]), "-o", str(fifo)]) == 2
    assert _err_line(capsys).startswith(f"tme predict: error: {fifo} is a FIFO")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


# 2. an output that is an input


def test_fit_refuses_to_overwrite_its_data(tmp_path, data, capsys, monkeypatch):
    path = data[0]
    before = path.read_bytes()
    monkeypatch.chdir(tmp_path)
    for out in (path.name, f"./{path.name}", str(path)):
        assert main(["fit", path.name, "-o", out]) == 2
        assert _err_line(capsys) == (
            f"tme fit: error: {out} is also an input of this command ({path.name}); "
            "expected a different output path, so that the input is not overwritten"
        )
    np.save(tmp_path / "X.npy", data[1])
    np.save(tmp_path / "y.npy", data[2])
    assert main(["fit", "X.npy", "--targets", "y.npy", "-o", "y.npy"]) == 2
    assert "y.npy is also an input" in _err_line(capsys)
    assert path.read_bytes() == before
    assert np.array_equal(np.load(tmp_path / "y.npy"), data[2])


def test_predict_refuses_to_overwrite_its_inputs(tmp_path, data, ridge_model, capsys):
    X = tmp_path / "X.npy"
    np.save(X, data[1])
    model_bytes = ridge_model.read_bytes()
    for out in (X, ridge_model):
        assert main(["predict", str(ridge_model), str(X), "-o", str(out)]) == 2
        assert _err_line(capsys).startswith(
            f"tme predict: error: {out} is also an input of this command"
        )
    assert np.array_equal(np.load(X), data[1])
    assert ridge_model.read_bytes() == model_bytes


# 3. output problems found before the work, naming the user's path


def test_fit_output_problems_are_found_before_fitting(
    tmp_path, data, capsys, monkeypatch, no_work
):
    monkeypatch.chdir(tmp_path)
    path = str(data[0])
    assert main(["fit", path, "-o", "nodir/m.tme"]) == 2
    assert _err_line(capsys) == (
        "tme fit: error: nodir/m.tme: the folder nodir does not exist"
    )
    assert main(["fit", path, "-o", ""]) == 2
    assert _err_line(capsys) == (
        "tme fit: error: the output path is empty; expected a file name"
    )
    assert main(["predict", "m.tme", path, "-o", "nodir/p.npy"]) == 2
    assert _err_line(capsys) == (
        "tme predict: error: nodir/p.npy: the folder nodir does not exist"
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.npz"]


@needs_proc
@pytest.mark.parametrize(
    "argv",
    [
        ["fit", "DATA", "-o", "/proc/m.tme"],
        ["demo", "--out", "/proc/tme-demo"],
        ["teleop", "--quick", "--out", "/proc/tme-teleop"],
        ["reproduce", "shapes", "--quick", "--out", "/proc/tme-shapes"],
        ["reproduce", "tmg", "--quick", "--out=/proc/tme-tmg"],
    ],
)
def test_outputs_under_proc_are_refused_before_the_work(data, capsys, no_work, argv):
    argv = [str(data[0]) if a == "DATA" else a for a in argv]
    out = next(a for a in argv if a.startswith(("/proc", "--out=")))
    out = out.removeprefix("--out=")
    assert main(argv) == 2
    assert _err_line(capsys) == (
        f"tme {argv[0]}: error: {out}: the folder /proc does not accept new files "
        "(creating one failed: No such file or directory)"
    )


def test_folder_output_that_is_a_file_is_refused(tmp_path, capsys, no_work):
    file = tmp_path / "taken"
    file.write_text("x")
    assert main(["demo", "--out", str(file)]) == 2
    assert _err_line(capsys) == (
        f"tme demo: error: {file} is a regular file; expected a folder"
    )
    assert file.read_text() == "x"


# 4. predict writes exactly the path given


def test_predict_writes_exactly_the_path_given(tmp_path, data, ridge_model, capsys):
    out = tmp_path / "m_copy.tme"
    assert main(["predict", str(ridge_model), str(data[0]), "-o", str(out)]) == 0
    assert capsys.readouterr().out == f"wrote {out}: 150 predictions of (1,)\n"
    assert np.load(out).shape == (150, 1)
    assert not (tmp_path / "m_copy.tme.npy").exists()


def test_predict_refuses_a_directory_output(tmp_path, data, ridge_model, capsys):
    folder = tmp_path / "dir.npz"
    folder.mkdir()
    assert main(["predict", str(ridge_model), str(data[0]), "-o", str(folder)]) == 2
    assert _err_line(capsys) == (
        f"tme predict: error: {folder} is a directory; expected a regular file or a "
        "new name (tme replaces only regular files)"
    )
    assert list(folder.iterdir()) == []
    assert not (tmp_path / "dir.npz.npy").exists()


# 5. integer (and other number) options


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["bench", "M", "--calls", "0"], "--calls must be an integer >= 1; found 0"),
        (["bench", "M", "--calls", "-5"], "--calls must be an integer >= 1; found -5"),
        (["bench", "M", "--calls", "x"], "--calls must be an integer >= 1; found 'x'"),
        (["bench", "M", "--seed", "-1"], "--seed must be an integer from 0 to"),
        (
            ["fit", "D", "-o", "m", "--experts", "0"],
            "--experts must be an integer >= 1",
        ),
        (["fit", "D", "-o", "m", "--gate-rank", "0"], "--gate-rank must be an"),
        (["fit", "D", "-o", "m", "--n-init", "0"], "--n-init must be an integer >= 1"),
        (["fit", "D", "-o", "m", "--max-iter", "0"], "--max-iter must be an integer"),
        (["fit", "D", "-o", "m", "--seed", "-1"], "--seed must be an integer from 0"),
        (["fit", "D", "-o", "m", "--alpha", "-1"], "--alpha must be a finite number"),
        (["fit", "D", "-o", "m", "--tol", "nan"], "--tol must be a finite number"),
        (["demo", "--seed", "-3"], "--seed must be an integer from 0 to 4294967295"),
        (["teleop", "--seed", "-3"], "--seed must be an integer from 0 to"),
        (["reproduce", "tmg", "--participants", "0"], "--participants must be an"),
        (["reproduce", "shapes", "--sweep-seeds", "0"], "--sweep-seeds must be an"),
        (["reproduce", "shapes", "--seed", "-1"], "--seed must be an integer from 0"),
    ],
)
def test_number_options_are_checked_in_one_line(
    data, ridge_model, capsys, no_work, argv, message
):
    argv = [{"M": str(ridge_model), "D": str(data[0])}.get(a, a) for a in argv]
    assert main(argv) == 2
    line = _err_line(capsys)
    prog = " ".join(argv[:2]) if argv[0] == "reproduce" else argv[0]
    assert line.startswith(f"tme {prog}: error: {message}")
    assert line.endswith(f"(see: tme {prog} --help)")


# 6. Ctrl-C


def test_interrupt_is_one_line_and_exit_130(tmp_path, data, capsys, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(tme.TensorMixtureOfExperts, "fit", interrupted)
    out = tmp_path / "m.tme"
    assert main(["fit", str(data[0]), "-o", str(out)]) == 130
    captured = capsys.readouterr()
    assert captured.err == "tme fit: interrupted\n" and captured.out == ""
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data.npz"]


def test_sigint_during_an_experiment_exits_130(tmp_path):
    out = tmp_path / "shapes"
    argv = [sys.executable, "-m", "tme", "reproduce", "shapes", "--quick"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    with subprocess.Popen(
        [*argv, "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    ) as proc:
        try:
            assert proc.stdout.readline()  # a first fit is done: the work is under way
            proc.send_signal(signal.SIGINT)
            _, err = proc.communicate(timeout=60)
        finally:
            proc.kill()
    assert proc.returncode == 130
    assert "Traceback" not in err
    assert re.split(r"[\r\n]+", err.strip())[-1] == "tme reproduce: interrupted"
    assert not out.exists()


# 7. bad data: one line, in the user's terms


@pytest.mark.parametrize(
    ("arrays", "message"),
    [
        (
            {"X": np.ones((20, 2, 3)) + 1j, "y": np.ones(20)},
            "data.npz: X holds complex numbers (dtype complex128); tme fits real "
            "values",
        ),
        ({"X": np.ones((0, 2, 3)), "y": np.ones(0)}, "data.npz: X has 0 samples"),
        (
            {"X": np.ones((20, 2, 3)), "y": np.where(np.arange(20) == 4, np.nan, 1)},
            "data.npz: y holds 1 NaN and 0 infinite values (the first in sample 4); "
            "tme fits finite values",
        ),
        (
            {"X": np.ones((20, 2, 3)), "y": np.ones(19)},
            "data.npz: y has 19 samples but X has 20; expected one target per sample",
        ),
        (
            {"X": np.array(["a"] * 20), "y": np.ones(20)},
            "data.npz: X holds text (dtype <U1); expected numbers",
        ),
        (
            {"X": np.ones(20), "y": np.ones(20)},
            "data.npz: X has shape (20,); expected one sample per row",
        ),
    ],
    ids=["complex", "empty", "nan", "lengths", "text", "1-d"],
)
def test_bad_data_is_one_line(tmp_path, capsys, monkeypatch, no_work, arrays, message):
    monkeypatch.chdir(tmp_path)
    np.savez("data.npz", **arrays)
    assert main(["fit", "data.npz", "-o", "m.tme"]) == 2
    assert _err_line(capsys).startswith(f"tme fit: error: {message}")
    assert not (tmp_path / "m.tme").exists()


def test_huge_values_are_fitted_or_refused_in_one_line(tmp_path, data, capsys):
    # X of magnitude 1e200 is fitted (the estimators scale it by a power of two);
    # y of that magnitude cannot be (its squares, the covariances, overflow), and
    # the estimator's message says so: one line, no traceback.
    X, y = data[1], data[2]
    path, model = tmp_path / "big.npz", tmp_path / "m.tme"
    np.savez(path, X=X * 1e200, y=y)
    assert main(["fit", str(path), "-o", str(model), "--quiet"]) == 0
    assert np.isfinite(tme.load(model).predict(X * 1e200)).all()
    np.savez(path, X=X, y=y * 1e200)
    model.unlink()
    assert main(["fit", str(path), "-o", str(model)]) == 2
    line = _err_line(capsys)
    assert line.startswith("tme fit: error: TensorMixtureOfExperts: ")
    assert "y holds values of magnitude up to" in line
    assert line.endswith("rescale the data")
    assert not model.exists()


def test_estimator_errors_are_cut_to_one_line(tmp_path, data, capsys, monkeypatch):
    def multi_line(*args, **kwargs):
        raise ValueError("first line\n" + "[1, 2, 3]\n" * 300)

    monkeypatch.setattr(tme.TensorMixtureOfExperts, "fit", multi_line)
    assert main(["fit", str(data[0]), "-o", str(tmp_path / "m.tme")]) == 2
    assert _err_line(capsys) == "tme fit: error: first line"


# 8. the messages say what to do


def test_npy_without_targets_asks_for_them(tmp_path, data, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    np.save("X.npy", data[1])
    assert main(["fit", "X.npy", "-o", "m.tme"]) == 2
    assert _err_line(capsys) == (
        "tme fit: error: X.npy is a .npy file, which holds X only; pass the targets "
        "with --targets y.npy, or give a .npz with arrays X and y"
    )
    np.save("y.npy", data[2])
    assert main(["fit", "X.npy", "--targets", "y.npy", "-o", "m.tme", "--quiet"]) == 0


def test_csv_input_says_which_formats_are_read(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("data.csv").write_text("a,b\n1,2\n")
    assert main(["fit", "data.csv", "-o", "m.tme"]) == 2
    assert _err_line(capsys) == (
        "tme fit: error: data.csv: not a .npy or .npz file (it starts with "
        "b'a,b\\n1,'); tme fit reads a .npz with arrays X and y (np.savez), or a .npy "
        "of X (np.save) with --targets naming a .npy of y"
    )
    np.save("objects.npy", np.array([{"a": 1}], dtype=object))
    assert main(["fit", "objects.npy", "--targets", "objects.npy", "-o", "m"]) == 2
    assert _err_line(capsys) == (
        "tme fit: error: objects.npy: X is an array of Python objects (pickled), "
        "which tme does not load since unpickling can run code; save a numeric "
        "array instead"
    )


def test_inspect_a_npy_says_it_is_not_a_model_file(tmp_path, data, capsys):
    path = tmp_path / "X.npy"
    np.save(path, data[1])
    for command in ("inspect", "bench"):
        assert main([command, str(path)]) == 2
        assert _err_line(capsys) == (
            f"tme {command}: error: {path} is not a tme model file (it is a NumPy "
            ".npy array; the model files are what tme fit -o writes)"
        )


def test_labels_beyond_experts_name_the_option(tmp_path, data, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    np.savez("six.npz", X=data[1], y=data[2], labels=np.arange(150) % 6)
    assert main(["fit", "six.npz", "-o", "m.tme", "--labels-key", "labels"]) == 2
    assert _err_line(capsys) == (
        "tme fit: error: six.npz: labels go from 0 to 5 (6 distinct values), but "
        "--experts is 2; each init label is an expert: pass --experts 6"
    )
    np.save("labels.npy", np.arange(150) % 3)
    argv = ["fit", "six.npz", "-o", "m.tme", "--labels", "labels.npy"]
    assert main([*argv, "--experts", "3", "--quiet"]) == 0
    assert tme.load("m.tme").n_experts == 3


def test_predict_into_a_closed_pipe_exits_quietly(tmp_path, data, ridge_model):
    X = tmp_path / "X.npy"
    np.save(X, np.random.default_rng(0).normal(size=(20_000, 4, 5)))
    argv = [sys.executable, "-m", "tme", "predict", str(ridge_model), str(X)]
    with subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        assert proc.stdout.readline()  # like `| head -1`
        proc.stdout.close()
        err = proc.stderr.read()
        assert proc.wait(timeout=60) == 141
    assert err == b""


# 9. --max-iter, --tol, defaults in the help, python -m tme


def test_max_iter_and_tol_reach_the_estimator(tmp_path, data, capsys):
    model = tmp_path / "m.tme"
    argv = ["fit", str(data[0]), "-o", str(model), "--max-iter", "1", "--tol", "0"]
    assert main([*argv, "--labels-key", "labels"]) == 0
    est = tme.load(model)
    assert (est.max_iter, est.tol, est.n_iter_) == (1, 0.0, 1)
    err = capsys.readouterr().err
    assert "did not converge in max_iter=1" in err
    assert err.rstrip("\n").endswith("(options --max-iter and --tol)")
    assert main(["fit", str(data[0]), "-o", str(model), "--model", "trr"]) == 0
    assert (tme.load(model).max_iter, tme.load(model).tol) == (200, 1e-6)


def _subparsers(parser):
    import argparse

    action = next(
        a for a in parser._actions if isinstance(a, argparse._SubParsersAction)
    )
    return action.choices


def test_every_option_states_its_default():
    import inspect

    parser = tme.cli.build_parser()
    for name, sub in _subparsers(parser).items():
        for action in sub._actions:
            if not action.option_strings or action.dest == "help":
                continue
            stated = "required" if action.required else "default"
            assert action.help and stated in action.help, (name, action.dest)
            if action.default not in (None, False):
                assert f"default: {action.default}" in action.help, action.dest
    # the defaults quoted for --max-iter and --tol are the estimators'
    fit_help = _subparsers(parser)["fit"].format_help()
    for cls, kind in ((tme.TensorMixtureOfExperts, "tme"), (tme.TensorRidge, "trr")):
        params = inspect.signature(cls).parameters
        assert f"{params['max_iter'].default} for {kind}" in fit_help
        assert f"{params['tol'].default} for {kind}" in fit_help
    params = inspect.signature(tme.TensorLogisticRegression).parameters
    assert (params["max_iter"].default, params["tol"].default) == (200, 1e-6)


def test_python_dash_m_tme(tmp_path):
    run = [sys.executable, "-m", "tme"]
    done = subprocess.run([*run, "--version"], capture_output=True, text=True)
    assert (done.returncode, done.stdout.strip()) == (0, tme.__version__)
    done = subprocess.run(
        [*run, "inspect", str(tmp_path / "none.tme")], capture_output=True, text=True
    )
    assert done.returncode == 2
    assert done.stderr == f"tme inspect: error: {tmp_path / 'none.tme'}: no such file\n"


# 10. no running time without the machine it was measured on


def test_help_gives_times_only_with_a_machine():
    parser = tme.cli.build_parser()
    texts = [parser.format_help()] + [
        sub.format_help() for sub in _subparsers(parser).values()
    ]
    for text in texts:
        flat = " ".join(text.split())
        for found in re.finditer(r"about [^,;()]*?(minute|second|\d+ s\b)", flat):
            assert "2-core machine" in flat[found.start() : found.end() + 60], found
    demo = _subparsers(parser)["demo"].format_help()
    assert "about half a minute on a 2-core machine" in " ".join(demo.split())
    assert "about a minute" not in " ".join(texts) and "2 minutes)" not in " ".join(
        texts
    )


# 11. the latency figure


def test_latency_figure_is_log_scaled_with_percentiles(tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    from tme import demo
    from tme.experiments.common import pyplot

    plt = pyplot()
    figures = []
    monkeypatch.setattr(plt, "close", figures.append)  # keep it to look at
    rng = np.random.default_rng(0)
    latency = np.concatenate([rng.normal(2000, 100, 5000), [15_000, 4_000_000]])
    path = demo.plot_latency(latency, tmp_path / "latency.png", plt)
    assert path.stat().st_size > 1000
    (ax,) = figures[0].axes
    assert ax.get_xscale() == "log"
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert [lab.split()[0] for lab in labels] == ["p50", "p99", "p99.9", "max"]
    assert labels[-1] == "max 4000.0 us" and "max 4000.0 us" in ax.get_title()
    lo, hi = ax.get_xlim()
    assert lo < np.percentile(latency, 50) / 1000 and hi > 4000  # all on the chart
    for fig in figures:
        fig.clear()


def test_fit_with_auto_ranks_and_experts_prints_what_it_tried(tmp_path, data, capsys):
    path, *_ = data
    model = tmp_path / "auto.tme"
    args = ["fit", str(path), "-o", str(model), "--model", "tme", "--rank", "auto"]
    args += ["--experts", "auto", "--max-experts", "3", "--max-rank", "2"]
    assert main([*args, "--max-iter", "15"]) == 0
    out = capsys.readouterr().out
    fitted = tme.load(model)
    table = [ln for ln in out.splitlines() if ln.startswith("| ")]
    # header, then one row per candidate: the numbers of experts, then the ranks
    assert table[0].startswith("| step | experts | gate rank | expert ranks |")
    steps = [row.split("|")[1].strip() for row in table[2:]]
    assert steps[0] == "experts" and "largest ranks" in steps
    chosen_k = [
        r for r in table[2:] if r.split("|")[1].strip() == "experts" and "yes" in r
    ]
    assert len(chosen_k) == 1
    assert int(chosen_k[0].split("|")[2]) == fitted.n_experts_
    assert (
        f"chosen: {fitted.n_experts_} expert(s), gate rank 1, expert ranks "
        f"{list(fitted.expert_rank_)}" in out
    )


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--model", "trr", "--rank", "auto"], "choices of --model tme"),
        (
            ["--model", "tme", "--experts", "auto", "--labels-key", "labels"],
            "init labels fix it",
        ),
        (["--model", "tme", "--rank", "two"], "must be an integer >= 1 or 'auto'"),
        (["--model", "tme", "--validation-fraction", "1"], "between 0 and 1"),
    ],
)
def test_fit_auto_options_refused_with_one_line(tmp_path, data, capsys, extra, message):
    path, *_ = data
    code = main(["fit", str(path), "-o", str(tmp_path / "m.tme"), *extra])
    assert code == 2
    err = capsys.readouterr().err
    assert message in err
    assert not (tmp_path / "m.tme").exists()
