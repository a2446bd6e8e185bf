"""Ranking stability over the simulator's variants (tme.experiments.tmg.stability)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from _usage_errors import refused
from tme.datasets.tmg import MECHANISM_GROUPS, TMGParameters
from tme.experiments.tmg import TmgSettings
from tme.experiments.tmg.stability import (
    conclusions,
    main,
    run_stability,
    stability_table,
    variants,
)


def test_variants_switch_off_each_used_group_once():
    p = TMGParameters(effort_gain_sd=0.3, drift_counts_per_min=10.0, taxel_gain_sd=0.1)
    found = dict(variants(p))
    assert list(found) == ["all", "effort off", "nonstationarity off", "sensor off"]
    assert found["all"] == p
    for group in ("effort", "nonstationarity", "sensor"):
        v = found[f"{group} off"]
        assert not v.uses(group)
        assert all(v.uses(g) == p.uses(g) for g in MECHANISM_GROUPS if g != group)
    assert dict(variants(TMGParameters())) == {"all": TMGParameters()}


def _rows(*means):
    return [
        {"variant": f"v{i}", "rmse": {"A": [a, a], "B": [b, b], "C": [c, c]}}
        for i, (a, b, c) in enumerate(means)
    ]


def test_a_conclusion_survives_only_when_it_holds_in_every_variant():
    rows = _rows((0.1, 0.2, 0.3), (0.1, 0.25, 0.2), (0.15, 0.3, 0.25))
    found = {(c["better"], c["worse"]): c for c in conclusions(rows)}
    assert found[("A", "B")]["survives"] and found[("A", "B")]["variants"] == 3
    assert found[("A", "C")]["survives"]
    # C beats B in two variants of three: reported, not surviving
    bc = found[("C", "B")]
    assert (bc["variants"], bc["of_variants"], bc["survives"]) == (2, 3, False)
    assert (bc["participants"], bc["of_participants"]) == (4, 6)


def test_table_orders_methods_best_first():
    table = stability_table(_rows((0.3, 0.1, 0.2)))
    assert "B < C < A" in table
    assert "0.3000 +- 0.0000" in table


def test_run_stability_and_main_write_every_variant(tmp_path):
    search = tmp_path / "search.json"
    search.write_text(json.dumps({"best": {"sensor": 1.0}}))
    out = tmp_path / "stability.json"
    argv = ["--knobs", str(search), "--participants", "2", "--methods", "RR"]
    assert main([*argv, "--out", str(out)]) == 0
    payload = json.loads(out.read_text())
    assert [r["variant"] for r in payload["runs"]] == ["all", "sensor off"]
    for r in payload["runs"]:
        assert len(r["rmse"]["RR"]) == 2 and np.all(np.isfinite(r["rmse"]["RR"]))
    # the "sensor off" run is the plain simulator's run
    plain = run_stability(
        TMGParameters(), TmgSettings(n_participants=2, methods=("RR",))
    )
    assert payload["runs"][1]["rmse"]["RR"] == plain[0]["rmse"]["RR"]
    assert payload["runs"][0]["rmse"]["RR"] != plain[0]["rmse"]["RR"]


_BAD_SEARCHES = [
    ("not json {", "not a JSON file"),
    (json.dumps({"evaluations": []}), "with 'best'; not found"),
    (json.dumps({"best": [1.0]}), "expected a JSON object of knobs"),
    (json.dumps({"best": {"sensr": 1.0}}), "unknown knobs ['sensr']"),
    (json.dumps({"best": {"sensor": "high"}}), "must be a number"),
    (json.dumps({"best": {"sensor": False}}), "must be a number"),
    (json.dumps({"best": {"session_shift": -1.0}}), "session_shift must be"),
    ('{"best": {"sensor": ' + "9" * 400 + "}}", "too large for a float"),
    ('{"best": {"pink_noise_counts": ' + "9" * 400 + "}}", "too large for a float"),
    ("[" * 100000, "not a JSON file"),
]


@pytest.mark.parametrize("text, message", _BAD_SEARCHES)
def test_a_bad_knobs_file_is_a_usage_error_before_any_run(
    text, message, tmp_path, monkeypatch, capsys
):
    from tme.experiments.tmg import stability

    search = tmp_path / "search.json"
    search.write_text(text)
    argv = ["--knobs", "SEARCH"]
    err = refused(stability, "run_stability", argv, search, monkeypatch, capsys)
    assert "argument --knobs" in err and message in err


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--participants", "0"], "argument --participants"),
        (["--methods", "RR,XX"], "XX"),
        (["--out", "/nonexistent-tme-folder/s.json"], "argument --out"),
        (["--out", "SEARCH"], "also an input"),
    ],
)
def test_refused_run_options_stop_before_any_run(
    extra, message, tmp_path, monkeypatch, capsys
):
    from tme.experiments.tmg import stability

    search = tmp_path / "search.json"
    search.write_text(json.dumps({"best": {"sensor": 1.0}}))
    argv = ["--knobs", "SEARCH", *extra]
    err = refused(stability, "run_stability", argv, search, monkeypatch, capsys)
    assert message in err
