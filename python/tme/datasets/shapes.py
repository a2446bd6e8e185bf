"""Binary shape images (cross, T-shape, disk, square, triangle) at any size, and the
data generator of the 2-D shapes experiment of the TME paper (docs/data.md)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .checks import is_integer
from .seeding import as_generator

__all__ = ["SHAPES", "make_tme_data", "shape_image"]

#: Names accepted by :func:`shape_image`.
SHAPES = ("cross", "t_shape", "disk", "square", "triangle")

#: Image size of the reference coordinates (docs/data.md, shape images).
_REFERENCE_SIZE = 64
#: Smallest image size whose shapes keep their topology.
_MIN_SIZE = 8
#: Largest batch of candidate samples of make_tme_data, in float64 entries.
_MAX_BATCH_ENTRIES = 2**23
#: make_tme_data gives up after this many candidates per requested sample.
_MAX_CANDIDATES_PER_SAMPLE = 1000


def _scaled(value: int, size: int) -> int:
    """Coordinate ``value`` of the 64-pixel reference, scaled to ``size``."""
    return round(value * size / _REFERENCE_SIZE)


def _fill(image: NDArray, rows: tuple[int, int], cols: tuple[int, int]) -> None:
    """Set the scaled rectangle ``rows[0]:rows[1] x cols[0]:cols[1]`` to 1."""
    size = image.shape[0]
    r0, r1 = (_scaled(v, size) for v in rows)
    c0, c1 = (_scaled(v, size) for v in cols)
    image[r0 : max(r1, r0 + 1), c0 : max(c1, c0 + 1)] = 1.0


def shape_image(name: str, size: int = 64) -> NDArray[np.float64]:
    """Binary image of a named shape.

    Parameters
    ----------
    name : {"cross", "t_shape", "disk", "square", "triangle"}
        The shape; its geometry is given in docs/data.md (shape images).
    size : int, default=64
        Side of the square image, at least 8. Coordinates scale linearly with
        ``size`` (``round(v * size / 64)``).

    Returns
    -------
    ndarray of shape (size, size)
        Float64 image, 1.0 inside the shape and 0.0 outside.

    Raises
    ------
    ValueError
        For an unknown ``name`` or a ``size`` that is not an integer >= 8.

    Examples
    --------
    >>> import numpy as np
    >>> from tme.datasets import shape_image
    >>> cross = shape_image("cross")
    >>> cross.shape, int(cross.sum())
    ((64, 64), 357)
    >>> [int(np.linalg.matrix_rank(shape_image(s))) for s in ("cross", "t_shape")]
    [2, 2]
    >>> print("\\n".join("".join("#" if v else "." for v in row)
    ...                  for row in shape_image("t_shape", size=16)[4:12, 4:12]))
    ########
    ########
    ...##...
    ...##...
    ...##...
    ...##...
    ...##...
    ...##...
    """
    if name not in SHAPES:
        raise ValueError(f"name must be one of {SHAPES}; found {name!r}")
    if not is_integer(size) or size < _MIN_SIZE:
        raise ValueError(f"size must be an integer >= {_MIN_SIZE}; found {size!r}")
    size = int(size)
    image = np.zeros((size, size))
    if name == "cross":
        _fill(image, (17, 46), (28, 35))
        _fill(image, (28, 35), (17, 46))
    elif name == "t_shape":
        _fill(image, (17, 46), (28, 35))
        _fill(image, (17, 24), (14, 49))
    elif name == "square":
        _fill(image, (22, 43), (22, 43))
    elif name == "disk":
        centre, radius = _scaled(32, size), _scaled(10, size)
        i = np.arange(size)
        dist2 = (i[:, None] - centre) ** 2 + (i[None, :] - centre) ** 2
        # Integer form of sqrt(dist2) <= radius + 0.5.
        image[4 * dist2 <= (2 * radius + 1) ** 2] = 1.0
    else:  # triangle
        top, stop, centre = _scaled(17, size), _scaled(46, size), _scaled(32, size)
        i = np.arange(size)
        rows = (i >= top) & (i < max(stop, top + 1))
        inside = 2 * np.abs(i[None, :] - centre) <= i[:, None] - top
        image[rows[:, None] & inside] = 1.0
    return image


def make_tme_data(
    gate_weights: ArrayLike,
    expert_weights: ArrayLike,
    n_per_expert: int = 500,
    noise: float = 0.1,
    random_state: Any = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Sample a data set from a tensor mixture of experts (2-D shapes protocol).

    The model has K experts with weight tensors ``W_k``, gate weight tensors
    ``V_k``, and zero biases everywhere:

    1. candidate inputs ``X`` have i.i.d. N(0, 1) entries and the shape of the
       weight tensors;
    2. the gate logits are ``a_k = <V_k, X>``, the gate ``g_k(X) = softmax_k(a)``,
       and a candidate's expert is its most probable gate class
       ``argmax_k a_k`` (the first one on a tie);
    3. candidates are drawn in sequence and, for each expert k, the first
       ``n_per_expert`` candidates assigned to k are kept; the others are
       discarded. The data set thus has ``n = K * n_per_expert`` samples,
       ``n_per_expert`` per expert, returned in the order they were drawn;
    4. ``y = <W_k, X>`` for the assigned expert k, plus Gaussian noise of standard
       deviation ``noise * std(y_clean)``, where ``std(y_clean)`` is the
       (population) standard deviation of the noise-free outputs of the returned
       samples.

    The expert is the gate's most probable class, not a draw from the gate: the
    data follow the "500 samples per class" protocol of the paper's experiment.
    (The authors' demo script instead mixes the experts softly,
    ``y = sum_k g_k(X) <W_k, X>``, with no per-class selection.)

    Parameters
    ----------
    gate_weights : array_like of shape (I_1, ..., I_D) or (K, I_1, ..., I_D)
        Gate weights. One tensor ``V`` (only for K = 2 experts) means the logits
        ``(0, <V, X>)``: ``g_1(X) = sigmoid(<V, X>)``, so ``V`` plays the role of
        the identifiable difference ``V_1 - V_0`` of a fitted gate (the sign
        convention of :meth:`tme.TensorLogisticRegression.decision_function`).
        K tensors give the logits ``<V_k, X>``.
    expert_weights : array_like of shape (K, I_1, ..., I_D)
        Expert weights ``W_k``, K >= 2 (a list of K images works).
    n_per_expert : int, default=500
        Samples kept per expert.
    noise : float, default=0.1
        Noise standard deviation relative to the standard deviation of the
        noise-free outputs; 0 gives noise-free outputs.
    random_state : int, numpy Generator or RandomState, or None, default=None
        Seed of the draws; the same seed gives the same data.

    Returns
    -------
    X : ndarray of shape (n, I_1, ..., I_D)
        Inputs, ``n = K * n_per_expert``.
    y : ndarray of shape (n,)
        Outputs.
    labels : ndarray of shape (n,), dtype int64
        The expert (gate argmax) of each sample.

    Raises
    ------
    ValueError
        For inconsistent shapes, invalid ``n_per_expert`` or ``noise``, non-finite
        weights, or an expert that the gate (almost) never selects (fewer than
        ``n_per_expert`` hits in ``1000 * n`` candidates).

    Examples
    --------
    The 2-D shapes problem: cross gate, disk and T-shape experts.

    >>> import numpy as np
    >>> from tme.datasets import make_tme_data, shape_image
    >>> V = shape_image("cross")
    >>> W = [shape_image("disk"), shape_image("t_shape")]
    >>> X, y, labels = make_tme_data(V, W, n_per_expert=500, random_state=0)
    >>> X.shape, y.shape, np.bincount(labels).tolist()
    ((1000, 64, 64), (1000,), [500, 500])
    >>> a = np.einsum("nij,ij->n", X, V)  # logit of expert 1
    >>> bool(np.all((a > 0) == (labels == 1)))
    True
    >>> clean = np.einsum("nij,nij->n", X, np.stack(W)[labels])
    >>> bool(abs(np.std(y - clean) / np.std(clean) - 0.1) < 0.01)
    True
    """
    W = np.asarray(expert_weights, dtype=np.float64)
    if W.ndim < 2 or W.shape[0] < 2:
        raise ValueError(
            "expert_weights must hold K >= 2 weight tensors, shape (K, I_1, ...); "
            f"found shape {W.shape}"
        )
    k = W.shape[0]
    shape = W.shape[1:]
    V = np.asarray(gate_weights, dtype=np.float64)
    if V.shape == shape:
        if k != 2:
            raise ValueError(
                f"a single gate tensor needs 2 experts; found {k} experts "
                f"(give {k} gate tensors, shape {(k, *shape)})"
            )
        V = np.stack([np.zeros(shape), V])
    elif V.shape != (k, *shape):
        raise ValueError(
            f"gate_weights must have shape {shape} (2 experts) or {(k, *shape)}; "
            f"found {V.shape}"
        )
    if not (np.all(np.isfinite(W)) and np.all(np.isfinite(V))):
        raise ValueError("gate_weights and expert_weights must be finite")
    if not is_integer(n_per_expert) or n_per_expert < 1:
        raise ValueError(
            f"n_per_expert must be an integer >= 1; found {n_per_expert!r}"
        )
    if isinstance(noise, bool) or not np.isfinite(noise) or noise < 0:
        raise ValueError(f"noise must be a finite number >= 0; found {noise!r}")
    n_per_expert = int(n_per_expert)
    rng = as_generator(random_state)

    p = int(np.prod(shape))
    v_flat = V.reshape(k, p).T  # (P, K)
    w_flat = W.reshape(k, p).T
    n_total = k * n_per_expert
    max_rows = max(64, _MAX_BATCH_ENTRIES // p)
    budget = _MAX_CANDIDATES_PER_SAMPLE * n_total
    n_kept = np.zeros(k, dtype=np.int64)  # samples kept per expert
    n_assigned = np.zeros(k, dtype=np.int64)  # candidates per expert, kept or not
    n_drawn = 0
    x_chunks, y_chunks, label_chunks = [], [], []
    while np.any(n_kept < n_per_expert):
        if n_drawn >= budget:
            short = np.flatnonzero(n_kept < n_per_expert)
            raise ValueError(
                f"the gate selects expert(s) {short.tolist()} too rarely: "
                f"{n_kept[short].tolist()} of {n_per_expert} samples after {n_drawn} "
                "candidates"
            )
        # Enough rows to fill the rarest missing class at its observed rate
        # (add-one smoothing), 25 % margin; deterministic given the seed.
        rate = (n_assigned + 1) / (n_drawn + k)
        missing = n_kept < n_per_expert
        want = np.max((n_per_expert - n_kept[missing]) / rate[missing])
        rows = int(min(max_rows, budget - n_drawn, max(64, np.ceil(1.25 * want))))
        candidates = rng.standard_normal((rows, p))
        label = np.argmax(candidates @ v_flat, axis=1)
        onehot = label[:, None] == np.arange(k)
        # Position of each candidate among the samples of its class so far.
        position = n_kept[label] + np.cumsum(onehot, axis=0)[np.arange(rows), label] - 1
        keep = position < n_per_expert
        x_chunks.append(candidates[keep])
        label_chunks.append(label[keep])
        y_chunks.append(np.einsum("np,np->n", candidates[keep], w_flat.T[label[keep]]))
        n_kept += np.count_nonzero(onehot & keep[:, None], axis=0)
        n_assigned += np.count_nonzero(onehot, axis=0)
        n_drawn += rows
    X = np.concatenate(x_chunks).reshape(n_total, *shape)
    labels = np.concatenate(label_chunks).astype(np.int64)
    clean = np.concatenate(y_chunks)
    y = clean + float(noise) * float(np.std(clean)) * rng.standard_normal(n_total)
    return X, y, labels
