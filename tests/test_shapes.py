"""Tests of tme.datasets.shapes: shape images and the TME data generator."""

from __future__ import annotations

import doctest

import numpy as np
import pytest
from tme.datasets import SHAPES, make_tme_data, shape_image
from tme.datasets import shapes as shapes_module

# ------------------------------------------------------------------ shape images


def test_docstring_examples_run() -> None:
    result = doctest.testmod(shapes_module, optionflags=doctest.ELLIPSIS)
    assert result.attempted >= 8
    assert result.failed == 0


@pytest.mark.parametrize("name", SHAPES)
@pytest.mark.parametrize("size", [8, 16, 32, 64, 100, 128])
def test_images_are_binary_and_non_empty(name: str, size: int) -> None:
    image = shape_image(name, size)
    assert image.shape == (size, size)
    assert image.dtype == np.float64
    assert set(np.unique(image).tolist()) == {0.0, 1.0}


def test_reference_geometry_at_64() -> None:
    cross = np.zeros((64, 64))
    cross[17:46, 28:35] = 1
    cross[28:35, 17:46] = 1
    np.testing.assert_array_equal(shape_image("cross"), cross)
    tee = np.zeros((64, 64))
    tee[17:46, 28:35] = 1
    tee[17:24, 14:49] = 1
    np.testing.assert_array_equal(shape_image("t_shape"), tee)
    i, j = np.indices((64, 64))
    disk = (np.hypot(i - 32, j - 32) <= 10.5).astype(float)
    np.testing.assert_array_equal(shape_image("disk"), disk)
    square = np.zeros((64, 64))
    square[22:43, 22:43] = 1
    np.testing.assert_array_equal(shape_image("square"), square)
    triangle = shape_image("triangle")
    assert np.flatnonzero(triangle.any(axis=1)).tolist() == list(range(17, 46))
    assert np.flatnonzero(triangle[17]).tolist() == [32]
    assert np.flatnonzero(triangle[45]).tolist() == list(range(18, 47))


def test_ranks() -> None:
    assert np.linalg.matrix_rank(shape_image("cross")) == 2
    assert np.linalg.matrix_rank(shape_image("t_shape")) == 2
    assert np.linalg.matrix_rank(shape_image("square")) == 1
    assert np.linalg.matrix_rank(shape_image("disk")) > 3
    assert np.linalg.matrix_rank(shape_image("triangle")) > 3


@pytest.mark.parametrize("name", SHAPES)
@pytest.mark.parametrize("small", [32, 64])
def test_sizes_scale(name: str, small: int) -> None:
    coarse = shape_image(name, small)
    fine = shape_image(name, 2 * small)
    # Area scales with the square of the size.
    assert fine.sum() / coarse.sum() == pytest.approx(4.0, rel=0.15)
    # The fine image averaged over 2 x 2 blocks is the coarse one, up to edges.
    pooled = fine.reshape(small, 2, small, 2).mean(axis=(1, 3)) >= 0.5
    inside = coarse > 0
    assert (pooled & inside).sum() / (pooled | inside).sum() > 0.9

    # Same centre of mass, in units of the image size.
    def centre(im: np.ndarray) -> np.ndarray:
        return (np.argwhere(im > 0) + 0.5).mean(axis=0) / im.shape[0]

    np.testing.assert_allclose(centre(fine), centre(coarse), atol=0.02)


@pytest.mark.parametrize(
    "kwargs",
    [{"name": "star"}, {"name": "cross", "size": 7}, {"name": "cross", "size": 32.0}],
)
def test_shape_image_rejects_bad_arguments(kwargs: dict) -> None:
    with pytest.raises(ValueError, match=r"name|size"):
        shape_image(**kwargs)


# ----------------------------------------------------------------- data generator


def _shapes_problem(n_per_expert: int, seed: int, noise: float = 0.1):
    gate = shape_image("cross")
    experts = np.stack([shape_image("disk"), shape_image("t_shape")])
    X, y, labels = make_tme_data(gate, experts, n_per_expert, noise, random_state=seed)
    return gate, experts, X, y, labels


def test_counts_shapes_and_dtypes() -> None:
    _, _, X, y, labels = _shapes_problem(300, seed=0)
    assert X.shape == (600, 64, 64) and X.dtype == np.float64
    assert y.shape == (600,) and y.dtype == np.float64
    assert labels.shape == (600,) and labels.dtype == np.int64
    assert np.bincount(labels, minlength=2).tolist() == [300, 300]


def test_inputs_are_standard_normal() -> None:
    _, _, X, _, _ = _shapes_problem(200, seed=1)
    n = X.size
    # Mean and variance of n i.i.d. N(0, 1) values: standard errors 1/sqrt(n) and
    # sqrt(2/n); 5 standard errors.
    assert abs(X.mean()) < 5 / np.sqrt(n)
    assert abs(X.var() - 1.0) < 5 * np.sqrt(2 / n)


