"""Model files, format v1 (docs/format.md): writing, reading and validating them,
and a pure-NumPy forward pass that works from a file alone (the reference that the
Rust core is tested against).
"""

from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass, field
from functools import reduce
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from safetensors.numpy import save as _st_save

from .exceptions import ModelFormatError
from .files import write_atomic

if TYPE_CHECKING:
    from ._core import Predictor

__all__ = [
    "FORMAT_VERSION",
    "ModelFile",
    "load",
    "read_model",
    "reference_forward",
    "reference_predict",
]

FORMAT_VERSION = "1"
KINDS = ("tme", "trr", "tlr")

PathLike = str | os.PathLike


def package_version() -> str:
    """Installed version of tme (``"unknown"`` when run from a source tree)."""
    try:
        return version("tme")
    except PackageNotFoundError:  # pragma: no cover - source tree without install
        return "unknown"


@dataclass
class ModelFile:
    """A validated model file: its metadata and its float64 tensors.

    Attributes
    ----------
    kind : {"tme", "trr", "tlr"}
    input_shape : tuple of int
    n_experts : int
        K (1 for trr; the number of classes for tlr).
    n_outputs : int
        D_out (0 for tlr).
    tensors : dict of str to ndarray
    metadata : dict of str to str
    """

    kind: str
    input_shape: tuple[int, ...]
    n_experts: int
    n_outputs: int
    tensors: dict[str, NDArray[np.float64]]
    metadata: dict[str, str] = field(default_factory=dict)

    @property
    def input_mean(self) -> NDArray[np.float64]:
        """Centering tensor (zeros when the file has none)."""
        mean = self.tensors.get("input.mean")
        return np.zeros(self.input_shape) if mean is None else mean

    def factors(self, prefix: str) -> list[NDArray[np.float64]]:
        """Factor tensors ``{prefix}.factor.{d}`` for d = 0..D-1."""
        return [
            self.tensors[f"{prefix}.factor.{d}"] for d in range(len(self.input_shape))
        ]


def model_bytes(tensors: dict[str, NDArray], metadata: dict[str, str]) -> bytes:
    """Serialise tensors and metadata to the bytes of a model file."""
    arrays = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in tensors.items()}
    raw = _st_save(arrays, metadata=metadata)
    # The library writes the header's keys in hash order; rewrite it sorted so the
    # same model always gives the same bytes. Offsets refer to the data section,
    # which is unchanged.
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    text = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    return struct.pack("<Q", len(text)) + text + raw[8 + n :]


