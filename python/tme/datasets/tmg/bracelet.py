"""The bracelet's taxel grid: an 8 x 40 torus around the forearm read in 12-bit
counts, and the smooth bumps that the simulator draws on it (docs/data.md)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["ADC_MAX", "N_ALONG", "N_AROUND", "N_TAXELS", "torus_bumps"]

#: Taxel rows along the forearm (axis 0 of a frame).
N_ALONG = 8
#: Taxel columns around the forearm (axis 1 of a frame, circular).
N_AROUND = 40
#: Taxels of a frame; flattened frames are in C order (``40 * row + column``).
N_TAXELS = N_ALONG * N_AROUND
#: Largest 12-bit count.
ADC_MAX = 4095


def torus_bumps(
    centres: NDArray[np.float64], widths: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Unit-peak bumps on the torus, shape (len(centres), 8, 40).

    Around the forearm the Gaussian is wrapped (summed over the neighbouring turns)
    so that the bump is smooth and periodic across column 39 -> 0.
    """
    rows = np.arange(N_ALONG, dtype=np.float64)
    cols = np.arange(N_AROUND, dtype=np.float64)
    d_row = rows[None, :] - centres[:, 0:1]
    d_col = cols[None, :] - centres[:, 1:2]
    w = widths[:, None]
    along = np.exp(-0.5 * (d_row / w) ** 2)
    around = np.zeros_like(d_col)
    for k in (-1, 0, 1):
        around += np.exp(-0.5 * ((d_col + k * N_AROUND) / w) ** 2)
    return along[:, :, None] * around[:, None, :]
