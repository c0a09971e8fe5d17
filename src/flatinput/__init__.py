"""flatinput: trajectory tracking with flat inputs and a dynamic compensator."""

from .design import FlatInputDesign, design
from .errors import (AlphaError, DesignError, ExpressionError, FileError, FlatInputError,
                     InputError, InputNotEffectiveError, ModelError, OptionError,
                     UnobservableError)
from .models import list_models
from .system import System, load_model

__version__ = "0.1.0"

__all__ = ["System", "load_model", "list_models", "design", "FlatInputDesign",
           "FlatInputError", "InputError", "ModelError", "OptionError", "FileError",
           "ExpressionError", "DesignError",
           "UnobservableError", "InputNotEffectiveError", "AlphaError"]

from .references import Constant, ExpressionReference, Segments, Sinusoid, Transition  # noqa: E402
from .simulation import SimulationResult, simulate  # noqa: E402
from . import export_c  # noqa: E402,F401
from .interop import closed_loop, to_control  # noqa: E402

__all__ += ["to_control", "closed_loop"]

# (``sweep`` stays in flatinput.sweep: a function of that name would hide the module)
from .tables import read_table  # noqa: E402

__all__ += ["read_table"]

__all__ += ["simulate", "SimulationResult", "Constant", "ExpressionReference", "Sinusoid",
            "Transition", "Segments"]
