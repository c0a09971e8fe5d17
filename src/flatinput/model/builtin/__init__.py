"""Built-in models, shipped as YAML files beside this module, and the published
example models of the repository's ``examples/models`` (shipped in ``examples/``
here, a link to that folder in a clone), loadable by name too."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["list_models", "list_examples", "builtin_path"]


def list_models() -> list[str]:
    """Names of the built-in models, sorted.

    Examples
    --------
    >>> "pendulum" in list_models()
    True
    """
    return sorted(p.name[:-5] for p in resources.files(__name__).iterdir()
                  if p.name.endswith(".yaml"))


def list_examples() -> list[str]:
    """Names of the example models (published SISO systems with their citations).

    Examples
    --------
    >>> "maglev" in list_examples()
    True
    """
    folder = resources.files(__name__).joinpath("examples")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml")) \
        if folder.is_dir() else []


def builtin_path(name: str) -> Path | None:
    """Path of the built-in or example model ``name``, or None if there is none."""
    if name in list_models():
        return Path(str(resources.files(__name__).joinpath(name + ".yaml")))
    if name in list_examples():
        return Path(str(resources.files(__name__).joinpath("examples").joinpath(name + ".yaml")))
    return None
