"""Tensor algebra for users, in Kolda & Bader's layout (one factor matrix (I_d, R)
per mode): the single-tensor functions of :mod:`tme.algebra`, under their public
name. Kept as a module so that ``tme.tensor.cp_to_tensor`` and friends keep working;
new code can import them from :mod:`tme.algebra`, where they are implemented.
"""

from __future__ import annotations

from .algebra import cp_inner, cp_norm_sq, cp_to_tensor, fold, inner, khatri_rao, unfold

__all__ = [
    "cp_inner",
    "cp_norm_sq",
    "cp_to_tensor",
    "fold",
    "inner",
    "khatri_rao",
    "unfold",
]
