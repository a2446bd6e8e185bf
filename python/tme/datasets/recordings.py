"""Read and write tactile-myography recordings as plain files, one directory each
(JSON metadata, CSV or .npy frames, CSV stimulus and phases; docs/data.md)."""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .tmg import N_ALONG, N_AROUND, N_TAXELS, PHASES, Recording

__all__ = [
    "FRAMES_CSV",
    "FRAMES_NPY",
    "META_JSON",
    "PHASES_CSV",
    "STIMULUS_CSV",
    "TAXEL_COLUMNS",
    "load_recording",
    "save_recording",
]

#: File names inside a recording directory.
META_JSON = "recording.json"
FRAMES_CSV = "tmg.csv"
FRAMES_NPY = "tmg.npy"
STIMULUS_CSV = "stimulus.csv"
PHASES_CSV = "phases.csv"

#: Taxel column names of ``tmg.csv``, in C order of the (8, 40) frame.
TAXEL_COLUMNS = tuple(f"r{i}c{j:02d}" for i in range(N_ALONG) for j in range(N_AROUND))
_TIME_COLUMN = "time_s"
_FRAMES_HEADER = (_TIME_COLUMN, *TAXEL_COLUMNS)
_PHASES_HEADER = (_TIME_COLUMN, "phase", "movement")
#: Largest disagreement (s) allowed between the time columns of two files.
_TIME_TOLERANCE_S = 1e-6


def _csv_lines(columns: list[list[str]]) -> str:
    """CSV lines (no header) of columns of cells."""
    return "".join(",".join(row) + "\n" for row in zip(*columns, strict=True))


def _exact_strings(values: NDArray[np.float64]) -> list[str]:
    """The shortest strings that read back to the same floats (their repr)."""
    return [repr(v) for v in values.tolist()]


def save_recording(
    recording: Recording, path: str | os.PathLike[str], frames_format: str = "csv"
) -> Path:
    """Write a recording to a directory (created if needed).

    Parameters
    ----------
    recording : Recording
        The recording to write.
    path : str or path-like
        Directory of the recording. Existing files of the layout are overwritten;
        a frames file of the other format is removed, so the directory stays
        unambiguous.
    frames_format : {"csv", "npy"}, default="csv"
        ``tmg.csv`` (portable) or ``tmg.npy`` (float64, shape (n, 320), faster).

    Returns
    -------
    Path
        The directory.

    Examples
    --------
    >>> import tempfile
    >>> from tme.datasets.tmg import simulate_participant
    >>> from tme.datasets.recordings import load_recording, save_recording
    >>> rec = simulate_participant(0, rate_hz=2.0, random_state=0)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     folder = save_recording(rec, tmp)
    ...     print(sorted(p.name for p in folder.iterdir()))
    ...     print(load_recording(folder) == rec)
    ['phases.csv', 'recording.json', 'stimulus.csv', 'tmg.csv']
    True
    """
    if frames_format not in ("csv", "npy"):
        raise ValueError(
            f"frames_format must be 'csv' or 'npy'; found {frames_format!r}"
        )
    folder = Path(path)
    folder.mkdir(parents=True, exist_ok=True)
    n = len(recording)
    times = _exact_strings(recording.timestamps)
    flat = recording.frames.reshape(n, N_TAXELS)

    meta = {"participant": recording.participant, "rate_hz": recording.rate_hz}
    (folder / META_JSON).write_text(json.dumps(meta) + "\n", encoding="utf-8")
    if frames_format == "csv":
        (folder / FRAMES_NPY).unlink(missing_ok=True)
        lines = [",".join(_FRAMES_HEADER) + "\n"]
        lines += [
            t + "," + ",".join(map(repr, row)) + "\n"
            for t, row in zip(times, flat.tolist(), strict=True)
        ]
        (folder / FRAMES_CSV).write_text("".join(lines), encoding="utf-8")
    else:
        (folder / FRAMES_CSV).unlink(missing_ok=True)
        np.save(folder / FRAMES_NPY, np.ascontiguousarray(flat, dtype=np.float64))
    names = recording.movements
    stim = [times] + [
        _exact_strings(recording.stimulus[:, k]) for k in range(len(names))
    ]
    (folder / STIMULUS_CSV).write_text(
        ",".join((_TIME_COLUMN, *names)) + "\n" + _csv_lines(stim), encoding="utf-8"
    )
    labels = [times, recording.phase.tolist(), [str(m) for m in recording.movement]]
    (folder / PHASES_CSV).write_text(
        ",".join(_PHASES_HEADER) + "\n" + _csv_lines(labels), encoding="utf-8"
    )
    return folder


def _require_file(file: Path) -> None:
    if not file.is_file():
        raise FileNotFoundError(f"{file}: recording file not found")


