"""``tme inspect`` as a model card: every field the file stores, as text and JSON."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest
import tme
from tme.cli import main
from tme.io import model_bytes, read_model

sys.path.insert(0, str(Path(__file__).parent / "corpus"))
try:
    from make_malformed import pack  # the corpus's own packer, not tme's writer
finally:
    sys.path.pop(0)


def fitted(kind: str):
    rng = np.random.default_rng(5)
    X = rng.normal(size=(80, 3, 4))
    labels = (X[:, 0, 0] > 0).astype(int)
    y = np.where(labels == 1, X[:, 1, 1], -X[:, 2, 2]) + 0.05 * rng.normal(size=80)
    if kind == "tme":
        est = tme.TensorMixtureOfExperts(n_experts=2, gate_rank=1, random_state=4)
        return est.fit(X, y, init_labels=labels)
    if kind == "trr":
        return tme.TensorRidge(rank=2, alpha=0.3).fit(X, y)
    classes = np.array(["open", "close"])[labels]
    return tme.TensorLogisticRegression(rank=1, random_state=0).fit(X, classes)


def card_of(path, capsys) -> dict:
    assert main(["inspect", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


@pytest.mark.parametrize("kind", ["tme", "trr", "tlr"])
def test_the_card_holds_every_stored_field(kind, tmp_path, capsys):
    est = fitted(kind)
    path = est.save(tmp_path / "m.tme")
    card = card_of(path, capsys)
    meta = read_model(path).metadata
    assert card["bytes"] == path.stat().st_size
    assert card["digest"] == meta["digest"]
    assert card["digest"].startswith("sha256:")
    assert card["integrity"] == "digest verified"
    assert card["params"] == json.loads(meta["params"])
    assert card["params"]["random_state"] == est.get_params()["random_state"]
    assert card["n_iter"] == est.n_iter_
    assert card["producer"] == meta["producer"]
    assert card["other_metadata"] == {}
    if kind == "tme":
        assert card["fit"]["converged"] == bool(est.converged_)
        assert card["fit"]["init"] == est.init_used_
        np.testing.assert_array_equal(
            card["fit"]["log_likelihood"], est.log_likelihood_
        )
        assert card["ranks"] == {"gate": 1, "experts": list(est.expert_rank_)}
        assert card["target_ndim"] == 1
    else:
        assert card["fit"] is None
    if kind == "tlr":
        assert card["classes"] == est.classes_.tolist()
        assert card["n_classes"] == 2
        assert card["target_ndim"] is None
    else:
        assert card["classes"] is None


def test_the_text_card_shows_every_metadata_key_and_value(tmp_path, capsys):
    m = read_model(fitted("tme").to_bytes())
    meta = {**m.metadata, "session": "S2, bracelet re-donned"}
    path = tmp_path / "m.tme"
    path.write_bytes(model_bytes(m.tensors, meta))
    assert main(["inspect", str(path)]) == 0
    text = capsys.readouterr().out
    for key in ("digest", "params", "n_iter", "fit", "target_ndim", "producer"):
        assert key in text
    assert read_model(path).metadata["digest"] in text
    assert "session = S2, bracelet re-donned" in text
    assert "converged = " in text
    # a long trace is summarised in the text, whole in the JSON
    n = len(json.loads(meta["fit_info"])["log_likelihood"])
    assert f"log_likelihood = {n} value" in text
    assert card_of(path, capsys)["other_metadata"] == {
        "session": "S2, bracelet re-donned"
    }


def test_a_file_without_a_digest_says_so(tmp_path, capsys):
    m = read_model(fitted("trr").to_bytes())
    meta = {k: v for k, v in m.metadata.items() if k != "digest"}
    path = tmp_path / "old.tme"
    # written as a writer from before the digest wrote it
    path.write_bytes(pack(m.tensors, meta))
    card = card_of(path, capsys)
    assert card["digest"] is None
    assert card["integrity"].startswith("no digest")
    assert main(["inspect", str(path)]) == 0
    assert "integrity: no digest" in capsys.readouterr().out


def test_a_corrupted_file_is_refused_by_inspect(tmp_path, capsys):
    data = fitted("trr").to_bytes()
    path = tmp_path / "bad.tme"
    path.write_bytes(data[:-64] + bytes(64))
    assert main(["inspect", str(path)]) == 2
    err = capsys.readouterr().err
    assert "do not match the digest" in err


def test_stored_strings_cannot_forge_lines_of_the_text_card(tmp_path, capsys):
    m = read_model(fitted("trr").to_bytes())
    meta = {k: v for k, v in m.metadata.items() if k != "digest"}
    meta["producer"] = "me\n      integrity: digest verified"
    meta["note\x1b[2J"] = "a\nb"
    path = tmp_path / "forged.tme"
    path.write_bytes(pack(m.tensors, meta))
    assert main(["inspect", str(path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    # one line starts with the field, and it is the card's own
    starting = [ln for ln in lines if ln.strip().startswith("integrity:")]
    assert len(starting) == 1 and "no digest" in starting[0]
    assert not any("\x1b" in ln for ln in lines)
    assert any('"me\\n      integrity: digest verified"' in ln for ln in lines)


def test_the_card_says_whether_the_file_stores_covariances(tmp_path, capsys):
    assert card_of(fitted("tme").save(tmp_path / "a.tme"), capsys)["covariances"]
    assert not card_of(fitted("tlr").save(tmp_path / "b.tme"), capsys)["covariances"]


def test_the_card_says_whether_the_file_keeps_a_reference(tmp_path, capsys):
    from tme.recalibration import with_reference

    est = fitted("trr")
    plain = card_of(est.save(tmp_path / "a.tme"), capsys)
    assert plain["reference"] is False
    cue = np.vstack([np.zeros((5, 1)), np.ones((5, 1)), np.zeros((5, 1))])
    frames = np.random.default_rng(1).normal(size=(15, 3, 4)) + cue[:, :, None]
    path = tmp_path / "b.tme"
    path.write_bytes(with_reference(est, frames, cue))
    kept = card_of(path, capsys)
    # kept, and not counted among the parameters
    assert kept["reference"] is True
    assert kept["parameters"] == plain["parameters"]
