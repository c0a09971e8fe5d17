"""The on-disk cache of generated kernels, which runs only what flatinput wrote.

A kernel is a Python module named after the digest of its source,
``kernels/flatinput_kernel_<digest>.py`` under ``$FLATINPUT_CACHE`` (default
``~/.cache/flatinput``), with numba's compiled pieces in
``kernels/__pycache__``; the sweep plans (:mod:`flatinput.sweeps.plans`) sit beside
it.  Since the cache holds code that is run, it is trusted only as a private
folder: created 0700, refused if it belongs to another user or others may
write to it.  A kernel is imported only from the bytes whose digest its name
states (an edited, truncated or foreign file is set aside and generated
again), a name is checked as a name and never used as a path, and sources are
written through a fresh temporary file, never through what a path points to.
The functions that kernels share (:mod:`~flatinput.engines.shared_functions`) are
modules of the same kind, one per function, stored, checked and pruned as a kernel is.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import stat
import sys
import tempfile
import time
import types
from typing import TypeGuard
from pathlib import Path

from ..errors import FileError, capped
from ..support.cache_folder import cache_root, private_folder

__all__ = ["cache_dir", "cache_info", "cache_max_bytes", "clear_cache", "kernel_name",
           "is_kernel_name", "store_kernel", "import_kernel", "shared_module", "SharedMissing",
           "kernel_modules",
           "identity_line", "purge_compiled", "CACHE_MAX_BYTES", "SPARE_SECONDS",
           "ENTRY_DECORATOR", "JIT_DECORATOR"]

#: Default bound of the kernel cache in bytes (``FLATINPUT_CACHE_MAX_MB`` overrides).
CACHE_MAX_BYTES = 500 * 2**20

#: Kernels used within this many seconds are not pruned to keep the bound: another
#: process may be loading them.
SPARE_SECONDS = 120.0

#: The decorator lines of a kernel's functions that Python calls and of those only
#: kernels call; a module of shared functions has only the second, which is how
#: :func:`cache_info` tells the two apart.
ENTRY_DECORATOR, JIT_DECORATOR = "@_entry", "@_jit"

_PREFIX = "flatinput_kernel_"
_NAME = re.compile(_PREFIX + "[0-9a-f]{20}")


def cache_dir() -> Path:
    """Where generated kernels live (``FLATINPUT_CACHE`` or ~/.cache/flatinput), created
    private (0700); a FileError if the folder is another user's or writable by others."""
    root = cache_root()
    path = root / "kernels"
    for folder in (root, path):
        private_folder(folder)
    (path / "__pycache__").mkdir(mode=0o700, exist_ok=True)    # numba's, made private
    return path


def kernel_name(source: bytes) -> str:
    """The module name of a kernel source: the prefix and 20 hex digits of its SHA-256."""
    return _PREFIX + hashlib.sha256(source).hexdigest()[:20]


def is_kernel_name(name) -> TypeGuard[str]:
    """Whether ``name`` is a kernel's name (and nothing else: no path, no suffix)."""
    return isinstance(name, str) and _NAME.fullmatch(name) is not None


def store_kernel(source: bytes, prune: bool = True) -> str:
    """Write ``source`` into the cache under its name (through a fresh temporary file,
    renamed into place) unless it is there already; returns the name.  With ``prune``
    the cache is then kept within its bound (:func:`cache_max_bytes`)."""
    name = kernel_name(source)
    folder = cache_dir()
    path = folder / f"{name}.py"
    if _read(path) == source:
        os.utime(path)         # in use again: not pruned before the kernel that needs it
        return name
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=f".{name}-", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(source)
        os.replace(tmp, path)
    except OSError as exc:          # (a folder in its place, a full disk, ...)
        raise FileError(f"cannot store a generated kernel: {exc.strerror or exc}", str(path),
                        field="FLATINPUT_CACHE") from None
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    if prune:
        clear_cache(keep_bytes=cache_max_bytes(), keep=name, spare=SPARE_SECONDS)
    return name


def import_kernel(name: str | None, identity: str | None = None):
    """The kernel module ``name`` (imported once per process), or None: no such
    kernel, a name that is not a kernel's, a source whose digest is not its name
    (removed; it is generated again), or, with ``identity``, a kernel generated
    for something else (its ``KERNEL_OF`` differs)."""
    if not is_kernel_name(name):
        return None
    module = sys.modules.get(name)
    if module is None:
        path = cache_dir() / f"{name}.py"
        source = _read(path)
        if source is None:
            return None
        if kernel_name(source) != name:
            path.unlink(missing_ok=True)       # edited or truncated: never run it
            return None
        if identity is not None and identity_line(identity).encode() not in source:
            return None
        os.utime(path)                         # recently used: the last to be pruned
        module = types.ModuleType(name)
        module.__file__ = str(path)
        # the verified bytes, not the file again: what runs is what was checked
        code = compile(source, str(path), "exec")
        sys.modules[name] = module
        try:
            exec(code, module.__dict__)
        except SharedMissing:          # the functions it shares were pruned: made again
            del sys.modules[name]
            return None
        except BaseException:
            del sys.modules[name]
            raise
    if identity is not None and getattr(module, "KERNEL_OF", None) != identity:
        return None
    return module


