"""Tests of the simulated teleoperation study: the simulator's forward model (the
refactor's proof), the world's rules, the scripted participant, the feasibility of
the tasks with perfect decoding and a short end-to-end run of ``tme teleop``."""

from __future__ import annotations

import csv
import doctest
import importlib
import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy import signal
from tme.datasets import tmg
from tme.datasets.tmg import (
    MOVEMENTS,
    OFFLINE_PROTOCOL,
    TELEOP_MOVEMENTS,
    TELEOP_PROTOCOL,
    Anatomy,
    Protocol,
    Recording,
    TMGParameters,
    participant_activation,
    simulate_participant,
    simulate_recording,
)
from tme.experiments import teleop
from tme.experiments.teleop import (
    CAUSES,
    OBJECTS,
    TASKS,
    Observation,
    OracleController,
    ParticipantSettings,
    ScriptedParticipant,
    Task,
    World,
    WorldConfig,
    controller_config,
    run_trial,
)

RATE = 50.0
DT = 1.0 / RATE


# ------------------------------------------------------------------ test oracles


class SpecMapper:
    """The command mapping of the control spec, in Python: a test oracle only."""

    def __init__(self, cfg: dict) -> None:
        self.cfg = cfg
        self.reset()

    def reset(self) -> None:
        self.posture = self.cfg["hand"]["initial_posture"]
        self.state = "free"

    def step(self, a, contact: bool) -> SimpleNamespace:
        c = self.cfg
        arm, hand, hold = c["arm"], c["hand"], c["holding"]

        def drive(ch: dict) -> float:
            return ch["gain"] * max(a[ch["output"]] - ch["threshold"], 0.0)

        v = drive(arm["forward"]) - drive(arm["backward"])
        v = min(max(v, -arm["max_velocity"]), arm["max_velocity"])
        r = drive(hand["close"]) - drive(hand["open"])
        r = min(max(r, -hand["max_rate"]), hand["max_rate"])
        if hold["enabled"]:
            if self.state == "free" and contact:
                self.state = "holding"
            if self.state == "holding" and r < 0:
                if a[hand["open"]["output"]] > hold["release_threshold"]:
                    self.state = "releasing"
                else:
                    r = 0.0
            elif self.state == "releasing" and not contact:
                self.state = "free"
        self.posture = min(
            max(self.posture + r / c["rate_hz"], hand["posture_min"]),
            hand["posture_max"],
        )
        return SimpleNamespace(
            arm_velocity=v,
            hand_rate=r,
            hand_posture=self.posture,
            hold=self.state,
            valid=True,
        )


class SpecController:
    """Filter (scipy) + Rust Predictor + :class:`SpecMapper`: a test oracle of
    ``tme.control.Controller`` for runs that do not need the bindings."""

    def __init__(self, model: bytes, cfg: dict) -> None:
        from tme import Predictor

        self.predictor = Predictor.from_bytes(model)
        self.cfg = cfg
        self.mapper = SpecMapper(cfg)
        self.b, self.a = signal.butter(1, cfg["filter"]["cutoff_hz"], fs=cfg["rate_hz"])
        self.reset()

    def reset(self) -> None:
        self.mapper.reset()
        self.zi = None
        self.activations = np.zeros(self.predictor.prediction_len)
        self.stats = {
            "steps": 0,
            "invalid_inputs": 0,
            "failed_predictions": 0,
            "novel_inputs": 0,
            "shift_warnings": 0,
        }

    def step(self, frame, contact: bool = False):
        x = np.asarray(frame, dtype=float).reshape(1, -1)
        if self.zi is None:
            self.zi = signal.lfilter_zi(self.b, self.a)[:, None] * x
        y, self.zi = signal.lfilter(self.b, self.a, x, axis=0, zi=self.zi)
        self.stats["steps"] += 1
        self.activations = self.predictor.predict_one(y[0] * self.cfg["input_scale"])
        return self.mapper.step(self.activations, contact)


def cmd(v=0.0, rate=0.0, posture=0.0, hold="free", valid=True) -> SimpleNamespace:
    return SimpleNamespace(
        arm_velocity=v, hand_rate=rate, hand_posture=posture, hold=hold, valid=valid
    )


@pytest.fixture(scope="module")
def anatomy() -> Anatomy:
    return Anatomy.draw(0, random_state=3, movements=TELEOP_MOVEMENTS)


# ------------------------------------------------------------------ docstrings


