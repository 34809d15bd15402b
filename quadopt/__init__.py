"""quadopt: quadrotor models, C export and optimal control from one CasADi model.

The public API is what this module re-exports; everything else is internal.
"""

from . import rotations
from .attitude import AttitudeKind, attitude_kind
from .dynamics import Model, build_model
from .errors import ProblemError, QuadoptError, VehicleError
from .integrators import TABLEAUS, ButcherTableau, discretise, get_tableau
from .propulsion import allocation_function, mixer_matrix
from .scenario import load_scenario
from .simulation import Trajectory, simulate
from .state_layout import StateLayout, state_layout
from .vehicle import Vehicle, list_vehicles, load_vehicle

__version__ = "0.1.0"
__all__ = [
    "rotations", "AttitudeKind", "attitude_kind", "StateLayout", "state_layout", "Model", "build_model", "QuadoptError", "VehicleError", "ProblemError",
    "TABLEAUS", "ButcherTableau", "discretise", "get_tableau", "allocation_function", "mixer_matrix",
    "load_scenario", "Trajectory", "simulate", "Vehicle", "list_vehicles", "load_vehicle",
]
