"""Data sets: synthetic generators and the loader of recorded sessions.

:mod:`tme.datasets.shapes`
    Binary 2-D shape images (cross, T-shape, disk, square, triangle) and the
    generator of the 2-D shapes experiment of the TME paper
    (:func:`make_tme_data`).
:mod:`tme.datasets.tmg`
    A simulator of the 8 x 40 tactile bracelet for virtual participants following
    the paper's stimulus protocols (offline and teleoperation), the participant's
    forward model for any activation (:class:`~tme.datasets.tmg.Anatomy`), its
    preprocessing (1 Hz low-pass, centring) and the train/test split of the paper
    (docs/data.md).
:mod:`tme.datasets.recordings`
    Reading and writing recordings laid out as files (docs/data.md).
"""

from __future__ import annotations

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
    "make_tme_data",
    "preprocess",
    "save_recording",
    "shape_image",
    "simulate_participant",
    "simulate_recording",
    "simulate_study",
    "train_test_split",
]
