"""Tests of the 2-D shapes experiment (tme.experiments.shapes)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
from tme.experiments.shapes import (
    PROTOCOLS,
    TABLE_COLUMNS,
    ShapesResult,
    ShapesSettings,
    results_table,
    run_shapes,
    run_sweeps,
    table_rows,
    write_csv,
)

RANKS = (1, 2)
MESSAGES: list[str] = []


@pytest.fixture(scope="module")
def tiny() -> ShapesResult:
    """Both protocols, ME and TME at ranks (1, 2) x (1, 2), on 16 x 16 inputs."""
    settings = ShapesSettings(
        size=16, n_per_expert=60, ranks=RANKS, n_init=1, max_iter=30, seed=0
    )
    return run_shapes(settings, progress=MESSAGES.append)


def _table_cells(table: str) -> list[list[str]]:
    lines = table.splitlines()
    return [[c.strip() for c in line.strip("|").split("|")] for line in lines]


def test_one_row_per_model_and_protocol(tiny: ShapesResult) -> None:
    cells = _table_cells(results_table(tiny))
    assert cells[0] == list(TABLE_COLUMNS)
    body = cells[2:]
    n_models = 1 + len(RANKS) ** 2
    assert len(body) == len(PROTOCOLS) * n_models
    assert len(MESSAGES) == len(body)  # one progress message per fit
    keys = {(r[0], r[1], r[2], r[3]) for r in body}
    assert len(keys) == len(body)
    for protocol in PROTOCOLS:
        assert (protocol, "ME", "-", "-") in keys
        for g in RANKS:
            for e in RANKS:
                assert (protocol, "TME", str(g), str(e)) in keys
    # The true-assignments rows start from the labels; data-driven ones do not.
    col = TABLE_COLUMNS.index("start used")
    for r in body:
        assert (r[col] == "labels") == (r[0] == "true-assignments")


def test_metrics_finite_and_non_negative(tiny: ShapesResult) -> None:
    for f in tiny.fits:
        rmse = [*f.rmse_experts, f.rmse_experts_pooled, f.rmse_gate, f.rmse_all]
        assert all(math.isfinite(v) and v >= 0 for v in rmse)
        assert math.isfinite(f.bic)
        assert -1.0 <= f.gate_cosine <= 1.0
        assert f.fit_time >= 0 and f.n_iter >= 1
        assert sorted(f.permutation) == [0, 1]
        assert f.expert_images.shape == (2, 16, 16)
        assert f.gate_image.shape == (16, 16)
        pooled = np.sqrt(np.mean(np.square(f.rmse_experts)))
        assert f.rmse_experts_pooled == pytest.approx(pooled)


def test_get_and_truth(tiny: ShapesResult) -> None:
    fit = tiny.get("data-driven", "TME", 2, 1)
    assert (fit.protocol, fit.gate_rank, fit.expert_rank) == ("data-driven", 2, 1)
    assert tiny.get("true-assignments", "ME").model == "ME"
    with pytest.raises(KeyError):
        tiny.get("true-assignments", "TME", 3, 3)
    assert tiny.true_gate.sum() > 0 and tiny.true_experts.shape == (2, 16, 16)


def test_tme_beats_me_on_expert_rmse() -> None:
    # Verified for seeds 0-5: TME (2, 2) about 0.05, ME about 0.26.
    res = run_shapes(
        ShapesSettings(
            size=24,
            n_per_expert=300,
            noise=0.1,
            rank_pairs=((2, 2),),
            protocols=("true-assignments",),
            seed=0,
        )
    )
    me = res.get("true-assignments", "ME")
    tme = res.get("true-assignments", "TME", 2, 2)
    assert tme.rmse_experts_pooled < 0.5 * me.rmse_experts_pooled


def test_csv_round_trip(tiny: ShapesResult, tmp_path: Path) -> None:
    path = write_csv(tiny, tmp_path / "shapes.csv")
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    expected = table_rows(tiny)
    assert len(rows) == len(expected)
    table_body = _table_cells(results_table(tiny))[2:]
    for got, want, cells in zip(rows, expected, table_body, strict=True):
        assert list(got) == list(TABLE_COLUMNS)
        for i, column in enumerate(TABLE_COLUMNS):
            value = want[column]
            if isinstance(value, bool):
                assert got[column] == str(value)
            elif isinstance(value, float):
                assert float(got[column]) == value  # full precision
                # ... and it rounds to the markdown table's cell.
                decimals = len(cells[i].split(".")[1]) if "." in cells[i] else 0
                assert f"{float(got[column]):.{decimals}f}" == cells[i]
            else:
                assert got[column] == str(value)
                assert cells[i] == (str(value) or "-")


def test_invalid_arguments() -> None:
    with pytest.raises(ValueError, match="protocols"):
        ShapesSettings(size=16, n_per_expert=10, protocols=("oracle",))
    with pytest.raises(ValueError, match="matching"):
        ShapesSettings(size=16, n_per_expert=10, matching="best")
    with pytest.raises(ValueError, match="size"):
        ShapesSettings(size=4, n_per_expert=10)


def test_weight_figure_written(tiny: ShapesResult, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from tme.experiments.shapes import plot_weights

    for protocol in PROTOCOLS:
        path = plot_weights(tiny, tmp_path / f"w-{protocol}.png", protocol=protocol)
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_sweeps_and_figure(tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from tme.experiments.shapes import plot_sweeps

    sweeps = run_sweeps(
        ShapesSettings(
            size=16,
            sweep_n_per_expert=(30, 60),
            sweep_noise=(0.05, 0.2),
            n_per_expert=60,
            max_iter=20,
            sweep_seeds=(0, 1),
        )
    )
    # 4 settings x 2 seeds x (ME, TME (2, 2)).
    assert len(sweeps.points) == 16
    x, mean, std = sweeps.curve("noise", "TME (2, 2)")
    assert x.tolist() == [0.05, 0.2]
    assert np.all(np.isfinite(mean)) and np.all(std >= 0)
    path = plot_sweeps(sweeps, tmp_path / "sweeps.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
