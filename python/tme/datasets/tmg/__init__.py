"""Simulated tactile myography (TMG): virtual participants wearing the paper's
320-taxel bracelet, its stimulus protocols and preprocessing (docs/data.md)."""

from __future__ import annotations

from ..seeding import participant_rng
from .anatomy import Anatomy
from .bracelet import ADC_MAX, N_ALONG, N_AROUND, N_TAXELS, torus_bumps
from .effort import effort_activation
from .movements import MOVEMENTS, NOMINAL_CENTRES, TELEOP_MOVEMENTS
from .parameters import (
    CALIBRATED,
    MECHANISM_GROUPS,
    SIMULATORS,
    TMGParameters,
    describe_simulator,
    nearest_simulator,
)
from .preprocessing import lowpass, preprocess, train_test_split
from .protocol import (
    ACTIVATION_S,
    CYCLE_S,
    N_REPETITIONS,
    OFFLINE_PROTOCOL,
    PHASES,
    RELAXATION_S,
    TELEOP_PROTOCOL,
    TRANSITION_S,
    Protocol,
    cycle_profile,
)
from .recording import Recording
from .redonning import (
    CALIBRATION_PROTOCOL,
    Donning,
    redon,
    simulate_calibration,
    simulate_redonned,
)
from .simulate import (
    draw_participant,
    participant_activation,
    simulate_participant,
    simulate_recording,
    simulate_study,
)
from .streams import mechanism_seed

__all__ = [
    "ACTIVATION_S",
    "ADC_MAX",
    "CALIBRATED",
    "CALIBRATION_PROTOCOL",
    "CYCLE_S",
    "MECHANISM_GROUPS",
    "MOVEMENTS",
    "NOMINAL_CENTRES",
    "N_ALONG",
    "N_AROUND",
    "N_REPETITIONS",
    "N_TAXELS",
    "OFFLINE_PROTOCOL",
    "PHASES",
    "RELAXATION_S",
    "SIMULATORS",
    "TELEOP_MOVEMENTS",
    "TELEOP_PROTOCOL",
    "TRANSITION_S",
    "Anatomy",
    "Donning",
    "Protocol",
    "Recording",
    "TMGParameters",
    "cycle_profile",
    "describe_simulator",
    "draw_participant",
    "effort_activation",
    "lowpass",
    "mechanism_seed",
    "nearest_simulator",
    "participant_activation",
    "participant_rng",
    "preprocess",
    "redon",
    "simulate_calibration",
    "simulate_participant",
    "simulate_recording",
    "simulate_redonned",
    "simulate_study",
    "torus_bumps",
    "train_test_split",
]
