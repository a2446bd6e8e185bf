"""An input-novelty score kept in a model file: a low-rank Gaussian of the inputs
the model was trained on, and the score's quantile on them (docs/control.md, "Input
novelty"; docs/format.md, "Novelty score").

The score of an input ``x`` (centred on the model's ``input.mean``, z = x - m) is
its squared Mahalanobis distance under the probabilistic PCA of the training inputs:

    s(x) = sum_i (u_i . z)^2 / lambda_i + (|z|^2 - sum_i (u_i . z)^2) / sigma2

with the ``q`` leading principal directions ``u_i`` of the centred training inputs,
their variances ``lambda_i``, and the mean variance ``sigma2`` of every other
direction (the maximum-likelihood estimate of probabilistic PCA). The controller
computes it each step (``tme_core::Novelty::score``, O(q P)) and flags an input whose
score exceeds the stored quantile.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .io import model_bytes, read_model
from .validation import finite_array

__all__ = ["Novelty", "fit_novelty", "novelty_of", "with_novelty"]

#: Tensor names of the score in a model file.
TENSORS = ("novelty.basis", "novelty.variance", "novelty.residual", "novelty.threshold")


@dataclass(frozen=True)
class Novelty:
    """A low-rank Gaussian of a model's inputs and the threshold of its score.

    Attributes
    ----------
    basis : ndarray of shape (q, *input_shape)
        Orthonormal principal directions of the centred training inputs.
    variance : ndarray of shape (q,)
        Their variances.
    residual : float
        The mean variance of every other direction.
    threshold : float
        The score's ``quantile`` on the training inputs.
    """

    basis: NDArray[np.float64]
    variance: NDArray[np.float64]
    residual: float
    threshold: float

    def score(self, X: ArrayLike, mean: ArrayLike | None = None) -> NDArray[np.float64]:
        """The score of each sample of ``X`` (shape (n, *input_shape)), centred on
        ``mean`` (default zeros): what the controller computes, in NumPy.

        Examples
        --------
        >>> import numpy as np
        >>> from tme.novelty import fit_novelty
        >>> rng = np.random.default_rng(0)
        >>> X = rng.normal(size=(2000, 4, 5))
        >>> nov = fit_novelty(X, n_components=3, quantile=0.99)
        >>> far = nov.score(10 * X[:100])
        >>> flagged = np.mean(nov.score(X) > nov.threshold)
        >>> bool(flagged < 0.02), bool(far.min() > nov.threshold)
        (True, True)
        """
        q = len(self.variance)
        z = finite_array("X", X)
        flat = z.reshape(len(z), -1)
        if mean is not None:
            flat = flat - np.asarray(mean, dtype=np.float64).reshape(-1)
        u = self.basis.reshape(q, -1)
        if flat.shape[1] != u.shape[1]:
            raise ValueError(
                f"X must have samples of {u.shape[1]} values (shape "
                f"{self.basis.shape[1:]}); found {z.shape[1:]}"
            )
        proj = flat @ u.T
        explained = np.sum(proj**2, axis=1)
        rest = np.maximum(np.sum(flat**2, axis=1) - explained, 0.0)
        return np.sum(proj**2 / self.variance, axis=1) + rest / self.residual


def fit_novelty(
    X: ArrayLike,
    mean: ArrayLike | None = None,
    n_components: int = 8,
    quantile: float = 0.999,
) -> Novelty:
    """The low-rank Gaussian of ``X`` and the ``quantile`` of its score on ``X``.

    Parameters
    ----------
    X : array of shape (n, *input_shape)
        The training inputs, in the model's input space (as the controller feeds
        it: filtered and scaled as the model's training inputs were).
    mean : array of input_shape, optional
        The centring (the model's ``input.mean``); default the mean of ``X``.
    n_components : int, default=8
        q, the directions kept: 1 <= q < the number of values per sample, and
        fewer than the samples.
    quantile : float, default=0.999
        In (0, 1): the share of training inputs whose score is at most the
        threshold. With 0.999, a stationary stream of training-like inputs is
        flagged about once per 1000 steps.

    Returns
    -------
    Novelty
    """
    x = finite_array("X", X)
    if x.ndim < 2:
        raise ValueError(f"X must have shape (n, *input_shape); found {x.shape}")
    n, p = len(x), int(np.prod(x.shape[1:]))
    q = n_components
    if isinstance(q, bool) or not isinstance(q, int | np.integer) or not 1 <= q < p:
        raise ValueError(
            f"n_components must be an integer from 1 to {p - 1} (below the {p} "
            f"values of a sample); found {n_components!r}"
        )
    if n <= q:
        raise ValueError(f"X needs more than n_components = {q} samples; found {n}")
    if not (isinstance(quantile, float | int) and 0 < quantile < 1):
        raise ValueError(f"quantile must be in (0, 1); found {quantile!r}")
    flat = x.reshape(n, p)
    m = flat.mean(axis=0) if mean is None else finite_array("mean", mean).reshape(-1)
    if m.shape != (p,):
        raise ValueError(f"mean must have {p} values; found {m.size}")
    z = flat - m
    _, s, vt = np.linalg.svd(z, full_matrices=False)
    var = s**2 / n
    total = float(np.sum(z**2)) / n
    lam = var[:q]
    if lam[-1] <= 0:
        raise ValueError(
            f"X spans fewer than n_components = {q} directions: choose fewer"
        )
    residual = (total - float(lam.sum())) / (p - q)
    # the inputs may span only q directions: a floor keeps the score finite
    residual = max(residual, 1e-12 * total / p)
    nov = Novelty(vt[:q].reshape(q, *x.shape[1:]), lam, residual, 1.0)
    threshold = float(np.quantile(nov.score(z.reshape(x.shape)), quantile))
    return Novelty(nov.basis, lam, residual, threshold)


def with_novelty(
    model: Any,
    X: ArrayLike,
    n_components: int = 8,
    quantile: float = 0.999,
) -> bytes:
    """The model file with the novelty score of its training inputs kept in it.

    Parameters
    ----------
    model : estimator, bytes or path
        A fitted estimator or its model file (any kind).
    X : array of shape (n, *input_shape)
        The inputs the model was trained on, in its input space.
    n_components, quantile
        As in :func:`fit_novelty`; the centring is the file's ``input.mean``.

    Returns
    -------
    bytes
        The same model file with tensors ``novelty.basis``, ``novelty.variance``,
        ``novelty.residual`` and ``novelty.threshold`` and metadata ``novelty``
        (JSON: ``n_components``, ``quantile``, ``n_samples``). Prediction is
        unchanged; a controller with ``"novelty": {...}`` in its configuration
        scores every input.

    Examples
    --------
    >>> import numpy as np, tme
    >>> from tme.novelty import novelty_of, with_novelty
    >>> rng = np.random.default_rng(0)
    >>> X, y = rng.normal(size=(500, 2, 3)), rng.normal(size=500)
    >>> data = with_novelty(tme.TensorRidge().fit(X, y), X, n_components=2)
    >>> nov = novelty_of(data)
    >>> nov.basis.shape, bool(np.mean(nov.score(X) <= nov.threshold) >= 0.99)
    ((2, 2, 3), True)
    """
    m = read_model(model.to_bytes() if hasattr(model, "to_bytes") else model)
    x = finite_array("X", X)
    if tuple(x.shape[1:]) != tuple(m.input_shape):
        raise ValueError(
            f"X must have shape (n, {', '.join(map(str, m.input_shape))}) (the "
            f"model's input shape); found {x.shape}"
        )
    nov = fit_novelty(x, m.input_mean, n_components, quantile)
    tensors = dict(m.tensors)
    tensors["novelty.basis"] = nov.basis
    tensors["novelty.variance"] = nov.variance
    tensors["novelty.residual"] = np.array([nov.residual])
    tensors["novelty.threshold"] = np.array([nov.threshold])
    metadata = dict(m.metadata)
    metadata["novelty"] = json.dumps(
        {"n_components": n_components, "quantile": quantile, "n_samples": len(x)}
    )
    data = model_bytes(tensors, metadata)
    read_model(data)  # through the one reader
    return data


def novelty_of(model: Any) -> Novelty | None:
    """The novelty score a model file keeps (:func:`with_novelty`), or None."""
    m = read_model(model.to_bytes() if hasattr(model, "to_bytes") else model)
    t = m.tensors
    if "novelty.basis" not in t:
        return None
    return Novelty(
        t["novelty.basis"],
        t["novelty.variance"],
        float(t["novelty.residual"][0]),
        float(t["novelty.threshold"][0]),
    )
