"""flatinput: trajectory tracking with flat inputs and a dynamic compensator.

The package reads as its pipeline, a folder per layer, each importing only
the layers below it: ``support`` (budgets, atomic files, memos), ``results``
(metrics, run records, figures, result tables), ``model`` (model files and
the expression language), ``program`` (the closed loop's algorithms written
once and printed), ``symbolic`` (the design and its numeric products),
``laws`` (controllers, compensators, the loop's description), ``engines``
(simulation: the Python and numba engines), ``sweeps``, ``export`` (C,
python-control), ``studies`` (comparisons, the paper's example) and the
command line, ``cli``.
"""

import importlib
from typing import TYPE_CHECKING

#: Where each public name lives: imported on first use, so that a command whose
#: design and kernels are cached does not pay for SymPy (``import flatinput`` loads
#: none of the layers below until a name is asked for).
_HOMES = {
    "System": "model.system", "load_model": "model.system", "list_models": "model.builtin",
    "design": "symbolic.design", "FlatInputDesign": "symbolic.design",
    "simulate": "engines.simulation", "SimulationResult": "engines.simulation",
    "StableInversion": "results.inversion", "sweep": "sweeps.runner",
    "compare": "studies.compare", "read_table": "results.tables",
    "to_control": "export.interop", "closed_loop": "export.interop", "export_c": "export.c_code",
    **{name: "engines.references"
       for name in ("Constant", "ExpressionReference", "Sinusoid", "Transition", "Segments")},
    **{name: "errors"
       for name in ("FlatInputError", "InputError", "ModelError", "OptionError", "FileError",
                    "ExpressionError", "DesignError", "UnobservableError",
                    "InputNotEffectiveError", "AlphaError")},
}

if TYPE_CHECKING:      # (the same names for type checkers, which do not run __getattr__)
    from .model.system import System, load_model
    from .model.builtin import list_models
    from .symbolic.design import design, FlatInputDesign
    from .engines.simulation import simulate, SimulationResult
    from .results.inversion import StableInversion
    from .sweeps.runner import sweep
    from .studies.compare import compare
    from .results.tables import read_table
    from .export.interop import to_control, closed_loop
    from .export.c_code import export_c
    from .engines.references import Constant, ExpressionReference, Sinusoid, Transition, Segments
    from .errors import (FlatInputError, InputError, ModelError, OptionError, FileError,
                         ExpressionError, DesignError, UnobservableError, InputNotEffectiveError,
                         AlphaError)

__version__ = "0.1.0"

__all__ = list(_HOMES)


def __getattr__(name: str):
    if name in _HOMES:
        value = getattr(importlib.import_module(f".{_HOMES[name]}", __name__), name)
        globals()[name] = value           # (found directly from now on)
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_HOMES})
