"""Random streams of the simulator's switchable mechanisms: independent of the
participant's main stream, so that switching a mechanism on or off changes no other
draw (docs/data.md, "Parameters")."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["TAGS", "mechanism_rng", "mechanism_seed"]

# Spawn-key element that marks the mechanisms' streams; the teleoperation study keys
# its own streams with (participant, 1) and (participant, 2, task).
_MARK = 7_317
#: One tag per stream: the draws of one mechanism never move another's.
TAGS: dict[str, int] = {
    "gain": 1,
    "jitter": 2,
    "ramp": 3,
    "recruitment": 10,
    "rotation": 11,
    "drift": 20,
    "taxel_gain": 30,
    "broken": 31,
    "pink": 32,
    "spike_count": 33,
    "spike_place": 34,
    "spread": 40,
    "donning": 50,
}


def mechanism_seed(random_state: Any, participant: int = 0) -> np.random.SeedSequence:
    """The root of the mechanisms' streams for a participant's random source.

    A Generator built on a SeedSequence (as :func:`participant_rng` builds them) gives
    that SeedSequence, whatever the Generator has drawn; an integer seed gives
    ``SeedSequence(seed, spawn_key=(participant,))``, the same root. Nothing is drawn
    from ``random_state``. Anything else (None, a legacy RandomState, a Generator
    without a SeedSequence) gives the fixed root ``SeedSequence(0,
    spawn_key=(participant,))``.
    """
    if isinstance(random_state, np.random.Generator):
        seq = getattr(random_state.bit_generator, "seed_seq", None)
        if isinstance(seq, np.random.SeedSequence):
            return seq
    elif isinstance(random_state, (int, np.integer)) and not isinstance(
        random_state, bool
    ):
        return np.random.SeedSequence(int(random_state), spawn_key=(participant,))
    return np.random.SeedSequence(0, spawn_key=(participant,))


def mechanism_rng(root: np.random.SeedSequence, tag: str) -> np.random.Generator:
    """The Generator of one mechanism's draws, a child of ``root`` keyed by ``tag``."""
    seq = np.random.SeedSequence(
        root.entropy, spawn_key=(*root.spawn_key, _MARK, TAGS[tag])
    )
    return np.random.default_rng(seq)
