"""Writing result files atomically: a file appears complete or not at all."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable

from .errors import ModelError

__all__ = ["atomic_write", "atomic_text", "sync"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | Path, write: Callable[[str], object]) -> None:
    """Call ``write(temporary_path)`` next to ``path``, then rename it onto ``path``.

    The temporary file gets the permissions a newly created file would get
    (mkstemp's 0600 would otherwise survive the rename).
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise ModelError(f"cannot write {path}: the folder {path.parent} does not exist",
                         field=str(path))
    if path.is_dir():
        raise ModelError(f"cannot write {path}: it is a folder", field=str(path))
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        sync(tmp)               # the data on disk before the name: no empty file after a crash
        os.replace(tmp, path)
        sync(path.parent)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def sync(path: str | Path) -> None:
    """fsync a file or a folder (folders only where the platform allows it)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:      # some file systems refuse fsync on folders
        pass
    finally:
        os.close(fd)


def atomic_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    atomic_write(path, lambda tmp: Path(tmp).write_text(text))
