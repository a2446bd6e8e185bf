"""Files the user owns: writing them atomically, and checking paths before any work.

Every file tme writes (model files, CSV tables, predictions) goes through
:func:`write_atomic`, and every command checks its outputs with
:func:`check_output_path` before it starts, so that a mistyped folder is reported in
a second, not after an hour of fitting, and in the user's words: the path as given,
never a temporary name.
"""

from __future__ import annotations

import os
import secrets
import stat
from collections.abc import Iterable
from pathlib import Path

from .exceptions import PathError

__all__ = ["OutputPathError", "check_output_path", "file_kind", "write_atomic"]

PathLike = str | os.PathLike


class OutputPathError(PathError):
    """An output path tme cannot or will not write (a :class:`tme.PathError`).

    For instance a missing or read-only folder, an empty name, a device, FIFO or
    folder where a file should go, or one of the command's own inputs. The message
    starts with the path as the user gave it and says what was found there.
    """


def file_kind(mode: int) -> str | None:
    """What a file that is not a regular file is, in words.

    Parameters
    ----------
    mode : int
        ``st_mode`` of :func:`os.stat`.

    Returns
    -------
    str or None
        E.g. ``"a directory"`` or ``"a FIFO (named pipe)"``; None for a regular file.

    Examples
    --------
    >>> import os
    >>> file_kind(os.stat("/dev/null").st_mode)
    'a character device'
    """
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"  # pragma: no cover - doors, whiteouts


def _stat(text: str, real: Path) -> os.stat_result | None:
    """``os.stat`` of ``real`` (symlinks followed); None when nothing is there."""
    try:
        return os.stat(real)
    except (FileNotFoundError, NotADirectoryError):  # ENOTDIR: a parent is a file
        return None
    except OSError as exc:  # ELOOP, EACCES, ENAMETOOLONG
        raise OutputPathError(f"{text}: cannot be written ({exc.strerror})") from None


def _refuse_non_regular(text: str, st: os.stat_result | None) -> None:
    kind = None if st is None else file_kind(st.st_mode)
    if kind is not None:
        raise OutputPathError(
            f"{text} is {kind}; expected a regular file or a new name (tme replaces "
            "only regular files)"
        )


def _folder_shown(text: str, target: Path, real: Path) -> str:
    """The folder of the output, as the user would name it."""
    if target.is_symlink():
        return str(real.parent)
    return os.path.dirname(text) or "."


def _probe(text: str, folder: Path, shown: str) -> None:
    """Create and remove a file in ``folder``: the only test that tells, e.g., that
    /proc refuses new files even to root (os.access says it may write there)."""
    probe = folder / f".tme-probe.{secrets.token_hex(6)}.tmp"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise OutputPathError(
            f"{text}: the folder {shown} does not accept new files (creating one "
            f"failed: {exc.strerror})"
        ) from None
    os.close(fd)
    probe.unlink(missing_ok=True)


def _same_file(real: Path, other: PathLike) -> bool:
    try:
        return os.path.samefile(real, other)
    except OSError:  # one of them does not exist (yet): compare the names
        return real == Path(os.path.realpath(other))