def test_labels_agree_with_argmax_gate_single_tensor() -> None:
    gate, _, X, _, labels = _shapes_problem(250, seed=2)
    logit = np.einsum("nij,ij->n", X, gate)  # logits (0, <V, X>)
    np.testing.assert_array_equal(labels, (logit > 0).astype(np.int64))


def test_labels_agree_with_argmax_gate_k_tensors() -> None:
    rng = np.random.default_rng(5)
    gate = rng.normal(size=(3, 4, 6))
    experts = rng.normal(size=(3, 4, 6))
    X, _, labels = make_tme_data(gate, experts, 150, 0.2, random_state=7)
    assert np.bincount(labels, minlength=3).tolist() == [150, 150, 150]
    logits = np.einsum("nij,kij->nk", X, gate)
    np.testing.assert_array_equal(labels, np.argmax(logits, axis=1))


def test_outputs_follow_the_assigned_expert_and_noise_level() -> None:
    for noise in (0.1, 0.5):
        _, experts, X, y, labels = _shapes_problem(500, seed=3, noise=noise)
        clean = np.einsum("nij,nij->n", X, experts[labels])
        n = len(y)
        ratio = np.std(y - clean) / np.std(clean)
        # Sample std of n Gaussian values: relative standard error 1/sqrt(2n);
        # allow 5 standard errors.
        assert ratio == pytest.approx(noise, rel=5 / np.sqrt(2 * n))
        # The noise is independent of the expert and centred.
        assert abs(np.mean(y - clean)) < 5 * noise * np.std(clean) / np.sqrt(n)


def test_noise_free() -> None:
    _, experts, X, y, labels = _shapes_problem(50, seed=4, noise=0.0)
    np.testing.assert_allclose(y, np.einsum("nij,nij->n", X, experts[labels]))


def test_reproducible() -> None:
    a = _shapes_problem(100, seed=11)[2:]
    b = _shapes_problem(100, seed=11)[2:]
    c = _shapes_problem(100, seed=12)[2:]
    for u, v in zip(a, b, strict=True):
        np.testing.assert_array_equal(u, v)
    assert not np.array_equal(a[0], c[0])
    gen = make_tme_data(
        shape_image("cross", 16),
        [shape_image("disk", 16), shape_image("t_shape", 16)],
        20,
        random_state=np.random.default_rng(3),
    )
    again = make_tme_data(
        shape_image("cross", 16),
        [shape_image("disk", 16), shape_image("t_shape", 16)],
        20,
        random_state=np.random.default_rng(3),
    )
    np.testing.assert_array_equal(gen[0], again[0])


def test_unbalanced_gate_still_fills_every_class() -> None:
    # Class 2 wins the argmax only for a small fraction of the candidates.
    rng = np.random.default_rng(0)
    g, u = rng.normal(size=(2, 5, 5))
    gate = np.stack([np.zeros((5, 5)), g, 0.9 * g + 0.02 * u])  # class 2: ~4 %
    experts = rng.normal(size=(3, 5, 5))
    X, _, labels = make_tme_data(gate, experts, 40, random_state=1)
    assert np.bincount(labels, minlength=3).tolist() == [40, 40, 40]
    np.testing.assert_array_equal(
        labels, np.argmax(np.einsum("nij,kij->nk", X, gate), axis=1)
    )


def test_expert_never_selected_is_an_error() -> None:
    gate = np.stack([np.zeros((3, 3)), np.zeros((3, 3))])  # ties -> class 0
    experts = np.ones((2, 3, 3))
    with pytest.raises(ValueError, match=r"expert\(s\) \[1\]"):
        make_tme_data(gate, experts, 2, random_state=0)


@pytest.mark.parametrize(
    ("gate_shape", "expert_shape", "match"),
    [
        ((4, 4), (1, 4, 4), "K >= 2"),
        ((4,), (4,), "K >= 2"),
        ((4, 4), (3, 4, 4), "single gate tensor"),
        ((2, 4, 5), (2, 4, 4), "gate_weights must have shape"),
    ],
)
def test_make_tme_data_rejects_bad_shapes(gate_shape, expert_shape, match) -> None:
    with pytest.raises(ValueError, match=match):
        make_tme_data(np.ones(gate_shape), np.ones(expert_shape), 5)


@pytest.mark.parametrize(
    "kwargs",
    [{"n_per_expert": 0}, {"n_per_expert": 2.0}, {"noise": -0.1}, {"noise": np.nan}],
)
def test_make_tme_data_rejects_bad_parameters(kwargs: dict) -> None:
    with pytest.raises(ValueError, match=r"n_per_expert|noise"):
        make_tme_data(
            np.ones((3, 3)), np.ones((2, 3, 3)), **{"n_per_expert": 5, **kwargs}
        )
