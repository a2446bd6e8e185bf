"""What ``tme inspect`` shows of a model file: every field the file stores (its
shapes and ranks, the fit's parameters, iterations, convergence and log-likelihood,
the classes, the integrity digest, any other metadata), as a dict for ``--json``
and as text."""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from .. import io

__all__ = ["format_card", "model_card"]

#: The metadata keys that the card shows in their own fields (docs/format.md).
KNOWN_KEYS = {
    "format",
    "format_version",
    "model",
    "input_shape",
    "n_experts",
    "n_outputs",
    "producer",
    "params",
    "n_iter",
    "target_ndim",
    "classes",
    "fit_info",
    "digest",
}


def parameter_count(m: io.ModelFile) -> int:
    """Stored parameters: every factor entry, bias and covariance entry (not the
    centring, nor a reference recording)."""
    return int(
        sum(
            t.size
            for name, t in m.tensors.items()
            if name != "input.mean" and not name.startswith("reference.")
        )
    )


def model_card(m: io.ModelFile, path: str, size: int) -> dict[str, Any]:
    """Every field of a validated model file, as JSON-ready values.

    Parameters
    ----------
    m : tme.io.ModelFile
        The file, read by the one reader (so its digest, when it has one, matched).
    path : str
        Where it was read from, as the user gave it.
    size : int
        Its size in bytes.

    Returns
    -------
    dict
        ``kind``, shapes, ``ranks``, ``parameters``, ``dense_weights``,
        ``covariances`` (whether the file stores any: tme always, trr optionally),
        ``reference`` (whether it keeps a reference recording), ``digest``
        (None for a file written before the digest existed) and ``integrity``,
        ``params``, ``n_iter``, ``target_ndim``, ``fit`` (tme: ``converged``,
        ``init``, ``log_likelihood``), ``classes`` (tlr) and ``other_metadata``;
        a field the file does not store is None.

    Examples
    --------
    >>> import numpy as np, tme
    >>> X, y = np.random.default_rng(0).normal(size=(40, 2, 3)), np.arange(40.0)
    >>> data = tme.TensorRidge(rank=2).fit(X, y).to_bytes()
    >>> card = model_card(tme.io.read_model(data), "m.tme", len(data))
    >>> card["kind"], card["ranks"], card["params"]["rank"], card["integrity"]
    ('trr', {'experts': [2]}, 2, 'digest verified')
    """
    meta = m.metadata
    ranks: dict[str, Any] = {}
    if m.kind in ("tme", "tlr"):
        ranks["gate"] = int(m.tensors["gate.factor.0"].shape[1])
    if m.kind in ("tme", "trr"):
        ranks["experts"] = [
            int(m.tensors[f"expert.{k}.factor.0"].shape[1]) for k in range(m.n_experts)
        ]
    p = int(np.prod(m.input_shape))
    columns = (m.n_experts if m.kind != "trr" else 0) + m.n_experts * m.n_outputs
    digest = meta.get("digest")

    def parsed(key: str) -> Any:
        # the reader validated every one of these that is present
        return json.loads(meta[key]) if key in meta else None

    return {
        "file": path,
        "bytes": size,
        "kind": m.kind,
        "format_version": meta.get("format_version"),
        "producer": meta.get("producer"),
        "input_shape": list(m.input_shape),
        "n_experts" if m.kind != "tlr" else "n_classes": m.n_experts,
        "n_outputs": m.n_outputs,
        "ranks": ranks,
        "parameters": parameter_count(m),
        "dense_weights": [p, columns],
        "centred": "input.mean" in m.tensors,
        "covariances": any(name.endswith(".covariance") for name in m.tensors),
        "reference": "reference.rest" in m.tensors,
        "digest": digest,
        "integrity": (
            "digest verified"
            if digest is not None
            else "no digest (written before the digest existed, or by another "
            "writer): not checked"
        ),
        "params": parsed("params"),
        "n_iter": int(meta["n_iter"]) if "n_iter" in meta else None,
        "target_ndim": int(meta["target_ndim"]) if "target_ndim" in meta else None,
        "fit": parsed("fit_info"),
        "classes": parsed("classes"),
        "other_metadata": {k: v for k, v in meta.items() if k not in KNOWN_KEYS},
    }


def _log_likelihood(values: list[float | None]) -> str:
    finite = [v for v in values if v is not None]
    if not finite:
        return f"{len(values)} values, none finite"
    return (
        f"{len(values)} values, first {finite[0]:.6g}, last {finite[-1]:.6g}"
        if len(finite) > 1
        else f"1 value, {finite[0]:.6g}"
    )


def _text(value: Any) -> str:
    """A value as the text card shows it: a string as it is unless it holds a
    character that is not printable (a newline, a terminal escape), which would
    let a file forge lines of the card; then, and for anything else, as JSON."""
    if isinstance(value, str) and value.isprintable():
        return value
    return json.dumps(value)


def format_card(card: dict[str, Any]) -> str:
    """The card as text: one field per line, the nested ones indented below it.

    A long log-likelihood trace is summarised (its length, first and last value);
    ``--json`` gives it whole. Strings the file stores are shown as JSON when
    they hold a character that is not printable.
    """
    lines = []
    width = 15
    for key, value in card.items():
        if value is None or value == {}:
            value = "none"
        if key == "bytes":
            continue
        if key == "file":
            value = f"{value} ({card['bytes']} bytes)"
        if isinstance(value, dict) and key in ("params", "fit", "other_metadata"):
            lines.append(f"{key:>{width}}:")
            for sub, v in value.items():
                if sub == "log_likelihood" and isinstance(v, list):
                    shown = _log_likelihood(v)
                else:
                    shown = _text(v)
                lines.append(f"{'':>{width}}  {_text(sub)} = {shown}")
            continue
        lines.append(
            f"{key:>{width}}: {_text(value) if isinstance(value, str) else value}"
        )
    return "\n".join(lines)
