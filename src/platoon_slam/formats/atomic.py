"""Atomic output files: every writer writes a temporary file beside the target and renames it
onto the target only when the file is complete, so a crash (or a full disk) never leaves a
file that looks finished but is not, and never destroys the previous version half-way."""

from __future__ import annotations

import os
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


def temporary_name(path: Path) -> Path:
    """Beside ``path``, hidden, with the same suffix (writers that go by the extension, such as
    matplotlib, laspy and trimesh, still pick the right format)."""
    return path.with_name(f".{path.stem}.{os.getpid()}.partial{path.suffix}")


@contextmanager
def replacing(path: Path | str) -> Iterator[Path]:
    """``with replacing(path) as tmp:`` write ``tmp``; on leaving the block without an error it
    is flushed to disk and renamed onto ``path`` in one step; on an error it is deleted."""
    path = Path(path)
    tmp = temporary_name(path)
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_bytes(path: Path | str, data: bytes) -> Path:
    with replacing(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def write_text(path: Path | str, text: str) -> Path:
    return write_bytes(path, text.encode("utf-8"))


def check_writable(path: Path | str) -> None:
    """Refuse an output file whose folder does not exist or cannot be written, before the work
    that makes it (a solve, a calibration) rather than after."""
    from ..errors import PlatoonSlamError

    path = Path(path)
    folder = path.parent
    if path.is_dir():
        raise PlatoonSlamError(f"{path}: is a folder; expected a file name")
    if not folder.is_dir():
        raise PlatoonSlamError(f"{path}: cannot write here: the folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise PlatoonSlamError(f"{path}: cannot write here: the folder {folder} is not writable")


def make_folder(path: Path | str) -> Path:
    """The output folder ``path``, created with its parents if need be; an error that names it if
    it cannot be (a file in the way, no permission)."""
    from ..errors import PlatoonSlamError

    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise PlatoonSlamError(f"{path}: cannot create the output folder ({err.strerror})") from None
    return path
