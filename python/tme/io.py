"""Model files, format v1 (docs/format.md): the writer, the estimators' side of it
(:class:`ModelFileMixin`), and reading through the one reader, the Rust core.

This module imports no estimator: each estimator turns itself into a file and back
(``_file_content``, ``_restore``), and :mod:`tme.loading` maps a file's kind to its
class.
"""

from __future__ import annotations

import json
import os
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from safetensors.numpy import save as _st_save

from .exceptions import ModelFormatError
from .files import write_atomic

if TYPE_CHECKING:
    import onnx
    from numpy.typing import DTypeLike
    from typing_extensions import Self

    from ._core import Predictor

__all__ = [
    "FORMAT_VERSION",
    "FileContent",
    "ModelFile",
    "ModelFileMixin",
    "factor_tensors",
    "limits",
    "model_bytes",
    "read_model",
]

FORMAT_VERSION = "1"
KINDS = ("tme", "trr", "tlr")

PathLike = str | os.PathLike


def package_version() -> str:
    """Installed version of tme (``"unknown"`` when run from a source tree)."""
    # imported here: importlib.metadata costs a tenth of a second at start-up,
    # which a process that only predicts (tme.runtime) should not pay
    from importlib.metadata import PackageNotFoundError, version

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

    @property
    def n_iter(self) -> int:
        """Iterations of the fit that wrote the file (0 when it does not say)."""
        return int(self.metadata.get("n_iter", "0"))

    def factors(self, prefix: str) -> list[NDArray[np.float64]]:
        """Factor tensors ``{prefix}.factor.{d}`` for d = 0..D-1."""
        return [
            self.tensors[f"{prefix}.factor.{d}"] for d in range(len(self.input_shape))
        ]


def model_bytes(tensors: dict[str, NDArray], metadata: dict[str, str]) -> bytes:
    """Serialise tensors and metadata to the bytes of a model file.

    The file records the digest of its content as metadata ``digest``
    (docs/format.md, "Digest"), computed by the one reader's code; a ``digest``
    in ``metadata`` is replaced.
    """
    from ._core import content_digest

    arrays = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in tensors.items()}
    raw = _st_save(arrays, metadata=metadata)
    # The library writes the header's keys in hash order; rewrite it sorted so the
    # same model always gives the same bytes. Offsets refer to the data section,
    # which is unchanged, and the digest covers the content, not the header's text.
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    header.setdefault("__metadata__", {})["digest"] = content_digest(raw)
    text = json.dumps(header, sort_keys=True, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    return struct.pack("<Q", len(text)) + text + raw[8 + n :]


def factor_tensors(prefix: str, factors: list[NDArray]) -> dict[str, NDArray]:
    """The tensors ``{prefix}.factor.{d}`` of one group of CP tensors."""
    return {f"{prefix}.factor.{d}": f for d, f in enumerate(factors)}


@dataclass
class FileContent:
    """What one estimator puts in its model file besides the common metadata:
    its tensors (``input.mean`` is added for it), its own metadata keys, K and
    D_out."""

    tensors: dict[str, NDArray]
    metadata: dict[str, str]
    n_experts: int
    n_outputs: int


class ModelFileMixin:
    """Model files for the estimators: ``to_bytes``, ``save``, ``to_predictor``,
    ``to_onnx`` and the class method ``from_model_file``.

    An estimator sets ``model_kind`` and implements ``_file_content`` (what it
    writes) and ``_restore`` (how it takes back what :func:`read_model` hands
    over); everything common to the three kinds lives here.
    """

    model_kind: ClassVar[str]
    input_shape_: tuple[int, ...]
    input_mean_: NDArray[np.float64]
    n_iter_: int
    n_features_in_: int

    if TYPE_CHECKING:

        def get_params(self, deep: bool = True) -> dict[str, Any]: ...

    def _file_content(self) -> FileContent:
        raise NotImplementedError

    def _restore(self, m: ModelFile) -> None:
        raise NotImplementedError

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
        from sklearn.utils.validation import check_is_fitted

        from ._core import read_model_bytes

        check_is_fitted(self)
        content = self._file_content()
        params = {}
        for key, value in self.get_params(deep=False).items():
            try:
                json.dumps(value, allow_nan=False)
                params[key] = value
            except (TypeError, ValueError):
                params[key] = None  # e.g. a RandomState instance, or a NaN
        meta = {
            **content.metadata,
            "format": "tme",
            "format_version": FORMAT_VERSION,
            "model": self.model_kind,
            "input_shape": json.dumps(list(self.input_shape_)),
            "n_experts": str(content.n_experts),
            "n_outputs": str(content.n_outputs),
            "producer": f"tme {package_version()}",
            "params": json.dumps(params),
            "n_iter": str(int(self.n_iter_)),
        }
        data = model_bytes({"input.mean": self.input_mean_, **content.tensors}, meta)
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

    def to_onnx(self, dtype: DTypeLike = np.float64) -> onnx.ModelProto:
        """The fitted model as an ONNX graph of its forward pass (needs ``onnx``).

        The graph computes what :meth:`to_predictor` computes, from the same model
        file: one input ``"X"`` (N, P), the samples flattened in C order; outputs
        ``"y"`` (trr), ``"probabilities"`` (tlr), or ``"y"`` and ``"gate"`` (tme).
        Opset 13; see :func:`tme.export_onnx.model_to_onnx` and docs/deploy.md.

        Parameters
        ----------
        dtype : {numpy.float64, numpy.float32}, default=numpy.float64
            Element type of the input, the weights and the outputs.

        Returns
        -------
        onnx.ModelProto

        Raises
        ------
        sklearn.exceptions.NotFittedError
            When the estimator is not fitted.
        ImportError
            When ``onnx`` is not installed (``pip install 'tme[onnx]'``).

        Examples
        --------
        >>> import numpy as np, tme
        >>> X, y = np.random.default_rng(0).normal(size=(50, 2, 3)), np.arange(50.0)
        >>> graph = tme.TensorRidge().fit(X, y).to_onnx(dtype=np.float32)
        >>> graph.graph.input[0].name, graph.opset_import[0].version
        ('X', 13)
        """
        from .export_onnx import model_to_onnx

        return model_to_onnx(read_model(self.to_bytes()), dtype=dtype)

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

    @classmethod
    def from_model_file(cls, m: ModelFile) -> Self:
        """The fitted estimator that a validated :class:`ModelFile` describes.

        The Rust reader has checked every informational key that this reads
        (docs/format.md, "Informational metadata"), so this only parses them.

        Parameters
        ----------
        m : ModelFile
            From :func:`read_model`, of this estimator's kind.

        Returns
        -------
        estimator
            Its predictions equal those of the estimator that was saved, exactly.
        """
        if m.kind != cls.model_kind:
            raise ModelFormatError(
                f"metadata `model`: expected {cls.model_kind!r} for "
                f"{cls.__name__}, found {m.kind!r}"
            )
        params = json.loads(m.metadata.get("params", "{}"))
        known = cls().get_params()  # type: ignore[call-arg]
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
        est._restore(m)
        return est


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