def test_docstring_examples_run() -> None:
    attempted = failed = 0
    for name in ("world", "participant", "trial", "study", "report"):
        module = importlib.import_module(f"tme.experiments.teleop.{name}")
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        attempted += result.attempted
        failed += result.failed
    assert attempted >= 8
    assert failed == 0


# --------------------------------------------------- simulator: the refactor


def _pre_refactor_simulate(participant, rate_hz, random_state, p):
    """simulate_participant as it was before the Anatomy refactor (copied)."""
    rng = tmg.participant_rng(random_state, participant)
    n_mov = len(MOVEMENTS)
    n_cycles = 3 * n_mov
    n = round(n_cycles * 20.0 * rate_hz)
    t = np.arange(n) / rate_hz
    cycle = np.minimum((t // 20.0).astype(np.int64), n_cycles - 1)
    repetition = cycle // n_mov
    nominal = np.array(
        [[2.5, 6.0], [2.5, 26.0], [1.5, 16.0], [5.0, 10.0], [4.5, 2.0], [4.0, 34.0]]
    )
    v = p.anatomy_variability
    rotation = rng.uniform(0, 40)
    spacing = np.array([8 / 4, 40 / n_mov])
    centres = nominal + rng.normal(0, v, (n_mov, 2)) * spacing
    centres[:, 1] += rotation
    centres[:, 0] = np.clip(centres[:, 0], 0, 7)
    widths = p.pattern_width * np.exp(rng.normal(0, v, n_mov))
    amplitudes = p.amplitude_counts * np.exp(rng.normal(0, v, n_mov))
    base_centres = np.column_stack([rng.uniform(0, 7, 4), rng.uniform(0, 40, 4)])
    base_bumps = tmg.torus_bumps(base_centres, np.full(4, 2 * p.pattern_width))
    base_var = np.tensordot(rng.normal(0, 1, 4), base_bumps, axes=1)
    base_var /= max(float(base_var.std()), 1e-12)
    baseline = p.baseline_counts * (1 + base_var / 4)
    patterns = np.empty((3, n_mov, 320))
    for r in range(3):
        shift = rng.normal(0, p.session_shift, 2)
        bumps = tmg.torus_bumps(centres + shift, widths) * amplitudes[:, None, None]
        patterns[r] = bumps.reshape(n_mov, -1)

    def stimulus_at(tt):
        cyc = np.floor(tt / 20.0).astype(np.int64)
        inside = (tt >= 0) & (cyc < n_cycles)
        level, _ = tmg.cycle_profile(tt - cyc * 20.0)
        out = np.zeros((tt.size, n_mov))
        rows = np.flatnonzero(inside)
        out[rows, cyc[rows] % n_mov] = level[rows]
        return out

    activation = stimulus_at(t - p.lag_s)
    if p.response_tau_s > 0:
        alpha = 1 - np.exp(-1 / (rate_hz * p.response_tau_s))
        activation = signal.lfilter([alpha], [1, -(1 - alpha)], activation, axis=0)
    drive = activation + p.crosstalk * (
        activation.sum(axis=1, keepdims=True) - activation
    )
    response = (
        np.tanh(p.saturation * drive) / np.tanh(p.saturation)
        if p.saturation > 0
        else drive
    )
    pressure = np.empty((n, 320))
    for r in range(3):
        rows = repetition == r
        pressure[rows] = response[rows] @ patterns[r]
    pressure += baseline.reshape(1, -1)
    if p.noise_counts > 0:
        pressure += rng.normal(0, p.noise_counts, pressure.shape)
    return np.clip(np.round(pressure), 0, 4095).reshape(n, 8, 40), stimulus_at(t)


@pytest.mark.parametrize(
    ("participant", "rate", "seed", "params"),
    [
        (0, 20.0, 0, TMGParameters()),
        (4, 10.0, 9, TMGParameters(saturation=0.0, crosstalk=0.3, lag_s=0.0)),
        (2, 7.0, 5, TMGParameters(response_tau_s=0.0, noise_counts=0.0)),
    ],
)
def test_offline_recordings_unchanged_by_the_refactor(participant, rate, seed, params):
    frames, stimulus = _pre_refactor_simulate(participant, rate, seed, params)
    rec = simulate_participant(participant, rate, seed, params)
    np.testing.assert_array_equal(rec.frames, frames)
    np.testing.assert_array_equal(rec.stimulus, stimulus)
    assert rec.movements == MOVEMENTS


def _same_draws(participant: int, seed: int, protocol: Protocol, rate: float):
    """Anatomy, shifts and activation that simulate_participant uses, drawn
    through the public API with the documented seeding rule."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(participant,)))
    anat = Anatomy.draw(participant, rng, None, protocol.movements)
    p = anat.parameters
    shifts = [rng.normal(0, p.session_shift, 2) for _ in range(protocol.n_repetitions)]
    n = round(protocol.duration_s * rate)
    t = np.arange(n) / rate
    act = participant_activation(protocol, t, rate, p)
    rep = (t // protocol.cycle_s).astype(int) // len(protocol.movements)
    return rng, anat, shifts, act, rep


@pytest.mark.parametrize("protocol", [OFFLINE_PROTOCOL, TELEOP_PROTOCOL])
def test_forward_model_equals_simulate_participant(protocol: Protocol) -> None:
    rate = 10.0
    rec = simulate_participant(1, rate, 21, protocol=protocol)
    rng, anat, shifts, act, rep = _same_draws(1, 21, protocol, rate)
    # In blocks (one per repetition) ...
    blocks = [
        anat.shifted(shifts[r]).frames(act[rep == r], rng)
        for r in range(protocol.n_repetitions)
    ]
    np.testing.assert_array_equal(np.concatenate(blocks), rec.frames)
    # ... and one frame at a time, as in a closed loop.
    rng, anat, shifts, act, rep = _same_draws(1, 21, protocol, rate)
    sensor = anat.shifted(shifts[0])
    first = rep == 0
    frames = np.array([sensor.frames(a, rng) for a in act[first][:300]])
    np.testing.assert_array_equal(frames, rec.frames[first][:300])


def test_forward_model_physics(anatomy: Anatomy) -> None:
    quiet = Anatomy(
        anatomy.movements,
        anatomy.centres,
        anatomy.widths,
        anatomy.amplitudes,
        anatomy.baseline,
        TMGParameters(crosstalk=0.0, saturation=0.0, noise_counts=0.0),
    )
    rest = quiet.frames(np.zeros(4))
    np.testing.assert_array_equal(rest, np.clip(np.round(anatomy.baseline), 0, 4095))
    # Linear and without crosstalk: each movement adds its own pattern.
    for j in range(4):
        a = np.zeros(4)
        a[j] = 0.5
        expected = np.round(anatomy.baseline + 0.5 * quiet.patterns[j])
        np.testing.assert_array_equal(quiet.frames(a), np.clip(expected, 0, 4095))
    # Crosstalk: one movement also drives the other patterns.
    a = np.array([1.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(
        anatomy.response(a), np.tanh(2 * np.array([1, 0.15, 0.15, 0.15])) / np.tanh(2)
    )
    # Noise comes only from a Generator; the bracelet shift moves the patterns.
    g = np.random.default_rng(0)
    assert not np.array_equal(anatomy.frames(a, g), anatomy.frames(a))
    moved = anatomy.shifted((0.0, 5.0))
    peak = np.unravel_index(np.argmax(anatomy.patterns[2]), (8, 40))
    peak_moved = np.unravel_index(np.argmax(moved.patterns[2]), (8, 40))
    assert (peak_moved[1] - peak[1]) % 40 in (4, 5, 6)
    np.testing.assert_array_equal(moved.baseline, anatomy.baseline)


def test_anatomy_and_protocol_validate() -> None:
    with pytest.raises(ValueError, match="movements"):
        Anatomy.draw(0, 0, movements=("wrist_flexion", "juggling"))
    with pytest.raises(ValueError, match="activation must have shape"):
        Anatomy.draw(0, 0).frames(np.zeros(4))
    with pytest.raises(ValueError, match="shift"):
        Anatomy.draw(0, 0).shifted((1.0, np.nan))
    with pytest.raises(ValueError, match="transition_s"):
        Protocol(TELEOP_MOVEMENTS, 0.0, 6.0, 4.0)
    with pytest.raises(ValueError, match="differ"):
        simulate_recording(Anatomy.draw(0, 0), TELEOP_PROTOCOL, 10.0, 0)
    rec = simulate_participant(0, 5.0, 0, protocol=TELEOP_PROTOCOL)
    with pytest.raises(ValueError, match="stimulus must have shape"):
        Recording(
            rec.frames, rec.timestamps, rec.stimulus, rec.phase, rec.movement
        )  # six movements by default, four columns given


def test_teleop_protocol_recording() -> None:
    rate = 20.0
    rec = simulate_participant(3, rate, 0, protocol=TELEOP_PROTOCOL)
    assert rec.movements == TELEOP_MOVEMENTS
    assert len(rec) == round(4 * 3 * 14.0 * rate) == 3360
    cycle = (rec.timestamps // 14.0).astype(int)
    for c in range(12):
        labels = rec.phase[cycle == c]
        starts = np.flatnonzero(np.r_[True, labels[1:] != labels[:-1]])
        assert list(labels[starts]) == [
            "transition",
            "activation",
            "transition",
            "relaxation",
        ]
        np.testing.assert_allclose(
            np.diff(np.r_[starts, labels.size]) / rate, [2, 6, 2, 4]
        )
        assert set(rec.movement[cycle == c].tolist()) == {c % 4}
    own = rec.stimulus[np.arange(len(rec)), rec.movement]
    np.testing.assert_array_equal(rec.stimulus.sum(axis=1), own)
    # The hand movements press where the design puts them: power grasp on the
    # flexor side with wrist flexion, fingers extension with wrist extension.
    anat = Anatomy.draw(0, 0, TMGParameters(anatomy_variability=0.0), TELEOP_MOVEMENTS)
    cols = [int(np.argmax(anat.patterns[j].max(axis=0))) for j in range(4)]
    rot = cols[0] - 6
    assert [(c - rot) % 40 for c in cols] == [6, 26, 11, 21]


# ---------------------------------------------------------------------- world


def test_world_geometry_follows_the_diameters() -> None:
    w = WorldConfig()
    chips, stick, bottle = OBJECTS
    assert (
        w.contact_posture(stick) > w.contact_posture(bottle) > w.contact_posture(chips)
    )
    assert (
        w.grasp_tolerance(stick) > w.grasp_tolerance(bottle) > w.grasp_tolerance(chips)
    )
    assert math.isclose(w.contact_posture(chips), 1 - 0.075 / 0.11)
    assert w.location("A") > w.object_m > w.location("B")
    with pytest.raises(ValueError, match="location"):
        w.location("C")


def test_tasks_are_the_papers_eight() -> None:
    assert len(TASKS) == 8
    assert sum(t.holding for t in TASKS) == 6
    assert {(t.obj.name, t.location) for t in TASKS if t.holding} == {
        (o.name, loc) for o in OBJECTS for loc in "AB"
    }
    assert [(t.obj.name, t.location) for t in TASKS if not t.holding] == [
        ("bottle", "A"),
        ("bottle", "B"),
    ]
    assert len({t.name for t in TASKS}) == 8


def _at_object(task: Task = TASKS[4]) -> World:
    world = World(task)
    world.x = world.config.object_m
    return world


def test_contact_only_when_the_hand_closes_around_the_object() -> None:
    world = _at_object()
    hc = world.contact_posture
    world.step(cmd(posture=hc - 0.1, rate=1.0), DT)  # open fingers around it
    assert not world.contact and world.around
    world.step(cmd(posture=hc + 0.01, rate=1.0), DT)
    assert world.contact and world.grasp_attempts == 1
    # Closing away from the object gives no contact.
    away = World(TASKS[4])
    away.x = away.config.object_m + away.tolerance + 0.01
    for h in (0.2, hc + 0.05, 1.0):
        away.step(cmd(posture=h, rate=1.0), DT)
        assert not away.contact
    # Arriving with a closed hand: the object is not between the fingers.
    closed = World(TASKS[4])
    closed.x = closed.config.object_m - 0.2
    closed.step(cmd(posture=1.0), DT)
    for _ in range(50):
        closed.step(cmd(v=0.2, posture=1.0, rate=1.0), DT)
    assert abs(closed.x - closed.config.object_m) < closed.tolerance
    assert not closed.contact and not closed.held


def _lift_time(world: World, command: SimpleNamespace, max_s: float = 2.0) -> float:
    world.step(cmd(posture=0.0), DT)
    for k in range(round(max_s * RATE)):
        if world.step(command, DT) == "lift":
            return (k + 1) * DT
    return math.inf


def test_grasp_needs_persistent_closing_and_squeeze() -> None:
    hc = _at_object().contact_posture
    # Without assistance: powered by the closing command, lifted after the grip
    # rises to 0.7 with a 0.2 s time constant (0.24 s).
    t = _lift_time(_at_object(), cmd(posture=hc + 0.05, rate=0.5))
    assert 0.2 <= t <= 0.3
    # Too weak a closing command, or not pressed into the object: no lift.
    assert _lift_time(_at_object(), cmd(posture=hc + 0.05, rate=0.05)) == math.inf
    assert _lift_time(_at_object(), cmd(posture=hc + 0.01, rate=1.0)) == math.inf
    # With assistance the holding state powers the grip without closing.
    t = _lift_time(_at_object(), cmd(posture=hc + 0.05, hold="holding"))
    assert 0.2 <= t <= 0.3


def _lifted(task: Task) -> World:
    """A world whose object was just lifted, with the grip then built up fully."""
    world = _at_object(task)
    hc = world.contact_posture
    assert _lift_time(world, cmd(posture=hc + 0.1, rate=0.5)) < 1
    for _ in range(50):
        world.step(cmd(posture=hc + 0.1, rate=0.5), DT)
    assert world.held and world.lifted and world.grip > 0.99
    return world


def test_object_drops_when_the_close_command_stops_without_assistance() -> None:
    world = _lifted(TASKS[6])
    hc = world.contact_posture
    events = [world.step(cmd(posture=hc + 0.1, rate=0.0), DT) for _ in range(25)]
    drop = (events.index("release") + 1) * DT
    assert 0.2 <= drop <= 0.3  # from full grip to 0.3 in 0.2 s * ln(1 / 0.3)
    assert world.outcome == "moving" and not world.held
    # The same pause with the holding assistance keeps the object.
    kept = _lifted(TASKS[4])
    for _ in range(200):
        kept.step(cmd(v=0.1, posture=hc + 0.1, hold="holding"), DT)
    assert kept.held and abs(kept.object_x - kept.x) < 1e-12
    # Opening below the contact posture drops it at once, even when holding.
    kept.step(cmd(posture=hc - 0.01, hold="holding"), DT)
    assert not kept.held


def test_release_outcomes() -> None:
    # Released inside the location's zone: success, with the completion time.
    world = _lifted(TASKS[4])  # bottle -> A
    hc = world.contact_posture
    while world.x < world.target_x:
        world.step(cmd(v=0.2, posture=hc + 0.1, hold="holding"), DT)
    assert world.reached
    assert world.step(cmd(posture=0.0, hold="releasing"), DT) == "release"
    assert world.outcome == "success"
    assert world.outcome_time == pytest.approx(world.time)
    assert abs(world.object_x - world.target_x) <= world.config.place_tolerance_m
    assert world.step(cmd(posture=1.0, rate=1.0), DT) is None and not world.contact
    # Reached the zone, then left it and released: a releasing failure.
    world = _lifted(TASKS[4])
    while world.x < world.target_x:
        world.step(cmd(v=0.2, posture=hc + 0.1, hold="holding"), DT)
    while world.x < world.target_x + 0.08:
        world.step(cmd(v=0.2, posture=hc + 0.1, hold="holding"), DT)
    world.step(cmd(posture=0.0), DT)
    assert world.outcome == "releasing"
    # Released before reaching the zone: a moving failure.
    world = _lifted(TASKS[5])  # bottle -> B
    world.step(cmd(v=-0.2, posture=0.0), DT)
    assert world.outcome == "moving"


def test_arm_limits_invalid_commands_and_timeout_causes() -> None:
    world = World(TASKS[0])
    for _ in range(500):
        world.step(cmd(v=0.2), DT)
    assert world.x == world.config.arm_max_m
    for _ in range(1000):
        world.step(cmd(v=-0.2), DT)
    assert world.x == world.config.arm_min_m
    x = world.x
    world.step(cmd(v=0.2, valid=False), DT)
    assert world.x == x and world.v == 0.0
    assert world.timeout_cause() == "grasping"
    world = _lifted(TASKS[0])
    assert world.timeout_cause() == "moving"
    world.reached = True
    assert world.timeout_cause() == "releasing"


# ---------------------------------------------------------------- participant


def _obs(x=0.0, v=0.0, posture=0.0, held=False, contact=False, obj=0.30):
    return Observation(0.0, x, v, posture, held, contact, obj)


def _after(anatomy, task, o, phase="reach", steps=40) -> ScriptedParticipant:
    """A fresh participant in ``phase`` that has seen ``o`` for ``steps`` steps."""
    person = ScriptedParticipant(anatomy, task, RATE, ParticipantSettings(), 0)
    person.phase = phase
    for _ in range(steps):
        person.update(o)
    return person


def test_participant_plan_decisions(anatomy: Anatomy) -> None:
    s = ParticipantSettings()
    chips_a, bottle_b_alone = TASKS[0], TASKS[7]
    # A closed hand is opened before reaching: one movement at a time.
    person = _after(anatomy, chips_a, _obs(posture=0.5), steps=20)
    assert person.intention[3] == s.open_level and person.intention[:3].sum() == 0
    # An action without visible progress is pushed harder (the hand stays shut).
    person = _after(anatomy, chips_a, _obs(posture=0.5), steps=round(1.5 * RATE))
    assert person.intention[3] == pytest.approx(s.open_level + s.effort_step)
    person = _after(anatomy, chips_a, _obs(posture=0.5), steps=round(5 * RATE))
    assert person.intention[3] == 1.0  # at most full activation
    # Open hand, object ahead: wrist flexion (forward) once the arm is still.
    person = _after(anatomy, chips_a, _obs())
    assert person.phase == "reach"
    assert person.intention[0] > 0 and person.intention[1:].sum() == 0
    # Object behind: wrist extension.
    person = _after(anatomy, chips_a, _obs(x=0.5))
    assert person.intention[1] > 0 and person.intention[0] == 0
    # At the object, settled: grasp.
    person = _after(anatomy, chips_a, _obs(0.30))
    assert person.phase == "grasp" and person.intention[2] == s.grasp_level
    # Lifted: transport towards A (forward), the grasp relaxed with assistance ...
    held = _obs(0.30, posture=0.5, held=True, contact=True)
    person = _after(anatomy, chips_a, held, phase="grasp")
    assert person.phase == "transport"
    assert person.intention[0] > 0 and person.intention[2] == 0
    # ... and kept without it; to B with wrist extension.
    person = _after(anatomy, bottle_b_alone, held, phase="grasp")
    assert person.phase == "transport"
    assert person.intention[1] > 0 and person.intention[0] == 0
    assert person.intention[2] == s.hold_level
    # At the location, settled: release with fingers extension ...
    at_b = _obs(0.05, posture=0.5, held=True, contact=True)
    person = _after(anatomy, bottle_b_alone, at_b, phase="transport")
    assert person.phase == "release" and person.intention[3] >= s.open_level
    assert person.intention[:3].sum() == 0
    # ... pushed out of the zone while releasing: back to transport.
    person = _after(anatomy, bottle_b_alone, _obs(0.2, held=True), phase="release")
    assert person.phase == "transport"
    # Released: return to the start, then done.
    person = _after(anatomy, bottle_b_alone, _obs(0.05), phase="release", steps=5)
    assert person.phase == "return"
    person = _after(anatomy, bottle_b_alone, _obs(0.0), phase="return")
    assert person.phase == "done" and person.intention.sum() == 0
    # A drop during transport ends the carrying.
    person = _after(anatomy, chips_a, _obs(0.40, posture=0.5), phase="transport")
    assert person.phase in ("return", "done")
    assert "return" in [p for _, p in person.transitions]


def test_participant_gives_up_a_failed_grasp(anatomy: Anatomy) -> None:
    s = ParticipantSettings()
    person = ScriptedParticipant(anatomy, TASKS[2], RATE, s, 0)
    person.phase = "grasp"
    for _ in range(round((s.closed_wait_s + 0.2) * RATE)):
        person.update(_obs(0.30, posture=1.0))  # closed, nothing lifted
    assert person.phase == "reopen"
    assert person.intention[3] == s.open_level  # opens the hand ...
    for _ in range(40):
        person.update(_obs(0.30, posture=0.05))
        if person.phase != "reopen":
            break
    assert person.phase == "reach"  # ... then approaches again
    assert [p for _, p in person.transitions] == ["reach", "reopen", "reach"]


def test_participant_reacts_after_its_lag(anatomy: Anatomy) -> None:
    s = ParticipantSettings(tremor_sd=0.0)
    person = ScriptedParticipant(anatomy, TASKS[0], RATE, s, 0)
    person.phase = "grasp"
    lag = round(s.lag_s * RATE)
    for _ in range(lag):
        person.update(_obs(0.30, posture=0.5))
    assert person.phase == "grasp"  # still sees the open hand
    person.update(_obs(0.30, posture=0.5, held=True, contact=True))
    for _ in range(lag):
        assert person.phase == "grasp"
        person.update(_obs(0.30, posture=0.5, held=True, contact=True))
    assert person.phase == "transport"
    # The muscles follow the intention through a first-order response.
    person = ScriptedParticipant(anatomy, TASKS[0], RATE, s, 0)
    person.phase = "grasp"
    for _ in range(round(s.response_tau_s * RATE)):
        person.update(_obs(0.30, posture=0.5))
    assert person.activation[2] == pytest.approx(
        s.grasp_level * (1 - math.exp(-1)), rel=0.05
    )


def test_participant_rejects_other_anatomies() -> None:
    with pytest.raises(ValueError, match="movements"):
        ScriptedParticipant(Anatomy.draw(0, 0), TASKS[0])


# ------------------------------------------------------------- feasibility


def _oracle_trial(task_index: int, pid: int, record: bool = False):
    task = TASKS[task_index]
    anat = Anatomy.draw(pid, 10 + pid, movements=TELEOP_MOVEMENTS)
    person = ScriptedParticipant(anat, task, RATE, random_state=(pid, task_index))
    mapper = SpecMapper(controller_config(RATE, 1.0, task.holding, cutoff_hz=None))
    return run_trial(
        OracleController(mapper, person),
        person,
        World(task),
        RATE,
        120.0,
        method="oracle",
        record=record,
    )


def test_tasks_are_feasible_with_perfect_activations() -> None:
    trials = [_oracle_trial(i, pid) for pid in range(2) for i in range(len(TASKS))]
    successes = sum(t.success for t in trials)
    assert successes >= 0.9 * len(trials)
    assert all(t.decoding_rmse == 0.0 for t in trials)
    times = [t.completion_s for t in trials if t.success]
    assert 4.0 < min(times) and max(times) < 60.0


def test_trial_trace_follows_the_plan() -> None:
    trial = _oracle_trial(4, 0, record=True)  # bottle -> A, with assistance
    assert trial.success and trial.cause == ""
    phases = [p for _, p in trial.trace["transitions"]]
    assert phases == ["reach", "grasp", "transport", "release", "return", "done"]
    tr = trial.trace
    assert tr["intention"].shape == tr["activation"].shape == (len(tr["t"]), 4)
    held = tr["held"]
    assert held.any() and not held[0] and not held[-1]
    assert "holding" in set(tr["hold"].tolist())
    assert trial.lift_s < trial.completion_s <= trial.duration_s
    # Reproducible: same seeds, same trial.
    again = _oracle_trial(4, 0, record=True)
    np.testing.assert_array_equal(again.trace["x"], tr["x"])


# ------------------------------------------------------------------ the study


def _check_counts(rows: list[dict], methods: tuple[str, ...], n_part: int) -> None:
    assert len(rows) == n_part * len(methods) * len(TASKS)
    for m in methods:
        for holding in ("True", "False"):
            sel = [r for r in rows if r["method"] == m and r["holding"] == holding]
            succ = sum(r["success"] == "True" for r in sel)
            fails = sum(r["cause"] in CAUSES for r in sel)
            assert succ + fails == len(sel) > 0
            assert all((r["success"] == "True") == (r["cause"] == "") for r in sel)


def test_study_with_a_python_controller(tmp_path) -> None:
    # Any object with step(frame, contact) and reset() can drive the loop.
    settings = teleop.TeleopSettings(
        n_participants=1,
        methods=("TME", "RR"),
        task_s=25.0,
        max_train=600,
        rr_alphas=(1.0,),
        tme_ranks=((2, 2),),
    )
    result = teleop.run_teleop(settings, controller_factory=SpecController)
    assert len(result.trials) == 16
    assert {t.method for t in result.trials} == {"TME", "RR"}
    assert all(t.steps > 0 for t in result.trials)
    path = teleop.write_csv(result, tmp_path / "trials.csv")
    with path.open() as fh:
        _check_counts(list(csv.DictReader(fh)), ("TME", "RR"), 1)
    table = teleop.table_failures(result)
    assert table.count("\n") == 1 + 4
    assert set(result.traces) == {"TME", "RR"}
    assert result.training[0]["offline_rmse"]["TME"] < 0.5


def test_study_runs_time_dependent_mechanisms() -> None:
    # Drift and coloured noise need the anatomy's clock: each method's session
    # gets one, and the drift reaches the decoder.
    def run(parameters: TMGParameters) -> teleop.TeleopResult:
        settings = teleop.TeleopSettings(
            n_participants=1,
            methods=("RR",),
            tasks=TASKS[:1],
            task_s=15.0,
            max_train=600,
            rr_alphas=(1.0,),
            parameters=parameters,
        )
        return teleop.run_teleop(settings)

    plain = run(TMGParameters())
    drifting = run(TMGParameters(drift_counts_per_min=200.0, pink_noise_counts=20.0))
    assert plain.trials[0].steps > 0 and drifting.trials[0].steps > 0
    assert plain.trials[0].decoding_rmse != drifting.trials[0].decoding_rmse
    # the report names the simulator's set, and what was changed in it
    assert "Simulator: the original parameter set." in teleop.describe(plain)
    assert '"drift_counts_per_min": 200.0' in teleop.describe(drifting)


def test_study_draws_each_participant_with_the_spread(monkeypatch) -> None:
    # participant_spread acts in the teleoperation study as in
    # simulate_participant: one factor per participant, from the mechanisms'
    # own stream of the participant's seed.
    from tme.datasets.tmg import mechanism_seed
    from tme.datasets.tmg.streams import mechanism_rng
    from tme.experiments.teleop import study

    seen = {}

    class Stop(Exception):
        pass

    def capture(anatomy, rng, settings):
        seen[anatomy.participant] = anatomy.parameters
        raise Stop

    monkeypatch.setattr(study, "train_models", capture)
    params = TMGParameters(participant_spread=0.5, drift_counts_per_min=10.0)
    settings = teleop.TeleopSettings(
        n_participants=1, methods=("RR",), parameters=params
    )
    for pid in (0, 1):
        with pytest.raises(Stop):
            study._run_participant(pid, settings, None, None)
        seq = np.random.SeedSequence(0, spawn_key=(pid,))
        spread = mechanism_rng(
            mechanism_seed(np.random.default_rng(seq), pid), "spread"
        )
        assert seen[pid] == params.for_participant(spread)
    assert seen[0] != seen[1] and seen[0] != params


def test_run_teleop_rejects_bad_arguments() -> None:
    with pytest.raises(ValueError, match="methods"):
        teleop.TeleopSettings(1, methods=("GP",))
    with pytest.raises(ValueError, match="n_participants"):
        teleop.TeleopSettings(0)
    with pytest.raises(ValueError, match="task_s"):
        teleop.TeleopSettings(1, task_s=0.0)


def test_package_oracle_maps_like_the_spec() -> None:
    from tme import control

    cfg = controller_config(RATE, 1.0, True, cutoff_hz=None)
    ours = control.CommandMapper(control.ControlConfig.from_dict(cfg))
    spec = SpecMapper(cfg)
    rng = np.random.default_rng(0)
    acts = np.clip(rng.normal(0.3, 0.35, (400, 4)), 0, 1)
    contact = np.repeat(rng.random(40) < 0.5, 10)
    for a, c in zip(acts, contact, strict=True):
        got, want = ours.step(a, bool(c)), spec.step(a, bool(c))
        for key in ("arm_velocity", "hand_rate", "hand_posture"):
            assert getattr(got, key) == pytest.approx(getattr(want, key), abs=1e-12)
        assert got.hold == want.hold


def test_cli_teleop_quick_end_to_end(tmp_path, capsys) -> None:
    from tme.cli import main

    assert main(["teleop", "--quick", "--seed", "1", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for title in ("Success per task", "Failure causes", "Completion time"):
        assert title in out
    with (tmp_path / "teleop_trials.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    _check_counts(rows, teleop.METHODS, 1)
    assert all(int(r["invalid_inputs"]) == 0 for r in rows)
    assert all(int(r["failed_predictions"]) == 0 for r in rows)
    assert all(int(r["steps"]) > 0 for r in rows if r["method"] != "oracle")
    # The failure table's numbers add up too.
    lines = [ln for ln in out.splitlines() if ln.startswith("| ") and " | yes |" in ln]
    lines += [ln for ln in out.splitlines() if ln.startswith("| ") and " | no |" in ln]
    counted = 0
    for ln in lines:
        cells = [c.strip() for c in ln.strip("|").split("|")]
        if cells[0] not in teleop.METHODS or len(cells) != 7:
            continue
        trials, succ, *causes = (int(c) for c in cells[2:])
        assert succ + sum(causes) == trials
        counted += 1
    assert counted == 2 * len(teleop.METHODS)


def test_cli_teleop_errors_are_one_line(capsys) -> None:
    from tme.cli import main

    assert main(["teleop", "--participants", "0", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert "--participants must be an integer >= 1; found 0" in err[0]
