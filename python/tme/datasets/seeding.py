"""Random sources of the data sets: a NumPy Generator from any ``random_state``, and
the stream of one participant, the same alone or within a study (docs/data.md)."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["as_generator", "participant_rng"]


def _seed_of(random_state: Any) -> Any:
    """``random_state``, or for a legacy RandomState an integer seed drawn from it."""
    if isinstance(random_state, np.random.RandomState):
        return int(random_state.randint(2**31 - 1))
    return random_state


def as_generator(random_state: Any) -> np.random.Generator:
    """A Generator from a seed, a Generator (returned as is) or a RandomState."""
    return np.random.default_rng(_seed_of(random_state))


def participant_rng(random_state: Any, participant: int) -> np.random.Generator:
    """Generator of one participant: seeds give independent streams per participant.

    A Generator is returned as is. A seed (or None, fresh entropy) is keyed by the
    participant, ``SeedSequence(seed, spawn_key=(participant,))``, so participant
    ``p`` is the same whether it is simulated alone or within a study.
    """
    if isinstance(random_state, np.random.Generator):
        return random_state
    return np.random.default_rng(
        np.random.SeedSequence(entropy=_seed_of(random_state), spawn_key=(participant,))
    )
