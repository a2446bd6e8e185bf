"""Non-separable deformation and forearm rotation (groups ``deformation`` and
``rotation`` of ``MECHANISM_GROUPS``): pressure patterns that change shape and place
with the activation (docs/data.md, "Parameters")."""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .bracelet import N_AROUND, N_TAXELS, torus_bumps
from .parameters import TMGParameters
from .streams import mechanism_rng

__all__ = [
    "ROTATING_MOVEMENTS",
    "Deformation",
    "deformed_rise",
    "draw_deformation",
]

#: Movements whose activation rotates the forearm under the bracelet (by name). A
#: movement set without any of them gets one movement drawn per participant.
ROTATING_MOVEMENTS = ("wrist_supination",)
#: Offset (columns around) of a movement's pressure drop: half a turn, the
#: antagonist side (*assumed*).
NEGATIVE_OFFSET = N_AROUND / 2
# Frames per chunk of the vectorised bump computation (memory bound).
_CHUNK = 256


class Deformation(NamedTuple):
    """A participant's draws for the deformation and rotation mechanisms."""

    sub_offsets: NDArray[np.float64]
    """(n_movements, k, 2) offsets (rows, columns) of the recruited sub-bumps."""
    sub_widths: NDArray[np.float64]
    """(n_movements, k) width of each sub-bump relative to its movement's."""
    sub_amplitudes: NDArray[np.float64]
    """(n_movements, k) peak of each sub-bump relative to its movement's."""
    thresholds: NDArray[np.float64]
    """(n_movements, k) activation above which a sub-bump is recruited."""
    rotating: NDArray[np.bool_]
    """(n_movements,) whether a movement rotates the forearm."""


def draw_deformation(
    movements: Sequence[str],
    widths: NDArray[np.float64],
    parameters: TMGParameters,
    root: np.random.SeedSequence,
) -> Deformation:
    """Draw the sub-bumps (``recruitment_components`` per movement) and the
    rotating movements, each from its own stream.

    Sub-bump ``k`` of movement ``j`` sits at ``N(0, widths_j)`` taxels from the
    centre (rows and columns), has ``U(0.4, 0.7)`` times the width and ``U(0.2,
    0.5)`` times the peak, and a threshold ``U(0.2, 0.8)``.
    """
    m = len(movements)
    k = int(parameters.recruitment_components)
    rng = mechanism_rng(root, "recruitment")
    offsets = rng.normal(0.0, 1.0, (m, k, 2)) * widths[:, None, None]
    sub_widths = rng.uniform(0.4, 0.7, (m, k))
    sub_amplitudes = rng.uniform(0.2, 0.5, (m, k))
    thresholds = rng.uniform(0.2, 0.8, (m, k))
    rotating = np.array([name in ROTATING_MOVEMENTS for name in movements])
    if not rotating.any():
        rotating[mechanism_rng(root, "rotation").integers(m)] = True
    return Deformation(offsets, sub_widths, sub_amplitudes, thresholds, rotating)


def deformed_rise(
    centres: NDArray[np.float64],
    widths: NDArray[np.float64],
    amplitudes: NDArray[np.float64],
    draws: Deformation,
    parameters: TMGParameters,
    activation: NDArray[np.float64],
    response: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Pressure rise (n, 320) of patterns that move and change with the activation.

    For frame ``i`` and movement ``j``, with ``u = max(activation_ij, 0)`` and
    ``r = response_ij`` (crosstalk and saturation applied, fatigue included):

    - the whole pattern turns around by ``supination_taxels * sum of the rotating
      movements' activations``;
    - the main bump, of peak ``amplitudes_j * r``, moves around by
      ``pattern_shift_taxels * u`` and widens by ``1 + pattern_widen * u``;
    - each sub-bump (same shift and widening) adds ``amplitudes_j * relative peak
      * r * clip((u - threshold) / (1 - threshold), 0, 1)``;
    - the pressure drop, ``negative_loading * amplitudes_j * r``, is the main bump
      moved half a turn around.
    """
    p = parameters
    a = np.asarray(activation, dtype=np.float64)
    n, m = a.shape
    u = np.maximum(a, 0.0)
    turn = p.supination_taxels * a[:, draws.rotating].sum(axis=1)  # (n,)
    col = centres[None, :, 1] + p.pattern_shift_taxels * u + turn[:, None]
    grow = 1.0 + p.pattern_widen * u  # (n, m)
    row = np.broadcast_to(centres[None, :, 0], (n, m))
    peak = amplitudes[None, :] * response  # (n, m)
    parts_c = [np.stack([row, col], axis=-1)]  # each (n, m, 2)
    parts_w = [widths[None, :] * grow]
    parts_a = [peak]
    if p.negative_loading > 0:
        parts_c.append(np.stack([row, col + NEGATIVE_OFFSET], axis=-1))
        parts_w.append(parts_w[0])
        parts_a.append(-p.negative_loading * peak)
    for k in range(draws.thresholds.shape[1]):
        off = draws.sub_offsets[:, k, :]
        parts_c.append(np.stack([row + off[:, 0], col + off[:, 1]], axis=-1))
        parts_w.append(widths[None, :] * draws.sub_widths[:, k] * grow)
        th = draws.thresholds[:, k]
        recruit = np.clip((u - th) / (1.0 - th), 0.0, 1.0)
        parts_a.append(peak * draws.sub_amplitudes[:, k] * recruit)
    c_all = np.concatenate(parts_c, axis=1)  # (n, b, 2)
    w_all = np.concatenate(parts_w, axis=1)  # (n, b)
    a_all = np.concatenate(parts_a, axis=1)  # (n, b)
    b = c_all.shape[1]
    rise = np.empty((n, N_TAXELS))
    for start in range(0, n, _CHUNK):
        stop = min(start + _CHUNK, n)
        bumps = torus_bumps(
            c_all[start:stop].reshape(-1, 2), w_all[start:stop].reshape(-1)
        ).reshape(stop - start, b, N_TAXELS)
        rise[start:stop] = np.einsum("ib,ibx->ix", a_all[start:stop], bumps)
    return rise
