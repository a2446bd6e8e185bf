"""Synthetic data sets for tests, examples and benchmarks.

:mod:`tme.datasets.shapes`
    Binary 2-D shape images (cross, T-shape, disk, square, triangle) and the
    generator of the 2-D shapes experiment of the TME paper
    (:func:`make_tme_data`).
"""

from __future__ import annotations

from .shapes import SHAPES, make_tme_data, shape_image

__all__ = ["SHAPES", "make_tme_data", "shape_image"]
