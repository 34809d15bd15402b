"""The 6-DOF quadrotor model (seed eqs. 2.16-2.35) as one casadi Function `f(x, u[, p]) -> xdot`.

Frames: NED inertial, body front-right-down. States (README, Conventions):

- Euler 123: `x y z u v w phi theta psi p q r`  (m, m/s body, rad, rad/s body)
- Euler 121: `x y z u v w phi1 theta1 psi1 p q r`  (the seed's alternative sequence, §2.1.3)
- quaternion: `x y z u v w qw qx qy qz p q r`  (Hamilton, scalar first, body -> inertial)

Translation:  d(xyz)/dt = R_b^v uvw;  d(uvw)/dt = F_b/m + R_v^b [0,0,g] - omega x uvw  (eqs. 2.16, 2.22-2.25)
Rotation:     I d(omega)/dt = m_b - omega x I omega                                   (eq. 2.29)
Thrust acts along -z_body. The attitude parametrisations share this force and moment code and differ
only in their kinematics (eqs. 2.18, the 121 inverse, and q' = q (x) (0, omega) / 2).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from . import propulsion
from .attitude import KINDS, SINGULARITY_MARGIN_DEG, AttitudeKind, attitude_kind
from .errors import QuadoptError
from .state_layout import POSITION, RATES, VELOCITY, StateLayout, state_layout
from .vehicle import Vehicle

__all__ = ["Model", "build_model", "rigid_body_rhs", "POSITION", "VELOCITY", "RATES", "ATTITUDE_STATES",
           "INPUT_KINDS", "PARAMETER_NAMES"]

ATTITUDE_STATES = {name: kind.state_names for name, kind in KINDS.items()}  # kind -> its state names
INPUT_KINDS = {
    # kind: (element names pattern, unit)
    "wrench": (("T", "l", "m", "n"), ("N", "N*m", "N*m", "N*m")),
    "thrust": ("thrust{i}", "N"),
    "omega_sq": ("omega{i}_sq", "(rad/s)^2"),
    "pwm": ("pwm{i}", "us"),
}
PARAMETER_NAMES = ("mass_kg", "Ixx_kg_m2", "Iyy_kg_m2", "Izz_kg_m2", "torque_to_thrust_m",
                   "thrust_coeff_N_per_rpm2")


def _choose(registry: dict, name: str, what: str):
    if name not in registry:
        raise QuadoptError(f"unknown {what} '{name}'; valid: {', '.join(registry)}")
    return registry[name]


@dataclass(frozen=True)
class Model:
    """A quadrotor model: `f(x, u[, p]) -> xdot` with named inputs, bounds and trim.

    States are in `state_names` order (m NED, m/s body FRD, attitude, rad/s body FRD), inputs in
    `input_units` (N, N·m, (rad/s)^2 or us by kind); `f` returns their time derivatives (per s).

    `u_lb`/`u_ub` are the rotor limits expressed in the input kind (for `wrench`, the bounding box of
    the attainable wrenches). `p0` holds the vehicle's parameter values when `p` is symbolic.
    """

    f: ca.Function
    wrench: ca.Function  # (u[, p]) -> [T, l, m, n], the one mixer path
    rotor_thrust: ca.Function  # (u[, p]) -> per-rotor thrust (N); unsaturated allocation for wrench input
    vehicle: Vehicle
    attitude: str
    inputs: str
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    input_units: tuple[str, ...]
    u_lb: np.ndarray
    u_ub: np.ndarray
    u_hover: np.ndarray
    p0: np.ndarray
    parameter_names: tuple[str, ...]

    @property
    def nx(self) -> int:
        """Number of states."""
        return len(self.state_names)

    @property
    def nu(self) -> int:
        """Number of inputs."""
        return len(self.input_names)

    @property
    def has_parameters(self) -> bool:
        """True when `f`, `wrench` and `rotor_thrust` take the parameter vector `p` (PARAMETER_NAMES)."""
        return len(self.parameter_names) > 0

    def index(self, name: str) -> int:
        """Position of a state by name (raises QuadoptError listing the valid names)."""
        if name not in self.state_names:
            raise QuadoptError(f"unknown state '{name}'; valid: {', '.join(self.state_names)}")
        return self.state_names.index(name)

    @property
    def attitude_kind(self) -> AttitudeKind:
        """The attitude kind object of `attitude` (its name)."""
        return attitude_kind(self.attitude)

    @property
    def layout(self) -> StateLayout:
        """The named state layout: position, velocity, attitude and rates slices."""
        return state_layout(self.attitude)

    def x_hover(self, position=(0.0, 0.0, 0.0), yaw: float = 0.0) -> np.ndarray:
        """Hover state at `position` (m, NED) with heading `yaw` (rad), at rest.

        Raises QuadoptError when that attitude is within SINGULARITY_MARGIN_DEG of the kind's
        singularity: level flight has theta1 = |yaw| in the euler121 sequence, so euler121 hovers only
        with a heading at least 1 deg from 0 and ±180 deg (no other 121 angles give the same rotation
        farther from the singularity: the margin |sin theta1| is a property of the rotation).
        """
        kind = self.attitude_kind
        att = kind.level(yaw)
        if kind.near_singularity(att, SINGULARITY_MARGIN_DEG):
            s = kind.singularity
            raise QuadoptError(
                f"no {kind.name} hover state at yaw = {np.degrees(yaw):.3g} deg: level flight there is within "
                f"{SINGULARITY_MARGIN_DEG:g} deg of the {kind.name} singularity ({s.angle} = {s.where}: the "
                f"angle rates divide by {s.divisor}); give a yaw away from it, or {s.avoid}")
        return self.layout.pack(position=position, attitude=att)

    def attitude_dcm(self, x):
        """R_v^b (vehicle NED -> body) of a state; numeric or symbolic."""
        return self.attitude_kind.dcm(self.layout.split(x)[2])


def rigid_body_rhs(attitude: str | AttitudeKind, x, wrench, mass, inertia, gravity, quaternion_stabilisation=0.0):
    """xdot for state `x` under body wrench [T, l, m, n] (N, N·m): eqs. 2.16-2.35, any attitude kind."""
    kind = attitude_kind(attitude)
    pos, uvw, att, pqr = state_layout(kind).split(x)
    R_vb = kind.dcm(att)
    force_body = ca.vertcat(0, 0, -wrench[0])
    xyz_dot = ca.mtimes(R_vb.T, uvw)
    uvw_dot = force_body / mass + ca.mtimes(R_vb, ca.vertcat(0, 0, gravity)) - ca.cross(pqr, uvw)
    angular_momentum = ca.mtimes(inertia, pqr)
    net_moment = wrench[1:4] - ca.cross(pqr, angular_momentum)
    if isinstance(inertia, ca.SX):
        pqr_dot = ca.solve(inertia, net_moment)
    else:  # numeric: a sparse inverse keeps the diagonal case free of 0*x terms
        pqr_dot = ca.mtimes(ca.sparsify(ca.DM(np.linalg.inv(inertia))), net_moment)
    att_dot = kind.rates(att, pqr, quaternion_stabilisation)
    return ca.vertcat(xyz_dot, uvw_dot, att_dot, pqr_dot)


def build_model(vehicle: Vehicle, attitude: str = "euler123", inputs: str = "thrust",
                symbolic_params: bool = False, quaternion_stabilisation: float = 0.0) -> Model:
    """Build the model of `vehicle` as a casadi Function.

    attitude: "euler123" (the seed's), "euler121", or "quaternion" (for flights through theta = ±90°).
    inputs: "wrench" [T, l, m, n] (N, N·m), "thrust" per rotor (N), "omega_sq" per rotor ((rad/s)^2)
        or "pwm" per rotor (us). All go through the one mixer.
    symbolic_params: if True, f takes a third input `p` with PARAMETER_NAMES (mass, diagonal inertia,
        torque/thrust ratio, thrust coefficient); `Model.p0` holds the file's values.
    quaternion_stabilisation: gain (1/s) of a term that is zero at unit norm (quaternion only).
    """
    layout = state_layout(attitude)  # an unknown kind lists the valid ones
    names, units = _choose(INPUT_KINDS, inputs, "input kind")
    n_rot = vehicle.n_rotors
    if inputs == "wrench":
        input_names, input_units = names, units
    else:
        input_names = tuple(names.format(i=i + 1) for i in range(n_rot))
        input_units = (units,) * n_rot

    k_rpm = propulsion.thrust_coeff_N_per_rpm2(vehicle)
    p0 = np.array([vehicle.mass_kg, *np.diag(vehicle.inertia_kg_m2), vehicle.torque_to_thrust_m, k_rpm])
    if symbolic_params:
        p = ca.SX.sym("p", len(PARAMETER_NAMES))
        mass, kappa, k_rpm_s = p[0], p[4], p[5]
        inertia = ca.SX(vehicle.inertia_kg_m2 - np.diag(np.diag(vehicle.inertia_kg_m2))) + ca.diag(p[1:4])
    else:
        p = None
        mass, kappa, k_rpm_s, inertia = vehicle.mass_kg, None, k_rpm, vehicle.inertia_kg_m2

    x = ca.SX.sym("x", layout.nx)
    u = ca.SX.sym("u", len(input_names))
    mixer = ca.DM(propulsion.mixer_matrix(vehicle)) if kappa is None else propulsion.mixer_matrix(vehicle, kappa)
    if inputs == "wrench":
        thrust = ca.mtimes(ca.pinv(mixer), u) if kappa is not None else ca.mtimes(
            ca.DM(propulsion.allocation_matrix(vehicle)), u)
        wrench = u
    else:
        thrust = {
            "thrust": lambda: u,
            "omega_sq": lambda: k_rpm_s * propulsion.RPM_PER_RAD_S**2 * u,
            "pwm": lambda: k_rpm_s * propulsion.pwm_to_rpm(vehicle, u) ** 2,
        }[inputs]()
        wrench = ca.mtimes(mixer, thrust)
    xdot = rigid_body_rhs(attitude, x, wrench, mass, inertia, vehicle.gravity_m_s2, quaternion_stabilisation)

    args, arg_names = ([x, u, p], ["x", "u", "p"]) if symbolic_params else ([x, u], ["x", "u"])
    f = ca.Function("f", args, [xdot], arg_names, ["xdot"])
    wrench_fn = ca.Function("wrench", args[1:], [wrench], arg_names[1:], ["wrench"])
    thrust_fn = ca.Function("rotor_thrust", args[1:], [thrust], arg_names[1:], ["thrust_N"])

    t_lb = np.full(n_rot, vehicle.thrust_min_N)
    t_ub = np.full(n_rot, vehicle.thrust_max_N)
    t_hover = propulsion.allocation_matrix(vehicle) @ np.array([vehicle.weight_N, 0, 0, 0])
    to_input = _thrust_to_input(vehicle, inputs)
    if inputs == "wrench":
        u_lb, u_ub = _wrench_box(propulsion.mixer_matrix(vehicle), t_lb, t_ub)
    else:
        u_lb, u_ub = to_input(t_lb), to_input(t_ub)
    return Model(
        f=f, wrench=wrench_fn, rotor_thrust=thrust_fn, vehicle=vehicle, attitude=layout.kind.name, inputs=inputs,
        state_names=layout.names, input_names=tuple(input_names),
        input_units=tuple(input_units), u_lb=np.asarray(u_lb, float), u_ub=np.asarray(u_ub, float),
        u_hover=np.asarray(to_input(t_hover), float).ravel(),
        p0=p0 if symbolic_params else np.zeros(0),
        parameter_names=PARAMETER_NAMES if symbolic_params else (),
    )


def _thrust_to_input(vehicle: Vehicle, inputs: str):
    """Map per-rotor thrust (N, numpy) to the input kind (for trim and bounds)."""
    mixer = propulsion.mixer_matrix(vehicle)
    return {
        "wrench": lambda t: mixer @ t,
        "thrust": lambda t: np.asarray(t, float),
        "omega_sq": lambda t: np.asarray(t, float) / propulsion.thrust_coeff_N_per_rad2(vehicle),
        "pwm": lambda t: np.asarray(propulsion.thrust_to_pwm(vehicle, np.asarray(t, float))),
    }[inputs]


def _wrench_box(mixer: np.ndarray, t_lb: np.ndarray, t_ub: np.ndarray):
    """Smallest box holding every wrench M t with t_lb <= t <= t_ub (elementwise extreme rows)."""
    lo = np.where(mixer > 0, mixer * t_lb, mixer * t_ub).sum(axis=1)
    hi = np.where(mixer > 0, mixer * t_ub, mixer * t_lb).sum(axis=1)
    return lo, hi
