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

from .engines.references import Constant, ExpressionReference, Segments, Sinusoid, Transition
from .engines.simulation import SimulationResult, simulate
from .errors import (AlphaError, DesignError, ExpressionError, FileError, FlatInputError,
                     InputError, InputNotEffectiveError, ModelError, OptionError,
                     UnobservableError)
from .export.c_code import export_c
from .export.interop import closed_loop, to_control
from .model.builtin import list_models
from .model.system import System, load_model
from .results.inversion import StableInversion
from .results.tables import read_table
from .studies.compare import compare
from .sweeps.runner import sweep
from .symbolic.design import FlatInputDesign, design

__version__ = "0.1.0"

__all__ = ["System", "load_model", "list_models", "design", "FlatInputDesign",
           "simulate", "SimulationResult", "StableInversion", "sweep", "compare", "read_table",
           "to_control", "closed_loop", "export_c",
           "Constant", "ExpressionReference", "Sinusoid", "Transition", "Segments",
           "FlatInputError", "InputError", "ModelError", "OptionError", "FileError",
           "ExpressionError", "DesignError", "UnobservableError", "InputNotEffectiveError",
           "AlphaError"]
