"""The input files of the ``tme`` command line: .npy and .npz arrays and model files,
refused in one line, in the user's terms, when they cannot be used."""

from __future__ import annotations

import os
import re
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from ..exceptions import ModelFormatError
from ..files import file_kind
from ..io import limits
from .parsing import CliError, one_line

__all__ = [
    "NPY_MAGIC",
    "ZIP_MAGIC",
    "check_input_file",
    "check_values",
    "invalid_model",
    "is_npy",
    "is_npz",
    "load_predictor",
    "read_input",
    "read_model_bytes",
]

NPY_MAGIC = b"\x93NUMPY"
ZIP_MAGIC = (b"PK\x03\x04", b"PK\x05\x06")  # a .npz is a zip archive


def check_input_file(path: str, what: str) -> bytes:
    """The first bytes of the input file ``path``, after checking it is one.

    A FIFO or a device would block or never end; a folder fails with a message about
    ``[Errno 21]``: each is named for what it is.
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise CliError(f"{path}: no such file") from None
    except OSError as exc:
        raise CliError(f"{path}: cannot be read ({exc.strerror})") from None
    kind = file_kind(st.st_mode)
    if kind is not None:
        raise CliError(f"{path} is {kind}; expected {what}")
    try:
        with open(path, "rb") as fh:
            return fh.read(8)
    except OSError as exc:
        raise CliError(f"{path}: cannot be read ({exc.strerror})") from None


def is_npy(head: bytes) -> bool:
    return head.startswith(NPY_MAGIC)


def is_npz(head: bytes) -> bool:
    return head.startswith(ZIP_MAGIC)


def read_input(path: str, key: str, formats: str) -> np.ndarray:
    """The array of a .npy file, or the array ``key`` of a .npz file.

    ``formats`` says which files the command reads, for the message about a file
    that is neither (a CSV table, a pickle).
    """
    head = check_input_file(path, "a .npy or .npz file")
    if not (is_npy(head) or is_npz(head)):
        raise CliError(
            f"{path}: not a .npy or .npz file (it starts with {head[:6]!r}); {formats}"
        )
    with _read_errors(
        path, key, "not a readable .npy file", "not a readable .npy or .npz file"
    ):
        data = np.load(path, allow_pickle=False)
    if isinstance(data, np.ndarray):
        return data
    with data:
        if key not in data.files:
            raise CliError(
                f"{path}: expected an array named {key!r}, found {sorted(data.files)}"
            )
        unreadable = f"array {key!r} is not readable"
        with _read_errors(path, key, unreadable, unreadable):
            arr = np.asarray(data[key])
    return arr


@contextmanager
def _read_errors(path: str, key: str, bad_value: str, bad_file: str) -> Iterator[None]:
    """Turn the errors of reading an array into one-line :class:`CliError`.

    A pickled array is refused for what it is; another ``ValueError`` is
    ``bad_value``, an unreadable file or archive ``bad_file`` (with the reason).
    """
    try:
        yield
    except ValueError as exc:
        if "allow_pickle" in str(exc):
            raise CliError(_pickled(path, key)) from None
        raise CliError(f"{path}: {bad_value} ({one_line(str(exc))})") from None
    except (OSError, EOFError, zipfile.BadZipFile) as exc:
        raise CliError(f"{path}: {bad_file} ({exc})") from None


def _pickled(path: str, key: str) -> str:
    return (
        f"{path}: {key} is an array of Python objects (pickled), which tme does not "
        "load since unpickling can run code; save a numeric array instead"
    )


def _describe_dtype(dtype: np.dtype) -> str:
    kind = dtype.kind
    if kind in "US":
        return f"text (dtype {dtype})"
    if kind in "mM":
        return f"dates or times (dtype {dtype})"
    if kind == "V":
        return f"records (structured dtype {dtype})"
    return f"dtype {dtype}"


def check_values(arr: np.ndarray, where: str) -> None:
    """Refuse what the fits cannot use, with the reason in the user's terms.

    Magnitudes are the estimators' to judge: they fit X of any finite magnitude
    (scaled by a power of two) and say when y is too large for the covariances.
    """
    kind = arr.dtype.kind
    if kind == "c":
        raise CliError(
            f"{where} holds complex numbers (dtype {arr.dtype}); tme fits real values"
        )
    if kind not in "biuf":
        raise CliError(
            f"{where} holds {_describe_dtype(arr.dtype)}; expected numbers (a float "
            "or integer array)"
        )
    if kind != "f" or arr.size == 0:
        return
    bad = ~np.isfinite(arr)
    if bad.any():
        n_nan = int(np.isnan(arr).sum())
        first = np.unravel_index(int(np.flatnonzero(bad)[0]), arr.shape)[0]
        raise CliError(
            f"{where} holds {n_nan} NaN and {int(bad.sum()) - n_nan} infinite "
            f"values (the first in sample {first}); tme fits finite values"
        )


def read_model_bytes(path: str) -> bytes:
    """The bytes of the model file ``path``, refusing what is plainly not one."""
    head = check_input_file(path, "a tme model file")
    for test, what in ((is_npy, ".npy array"), (is_npz, ".npz (zip) archive")):
        if test(head):
            raise CliError(
                f"{path} is not a tme model file (it is a NumPy {what}; the model "
                "files are what tme fit -o writes)"
            )
    # Refused by its size before it is read, as the core's reader does.
    cap = int(limits()["max_file_bytes"])
    try:
        size = os.stat(path).st_size
        if size > cap:
            raise CliError(
                f"{path} is not a valid tme model file (file size: expected at most "
                f"{cap} bytes, found {size})"
            )
        return Path(path).read_bytes()
    except OSError as exc:
        raise CliError(f"{path}: cannot be read ({exc.strerror})") from None


def invalid_model(path: str, exc: Exception) -> CliError:
    text = re.sub(r"^invalid model file: ", "", one_line(str(exc)))
    return CliError(f"{path} is not a valid tme model file ({text})")


def load_predictor(path: str) -> Any:
    from .. import Predictor  # the compiled core, only needed to predict

    data = read_model_bytes(path)
    try:
        return Predictor.from_bytes(data)
    except ModelFormatError as exc:
        raise invalid_model(path, exc) from None
