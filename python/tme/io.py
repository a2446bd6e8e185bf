"""Model files, format v1 (docs/format.md): writing, reading and validating them,
and a pure-NumPy forward pass that works from a file alone (the reference that the
Rust core is tested against).
"""

from __future__ import annotations

import json
import os
import re
import secrets
import struct
from dataclasses import dataclass, field
from functools import reduce
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from safetensors.numpy import load as _st_load
from safetensors.numpy import save as _st_save

from .exceptions import ModelFormatError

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
# The caps of docs/format.md, the same in the Rust reader (tme_core::limits).
#: Largest header accepted, in bytes.
MAX_HEADER_BYTES = 16 * 2**20
#: Largest folded model accepted: P * (K + K * D_out) float64 entries.
MAX_DENSE_ENTRIES = 2**24
#: Largest number of input modes, of experts or classes, of outputs, and rank.
MAX_MODES, MAX_EXPERTS, MAX_OUTPUTS, MAX_RANK = 16, 256, 256, 256
#: Covariance symmetry tolerance, relative to its largest absolute entry.
SYMMETRY_RTOL = 1e-8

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


def write_atomic(path: PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` so that the file is either the old one or the
    complete new one, never half-written. The file gets the permissions of a plain
    ``open(path, "wb")`` (0o666 less the umask), not the temporary file's 0o600."""
    target = Path(path)
    # Not tempfile.mkstemp: its file is 0o600 whatever the umask. O_EXCL with mode
    # 0o666 lets the kernel apply the umask, as for any new file.
    while True:
        tmp = target.with_name(f".{target.name}.{secrets.token_hex(6)}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:  # pragma: no cover - 48 random bits
            continue
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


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
                    "log_likelihood": [float(v) for v in self.log_likelihood_],  # type: ignore[attr-defined]
                    "converged": bool(self.converged_),  # type: ignore[attr-defined]
                    "init": self.init_used_,  # type: ignore[attr-defined]
                }
            )
        params = {}
        for key, value in self.get_params(deep=False).items():  # type: ignore[attr-defined]
            try:
                json.dumps(value)
                params[key] = value
            except TypeError:
                params[key] = None  # e.g. a RandomState instance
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
        """
        tensors, meta = self._model_tensors()
        return model_bytes(tensors, meta)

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


def _fail(msg: str) -> ModelFormatError:
    return ModelFormatError(msg)


def _parse_header(data: bytes) -> dict[str, Any]:
    if len(data) < 8:
        raise _fail(f"file: expected at least 8 bytes, found {len(data)}")
    (n,) = struct.unpack("<Q", data[:8])
    if n > MAX_HEADER_BYTES or n > len(data) - 8:
        raise _fail(
            f"header: declared length {n} bytes, but the file has {len(data) - 8} "
            f"bytes after the length (cap {MAX_HEADER_BYTES})"
        )
    try:
        header = json.loads(data[8 : 8 + n])
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise _fail(f"header: expected JSON, found undecodable bytes ({exc})") from None
    if not isinstance(header, dict):
        raise _fail(f"header: expected a JSON object, found {type(header).__name__}")
    for name, info in header.items():
        if name != "__metadata__" and isinstance(info, dict):
            if info.get("dtype") != "F64":
                raise _fail(
                    f"tensor `{name}`: expected dtype F64, found {info.get('dtype')}"
                )
    return header


def _meta_int(meta: dict[str, str], key: str, minimum: int) -> int:
    raw = meta.get(key)
    if raw is None:
        raise _fail(f"metadata `{key}`: expected a decimal integer, found nothing")
    # ASCII digits without sign, spaces or leading zeros, as the Rust reader insists
    if re.fullmatch(r"0|[1-9][0-9]*", raw) is None:
        raise _fail(f"metadata `{key}`: expected a decimal integer, found {raw!r}")
    value = int(raw)
    if value < minimum:
        raise _fail(
            f"metadata `{key}`: expected an integer >= {minimum}, found {value}"
        )
    return value


def read_model(source: PathLike | bytes) -> ModelFile:
    """Read and validate a model file (format v1).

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
        When the path does not exist.
    ModelFormatError
        When the content is not a valid model file; the message names the tensor
        or key, the expected and the found value.

    Examples
    --------
    >>> import numpy as np, tme
    >>> X, y = np.random.default_rng(0).normal(size=(50, 2, 3)), np.arange(50.0)
    >>> m = tme.io.read_model(tme.TensorRidge().fit(X, y).to_bytes())
    >>> (m.kind, m.input_shape, m.n_outputs)
    ('trr', (2, 3), 1)
    """
    data = (
        bytes(source)
        if isinstance(source, bytes | bytearray)
        else Path(source).read_bytes()
    )
    header = _parse_header(data)
    meta = header.get("__metadata__") or {}
    if not isinstance(meta, dict) or not all(isinstance(v, str) for v in meta.values()):
        raise _fail("metadata: expected a map of strings to strings")
    if meta.get("format") != "tme":
        raise _fail(f"metadata `format`: expected 'tme', found {meta.get('format')!r}")
    if meta.get("format_version") != FORMAT_VERSION:
        raise _fail(
            f"metadata `format_version`: expected {FORMAT_VERSION!r}, found "
            f"{meta.get('format_version')!r}"
        )
    kind = meta.get("model")
    if kind not in KINDS:
        raise _fail(f"metadata `model`: expected one of {KINDS}, found {kind!r}")
    try:
        shape_raw = json.loads(meta.get("input_shape", ""))
    except json.JSONDecodeError:
        shape_raw = None
    if (
        not isinstance(shape_raw, list)
        or not shape_raw
        or not all(
            isinstance(s, int) and not isinstance(s, bool) and s > 0 for s in shape_raw
        )
    ):
        raise _fail(
            "metadata `input_shape`: expected a JSON list of positive integers, "
            f"found {meta.get('input_shape')!r}"
        )
    shape = tuple(shape_raw)
    n_experts = _meta_int(meta, "n_experts", 1)
    n_outputs = _meta_int(meta, "n_outputs", 0)
    for what, value, cap in (
        ("input_shape", len(shape), MAX_MODES),
        ("n_experts", n_experts, MAX_EXPERTS),
        ("n_outputs", n_outputs, MAX_OUTPUTS),
    ):
        if value > cap:
            raise _fail(f"metadata `{what}`: expected at most {cap}, found {value}")
    if kind == "trr" and n_experts != 1:
        raise _fail(f"metadata `n_experts`: expected 1 for trr, found {n_experts}")
    if kind == "tlr" and (n_outputs != 0 or n_experts < 2):
        raise _fail(
            "metadata: expected n_outputs = 0 and n_experts >= 2 for tlr, found "
            f"n_outputs = {n_outputs}, n_experts = {n_experts}"
        )
    if kind != "tlr" and n_outputs < 1:
        raise _fail(
            f"metadata `n_outputs`: expected >= 1 for {kind}, found {n_outputs}"
        )
    p = int(np.prod(shape, dtype=object))
    columns = (n_experts if kind != "trr" else 0) + (n_experts * n_outputs)
    if p * columns > MAX_DENSE_ENTRIES:
        raise _fail(
            f"metadata: the folded model would hold {p * columns} values "
            f"(input_shape {list(shape)}, n_experts {n_experts}, n_outputs "
            f"{n_outputs}); the cap is {MAX_DENSE_ENTRIES}"
        )
    try:
        tensors = _st_load(data)
    except Exception as exc:  # the library raises its own SafetensorError
        raise _fail(f"file: not a valid safetensors layout ({exc})") from None

    expected = _expected_shapes(kind, shape, n_experts, n_outputs, tensors)
    for name in sorted(tensors):
        if name not in expected:
            raise _fail(f"tensor `{name}`: not part of a {kind} model of this shape")
    for name, (exp_shape, required) in expected.items():
        arr = tensors.get(name)
        if arr is None:
            if required:
                raise _fail(
                    f"tensor `{name}`: expected shape {list(exp_shape)}, found nothing"
                )
            continue
        if arr.dtype != np.float64:
            raise _fail(f"tensor `{name}`: expected dtype F64, found {arr.dtype}")
        if tuple(arr.shape) != exp_shape:
            raise _fail(
                f"tensor `{name}`: expected shape {list(exp_shape)}, "
                f"found {list(arr.shape)}"
            )
        if not np.all(np.isfinite(arr)):
            idx = int(np.flatnonzero(~np.isfinite(arr.reshape(-1)))[0])
            raise _fail(
                f"tensor `{name}`: expected finite values, found "
                f"{arr.reshape(-1)[idx]} at flat index {idx}"
            )
    for name, arr in tensors.items():
        if name.endswith("covariance"):
            asym = float(np.abs(arr - arr.T).max())
            if asym > SYMMETRY_RTOL * float(np.abs(arr).max()):
                raise _fail(
                    f"tensor `{name}`: expected a symmetric matrix, found an "
                    f"asymmetry of {asym:.3g}"
                )
            tensors[name] = arr = 0.5 * (arr + arr.T)  # what the Rust reader uses
            try:
                np.linalg.cholesky(arr)
            except np.linalg.LinAlgError:
                raise _fail(
                    f"tensor `{name}`: expected a positive definite matrix"
                ) from None
    return ModelFile(kind, shape, n_experts, n_outputs, dict(tensors), dict(meta))


def _expected_shapes(
    kind: str,
    shape: tuple[int, ...],
    k: int,
    j: int,
    tensors: dict[str, NDArray],
) -> dict[str, tuple[tuple[int, ...], bool]]:
    """Name -> (shape, required). Ranks are read from mode 0 and must agree."""

    def rank_of(prefix: str) -> int:
        first = tensors.get(f"{prefix}.factor.0")
        if first is not None and first.ndim == 3 and first.shape[1] > MAX_RANK:
            raise _fail(
                f"tensor `{prefix}.factor.0`: expected a rank of at most {MAX_RANK}, "
                f"found {first.shape[1]}"
            )
        if first is None or first.ndim != 3 or first.shape[1] < 1:
            found = None if first is None else list(first.shape)
            raise _fail(
                f"tensor `{prefix}.factor.0`: expected shape "
                f"[{k if prefix == 'gate' else j}, rank >= 1, {shape[0]}], "
                f"found {found}"
            )
        return int(first.shape[1])

    out: dict[str, tuple[tuple[int, ...], bool]] = {"input.mean": (shape, False)}
    if kind in ("tme", "tlr"):
        rg = rank_of("gate")
        out["gate.bias"] = ((k,), True)
        for d, i_d in enumerate(shape):
            out[f"gate.factor.{d}"] = ((k, rg, i_d), True)
    if kind in ("tme", "trr"):
        for e in range(k):
            re = rank_of(f"expert.{e}")
            out[f"expert.{e}.bias"] = ((j,), True)
            for d, i_d in enumerate(shape):
                out[f"expert.{e}.factor.{d}"] = ((j, re, i_d), True)
            out[f"expert.{e}.covariance"] = ((j, j), kind == "tme")
    return out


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
    """Rebuild a fitted estimator from a validated :class:`ModelFile`."""
    from .logistic import TensorLogisticRegression
    from .mixture import TensorMixtureOfExperts
    from .ridge import TensorRidge

    cls = {
        "trr": TensorRidge,
        "tlr": TensorLogisticRegression,
        "tme": TensorMixtureOfExperts,
    }[m.kind]
    params = _meta_json(m, "params", dict, {})
    try:
        est = cls(**{k: v for k, v in params.items() if k in cls().get_params()})
        # JSON has no tuples: give sequence parameters back their tuple form.
        est.set_params(
            **{
                k: tuple(v)
                for k, v in est.get_params(deep=False).items()
                if isinstance(v, list)
            }
        )
    except (TypeError, ValueError) as exc:
        raise _fail(
            f"metadata `params`: not the estimator's parameters ({exc})"
        ) from None
    est.input_shape_ = m.input_shape
    est.n_features_in_ = int(np.prod(m.input_shape))
    n_iter = _meta_int({"n_iter": m.metadata.get("n_iter", "0")}, "n_iter", 0)
    mean = m.input_mean
    if m.kind != "tlr":
        raw = m.metadata.get("target_ndim", "2")
        if raw not in ("1", "2") or (raw == "1" and m.n_outputs != 1):
            raise _fail(
                "metadata `target_ndim`: expected '2', or '1' with one output; "
                f"found {raw!r} with {m.n_outputs} outputs"
            )
        est._y_ndim = int(raw)
    if m.kind == "tlr":
        classes = _meta_json(m, "classes", list, list(range(m.n_experts)))
        if len(classes) != m.n_experts or any(
            isinstance(c, list | dict) for c in classes
        ):
            raise _fail(
                f"metadata `classes`: expected a list of {m.n_experts} labels, "
                f"found {m.metadata.get('classes')!r}"
            )
        est.classes_ = np.asarray(classes)
        est.objective_ = float("nan")
        est._set_fitted(m.factors("gate"), m.tensors["gate.bias"], mean, n_iter)
    elif m.kind == "trr":
        est._set_fitted(m.factors("expert.0"), m.tensors["expert.0.bias"], mean, n_iter)
    else:
        info = _meta_json(m, "fit_info", dict, {})
        try:
            est.log_likelihood_ = np.asarray(
                info.get("log_likelihood", []), dtype=float
            ).reshape(-1)
        except (TypeError, ValueError):
            raise _fail(
                "metadata `fit_info`: expected `log_likelihood` to be a list of numbers"
            ) from None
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


def _meta_json(m: ModelFile, key: str, kind: type, default: Any) -> Any:
    """An optional JSON metadata value of the given type (``default`` if absent)."""
    raw = m.metadata.get(key)
    if raw is None:
        return default
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = None
    if not isinstance(value, kind):
        raise _fail(
            f"metadata `{key}`: expected a JSON {kind.__name__}, found {raw[:80]!r}"
        )
    return value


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
