"""Where every C export ends: the two files written, and the record that writes them
again for the same command line without the design (no SymPy, as
:mod:`flatinput.sweeps.replay` does for sweeps)."""

from __future__ import annotations

from pathlib import Path

from ..support.files import atomic_text
from ..sweeps.replay import given_path, load_record, model_unchanged, save_record

__all__ = ["write_controller", "record_export", "replay_export"]


def write_controller(directory, prefix: str, header: str, source: str) -> tuple[Path, Path]:
    """``<prefix>_controller.h`` and ``.c`` written atomically into ``directory`` (made
    where missing): every C export ends here."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    h_path, c_path = directory / f"{prefix}_controller.h", directory / f"{prefix}_controller.c"
    atomic_text(h_path, header)
    atomic_text(c_path, source)
    return h_path, c_path


def record_export(key: str, model_argument: str, source: str, header: Path,
                  code: Path, said: str) -> None:
    """Keep, as the record ``key``, the files an export of the model file ``source``
    just wrote and what it ``said`` (:func:`replay_export` writes and says them again)."""
    if Path(source).is_file():
        save_record(key, model_argument, source, {
            "command": "export", "said": said,
            "files": [[str(path), path.read_text()] for path in (header, code)]})


def replay_export(argv) -> int | None:
    """Write again the files of the command line ``argv`` (``export ...``) from its
    record and say so; None where there is no usable record."""
    record = load_record(argv)
    try:
        if record is None or record["command"] != "export" or not model_unchanged(record):
            return None
        (h_path, header), (c_path, source) = record["files"]
        directory = Path(h_path).parent
        prefix = Path(h_path).name.removesuffix("_controller.h")
        # (where the command says, a C name: the record is not trusted with paths)
        if Path(c_path) != directory / f"{prefix}_controller.c" or \
                directory != given_path(argv, "--c") or not prefix.isidentifier():
            return None
        said = str(record["said"])
    except (OSError, KeyError, TypeError, ValueError):
        return None
    write_controller(directory, prefix, str(header), str(source))
    print(said)
    return 0
