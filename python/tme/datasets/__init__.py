"""Data sets: the 2-D shape images and their TME generator (:mod:`.shapes`), random
CP mixtures (:mod:`.cp`), the tactile-myography simulator (:mod:`.tmg`), recording
files (:mod:`.recordings`) and a recorded HD-EMG contraction (:mod:`.hdemg`, not
imported here: it fetches its file from PyPI)."""

from __future__ import annotations

from .cp import make_cp_mixture
from .recordings import load_recording, save_recording
from .shapes import SHAPES, make_tme_data, shape_image
from .tmg import (
    MOVEMENTS,
    OFFLINE_PROTOCOL,
    PHASES,
    TELEOP_MOVEMENTS,
    TELEOP_PROTOCOL,
    Anatomy,
    Protocol,
    Recording,
    TMGParameters,
    lowpass,
    preprocess,
    simulate_participant,
    simulate_recording,
    simulate_study,
    train_test_split,
)

__all__ = [
    "MOVEMENTS",
    "OFFLINE_PROTOCOL",
    "PHASES",
    "SHAPES",
    "TELEOP_MOVEMENTS",
    "TELEOP_PROTOCOL",
    "Anatomy",
    "Protocol",
    "Recording",
    "TMGParameters",
    "load_recording",
    "lowpass",
    "make_cp_mixture",
    "make_tme_data",
    "preprocess",
    "save_recording",
    "shape_image",
    "simulate_participant",
    "simulate_recording",
    "simulate_study",
    "train_test_split",
]
