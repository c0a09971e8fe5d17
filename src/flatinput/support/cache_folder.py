"""The user's cache folder and the small records kept in it.

``$FLATINPUT_CACHE`` (default ``~/.cache/flatinput``) holds the generated kernels
(:mod:`flatinput.engines.kernel_cache`), the sweep plans and command records
(:mod:`flatinput.sweeps.plans`) and the answers of SymPy's slow steps
(:mod:`flatinput.symbolic.kept_answers`).  The kernels are code that is run, so every
folder of it is trusted only as a private one: created 0700, refused if it belongs
to another user or others may write to it.
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

from ..errors import FileError
from .files import atomic_text

__all__ = ["cache_root", "private_folder", "read_record", "write_record"]


def cache_root() -> Path:
    """``$FLATINPUT_CACHE``, else ``$XDG_CACHE_HOME/flatinput`` or ``~/.cache/flatinput``
    (not created: see :func:`private_folder`)."""
    return Path(os.environ.get("FLATINPUT_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "flatinput"))


def private_folder(path: Path) -> Path:
    """``path``, created 0700 if it is missing; a FileError if it cannot be made, belongs
    to another user or others may write to it."""
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
        info = path.stat()
    except OSError as exc:
        raise FileError(f"cannot be the kernel cache: {exc.strerror or exc}", str(path),
                         field="FLATINPUT_CACHE") from None
    if info.st_uid != os.geteuid():
        raise FileError("the kernel cache belongs to another user, and flatinput runs the "
                         "code it finds there; set FLATINPUT_CACHE to a folder of yours",
                         str(path), field="FLATINPUT_CACHE")
    if info.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise FileError(f"the kernel cache may be written by others (mode "
                         f"{stat.filemode(info.st_mode)}), and flatinput runs the code it "
                         "finds there; chmod go-w it, or set FLATINPUT_CACHE",
                         str(path), field="FLATINPUT_CACHE")
    return path


def read_record(path: Path) -> str:
    """The text of the record ``path``, marked as just used (its modification time:
    :func:`write_record` keeps the most recently used); an OSError where it cannot be
    read."""
    text = path.read_text()
    try:
        os.utime(path)
    except OSError:             # (removed meanwhile, or a cache it may only read)
        pass
    return text


def write_record(folder: Path, name: str, text: str, keep: int) -> None:
    """Write the record ``folder/name`` (atomically, private to the user); beyond ``keep``
    records of its suffix, remove the least recently used down to 90 % of ``keep`` (so
    that a full folder is sorted once per tenth of it written, not at every write).  A
    cache that cannot be written is skipped."""
    suffix = Path(name).suffix
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        atomic_text(folder / name, text, mode=0o600)
        names = [n for n in os.listdir(folder) if n.endswith(suffix) and not n.startswith(".")]
        if len(names) > keep:
            records = sorted((folder / n for n in names), key=_last_used, reverse=True)
            for path in records[keep - keep // 10:]:
                path.unlink(missing_ok=True)
    except (OSError, FileError):      # (FileError: ``name`` is a folder, say)
        pass


def _last_used(path: Path) -> float:
    try:
        return path.stat().st_mtime
    except OSError:             # (removed meanwhile by another process)
        return 0.0
