"""LQR from the one symbolic model: trim, linearisation (casadi Jacobians), exact ZOH, CARE/DARE,
Bryson weights from the vehicle file, prioritised desaturation, control laws in the one convention
(`control_law(x, x_ref, u_ref[, p]) -> u`), closed-loop simulation with mismatch and TVLQR tracking."""

from .closedloop import closed_loop
from .desaturation import desaturation_function
from .errorstate import ERROR_NAMES, N_ERROR, error_functions
from .hover import design, hover_lqr, wrench_model
from .law import flatten_gains, hover_law, scheduled_law, thrust_to_input
from .linearise import check_controllable, error_dynamics, jacobians, zoh
from .plant import Mismatch, plant_model
from .riccati import LqrResult, care, check_weights, dare
from .trim import Trim, forward_flight_trim, hover_trim, trim
from .weights import Bryson, bryson_from_vehicle

__all__ = [
    "closed_loop", "desaturation_function", "ERROR_NAMES", "N_ERROR", "error_functions", "design", "hover_lqr",
    "wrench_model", "flatten_gains", "hover_law", "scheduled_law", "thrust_to_input", "check_controllable",
    "error_dynamics", "jacobians", "zoh", "Mismatch", "plant_model", "LqrResult", "care", "check_weights",
    "dare", "Trim", "forward_flight_trim", "hover_trim", "trim", "Bryson", "bryson_from_vehicle",
]
