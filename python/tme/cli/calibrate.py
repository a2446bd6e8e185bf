"""``tme calibrate``: keep a reference recording in a model file, or adapt a model
file to a moved sensor from a short recording (:mod:`tme.recalibration`,
docs/adaptation.md)."""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from typing import Any

from .. import io
from ..exceptions import ModelFormatError, TmeError
from ..files import check_output_path, write_atomic
from .inputs import check_values, invalid_model, read_input, read_model_bytes
from .parsing import CliError, add_subcommand, int_at_least, one_line, sample_shape

__all__ = ["add_calibrate_command", "calibrate_command"]

_FORMATS = "tme calibrate reads a .npz with the frames and their cue (see --x-key)"


def calibrate_command(args: argparse.Namespace) -> int:
    """Write the model of ``args.model`` with a reference (``--reference``) or
    recalibrated from ``args.recording`` to ``args.output``."""
    check_output_path(args.output, inputs=[args.model, args.recording])
    data = read_model_bytes(args.model)
    try:
        io.read_model(data)
    except ModelFormatError as exc:
        raise invalid_model(args.model, exc) from None
    frames = read_input(args.recording, args.x_key, _FORMATS)
    targets = read_input(args.recording, args.y_key, _FORMATS)
    for arr, key in ((frames, args.x_key), (targets, args.y_key)):
        check_values(arr, f"{args.recording}: {key}")
    frame = tuple(args.frame_shape) if args.frame_shape else None
    if frame is not None and len(frame) != 2:
        raise CliError(
            f"--frame-shape must be rows x columns, e.g. 8x40; found {frame}"
        )
    if frame is not None and frames.ndim == 2:  # flattened frames, as RR reads them
        frames = frames.reshape(len(frames), *frame)

    from ..recalibration import recalibrate, with_reference

    grid = {"max_along": args.max_along, "max_around": args.max_around}
    try:
        if args.reference:
            out = with_reference(data, frames, targets, frame, args.max_delay)
            found: Any = None
        else:
            out, found = recalibrate(
                data,
                frames,
                targets,
                frame_shape=frame,
                method=args.method,
                max_delay=args.max_delay,
                fit_gain=args.fit_gain,
                **grid,
            )
    except (TmeError, ValueError) as exc:
        raise CliError(f"{args.recording}: {one_line(str(exc))}") from None
    path = write_atomic(args.output, out)
    if args.quiet:
        return 0
    if found is None:
        print(
            f"wrote {path}: {args.model} with the reference recording "
            f"{args.recording} ({len(frames)} samples); recalibrate it after the "
            "sensor moves with: tme calibrate MODEL RECORDING -o OUT"
        )
    elif args.json:
        print(json.dumps({"output": str(path), **asdict(found)}))
    else:
        print(
            f"wrote {path}: moved {found.along:+.2f} rows along and "
            f"{found.around:+.2f} columns around, gain {found.gain:.3f} "
            f"({found.method}); RMSE on {args.recording} {found.rmse_before:.4f} "
            f"before, {found.rmse_after:.4f} after"
        )
    return 0


def add_calibrate_command(sub: Any) -> None:
    """Add ``calibrate`` to the subparsers ``sub``."""
    parser = add_subcommand(
        sub,
        "calibrate",
        "keep a reference recording in a model file, or adapt one to a moved sensor",
        " With --reference, RECORDING (the frames and their cue, where the model was "
        "trained: the training recording, or a short protocol) is kept in the "
        "output. Without it, RECORDING is a short protocol (a rest and one "
        "contraction of each movement) recorded after the sensor moved, and the "
        "output reads the new frames as the model read the old ones. The output is "
        "an ordinary model file.",
    )
    parser.add_argument("model", help="model file (trr or tme)")
    parser.add_argument("recording", help=".npz with the frames and their cue")
    parser.add_argument(
        "-o", "--output", required=True, help="model file to write (required)"
    )
    parser.add_argument(
        "--reference",
        action="store_true",
        help="keep RECORDING as the model's reference instead of recalibrating "
        "(default: off)",
    )
    parser.add_argument(
        "--x-key", default="X", help="name of the frames in the .npz (default: X)"
    )
    parser.add_argument(
        "--y-key", default="y", help="name of the cue in the .npz (default: y)"
    )
    parser.add_argument(
        "--frame-shape",
        type=sample_shape,
        help="rows x columns of a frame, e.g. 8x40, for a model of flattened "
        "frames (default: the model's input shape)",
    )
    parser.add_argument(
        "--method",
        choices=("auto", "registration", "prediction"),
        default="auto",
        help="registration against the model's reference, or the model's own "
        "error on RECORDING (default: auto, registration)",
    )
    parser.add_argument(
        "--max-delay",
        type=int_at_least(0),
        default=0,
        help="longest delay of the response behind the cue tried, in samples "
        "(default: 0)",
    )
    parser.add_argument(
        "--fit-gain",
        action="store_true",
        help="also fit the patterns' amplitude, when the reference is the same "
        "short protocol (default: off)",
    )
    parser.add_argument(
        "--max-along",
        type=float,
        default=2.0,
        help="largest move along the forearm tried, rows (default: 2.0)",
    )
    parser.add_argument(
        "--max-around",
        type=float,
        default=4.0,
        help="largest move around the forearm tried, columns (default: 4.0)",
    )
    parser.add_argument(
        "--json",
        action="store_true",
        help="print what was found as JSON (default: off)",
    )
    parser.add_argument(
        "--quiet", action="store_true", help="print nothing on success (default: off)"
    )
    parser.set_defaults(run=calibrate_command)
