"""The teleoperation study with a moved bracelet (``--shift``, ``--adapt``): what
each adaptation hands the controllers."""

from __future__ import annotations

import json
from typing import ClassVar

import pytest
import tme
import tme.control
from tme.experiments import teleop
from tme.experiments.teleop.world import TASKS

SETTINGS = {
    "n_participants": 1,
    "methods": ("TME", "RR"),
    "task_s": 4.0,
    "max_train": 600,
    "rr_alphas": (1.0,),
    "tme_ranks": ((1, 1),),
    "tasks": TASKS[:3],
    "shift_taxels": 2.0,
}


class Recording:
    """A real controller that records what the study hands it."""

    made: ClassVar[list[dict]] = []

    def __init__(self, model: bytes, cfg: dict) -> None:
        self.inner = tme.control.Controller(model, cfg)
        self.entry = {"model": model, "cfg": cfg, "set": None}
        Recording.made.append(self.entry)

    def step(self, frame, contact=False):
        return self.inner.step(frame, contact)

    def set_shift(self, along, around):
        self.entry["set"] = (along, around)
        self.inner.set_shift(along, around)

    @property
    def shift(self):
        return self.inner.shift

    def __getattr__(self, name):
        return getattr(self.inner, name)


def _run(adapt: str) -> list[dict]:
    Recording.made = []
    settings = teleop.TeleopSettings(**SETTINGS, adapt=adapt)
    teleop.run_teleop(settings, controller_factory=Recording)
    return Recording.made


def test_online_adaptation_scores_and_carries_its_estimate():
    made = _run("online")
    assert len(made) == 6  # 2 methods x 3 tasks
    for entry in made:
        assert entry["cfg"]["adaptation"]["enabled"] is True
        assert "novelty.basis" in tme.io.read_model(entry["model"]).tensors
    rr = [e for e in made if e["cfg"]["adaptation"]["rows"] == 8]
    assert len(rr) == 3
    # the first task of each method starts at no shift, the next ones where the
    # previous task's controller ended
    for method in (made[:3], made[3:]):
        assert method[0]["set"] is None
        assert all(e["set"] is not None for e in method[1:])


def test_recalibration_hands_an_adapted_file():
    made = _run("calibrate")
    for entry in made:
        m = tme.io.read_model(entry["model"])
        found = json.loads(m.metadata["recalibration"])
        assert found["method"] == "registration"
        assert "adaptation" not in entry["cfg"] and entry["set"] is None
    plain = _run("none")
    assert all(
        "recalibration" not in tme.io.read_model(e["model"]).metadata for e in plain
    )


def test_settings_are_checked():
    with pytest.raises(ValueError, match="adapt must be one of"):
        teleop.TeleopSettings(adapt="magic")
    with pytest.raises(ValueError, match="shift_taxels must be finite"):
        teleop.TeleopSettings(shift_taxels=float("nan"))
