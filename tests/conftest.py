"""Shared fixtures: small synthetic tensor problems with known answers."""

import numpy as np
import pytest


def low_rank(rng, shape, rank):
    """A random CP tensor of the given rank (dense) and its factors (I_d, R)."""
    factors = [rng.normal(size=(i, rank)) for i in shape]
    dense = factors[0]
    for f in factors[1:]:
        dense = np.einsum("...r,ir->...ir", dense, f)
    return dense.sum(axis=-1), factors


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
