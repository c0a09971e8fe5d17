"""Writing result files atomically: a file appears complete or not at all."""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import Callable

from ..errors import FileError

__all__ = ["atomic_write", "atomic_text", "json_text", "sync", "writable"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str | Path, write: Callable[[str], object],
                 mode: int | None = None) -> None:
    """Call ``write(temporary_path)`` next to ``path``, then rename it onto ``path``.

    The temporary file gets ``mode``, by default the permissions a newly
    created file would get (mkstemp's 0600 would otherwise survive the rename).
    """
    path = Path(path)
    writable(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}-", suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask() if mode is None else mode)
        sync(tmp)               # the data on disk before the name: no empty file after a crash
        os.replace(tmp, path)
        sync(path.parent)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def writable(*paths: str | os.PathLike | None, field: str | None = None) -> None:
    """Refuse a result file that :func:`atomic_write` could not write (its folder
    missing, or a folder in its place) with a FileError naming it (or ``field``, the
    option that gave it); None is no file.  Commands and sweeps ask it before their
    work, so that a wrong path costs no run."""
    for path in map(Path, filter(None, paths)):
        if not path.parent.is_dir():
            raise FileError(f"cannot write {path}: the folder {path.parent} does not exist",
                            field=field or str(path))
        if path.is_dir():
            raise FileError(f"cannot write {path}: it is a folder", field=field or str(path))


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


def json_text(value, indent: int | None = None) -> str:
    """``value`` as strict JSON: a float that is not finite (an infinite RMS error of a
    run that blew up) becomes null, since JSON has no Infinity or NaN; the run's
    status says what happened."""
    def finite(item):
        if isinstance(item, float):
            return item if math.isfinite(item) else None
        if isinstance(item, dict):
            return {k: finite(v) for k, v in item.items()}
        if isinstance(item, (list, tuple)):
            return [finite(v) for v in item]
        return item
    return json.dumps(finite(value), indent=indent, allow_nan=False)


def atomic_text(path: str | Path, text: str, mode: int | None = None) -> None:
    """Write ``text`` to ``path`` atomically (with ``mode``, see :func:`atomic_write`)."""
    atomic_write(path, lambda tmp: Path(tmp).write_text(text), mode)
