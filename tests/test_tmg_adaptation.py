"""Recalibration measured on re-donned sessions (tme.experiments.tmg.adaptation)."""

from __future__ import annotations

import numpy as np
import pytest
from _usage_errors import refused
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
            for k in (
                "same_session",
                "redonned",
                "recalibrated",
                "recalibrated_by_error",
                "online_same_session",
                "online",
            )
        )
        n_cal = round(CALIBRATION_PROTOCOL.duration_s * SETTINGS.rate_hz)
        assert r["found"]["n_samples"] == n_cal
        assert r["found"]["method"] == "registration"
        assert r["found_by_reference"]["gain"] != 1.0 == r["found"]["gain"]
        assert r["found_by_error"]["method"] == "prediction"
    table = adaptation_table(rows)
    assert table.count("\n") == 3 and "| RR |" in table and "| TME |" in table


def test_unknown_method_is_refused():
    with pytest.raises(ValueError, match="methods must be among"):
        run_adaptation(SETTINGS, methods=("GP",))


def test_the_reference_recording_is_the_first_sessions_bracelet():
    # Recorded twice in the same place (the reference and a re-donning that moves
    # nothing; no jitter of the bracelet between recordings), the two differ only
    # by their streams: registration finds no move.
    from tme.datasets.tmg import TMGParameters, preprocess, simulate_calibration
    from tme.datasets.tmg.redonning import Donning
    from tme.registration import Reference, register

    still = TMGParameters(session_shift=0.0)
    ref = simulate_calibration(1, None, 20.0, 0, still)
    same = simulate_calibration(1, Donning(0.0, 0.0, 0.0, 1.0), 20.0, 0, still)
    assert not np.array_equal(ref.frames, same.frames)
    np.testing.assert_array_equal(ref.stimulus, same.stimulus)
    reference = Reference.from_recording(preprocess(ref), ref.stimulus)
    found = register(reference, preprocess(same), same.stimulus)
    assert abs(found.around) <= 0.25 and abs(found.along) <= 0.25
    assert found.gain == pytest.approx(1.0, abs=0.1)


def test_without_switches_a_group_of_the_chosen_set_off(monkeypatch, tmp_path):
    # --without takes a mechanism group out of the chosen set, for the ablations
    # of docs/adaptation.md, and the rows' file says which.
    import json

    from tme.datasets.tmg import SIMULATORS
    from tme.experiments.tmg import adaptation

    seen, firsts = [], []

    def fake(settings, n_jobs=None, first=0):
        seen.append(settings.parameters)
        firsts.append(first)
        return []

    monkeypatch.setattr(adaptation, "run_adaptation", fake)
    monkeypatch.setattr(adaptation, "adaptation_table", lambda rows: "")
    out = tmp_path / "rows.json"
    argv = ["--without", "deformation", "--without", "rotation", "--out", str(out)]
    assert adaptation.main(argv) == 0
    full = SIMULATORS["calibrated"]
    assert full.uses("deformation") and full.uses("rotation")
    assert seen == [full.without("deformation").without("rotation")]
    stored = json.loads(out.read_text())
    assert stored["without"] == ["deformation", "rotation"]
    assert stored["parameters"] == {} and stored["first_participant"] == 0
    # --parameters changes fields of the chosen set, checked as reproduce's is;
    # --first-participant reaches the run and its file
    seen.clear()
    argv = ["--parameters", '{"session_shift": 0}', "--first-participant", "9"]
    assert adaptation.main([*argv, "--out", str(out)]) == 0
    assert seen[0].session_shift == 0.0 != full.session_shift
    assert seen[0].supination_taxels == full.supination_taxels
    assert firsts[-1] == 9
    stored = json.loads(out.read_text())
    assert stored["parameters"] == {"session_shift": 0.0}
    assert stored["first_participant"] == 9


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--without", "gait"], "invalid choice"),
        (["--parameters", '{"session_shfit": 0}'], "session_shfit"),
        (["--parameters", '{"session_shift": "no"}'], "session_shift"),
        (["--parameters", "[1]"], "JSON object"),
        # a value the set refuses, before any work
        (["--parameters", '{"session_shift": -1}'], "in the calibrated set"),
        # --without would undo the change unseen
        (
            ["--parameters", '{"pattern_widen": 3}', "--without", "deformation"],
            "pattern_widen: in the group 'deformation'",
        ),
        (["--first-participant", "-1"], "integer >= 0"),
        (["--participants", "0"], "integer >= 1"),
        (["--out", "/nonexistent-tme-folder/rows.json"], "does not exist"),
        (["--table", "rows.json", "--jobs", "2"], "takes no other option"),
        (["--knobs", "/nonexistent-tme-folder/s.json"], "cannot be read"),
    ],
)
def test_refused_options_are_usage_errors_before_any_run(
    argv, message, monkeypatch, capsys
):
    from tme.experiments.tmg import adaptation

    err = refused(adaptation, "run_adaptation", argv, None, monkeypatch, capsys)
    assert message in err


