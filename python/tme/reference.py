"""The reference forward pass of a model file in plain NumPy, from the file alone:
the oracle that the Rust core is tested against (docs/format.md, "Semantics").
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .algebra import dense_weights
from .io import ModelFile, PathLike, read_model

__all__ = ["reference_forward", "reference_predict"]


def reference_forward(
    source: PathLike | bytes | ModelFile, X: ArrayLike
) -> dict[str, NDArray]:
    """Forward pass of a model file in plain NumPy, from the file alone.

    The reference for the Rust core: it folds the CP factors as docs/format.md
    defines the dense weights, with :func:`tme.algebra.dense_weights`.

    Parameters
    ----------
    source : path-like, bytes or ModelFile
    X : array_like of shape (n, *input_shape) or (n, P)

    Returns
    -------
    dict
        ``"gate"`` (n, K) gate/class probabilities (tme, tlr); ``"experts"``
        (n, K, D_out) expert means (tme, trr); ``"prediction"``: (n, D_out) for
        tme/trr, (n, K) probabilities for tlr; ``"covariance"`` (n, D_out, D_out)
        for tme.
    """
    m = source if isinstance(source, ModelFile) else read_model(source)
    p = int(np.prod(m.input_shape))
    x = np.asarray(X, dtype=np.float64).reshape(-1, p) - m.input_mean.reshape(-1)
    out: dict[str, NDArray] = {}
    if m.kind in ("tme", "tlr"):
        v = dense_weights(m.factors("gate"))  # (K, P)
        logits = x @ v.T + m.tensors["gate.bias"]
        logits -= logits.max(axis=1, keepdims=True)
        g = np.exp(logits)
        out["gate"] = g / g.sum(axis=1, keepdims=True)
    if m.kind in ("tme", "trr"):
        mus = []
        for k in range(m.n_experts):
            w = dense_weights(m.factors(f"expert.{k}"))  # (D_out, P)
            mus.append(x @ w.T + m.tensors[f"expert.{k}.bias"])
        out["experts"] = np.stack(mus, axis=1)
    if m.kind == "tlr":
        out["prediction"] = out["gate"]
    elif m.kind == "trr":
        out["prediction"] = out["experts"][:, 0]
    else:
        g, mu = out["gate"], out["experts"]
        y = np.einsum("nk,nkj->nj", g, mu)
        cov = np.stack(
            [m.tensors[f"expert.{k}.covariance"] for k in range(m.n_experts)]
        )
        second = np.einsum("nk,kij->nij", g, cov) + np.einsum(
            "nk,nki,nkj->nij", g, mu, mu
        )
        out["prediction"] = y
        out["covariance"] = second - np.einsum("ni,nj->nij", y, y)
    return out


def reference_predict(source: PathLike | bytes | ModelFile, X: ArrayLike) -> NDArray:
    """``reference_forward(source, X)["prediction"]``: (n, D_out), or class
    probabilities (n, K) for tlr."""
    return reference_forward(source, X)["prediction"]
