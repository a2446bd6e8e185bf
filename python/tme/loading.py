"""Loading model files as fitted estimators: the table from a file's kind to the
estimator class that rebuilds it.
"""

from __future__ import annotations

from typing import Any

from .io import ModelFile, PathLike, read_model
from .logistic import TensorLogisticRegression
from .mixture import TensorMixtureOfExperts
from .ridge import TensorRidge

__all__ = ["MODEL_CLASSES", "from_model_file", "load"]

#: The estimator class of each kind of model file (docs/format.md, `model`).
MODEL_CLASSES: dict[str, Any] = {
    "trr": TensorRidge,
    "tlr": TensorLogisticRegression,
    "tme": TensorMixtureOfExperts,
}


def from_model_file(m: ModelFile) -> Any:
    """Rebuild the fitted estimator that a validated :class:`tme.io.ModelFile`
    describes.

    Parameters
    ----------
    m : ModelFile

    Returns
    -------
    TensorRidge, TensorLogisticRegression or TensorMixtureOfExperts
    """
    return MODEL_CLASSES[m.kind].from_model_file(m)


def load(path: PathLike) -> Any:
    """Load a model file as a fitted estimator.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    TensorRidge, TensorLogisticRegression or TensorMixtureOfExperts
        Its predictions equal those of the estimator that was saved, exactly.

    Examples
    --------
    >>> import numpy as np, tempfile, os, tme
    >>> X, y = np.random.default_rng(0).normal(size=(50, 2, 3)), np.arange(50.0)
    >>> model = tme.TensorRidge().fit(X, y)
    >>> path = os.path.join(tempfile.mkdtemp(), "trr.tme")
    >>> _ = model.save(path)
    >>> bool(np.array_equal(tme.load(path).predict(X), model.predict(X)))
    True
    """
    return from_model_file(read_model(path))
