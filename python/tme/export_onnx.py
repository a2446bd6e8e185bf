"""ONNX export of a model file: the graph of the forward pass that the Rust core runs
(docs/format.md, "Semantics"; docs/deploy.md, "ONNX").

The graph is built from the model file alone, as :func:`tme.reference_forward` is:
from what :func:`tme.io.read_model` returns for it (which the estimators'
``to_onnx`` and ``tme export`` pass here), the CP factors folded to dense weights in
float64 with :func:`tme.algebra.dense_weights`, then stored in the graph's dtype.
This module imports nothing of :mod:`tme.io` (which calls it), and ``onnx`` only when
a graph is built, so it imports without it.

Opset 13 (IR version 7). It is the first opset in which ``Softmax`` normalises along
one axis (before, it flattened the input to 2-D around ``axis``), and none of the
operators the graph uses (Sub, MatMul, Add, Softmax, Reshape) has changed meaning
since: later versions only added element types (Add and Sub in 14) or an opt-in
attribute (``allowzero`` of Reshape in 14, off by default). So the lowest opset that
says exactly what the core computes is also the one that the most runtimes load:
ONNX Runtime since 1.6, and every runtime that reads a later opset (they keep the
older versions of each operator).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from numpy.typing import DTypeLike, NDArray

from ._core import __version__
from .algebra import dense_weights

if TYPE_CHECKING:
    import onnx

__all__ = [
    "INPUT_NAME",
    "IR_VERSION",
    "ONNX_MISSING",
    "OPSET",
    "ModelFileLike",
    "model_to_onnx",
    "output_names",
    "require_onnx",
]

#: The ONNX operator set of the exported graphs (see the module's docstring).
OPSET = 13
#: The IR version that goes with opset 13 (onnx 1.8).
IR_VERSION = 7
#: The name of the graph's one input, the batch of flattened samples (N, P).
INPUT_NAME = "X"
#: What a missing ``onnx`` package is reported as: one line, with the remedy.
ONNX_MISSING = (
    "ONNX export needs the onnx package, which is not installed: "
    "pip install 'tme[onnx]'"
)


class ModelFileLike(Protocol):
    """What the export reads of a :class:`tme.io.ModelFile` (``read_model``'s)."""

    @property
    def kind(self) -> str: ...
    @property
    def input_shape(self) -> tuple[int, ...]: ...
    @property
    def n_experts(self) -> int: ...
    @property
    def n_outputs(self) -> int: ...
    @property
    def tensors(self) -> Mapping[str, NDArray[np.float64]]: ...
    @property
    def metadata(self) -> Mapping[str, str]: ...
    def factors(self, prefix: str) -> list[NDArray[np.float64]]: ...


_DTYPES = {np.dtype(np.float32): "FLOAT", np.dtype(np.float64): "DOUBLE"}


def require_onnx() -> Any:
    """The ``onnx`` module, or an ImportError whose message is :data:`ONNX_MISSING`.

    Returns
    -------
    module
        ``onnx``.

    Raises
    ------
    ImportError
        When ``onnx`` cannot be imported; the message says ``pip install
        'tme[onnx]'``.
    """
    try:
        import onnx
    except ImportError as exc:
        raise ImportError(ONNX_MISSING) from exc
    return onnx


def output_names(kind: str) -> list[str]:
    """The outputs of the exported graph of a model of ``kind``, in order.

    Parameters
    ----------
    kind : {"tme", "trr", "tlr"}

    Returns
    -------
    list of str
        ``["y", "gate"]`` for tme (the mean prediction (N, D_out), the gate
        probabilities (N, K)); ``["y"]`` for trr (N, D_out); ``["probabilities"]``
        for tlr (N, K), one column per class in the order of ``classes_``.

    Examples
    --------
    >>> output_names("tme")
    ['y', 'gate']
    """
    return {"tme": ["y", "gate"], "trr": ["y"], "tlr": ["probabilities"]}[kind]


def _check_dtype(dtype: DTypeLike) -> np.dtype:
    try:
        dt: np.dtype | None = np.dtype(dtype)
    except TypeError:
        dt = None
    if dt is None or dt not in _DTYPES:
        raise ValueError(
            f"dtype: expected float32 or float64 (the graph's inputs, weights and "
            f"outputs), found {dtype!r}"
        )
    return dt


class _Graph:
    """The nodes and initializers of one graph, named as they are added."""

    def __init__(self, onnx: Any, dtype: np.dtype) -> None:
        self.onnx, self.dtype = onnx, dtype
        self.nodes: list[Any] = []
        self.initializers: list[Any] = []

    def constant(self, name: str, value: NDArray) -> str:
        """An initializer of the graph's dtype (weights) or int64 (shapes)."""
        arr = np.asarray(value)
        arr = arr.astype(np.int64 if arr.dtype.kind in "iu" else self.dtype)
        self.initializers.append(
            self.onnx.numpy_helper.from_array(np.ascontiguousarray(arr), name)
        )
        return name

    def node(self, op: str, inputs: list[str], output: str, **attrs: Any) -> str:
        self.nodes.append(
            self.onnx.helper.make_node(op, inputs, [output], name=output, **attrs)
        )
        return output

    def affine(self, x: str, weights: NDArray, bias: NDArray, name: str) -> str:
        """``x @ weights.T + bias``: ``weights`` (C, P) dense, stored as (P, C)."""
        w = self.constant(f"{name}.weight", weights.T)
        b = self.constant(f"{name}.bias", bias)
        return self.node("Add", [self.node("MatMul", [x, w], f"{name}.xw"), b], name)


def _layers(g: _Graph, m: ModelFileLike, x: str) -> list[str]:
    """The forward pass of ``m`` on the centred samples ``x``: the outputs' names."""
    k, d_out = m.n_experts, m.n_outputs
    if m.kind == "tlr":
        gate_w = dense_weights(m.factors("gate"))
        logits = g.affine(x, gate_w, m.tensors["gate.bias"], "logits")
        return [g.node("Softmax", [logits], "probabilities", axis=1)]
    # Experts: one (P, K * D_out) matrix, expert k's output j in column k*D_out + j.
    experts = np.concatenate(
        [dense_weights(m.factors(f"expert.{e}")) for e in range(k)], axis=0
    )
    bias = np.concatenate([m.tensors[f"expert.{e}.bias"] for e in range(k)])
    if m.kind == "trr":
        return [g.affine(x, experts, bias, "y")]
    means = g.affine(x, experts, bias, "experts")  # (N, K * D_out)
    gate_w = dense_weights(m.factors("gate"))
    logits = g.affine(x, gate_w, m.tensors["gate.bias"], "logits")
    gate = g.node("Softmax", [logits], "gate", axis=1)  # (N, K)
    # y_n = g_n (1 x K) @ mu_n (K x D_out), batched over n; a 0 in a Reshape shape
    # copies that dimension of the input (N).
    shape = {
        "mu": g.constant("shape.n_k_d", np.array([0, k, d_out])),
        "g": g.constant("shape.n_1_k", np.array([0, 1, k])),
        "y": g.constant("shape.n_d", np.array([0, d_out])),
    }
    mu3 = g.node("Reshape", [means, shape["mu"]], "experts.by_expert")
    g3 = g.node("Reshape", [gate, shape["g"]], "gate.row")
    y3 = g.node("MatMul", [g3, mu3], "y.row")
    return [g.node("Reshape", [y3, shape["y"]], "y"), gate]


def model_to_onnx(m: ModelFileLike, dtype: DTypeLike = np.float64) -> onnx.ModelProto:
    """The ONNX graph of a model file's forward pass, as the Rust core computes it.

    The graph has one input, ``"X"``, of shape (N, P) with N dynamic: a batch of
    samples, each flattened in C order (last index fastest, NumPy's
    ``x.reshape(-1)``), as :class:`tme.Predictor` reads them. A sample ``x`` of
    shape 8 x 40 is the row ``x.reshape(320)``: entry ``x[i, j]`` goes to column
    ``40 * i + j``, and a batch ``X`` of shape (N, 8, 40) is ``X.reshape(N, 320)``.
    The graph computes, from the file's tensors (docs/format.md, "Semantics"):

    - the centring ``X - input.mean`` (a Sub node, when the file has ``input.mean``);
    - trr: ``y`` (N, D_out), the prediction (also (N, 1) for a model fitted on a
      1-D target, as ``Predictor.predict`` gives);
    - tlr: ``probabilities`` (N, K), the class probabilities (softmax of the
      logits), one column per class in the order of the estimator's ``classes_``;
    - tme: ``y`` (N, D_out), the mean prediction ``sum_k g_k mu_k``, then ``gate``
      (N, K), the gate probabilities.

    The dense weights are folded in float64 and stored, like every other constant,
    in ``dtype``; inputs and outputs are ``dtype`` too. The graph uses opset 13
    (IR version 7), the lowest that expresses it (see the module's docstring), and
    passes :func:`onnx.checker.check_model`. Its ``metadata_props`` record the
    kind, the input shape, K, D_out and (tlr) the classes.

    Parameters
    ----------
    m : tme.io.ModelFile
        A validated model file: what :func:`tme.io.read_model` returns for a path
        or the bytes of a file (format v1).
    dtype : {numpy.float64, numpy.float32}, default=numpy.float64
        Element type of the input, the weights and the outputs.

    Returns
    -------
    onnx.ModelProto

    Raises
    ------
    ImportError
        When the ``onnx`` package is not installed: ``pip install 'tme[onnx]'``.
    ValueError
        For a dtype other than float32 and float64.

    Examples
    --------
    >>> import numpy as np, tme
    >>> from tme.export_onnx import model_to_onnx
    >>> rng = np.random.default_rng(0)
    >>> X, y = rng.normal(size=(50, 2, 3)), rng.normal(size=(50, 2))
    >>> data = tme.TensorRidge().fit(X, y).to_bytes()
    >>> graph = model_to_onnx(tme.io.read_model(data), dtype=np.float32)
    >>> [i.name for i in graph.graph.input], [o.name for o in graph.graph.output]
    (['X'], ['y'])
    >>> graph.opset_import[0].version
    13

    With ONNX Runtime installed, the graph predicts as the Predictor does:

    >>> import onnxruntime as ort  # doctest: +SKIP
    >>> text, cpu = graph.SerializeToString(), ["CPUExecutionProvider"]
    >>> run = ort.InferenceSession(text, providers=cpu).run  # doctest: +SKIP
    >>> x32 = X.reshape(50, 6).astype(np.float32)  # C order: (50, 2, 3) -> (50, 6)
    >>> (out,) = run(None, {"X": x32})  # doctest: +SKIP
    >>> want = tme.Predictor.from_bytes(data).predict(X)
    >>> bool(np.allclose(out, want, rtol=1e-4, atol=1e-4))  # doctest: +SKIP
    True
    """
    dt = _check_dtype(dtype)
    onnx = require_onnx()
    p = int(np.prod(m.input_shape))
    helper = onnx.helper
    elem = getattr(onnx.TensorProto, _DTYPES[dt])
    g = _Graph(onnx, dt)
    x = INPUT_NAME
    if "input.mean" in m.tensors:
        mean = g.constant("input.mean", m.tensors["input.mean"].reshape(1, p))
        x = g.node("Sub", [INPUT_NAME, mean], "X.centred")
    outputs = _layers(g, m, x)
    widths = {"y": m.n_outputs, "gate": m.n_experts, "probabilities": m.n_experts}
    graph = helper.make_graph(
        g.nodes,
        f"tme_{m.kind}",
        [helper.make_tensor_value_info(INPUT_NAME, elem, ["N", p])],
        [helper.make_tensor_value_info(o, elem, ["N", widths[o]]) for o in outputs],
        initializer=g.initializers,
        doc_string=(
            f"tme {m.kind} model, input shape {list(m.input_shape)}: input X (N, {p}) "
            f"(samples flattened in C order), outputs {', '.join(outputs)}"
        ),
    )
    model = helper.make_model(
        graph,
        opset_imports=[helper.make_opsetid("", OPSET)],
        producer_name="tme",
        producer_version=__version__,
        ir_version=IR_VERSION,
    )
    props = {
        "tme.kind": m.kind,
        "tme.input_shape": json.dumps(list(m.input_shape)),
        "tme.n_experts": str(m.n_experts),
        "tme.n_outputs": str(m.n_outputs),
    }
    if "classes" in m.metadata:
        props["tme.classes"] = m.metadata["classes"]
    helper.set_model_props(model, props)
    onnx.checker.check_model(model)
    return model