class SharedMissing(ImportError):
    """The shared module a kernel loads is not in the cache (pruned, or damaged)."""


def shared_module(name: str):
    """The module of shared functions ``name`` that a kernel's source loads
    (:mod:`flatinput.engines.shared_functions`), checked as a kernel is; SharedMissing
    where the cache no longer holds it."""
    module = import_kernel(name)
    if module is None:
        raise SharedMissing(f"the kernels' shared module {name} is not in the cache")
    return module


def kernel_modules(module) -> list[str]:
    """The names of the kernel ``module`` and of the shared modules it loads, and those
    they load (found by the functions each module holds)."""
    names, stack = [module.__name__], [module]
    while stack:
        for value in vars(stack.pop()).values():
            owner = getattr(getattr(value, "py_func", value), "__module__", None)
            if is_kernel_name(owner) and owner not in names and owner in sys.modules:
                names.append(owner)
                stack.append(sys.modules[owner])
    return names


def identity_line(identity: str) -> str:
    """The line of a kernel's source that says what it was generated for."""
    return f"KERNEL_OF = {identity!r}\n"


def purge_compiled(name: str) -> bool:
    """Remove numba's compiled pieces of the kernel ``name``; whether there were any."""
    found = list((cache_dir() / "__pycache__").glob(f"{name}.*")) if is_kernel_name(name) else []
    for path in found:
        path.unlink(missing_ok=True)
    return bool(found)


def _read(path: Path) -> bytes | None:
    """The bytes of the regular file at ``path`` (not through a link), or None."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
    except OSError:
        return None
    if not stat.S_ISREG(os.fstat(fd).st_mode):     # (before fdopen, which refuses a folder)
        os.close(fd)
        return None
    with os.fdopen(fd, "rb") as handle:
        return handle.read()


def _kernel_files(folder: Path) -> dict[str, list[Path]]:
    """Kernel name -> its files (the source and numba's compiled pieces)."""
    kernels: dict[str, list[Path]] = {}
    for path in folder.glob(f"{_PREFIX}*.py"):
        kernels[path.stem] = [path]
    for path in (folder / "__pycache__").glob(f"{_PREFIX}*"):
        name = path.name.split(".")[0]
        kernels.setdefault(name, []).append(path)
    return kernels


def _size(paths) -> int:
    total = 0
    for path in paths:
        try:
            total += path.stat().st_size
        except OSError:       # removed meanwhile by another process
            pass
    return total


def cache_info() -> dict:
    """The kernel cache: ``folder``, ``kernels`` (the modules that run loops),
    ``shared`` (the modules of functions they share), ``bytes``, ``max_bytes``.
    Files that are neither (no readable source, not flatinput's) count in the bytes
    only."""
    folder = cache_dir()
    modules = _kernel_files(folder)
    kinds = [_kind(folder / f"{name}.py") for name in modules]
    return {"folder": str(folder), "kernels": kinds.count("kernel"),
            "shared": kinds.count("shared"),
            "bytes": sum(_size(files) for files in modules.values()),
            "max_bytes": cache_max_bytes()}


def _kind(path: Path) -> str | None:
    """``"kernel"`` for a module with functions Python calls, ``"shared"`` for one whose
    functions only kernels call, None for a file that is neither."""
    source = _read(path) or b""
    if f"\n{ENTRY_DECORATOR}\n".encode() in source:
        return "kernel"
    return "shared" if f"\n{JIT_DECORATOR}\n".encode() in source else None


def cache_max_bytes() -> int:
    """The cache bound: ``$FLATINPUT_CACHE_MAX_MB`` megabytes, or :data:`CACHE_MAX_BYTES`."""
    text = os.environ.get("FLATINPUT_CACHE_MAX_MB", "")
    if not text:
        return CACHE_MAX_BYTES
    try:
        megabytes = float(text)
    except ValueError:
        megabytes = math.nan
    if not (math.isfinite(megabytes) and megabytes >= 0):
        raise FileError(f"FLATINPUT_CACHE_MAX_MB: {capped(text, 40)!r} is not a number of "
                         "megabytes >= 0")
    return int(megabytes * 2**20)


def clear_cache(keep_bytes: int = 0, keep: str | None = None, spare: float = 0.0) -> int:
    """Remove cached kernels, least recently used first, until at most ``keep_bytes``
    remain (0: all); ``keep`` names one kernel that stays, and kernels used within
    ``spare`` seconds stay too.  Returns the kernels removed."""
    kernels = _kernel_files(cache_dir())

    def used(name):          # the source's modification time is touched on every load
        sources = [p for p in kernels[name] if p.suffix == ".py" and p.exists()]
        return sources[0].stat().st_mtime if sources else 0.0
    recent = time.time() - spare
    order = sorted((n for n in kernels if n != keep), key=used)
    total = sum(_size(files) for files in kernels.values())
    removed = 0
    for name in order:
        if total <= keep_bytes or (spare and used(name) > recent):
            break
        total -= _size(kernels[name])
        for path in kernels[name]:
            try:
                path.unlink()
            except OSError:
                pass
        removed += 1
    return removed
