"""tme.files: outputs are checked before any work, and written atomically without
ever replacing a device, FIFO or folder; every message names the user's path."""

import os
import re
import stat
from pathlib import Path

import numpy as np
import pytest
import tme
from tme.files import OutputPathError, check_output_path, file_kind, write_atomic

needs_proc = pytest.mark.skipif(
    not Path("/proc/self").is_dir(), reason="needs Linux /proc"
)


def _fifo(tmp_path: Path) -> Path:
    if not hasattr(os, "mkfifo"):
        pytest.skip("needs os.mkfifo")
    path = tmp_path / "pipe.tme"
    os.mkfifo(path)
    return path


def _ridge() -> tme.TensorRidge:
    X = np.random.default_rng(0).normal(size=(40, 2, 3))
    return tme.TensorRidge(rank=1, random_state=0).fit(X, X[:, 0, 0])


# ------------------------------------------------------------ non-regular targets


def test_write_atomic_refuses_a_fifo_and_leaves_it(tmp_path):
    fifo = _fifo(tmp_path)
    with pytest.raises(OutputPathError) as info:
        write_atomic(fifo, b"data")
    assert str(info.value) == (
        f"{fifo} is a FIFO (named pipe); expected a regular file or a new name "
        "(tme replaces only regular files)"
    )
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe.tme"]


def test_save_refuses_a_fifo(tmp_path):
    fifo = _fifo(tmp_path)
    with pytest.raises(OutputPathError, match="is a FIFO"):
        _ridge().save(fifo)
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["pipe.tme"]


def test_write_atomic_refuses_a_directory(tmp_path):
    folder = tmp_path / "models"
    folder.mkdir()
    with pytest.raises(OutputPathError) as info:
        write_atomic(folder, b"data")
    assert str(info.value).startswith(f"{folder} is a directory; expected a regular")
    assert folder.is_dir() and list(folder.iterdir()) == []


def test_dev_null_is_refused_by_its_type_only():
    # Only the type of /dev/null is read: nothing here writes to it.
    assert file_kind(os.stat("/dev/null").st_mode) == "a character device"
    with pytest.raises(OutputPathError) as info:
        check_output_path("/dev/null")
    assert str(info.value) == (
        "/dev/null is a character device; expected a regular file or a new name "
        "(tme replaces only regular files)"
    )


def test_a_symlink_is_followed_and_kept(tmp_path):
    target = tmp_path / "real.tme"
    target.write_bytes(b"old")
    link = tmp_path / "link.tme"
    link.symlink_to(target.name)
    assert write_atomic(link, b"new") == link
    assert link.is_symlink() and os.readlink(link) == "real.tme"
    assert target.read_bytes() == b"new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link.tme", "real.tme"]
    # a link to a FIFO is refused like the FIFO
    fifo = _fifo(tmp_path)
    to_fifo = tmp_path / "to-fifo.tme"
    to_fifo.symlink_to(fifo)
    with pytest.raises(OutputPathError, match="^" + re.escape(f"{to_fifo} is a FIFO")):
        write_atomic(to_fifo, b"x")
    assert stat.S_ISFIFO(os.stat(to_fifo).st_mode)


def test_a_dangling_symlink_creates_its_target(tmp_path):
    link = tmp_path / "link.tme"
    link.symlink_to("made.tme")
    check_output_path(link)
    write_atomic(link, b"x")
    assert link.is_symlink() and (tmp_path / "made.tme").read_bytes() == b"x"


# ------------------------------------------------- missing or unwritable folders


def test_write_atomic_names_the_users_path_for_a_missing_folder(tmp_path):
    path = tmp_path / "nodir" / "m.tme"
    with pytest.raises(OutputPathError) as info:
        write_atomic(path, b"x")
    assert str(info.value) == f"{path}: the folder {tmp_path / 'nodir'} does not exist"
    assert ".tmp" not in str(info.value)
    with pytest.raises(OutputPathError) as info:
        _ridge().save(path)
    assert str(info.value) == f"{path}: the folder {tmp_path / 'nodir'} does not exist"


