"""Built-in models, shipped as YAML files beside this module."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["list_models", "builtin_path"]


def list_models() -> list[str]:
    """Names of the built-in models, sorted.

    Examples
    --------
    >>> "pendulum" in list_models()
    True
    """
    return sorted(p.name[:-5] for p in resources.files(__name__).iterdir()
                  if p.name.endswith(".yaml"))


def builtin_path(name: str) -> Path | None:
    """Path of the built-in model ``name``, or None if there is none."""
    if name not in list_models():
        return None
    return Path(str(resources.files(__name__).joinpath(name + ".yaml")))
