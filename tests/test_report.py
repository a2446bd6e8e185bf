"""The experiments' shared output helpers: progress display and CSV."""

from __future__ import annotations

import csv

from tme.experiments.common import iterate, progress_lines, write_rows_csv


def test_progress_lines_print_messages_and_a_bar(capsys):
    with progress_lines(2, "fits") as progress:
        progress("fit 1 done")
        progress("fit 2 done")
    captured = capsys.readouterr()
    assert captured.out.splitlines() == ["fit 1 done", "fit 2 done"]
    assert "fits" in captured.err  # the tqdm bar goes to stderr


def test_quiet_progress_prints_nothing(capsys):
    with progress_lines(2, "fits", quiet=True) as progress:
        progress("fit 1 done")
    assert list(iterate(range(4), "steps", quiet=True)) == [0, 1, 2, 3]
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == ""


def test_iterate_shows_a_bar_and_yields_every_item(capsys):
    assert list(iterate(range(5), "steps")) == [0, 1, 2, 3, 4]
    assert "steps" in capsys.readouterr().err


def test_csv_keeps_full_precision(tmp_path):
    path = write_rows_csv([{"a": 0.1 + 0.2, "b": "x"}], ["a", "b"], tmp_path / "t.csv")
    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert float(rows[0]["a"]) == 0.1 + 0.2 and rows[0]["b"] == "x"
