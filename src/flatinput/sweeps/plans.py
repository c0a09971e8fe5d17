"""What a sweep decides before it runs, kept on disk: the engine, the names of
its compiled kernels and the internal-dynamics warnings of its references.

All of it follows from the design's recipe, the loop options, the reference
and x0 texts and flatinput's own code, so a repeated sweep (another seed,
more samples, a resumed run) skips the symbolic work: 0.3 s of a 1.4 s
pendulum sweep whose kernel is cached, more on larger models.  Records live in
``plans/`` beside the kernels (:func:`flatinput.engines.codegen.cache_dir`) and are cleared with
the kernels.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import json
from pathlib import Path

from ..support.cache_folder import read_record, write_record

__all__ = ["plan_key", "load_plan", "save_plan", "plans_dir", "clear_plans", "MAX_RECORDS"]

#: Records kept in ``plans/`` at most (plans and the command lines' records together):
#: a change of flatinput's code or of a library orphans every earlier one, so the least
#: recently used go first once there are more.
MAX_RECORDS = 1000


def plans_dir(kernels: Path) -> Path:
    """The folder of the plan records, beside the kernel folder ``kernels``."""
    return kernels.parent / "plans"


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """A digest of flatinput's source files (path, size, modification time; the
    built-in models too) and of the versions of the libraries that shape a design."""
    package = Path(__file__).parents[1]
    stamps = [(str(p.relative_to(package)), p.stat().st_size, p.stat().st_mtime_ns)
              for p in sorted(package.rglob("*")) if p.suffix in (".py", ".yaml")]
    versions: list[str | None] = []
    for name in ("sympy", "symengine", "numba", "numpy"):
        try:
            versions.append(importlib.metadata.version(name))
        except importlib.metadata.PackageNotFoundError:
            versions.append(None)
    return hashlib.sha256(repr((stamps, versions)).encode()).hexdigest()


def plan_key(*parts) -> str:
    """The record name of a sweep described by ``parts`` (JSON-able) under this code."""
    text = json.dumps([code_fingerprint(), *parts], default=repr, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def load_plan(cache: Path, key: str) -> dict:
    """The record ``key`` ({} when there is none, it cannot be read or it is not a
    plan's shape: it is then made again)."""
    try:
        plan = json.loads(read_record(plans_dir(cache) / f"{key}.json"))
    except (OSError, ValueError):
        return {}
    return plan if _well_formed(plan) else {}


def _well_formed(plan) -> bool:
    """An engine name, kernels as {repr(dt): name}, warnings as {key: [text, ...]}
    (the kernel names are checked where they are loaded)."""
    if not isinstance(plan, dict) or not set(plan) <= {"engine", "kernels", "warnings"}:
        return False
    from ..laws.registry import ENGINES
    kernels, warnings = plan.get("kernels", {}), plan.get("warnings", {})
    try:
        periods = [float(k) for k in kernels] if isinstance(kernels, dict) else None
    except ValueError:
        periods = None
    return (plan.get("engine", "numba") in ENGINES
            and periods is not None and all(isinstance(v, str) for v in kernels.values())
            and isinstance(warnings, dict)
            and all(isinstance(v, list) and all(isinstance(t, str) for t in v)
                    for v in warnings.values()))


def save_plan(cache: Path, key: str, plan: dict) -> None:
    """Write the record ``key`` (atomically; a cache that cannot be written is skipped)."""
    write_record(plans_dir(cache), f"{key}.json", json.dumps(plan, sort_keys=True), MAX_RECORDS)


def clear_plans(cache: Path) -> int:
    """Remove every record; returns how many there were."""
    records = list(plans_dir(cache).glob("*.json"))
    for path in records:
        path.unlink(missing_ok=True)
    return len(records)
