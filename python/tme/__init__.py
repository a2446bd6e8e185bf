"""tme: tensor-variate mixture of experts.

Training (NumPy/SciPy, scikit-learn estimators) of tensor ridge regression, tensor
logistic regression and the tensor mixture of experts, saved as one model file that
the Rust core (``tme._core``) loads for real-time prediction.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from . import algebra, exceptions, io, tensor
from .exceptions import *  # noqa: F403
from .io import read_model
from .loading import load
from .logistic import TensorLogisticRegression
from .mixture import TensorMixtureOfExperts
from .reference import reference_forward, reference_predict
from .ridge import TensorRidge

if TYPE_CHECKING:
    from ._core import Predictor

__version__ = io.package_version()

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
    # The compiled module is only needed for prediction: importing tme for
    # training must work without it.
    if name == "Predictor":
        from ._core import Predictor

        return Predictor
    raise AttributeError(f"module 'tme' has no attribute {name!r}")
