"""``tme export``: a model file as an ONNX graph of its forward pass
(:mod:`tme.export_onnx`, docs/deploy.md "ONNX")."""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from .. import io
from ..exceptions import ModelFormatError
from ..files import check_output_path, write_atomic
from .inputs import invalid_model, read_model_bytes
from .parsing import CliError, add_subcommand

__all__ = ["DTYPES", "add_export_command", "export_command"]

#: The element types of ``--dtype``.
DTYPES = ("float32", "float64")


def export_command(args: argparse.Namespace) -> int:
    """Write the ONNX graph of the model file ``args.model`` to ``args.onnx``.

    The output is checked before any work and written atomically; a missing
    ``onnx`` package is one line saying ``pip install 'tme[onnx]'``.
    """
    check_output_path(args.onnx, inputs=[args.model])
    from ..export_onnx import OPSET, model_to_onnx, output_names, require_onnx

    try:
        require_onnx()
    except ImportError as exc:
        raise CliError(str(exc)) from None
    data = read_model_bytes(args.model)
    try:
        m = io.read_model(data)
    except ModelFormatError as exc:
        raise invalid_model(args.model, exc) from None
    graph = model_to_onnx(m, dtype=args.dtype)
    path = write_atomic(args.onnx, graph.SerializeToString())
    if not args.quiet:
        p = int(np.prod(m.input_shape))
        print(
            f"wrote {path}: the {m.kind} model as ONNX (opset {OPSET}, {args.dtype}); "
            f"input X (N, {p}), outputs {', '.join(output_names(m.kind))}"
        )
    return 0


def add_export_command(sub: Any) -> None:
    """Add ``export`` to the subparsers ``sub``."""
    parser = add_subcommand(
        sub,
        "export",
        "export a model file as an ONNX graph (needs the onnx package)",
        " The graph computes what tme predict computes: input X (N, P), the samples "
        "flattened in C order; outputs y (trr), probabilities (tlr), or y and gate "
        "(tme). Opset 13.",
    )
    parser.add_argument("model", help="model file")
    parser.add_argument(
        "--onnx",
        required=True,
        metavar="OUT.onnx",
        help="ONNX file to write, exactly this name (required)",
    )
    parser.add_argument(
        "--dtype",
        choices=DTYPES,
        default="float64",
        help="element type of the input, weights and outputs (default: float64)",
    )
    parser.add_argument(
        "--quiet", action="store_true", help="no 'wrote' line (default: off)"
    )
    parser.set_defaults(run=export_command)