def _read_rows(file: Path, header: tuple[str, ...]) -> list[list[str]]:
    """Rows (as strings) of a CSV file whose header must equal ``header``."""
    _require_file(file)
    with file.open(newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    if not rows:
        raise ValueError(f"{file}: empty file; expected the header {','.join(header)}")
    found = tuple(cell.strip() for cell in rows[0])
    if len(found) != len(header):
        raise ValueError(
            f"{file}: expected {len(header)} columns in the header, found {len(found)}"
        )
    if found != header:
        bad = next(
            i for i, (a, b) in enumerate(zip(found, header, strict=True)) if a != b
        )
        raise ValueError(
            f"{file}: header column {bad + 1} should be {header[bad]!r}; "
            f"found {found[bad]!r}"
        )
    body = rows[1:]
    if not body:
        raise ValueError(
            f"{file}: no samples; expected at least 1 row after the header"
        )
    for line, row in enumerate(body, start=2):
        if len(row) != len(header):
            raise ValueError(
                f"{file}: line {line}: expected {len(header)} columns, found {len(row)}"
            )
    return body


def _read_stimulus_header(file: Path) -> tuple[str, ...]:
    """The header of ``stimulus.csv``: ``time_s`` and distinct movement names."""
    _require_file(file)
    with file.open(newline="", encoding="utf-8") as handle:
        header = tuple(cell.strip() for cell in next(csv.reader(handle), []))
    if not header:
        raise ValueError(f"{file}: empty file; expected the header time_s,<movements>")
    if header[0] != _TIME_COLUMN:
        raise ValueError(
            f"{file}: header column 1 should be {_TIME_COLUMN!r}; found {header[0]!r}"
        )
    names = header[1:]
    if not names or not all(names) or len(set(names)) != len(names):
        raise ValueError(
            f"{file}: expected one named column per movement after {_TIME_COLUMN!r}, "
            f"distinct and non-empty; found {list(names)}"
        )
    return header


def _parse_floats(file: Path, rows: list[list[str]], what: str) -> NDArray[np.float64]:
    """Float array of string rows; non-numbers and non-finite values are errors."""
    try:
        values = np.array(rows, dtype=np.float64)
    except ValueError:
        for line, row in enumerate(rows, start=2):
            for cell in row:
                try:
                    float(cell)
                except ValueError:
                    raise ValueError(
                        f"{file}: line {line}: expected a number in the {what}, "
                        f"found {cell!r}"
                    ) from None
        raise
    if not np.all(np.isfinite(values)):
        line = int(np.flatnonzero(~np.isfinite(values).all(axis=1))[0]) + 2
        raise ValueError(f"{file}: line {line}: expected finite numbers, found NaN/inf")
    return values


def _check_times_increase(file: Path, times: NDArray[np.float64]) -> None:
    steps = np.diff(times)
    if np.any(steps <= 0):
        i = int(np.flatnonzero(steps <= 0)[0])
        raise ValueError(
            f"{file}: time_s must be strictly increasing; found {float(times[i])!r} "
            f"(line {i + 2}) then {float(times[i + 1])!r} (line {i + 3})"
        )


def _read_meta(file: Path) -> tuple[int, float]:
    _require_file(file)
    try:
        meta = json.loads(file.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"{file}: expected a JSON object; found invalid JSON") from err
    if not isinstance(meta, dict) or set(meta) != {"participant", "rate_hz"}:
        found = sorted(meta) if isinstance(meta, dict) else type(meta).__name__
        raise ValueError(
            f"{file}: expected the keys ['participant', 'rate_hz']; found {found}"
        )
    participant, rate = meta["participant"], meta["rate_hz"]
    if isinstance(participant, bool) or not isinstance(participant, int):
        raise ValueError(
            f"{file}: participant must be an integer; found {participant!r}"
        )
    if (
        isinstance(rate, bool)
        or not isinstance(rate, (int, float))
        or not (math.isfinite(rate) and rate > 0)
    ):
        raise ValueError(f"{file}: rate_hz must be a number > 0; found {rate!r}")
    return participant, float(rate)


def _read_frames_npy(file: Path) -> NDArray[np.float64]:
    try:
        # No pickles: a file is untrusted input.
        array = np.load(file, allow_pickle=False)
    except ValueError as err:
        raise ValueError(f"{file}: expected a numeric .npy array; {err}") from err
    if not isinstance(array, np.ndarray) or array.dtype.kind not in "iuf":
        raise ValueError(f"{file}: expected a numeric .npy array; found {array.dtype}")
    if array.ndim == 3 and array.shape[1:] == (N_ALONG, N_AROUND):
        array = array.reshape(array.shape[0], -1)
    if array.ndim != 2 or array.shape[1] != N_TAXELS:
        raise ValueError(
            f"{file}: expected shape (n, {N_TAXELS}) or "
            f"(n, {N_ALONG}, {N_AROUND}); found {array.shape}"
        )
    if array.shape[0] == 0:
        raise ValueError(f"{file}: no samples; expected at least 1 frame")
    array = array.astype(np.float64)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{file}: expected finite numbers, found NaN/inf")
    return array


def load_recording(path: str | os.PathLike[str]) -> Recording:
    """Read a recording directory written by :func:`save_recording` or by hand.

    Parameters
    ----------
    path : str or path-like
        Directory holding ``recording.json``, ``tmg.csv`` or ``tmg.npy`` (exactly
        one of them), ``stimulus.csv`` and ``phases.csv``.

    Returns
    -------
    Recording
        Frames of shape (n, 8, 40), in the units of the file.

    Raises
    ------
    FileNotFoundError
        If the directory or one of its files is missing (the message names it).
    ValueError
        If a file is malformed: wrong header or column count, a value that is not
        a finite number, time_s not strictly increasing or disagreeing between
        files, files of different lengths, an unknown phase label, a movement
        outside 0 .. (number of stimulus columns - 1), a stimulus outside [0, 1],
        or unnamed or repeated movement columns. The message names the file,
        the expected and the found value.

    Examples
    --------
    >>> import tempfile
    >>> from tme.datasets.tmg import simulate_participant
    >>> from tme.datasets.recordings import load_recording, save_recording
    >>> rec = simulate_participant(4, rate_hz=2.0, random_state=0)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     back = load_recording(save_recording(rec, tmp, frames_format="npy"))
    >>> back.participant, back.frames.shape, back == rec
    (4, (720, 8, 40), True)
    """
    folder = Path(path)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: recording directory not found")
    participant, rate_hz = _read_meta(folder / META_JSON)

    csv_file, npy_file = folder / FRAMES_CSV, folder / FRAMES_NPY
    if csv_file.is_file() and npy_file.is_file():
        raise ValueError(
            f"{folder}: expected one frames file, {FRAMES_CSV} or {FRAMES_NPY}; "
            "found both"
        )
    stim_file = folder / STIMULUS_CSV
    stim_header = _read_stimulus_header(stim_file)
    movements = stim_header[1:]
    stim = _parse_floats(stim_file, _read_rows(stim_file, stim_header), "stimulus")
    times = stim[:, 0]
    _check_times_increase(stim_file, times)

    if csv_file.is_file():
        table = _parse_floats(csv_file, _read_rows(csv_file, _FRAMES_HEADER), "frames")
        frames = table[:, 1:]
        _check_times_increase(csv_file, table[:, 0])
        timed_files = [(csv_file, table[:, 0])]
    elif npy_file.is_file():
        frames = _read_frames_npy(npy_file)
        timed_files = []
    else:
        raise FileNotFoundError(
            f"{csv_file}: recording file not found (nor {FRAMES_NPY})"
        )
    frames_file = csv_file if csv_file.is_file() else npy_file

    phase_file = folder / PHASES_CSV
    phase_rows = _read_rows(phase_file, _PHASES_HEADER)
    phase_times = _parse_floats(phase_file, [[row[0]] for row in phase_rows], "time_s")
    _check_times_increase(phase_file, phase_times[:, 0])
    timed_files.append((phase_file, phase_times[:, 0]))

    lengths = {stim_file: len(times), frames_file: len(frames)}
    lengths[phase_file] = len(phase_rows)
    if len(set(lengths.values())) > 1:
        found = ", ".join(f"{f.name}: {k}" for f, k in lengths.items())
        raise ValueError(f"{folder}: files must have the same number of rows; {found}")
    for file, file_times in timed_files:
        gap = np.abs(file_times - times)
        if np.any(gap > _TIME_TOLERANCE_S):
            i = int(np.argmax(gap > _TIME_TOLERANCE_S))
            raise ValueError(
                f"{file}: line {i + 2}: time_s {float(file_times[i])!r} disagrees with "
                f"{stim_file.name} ({float(times[i])!r})"
            )

    phases = [row[1].strip() for row in phase_rows]
    for line, label in enumerate(phases, start=2):
        if label not in PHASES:
            raise ValueError(
                f"{phase_file}: line {line}: phase must be one of {PHASES}; "
                f"found {label!r}"
            )
    movement = np.empty(len(phase_rows), dtype=np.int64)
    for i, row in enumerate(phase_rows):
        cell = row[2].strip()
        if not (cell.isdigit() and int(cell) < len(movements)):
            raise ValueError(
                f"{phase_file}: line {i + 2}: movement must be an integer in "
                f"0..{len(movements) - 1}; found {cell!r}"
            )
        movement[i] = int(cell)
    levels = stim[:, 1:]
    if levels.min() < 0 or levels.max() > 1:
        line = int(np.flatnonzero(((levels < 0) | (levels > 1)).any(axis=1))[0]) + 2
        raise ValueError(
            f"{stim_file}: line {line}: stimulus must be in [0, 1]; found "
            f"{levels[line - 2].tolist()}"
        )

    return Recording(
        frames=frames.reshape(-1, N_ALONG, N_AROUND),
        timestamps=times,
        stimulus=levels,
        phase=np.asarray(phases, dtype=str),
        movement=movement,
        participant=participant,
        rate_hz=rate_hz,
        movements=movements,
    )