def test_write_atomic_relative_path_names_the_folder_as_given(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(OutputPathError) as info:
        write_atomic("nodir/m.tme", b"x")
    assert str(info.value) == "nodir/m.tme: the folder nodir does not exist"


@needs_proc
def test_write_atomic_in_proc_names_the_users_path():
    with pytest.raises(OutputPathError) as info:
        write_atomic("/proc/m.tme", b"x")
    assert str(info.value).startswith(
        "/proc/m.tme: the folder /proc does not accept new files"
    )
    assert ".tmp" not in str(info.value)


@pytest.mark.skipif(
    not hasattr(os, "geteuid") or os.geteuid() == 0,
    reason="root writes in read-only folders",
)
def test_write_atomic_in_a_read_only_folder(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        with pytest.raises(OutputPathError, match="does not accept new files"):
            write_atomic(folder / "m.tme", b"x")
        with pytest.raises(OutputPathError, match="does not accept new files"):
            check_output_path(folder / "m.tme")
    finally:
        folder.chmod(0o700)


def test_empty_path_is_refused():
    for call in (lambda: write_atomic("", b"x"), lambda: check_output_path("")):
        with pytest.raises(OutputPathError) as info:
            call()
        assert str(info.value) == "the output path is empty; expected a file name"
    with pytest.raises(OutputPathError) as info:
        check_output_path("", directory=True)
    assert str(info.value) == "the output path is empty; expected a folder name"


# ------------------------------------------------------------ check_output_path


def test_check_output_path_accepts_and_leaves_nothing(tmp_path):
    assert check_output_path(tmp_path / "m.tme") == tmp_path / "m.tme"
    (tmp_path / "old.tme").write_bytes(b"old")
    check_output_path(tmp_path / "old.tme")
    assert check_output_path(tmp_path / "a" / "b", directory=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.tme"]
    assert (tmp_path / "old.tme").read_bytes() == b"old"


@needs_proc
def test_check_output_path_refuses_proc():
    with pytest.raises(OutputPathError) as info:
        check_output_path("/proc/m.tme")
    assert str(info.value) == (
        "/proc/m.tme: the folder /proc does not accept new files (creating one "
        "failed: No such file or directory)"
    )
    with pytest.raises(OutputPathError, match=r"^/proc/tme-out: the folder /proc "):
        check_output_path("/proc/tme-out", directory=True)


def test_check_output_path_missing_folder(tmp_path):
    path = tmp_path / "nodir" / "m.tme"
    with pytest.raises(OutputPathError) as info:
        check_output_path(path)
    assert str(info.value) == f"{path}: the folder {tmp_path / 'nodir'} does not exist"


def test_check_output_path_folder_outputs(tmp_path):
    file = tmp_path / "file.txt"
    file.write_text("x")
    with pytest.raises(OutputPathError) as info:
        check_output_path(file, directory=True)
    assert str(info.value) == f"{file} is a regular file; expected a folder"
    with pytest.raises(OutputPathError) as info:
        check_output_path(file / "sub", directory=True)
    assert str(info.value) == f"{file / 'sub'}: {file} is not a folder"
    fifo = _fifo(tmp_path)
    with pytest.raises(OutputPathError, match="is a FIFO"):
        check_output_path(fifo, directory=True)


def test_check_output_path_refuses_an_input(tmp_path, monkeypatch):
    data = tmp_path / "data.npz"
    data.write_bytes(b"precious")
    monkeypatch.chdir(tmp_path)
    link = tmp_path / "alias.npz"
    link.symlink_to(data)
    for out in ("data.npz", "./data.npz", str(data), "sub/../data.npz", "alias.npz"):
        (tmp_path / "sub").mkdir(exist_ok=True)
        with pytest.raises(OutputPathError) as info:
            check_output_path(out, inputs=[str(data)])
        assert str(info.value) == (
            f"{out} is also an input of this command ({data}); expected a different "
            "output path, so that the input is not overwritten"
        )
    # an input that does not exist yet is compared by name
    with pytest.raises(OutputPathError, match="is also an input"):
        check_output_path("new.npy", inputs=["./new.npy"])
    check_output_path("other.tme", inputs=[str(data)])
    assert data.read_bytes() == b"precious"


def test_output_path_errors_are_path_errors(tmp_path):
    # One family for every path tme refuses, input or output: except tme.PathError.
    with pytest.raises(tme.PathError):
        check_output_path("")