def test_the_output_may_not_be_the_knobs_file(monkeypatch, tmp_path, capsys):
    import shutil
    from pathlib import Path

    from tme.experiments.tmg import adaptation

    knobs = tmp_path / "search.json"
    docs = Path(__file__).resolve().parents[1] / "docs" / "calibration"
    shutil.copy(docs / "search-3.json", knobs)
    before = knobs.read_bytes()
    monkeypatch.setattr(adaptation, "run_adaptation", lambda *a, **k: 1 / 0)
    with pytest.raises(SystemExit) as excinfo:
        adaptation.main(["--knobs", str(knobs), "--out", str(knobs)])
    assert excinfo.value.code == 2 and "also an input" in capsys.readouterr().err
    assert knobs.read_bytes() == before


def test_guarded_keeps_the_recalibration_only_where_the_recording_says_so(rows):
    from tme.experiments.tmg.adaptation import guarded_rmse

    for r in rows:
        found = r["found_aligned"]
        helped = found["rmse_after"] < found["rmse_before"]
        expected = r["recalibrated_aligned"] if helped else r["redonned"]
        assert guarded_rmse(r) == expected
    # both branches, on a row made to take the other one
    r = dict(rows[0])
    before = r["found_aligned"]["rmse_before"]
    for after, key in ((before / 2, "recalibrated_aligned"), (before, "redonned")):
        r["found_aligned"] = {**rows[0]["found_aligned"], "rmse_after": after}
        assert guarded_rmse(r) == r[key]
    # the table has one cell per column of its header, in every row, and the
    # guarded column is the mean of guarded_rmse
    lines = adaptation_table(rows).splitlines()
    assert len({line.count("|") for line in lines}) == 1
    header = [c.strip() for c in lines[0].split("|")]
    column = next(i for i, c in enumerate(header) if c.startswith("aligned, kept"))
    for line in lines[2:]:
        cells = [c.strip() for c in line.split("|")]
        mine = [guarded_rmse(r) for r in rows if r["method"] == cells[1]]
        assert float(cells[column].split()[0]) == pytest.approx(np.mean(mine), abs=5e-5)


def test_participant_numbers_are_absolute_in_a_later_range(rows):
    later = run_adaptation(
        TmgSettings(
            n_participants=1, rate_hz=5.0, rr_alphas=(1.0,), tme_ranks=((1, 1),)
        ),
        methods=("RR",),
        first=1,
    )
    assert [r["participant"] for r in later] == [1]
    same = [r for r in rows if r["participant"] == 1 and r["method"] == "RR"]
    assert later[0]["same_session"] == same[0]["same_session"]
    assert later[0]["donning"] == same[0]["donning"]


def test_table_prints_the_stored_rows(rows, tmp_path, capsys):
    import json

    from tme.experiments.tmg import adaptation

    stored = tmp_path / "rows.json"
    stored.write_text(json.dumps({"rows": rows}))
    assert adaptation.main(["--table", str(stored)]) == 0
    assert capsys.readouterr().out.strip() == adaptation_table(rows)
    # rows of an earlier version, without the guarded column's record
    old = [{k: v for k, v in r.items() if k != "found_aligned"} for r in rows]
    stored.write_text(json.dumps({"rows": old}))
    with pytest.raises(SystemExit) as excinfo:
        adaptation.main(["--table", str(stored)])
    assert excinfo.value.code == 2 and "found_aligned" in capsys.readouterr().err


@pytest.mark.parametrize(
    "name",
    [
        "adaptation-participants-9-17.json",
        "adaptation-without-deformation.json",
        "adaptation-without-rotation.json",
    ],
)
def test_the_documented_figures_are_the_stored_rows(name):
    # docs/adaptation.md quotes these runs' re-donned, aligned and guarded cells;
    # they must be what the stored rows give, not copied by hand wrongly.
    import json
    from pathlib import Path

    from tme.experiments.tmg.adaptation import guarded_rmse

    root = Path(__file__).resolve().parents[1]
    rows = json.loads((root / "docs" / "calibration" / name).read_text())["rows"]
    doc = (root / "docs" / "adaptation.md").read_text()
    for method in ("RR", "TME"):
        mine = [r for r in rows if r["method"] == method]
        assert len(mine) == 9
        for values in (
            [r["redonned"] for r in mine],
            [r["recalibrated_aligned"] for r in mine],
            [guarded_rmse(r) for r in mine],
        ):
            cell = f"{np.mean(values):.4f} +- {np.std(values, ddof=1):.4f}"
            assert cell in doc, (name, method, cell)