class ModelFileMixin:
    """``to_bytes``/``save`` for the estimators; each supplies ``_model_tensors``."""

    _model_kind: str

    def _model_tensors(self) -> tuple[dict[str, NDArray], dict[str, str]]:
        from sklearn.utils.validation import check_is_fitted

        check_is_fitted(self)
        shape = tuple(self.input_shape_)  # type: ignore[attr-defined]
        tensors: dict[str, NDArray] = {"input.mean": self.input_mean_}  # type: ignore[attr-defined]
        meta: dict[str, str] = {}
        if self._model_kind == "tlr":
            tensors["gate.bias"] = self.bias_  # type: ignore[attr-defined]
            for d, f in enumerate(self.factors_):  # type: ignore[attr-defined]
                tensors[f"gate.factor.{d}"] = f
            n_experts, n_outputs = len(self.bias_), 0  # type: ignore[attr-defined]
            meta["classes"] = json.dumps(np.asarray(self.classes_).tolist())  # type: ignore[attr-defined]
        elif self._model_kind == "trr":
            tensors["expert.0.bias"] = self.bias_  # type: ignore[attr-defined]
            for d, f in enumerate(self.factors_):  # type: ignore[attr-defined]
                tensors[f"expert.0.factor.{d}"] = f
            n_experts, n_outputs = 1, len(self.bias_)  # type: ignore[attr-defined]
            meta["target_ndim"] = str(self._y_ndim)  # type: ignore[attr-defined]
        else:
            tensors["gate.bias"] = self.gate_bias_  # type: ignore[attr-defined]
            for d, f in enumerate(self.gate_factors_):  # type: ignore[attr-defined]
                tensors[f"gate.factor.{d}"] = f
            for k, (b, fs, cov) in enumerate(
                zip(
                    self.expert_bias_,
                    self.expert_factors_,
                    self.covariances_,
                    strict=True,
                )  # type: ignore[attr-defined]
            ):
                tensors[f"expert.{k}.bias"] = b
                for d, f in enumerate(fs):
                    tensors[f"expert.{k}.factor.{d}"] = f
                tensors[f"expert.{k}.covariance"] = cov
            n_experts = len(self.gate_bias_)  # type: ignore[attr-defined]
            n_outputs = self.covariances_.shape[1]  # type: ignore[attr-defined]
            meta["target_ndim"] = str(self._y_ndim)  # type: ignore[attr-defined]
            meta["fit_info"] = json.dumps(
                {
                    # JSON has no NaN or infinity (the reader rejects them): null.
                    "log_likelihood": [
                        float(v) if np.isfinite(v) else None
                        for v in self.log_likelihood_  # type: ignore[attr-defined]
                    ],
                    "converged": bool(self.converged_),  # type: ignore[attr-defined]
                    "init": self.init_used_,  # type: ignore[attr-defined]
                }
            )
        params = {}
        for key, value in self.get_params(deep=False).items():  # type: ignore[attr-defined]
            try:
                json.dumps(value, allow_nan=False)
                params[key] = value
            except (TypeError, ValueError):
                params[key] = None  # e.g. a RandomState instance, or a NaN
        meta.update(
            {
                "format": "tme",
                "format_version": FORMAT_VERSION,
                "model": self._model_kind,
                "input_shape": json.dumps(list(shape)),
                "n_experts": str(n_experts),
                "n_outputs": str(n_outputs),
                "producer": f"tme {package_version()}",
                "params": json.dumps(params),
                "n_iter": str(int(self.n_iter_)),  # type: ignore[attr-defined]
            }
        )
        return tensors, meta

    def to_bytes(self) -> bytes:
        """The fitted model as the bytes of a model file (format v1).

        Returns
        -------
        bytes

        Raises
        ------
        ModelFormatError
            When the model breaks a cap of the format (a rank, a number of experts
            or outputs, a size): the file would be refused by the reader, so it is
            not written. The message names the cap.
        """
        from ._core import read_model_bytes

        tensors, meta = self._model_tensors()
        data = model_bytes(tensors, meta)
        # The writer refuses what the one reader refuses, with the reader's words.
        try:
            read_model_bytes(data)
        except ModelFormatError as exc:
            refused = ModelFormatError(
                f"this model cannot be written as a format v1 file: {exc}"
            )
            refused.kind, refused.subject = exc.kind, exc.subject
            raise refused from None
        return data

    def to_predictor(self) -> Predictor:
        """The fitted model as a :class:`tme.Predictor` of the Rust core.

        Goes through the bytes of the model file, without a temporary file.

        Returns
        -------
        tme.Predictor
        """
        from ._core import Predictor

        return Predictor.from_bytes(self.to_bytes())

    def save(self, path: PathLike) -> Path:
        """Write the fitted model to ``path`` (format v1, safetensors).

        The file is written to a temporary name and renamed, so a failure never
        leaves a half-written model behind.

        Parameters
        ----------
        path : str or path-like

        Returns
        -------
        pathlib.Path
            The path written.
        """
        return write_atomic(path, self.to_bytes())


# --------------------------------------------------------------------------- reading


def limits() -> dict[str, int | float]:
    """The caps of format v1, from the one reader (the Rust core).

    Returns
    -------
    dict
        ``max_modes``, ``max_inputs``, ``max_experts``, ``max_outputs``,
        ``max_rank``, ``max_dense_entries``, ``max_load_work``, ``max_file_bytes``,
        ``max_header_bytes``, ``max_tensor_elements``, ``symmetry_rtol``
        (docs/format.md).

    Examples
    --------
    >>> import tme
    >>> tme.io.limits()["max_rank"]
    256
    """
    from ._core import limits as core_limits

    return dict(core_limits())


def read_model(source: PathLike | bytes) -> ModelFile:
    """Read and validate a model file (format v1).

    The file is read and validated by the Rust core, the one reader of model
    files, so a file that :class:`tme.Predictor` accepts is accepted here and the
    other way round.

    Parameters
    ----------
    source : path-like or bytes
        A file path, or the file's bytes.

    Returns
    -------
    ModelFile

    Raises
    ------
    FileNotFoundError
        When the path does not exist (``tme.ModelFileNotFoundError``).
    tme.PathError
        When the path is not a regular file (a directory, a FIFO, a device); it is
        refused before anything is read from it.
    ModelFormatError
        When the content is not a valid model file; the message names the tensor
        or key, the expected and the found value. A file over the size cap is
        refused by its size, before it is read.

    Examples
    --------
    >>> import numpy as np, tme
    >>> X, y = np.random.default_rng(0).normal(size=(50, 2, 3)), np.arange(50.0)
    >>> m = tme.io.read_model(tme.TensorRidge().fit(X, y).to_bytes())
    >>> (m.kind, m.input_shape, m.n_outputs)
    ('trr', (2, 3), 1)
    """
    from ._core import read_model_bytes, read_model_path

    if isinstance(source, bytes | bytearray | memoryview):
        raw = read_model_bytes(bytes(source))
    else:
        raw = read_model_path(os.fspath(source))
    return ModelFile(
        kind=raw["kind"],
        input_shape=tuple(raw["input_shape"]),
        n_experts=int(raw["n_experts"]),
        n_outputs=int(raw["n_outputs"]),
        tensors=dict(raw["tensors"]),
        metadata=dict(raw["metadata"]),
    )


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


