"""tme: tensor-variate mixture of experts.

Training (NumPy/SciPy, scikit-learn estimators) of tensor ridge regression, tensor
logistic regression and the tensor mixture of experts, saved as one model file that
the Rust core (``tme._core``) loads for real-time prediction.

The estimators, and with them scikit-learn and SciPy, are imported on first use, so
that a process that only predicts (:mod:`tme.runtime`) does not pay for them.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from . import exceptions, io
from .exceptions import *  # noqa: F403
from .io import read_model

if TYPE_CHECKING:
    from . import algebra, tensor
    from ._core import Predictor
    from .loading import load
    from .logistic import TensorLogisticRegression
    from .mixture import TensorMixtureOfExperts
    from .reference import reference_forward, reference_predict
    from .ridge import TensorRidge

    __version__: str

#: Names imported on first use, and the module that holds each.
_LAZY = {
    "Predictor": "._core",
    "TensorLogisticRegression": ".logistic",
    "TensorMixtureOfExperts": ".mixture",
    "TensorRidge": ".ridge",
    "load": ".loading",
    "reference_forward": ".reference",
    "reference_predict": ".reference",
}
_LAZY_MODULES = ("algebra", "tensor")

# The exceptions and warnings are exported under their names in exceptions.__all__.
__all__ = [
    *exceptions.__all__,
    "Predictor",
    "TensorLogisticRegression",
    "TensorMixtureOfExperts",
    "TensorRidge",
    "__version__",
    "algebra",
    "io",
    "load",
    "read_model",
    "reference_forward",
    "reference_predict",
    "tensor",
]


def __getattr__(name: str) -> Any:
    # The compiled module is only needed for prediction (importing tme for
    # training works without it), and the estimators only for training.
    if name == "__version__":
        value: Any = io.package_version()
    elif name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name], __name__), name)
    elif name in _LAZY_MODULES:
        value = importlib.import_module(f".{name}", __name__)
    else:
        raise AttributeError(f"module 'tme' has no attribute {name!r}")
    globals()[name] = value  # the next lookup is an ordinary attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