def check_output_path(
    path: PathLike, *, inputs: Iterable[PathLike] = (), directory: bool = False
) -> Path:
    """Check, before any work, that the command can write its output at ``path``.

    A file output must be a regular file or a new name in an existing folder where
    files can be created; a folder output (``directory=True``) must be a folder, or
    a new name under a folder where files can be created (the command creates it).
    Symbolic links are followed, as :func:`write_atomic` does. Nothing is written
    but a probe file, created and removed at once in the folder.

    Parameters
    ----------
    path : str or path-like
        The output as the user gave it.
    inputs : iterable of path-like, optional
        The command's input files: the output must be none of them (compared after
        resolving symbolic links, and with :func:`os.path.samefile` when both
        exist), so that ``tme fit data.npz -o data.npz`` cannot overwrite its data.
    directory : bool, default=False
        The output is a folder rather than a file.

    Returns
    -------
    pathlib.Path
        ``path`` as a Path.

    Raises
    ------
    OutputPathError
        When the output cannot or must not be written; the message starts with
        ``path`` as given and says what was found.

    Examples
    --------
    >>> check_output_path("")
    Traceback (most recent call last):
    ...
    tme.files.OutputPathError: the output path is empty; expected a file name
    """
    text = os.fspath(path)
    what = "a folder name" if directory else "a file name"
    if text == "":
        raise OutputPathError(f"the output path is empty; expected {what}")
    target = Path(text)
    real = Path(os.path.realpath(target))
    for source in inputs:
        if _same_file(real, source):
            raise OutputPathError(
                f"{text} is also an input of this command ({os.fspath(source)}); "
                "expected a different output path, so that the input is not "
                "overwritten"
            )
    st = _stat(text, real)
    if directory:
        if st is not None:
            if not stat.S_ISDIR(st.st_mode):
                kind = file_kind(st.st_mode) or "a regular file"
                raise OutputPathError(f"{text} is {kind}; expected a folder")
            _probe(text, real, text)
            return target
        # The command creates the folder (and its parents): the nearest existing
        # ancestor must be a folder that accepts new entries.
        ancestor = real.parent
        while (anc_st := _stat(text, ancestor)) is None and ancestor != ancestor.parent:
            ancestor = ancestor.parent
        if anc_st is not None and not stat.S_ISDIR(anc_st.st_mode):
            raise OutputPathError(f"{text}: {ancestor} is not a folder")
        _probe(text, ancestor, str(ancestor))
        return target
    _refuse_non_regular(text, st)
    shown = _folder_shown(text, target, real)
    folder_st = _stat(text, real.parent)
    if folder_st is None:
        raise OutputPathError(f"{text}: the folder {shown} does not exist")
    if not stat.S_ISDIR(folder_st.st_mode):
        raise OutputPathError(f"{text}: {shown} is not a folder")
    _probe(text, real.parent, shown)
    return target


def write_atomic(path: PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path``: the file is either the old one or the complete new
    one, never half-written.

    The bytes go to a temporary file in the same folder, which then replaces
    ``path`` (:func:`os.replace`). A symbolic link is followed: its target is
    replaced and the link kept. A device, FIFO, socket or folder at ``path`` is
    refused rather than replaced by a regular file. The new file gets the
    permissions of a plain ``open(path, "wb")`` on a new file (0o666 less the
    umask), not the temporary file's usual 0o600.

    Parameters
    ----------
    path : str or path-like
        The file to write.
    data : bytes
        Its whole content.

    Returns
    -------
    pathlib.Path
        ``path`` as given (not the resolved target of a link).

    Raises
    ------
    OutputPathError
        When ``path`` is empty or not a regular file, its folder is missing or
        refuses new files, or the write fails; the message names ``path`` as given,
        never the temporary name.
    """
    text = os.fspath(path)
    if text == "":
        raise OutputPathError("the output path is empty; expected a file name")
    target = Path(text)
    # realpath resolves every link of the chain, so os.replace acts on the file the
    # link points to; replacing the link itself would turn it into a plain file.
    real = Path(os.path.realpath(target))
    _refuse_non_regular(text, _stat(text, real))
    # Not tempfile.mkstemp: its file is 0o600 whatever the umask. O_EXCL with mode
    # 0o666 lets the kernel apply the umask, as for any new file.
    while True:
        tmp = real.with_name(f".{real.name}.{secrets.token_hex(6)}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:  # pragma: no cover - 48 random bits
            continue
        except OSError as exc:
            shown = _folder_shown(text, target, real)
            # ENOENT also comes from folders that exist but take no new files
            # (/proc), so ask the folder rather than trust the errno.
            reason = (
                "does not exist"
                if not real.parent.is_dir()
                else f"does not accept new files (creating one failed: {exc.strerror})"
            )
            raise OutputPathError(f"{text}: the folder {shown} {reason}") from None
    try:
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, real)
        except OSError as exc:  # ENOSPC, EDQUOT, EIO: name the user's path
            raise OutputPathError(
                f"{text}: writing failed ({exc.strerror or exc}); the old file, if "
                "any, is unchanged"
            ) from exc
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return target