def from_model_file(m: ModelFile) -> Any:
    """Rebuild a fitted estimator from a validated :class:`ModelFile`.

    The Rust reader has checked every informational key that this reads
    (docs/format.md, "Informational metadata"), so this only parses them.
    """
    from .logistic import TensorLogisticRegression
    from .mixture import TensorMixtureOfExperts
    from .ridge import TensorRidge

    cls = {
        "trr": TensorRidge,
        "tlr": TensorLogisticRegression,
        "tme": TensorMixtureOfExperts,
    }[m.kind]
    meta = m.metadata
    params = json.loads(meta.get("params", "{}"))
    known = cls().get_params()
    # JSON has no tuples: give sequence parameters back their tuple form.
    est = cls(
        **{
            k: tuple(v) if isinstance(v, list) else v
            for k, v in params.items()
            if k in known
        }
    )
    est.input_shape_ = m.input_shape
    est.n_features_in_ = int(np.prod(m.input_shape))
    n_iter = int(meta.get("n_iter", "0"))
    mean = m.input_mean
    if m.kind != "tlr":
        est._y_ndim = int(meta.get("target_ndim", "2"))
    if m.kind == "tlr":
        est.classes_ = _classes_array(
            json.loads(meta["classes"])
            if "classes" in meta
            else list(range(m.n_experts))
        )
        est.objective_ = float("nan")
        est._set_fitted(m.factors("gate"), m.tensors["gate.bias"], mean, n_iter)
    elif m.kind == "trr":
        est._set_fitted(m.factors("expert.0"), m.tensors["expert.0.bias"], mean, n_iter)
    else:
        info = json.loads(meta.get("fit_info", "{}"))
        est.log_likelihood_ = np.array(
            [np.nan if v is None else v for v in info.get("log_likelihood", [])],
            dtype=float,
        )
        est.converged_ = bool(info.get("converged", False))
        est.init_used_ = str(info.get("init", "file"))
        est._set_fitted(
            m.factors("gate"),
            m.tensors["gate.bias"],
            [m.factors(f"expert.{k}") for k in range(m.n_experts)],
            np.stack([m.tensors[f"expert.{k}.bias"] for k in range(m.n_experts)]),
            np.stack([m.tensors[f"expert.{k}.covariance"] for k in range(m.n_experts)]),
            mean,
            n_iter,
        )
    return est


def _classes_array(classes: list[Any]) -> NDArray:
    """Class labels as written (JSON numbers, strings or booleans) in the NumPy dtype
    that holds them exactly: integers above 2**63 - 1 need uint64, which
    ``np.asarray`` would turn into float64."""
    if classes and all(isinstance(c, int) and not isinstance(c, bool) for c in classes):
        if min(classes) >= 0 and max(classes) > np.iinfo(np.int64).max:
            return np.array(classes, dtype=np.uint64)
        if (
            min(classes) < np.iinfo(np.int64).min
            or max(classes) > np.iinfo(np.int64).max
        ):
            return np.array(classes, dtype=object)
        return np.array(classes, dtype=np.int64)
    return np.asarray(classes)


# ---------------------------------------------------------------- reference forward


def _dense(factors: list[NDArray], group: int) -> NDArray:
    """Dense flattened weight of one group: sum_r kron(f_0[g, r], ..., f_D-1[g, r])."""
    rank = factors[0].shape[1]
    return sum(reduce(np.kron, [f[group, r] for f in factors]) for r in range(rank))


def reference_forward(
    source: PathLike | bytes | ModelFile, X: ArrayLike
) -> dict[str, NDArray]:
    """Forward pass of a model file in plain NumPy, from the file alone.

    The reference for the Rust core: it folds the CP factors with ``np.kron``
    exactly as docs/format.md defines the dense weights.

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
        gf = m.factors("gate")
        v = np.stack([_dense(gf, k) for k in range(m.n_experts)])
        logits = x @ v.T + m.tensors["gate.bias"]
        logits -= logits.max(axis=1, keepdims=True)
        g = np.exp(logits)
        out["gate"] = g / g.sum(axis=1, keepdims=True)
    if m.kind in ("tme", "trr"):
        mus = []
        for k in range(m.n_experts):
            fk = m.factors(f"expert.{k}")
            w = np.stack([_dense(fk, j) for j in range(m.n_outputs)])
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
