"""Reading a YAML model file: bounded in size, strict about duplicate keys and aliases,
every problem a :class:`~flatinput.errors.ModelError` that names the file."""

from __future__ import annotations

from pathlib import Path

import yaml

from ..errors import ModelError

__all__ = ["read_yaml", "MAX_FILE_BYTES"]

#: Model files larger than this are refused unread.
MAX_FILE_BYTES = 1_000_000


def read_yaml(path: Path):
    """The data of the YAML file ``path`` (None for an empty file).

    Raises
    ------
    ModelError
        If the file cannot be read, is too large, not UTF-8 or not valid YAML, or has
        duplicate keys or aliases.
    """
    path = Path(path)
    source = str(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ModelError(f"cannot read the model file: {exc.strerror}", source) from None
    if len(raw) > MAX_FILE_BYTES:
        raise ModelError(f"model file larger than {MAX_FILE_BYTES} bytes", source)
    try:
        data = yaml.load(raw.decode("utf-8"), Loader=_StrictLoader)
    except UnicodeDecodeError:
        raise ModelError("the model file is not UTF-8 text", source) from None
    except RecursionError:
        raise ModelError("the model file nests lists or mappings too deeply", source) from None
    except _DuplicateKey as exc:
        raise ModelError(str(exc), source) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc)
        raise ModelError(f"YAML syntax error{where}: {problem}", source) from None
    return data


class _DuplicateKey(Exception):
    pass


class _StrictLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing duplicate keys instead of keeping the last, and
    aliases (``*name``): a few hundred bytes of nested aliases expand to billions of
    nodes, and a model file has no use for them."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise _DuplicateKey(f"YAML aliases (*{event.anchor}) are not allowed in a model "
                                f"file (line {event.start_mark.line + 1})")
        return super().compose_node(parent, index)

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise _DuplicateKey(f"duplicate key '{key}' at line {key_node.start_mark.line + 1}")
            seen.add(key)
        return super().construct_mapping(node, deep=deep)
