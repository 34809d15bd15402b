"""Attitude kinds: the ways a state vector can hold the vehicle's attitude, as objects.

A kind knows its state names and size, its DCM R_v^b (vehicle NED -> body FRD), its kinematics (the
attitude derivative from the body rates p, q, r in rad/s), the level attitude at a heading, conversions
from Euler 123 angles and from a DCM, and where it is singular. Every method works on casadi SX/MX and
on numpy alike, through `quadopt.rotations` (one code path).

The kinds (seed §2.1; conventions as in the README):

- `euler123`: (phi, theta, psi) rad, R_v^b = R_x(phi) R_y(theta) R_z(psi); singular at theta = ±90 deg.
- `euler121`: (phi1, theta1, psi1) rad, R_v^b = R_x(phi1) R_y(theta1) R_x(psi1); singular at
  theta1 = 0 and 180 deg, which includes level flight heading north (yaw 0).
- `quaternion`: (qw, qx, qy, qz), Hamilton, scalar first, body -> inertial; never singular.

Choose one by name with `attitude_kind(name)`; an unknown name raises QuadoptError listing the valid
ones. Only `quadopt.rotations` is imported: dynamics, simulation and everything above build on this.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

from . import rotations
from .errors import QuadoptError

__all__ = ["AttitudeKind", "EulerAngles", "Quaternion", "Singularity", "KINDS", "EULER", "attitude_kind",
           "SINGULARITY_MARGIN_DEG"]

SINGULARITY_MARGIN_DEG = 1.0
"""An attitude closer than this (deg) to its kind's singularity is refused where the kind cannot be
left (a simulation start, a hover state): there the angle rates divide by sin(1 deg) = 0.017 or less,
and at the singularity itself by 0 (the first step is NaN)."""


@dataclass(frozen=True)
class Singularity:
    """Where an Euler sequence is singular, in words for messages: the angle state that decides it,
    where it is singular, the quantity the angle rates divide by, and how to avoid it."""

    angle: str
    where: str
    divisor: str
    avoid: str


class AttitudeKind:
    """Interface of an attitude parametrisation: the orientation of the body FRD frame relative to the
    vehicle NED frame (see the module docstring). Subclasses set `name`,
    `state_names`, `sequence` (the Euler sequence, "" for none), `unit`, `singularity` (or None),
    `alternate` (the kind a simulation may switch to near the singularity, or None) and `unit_norm`
    (True when the states live on the unit sphere: a discrete step should be renormalised)."""

    name: str
    state_names: tuple[str, ...]
    sequence: str
    unit: str
    singularity: Singularity | None
    alternate: str | None
    unit_norm: bool

    @property
    def size(self) -> int:
        """Number of attitude states."""
        return len(self.state_names)

    def dcm(self, att):
        """R_v^b (vehicle NED -> body FRD) of attitude states `att`; numeric or symbolic."""
        raise NotImplementedError

    def from_dcm(self, R):
        """Attitude states of a DCM R = R_v^b (the principal branch of the kind)."""
        raise NotImplementedError

    def from_euler123(self, angles):
        """Attitude states of Euler 123 angles (phi, theta, psi) rad."""
        raise NotImplementedError

    def rates(self, att, pqr, stabilisation: float = 0.0):
        """d(att)/dt for body rates pqr (rad/s, body FRD). `stabilisation` (1/s) only acts on the
        quaternion kind (a term zero at unit norm)."""
        raise NotImplementedError

    def singularity_margin(self, att):
        """Distance from the singularity in [0, 1] (dimensionless; 0: singular): |cos theta| for euler123,
        |sin theta1| for euler121 (`rotations.singularity_margin` of the DCM R_v^b), 1 for the quaternion."""
        raise NotImplementedError

    def normalised(self, att):
        """The same rotation in canonical form: the unit quaternion (dimensionless); Euler angles (rad)
        unchanged."""
        return att

    def continuous(self, A: np.ndarray) -> np.ndarray:
        """Samples A (K, size) of one attitude history with no jumps between neighbours that the
        parametrisation allows (2 pi in an angle, q -> -q); each row keeps its rotation."""
        raise NotImplementedError

    def level(self, yaw: float = 0.0) -> np.ndarray:
        """Attitude states of level flight with heading `yaw` (rad), R_v^b = R_z(yaw). Not checked
        against the singularity: `near_singularity` says whether it is usable."""
        return np.asarray(self.from_euler123([0.0, 0.0, float(yaw)]), float).ravel()

    def to_quaternion(self, att):
        """Unit quaternion (qw, qx, qy, qz), body -> inertial, qw >= 0 (Shepperd, via the DCM)."""
        return rotations.dcm_to_quat(self.dcm(att))

    def near_singularity(self, att, within_deg: float = 0.0) -> bool:
        """True when numeric `att` is within `within_deg` degrees of the singularity, i.e. the margin
        is at most sin(within_deg); with the default 0, exactly when the margin is 0."""
        return float(self.singularity_margin(att)) <= math.sin(math.radians(within_deg))

    def __repr__(self) -> str:
        return f"<attitude kind {self.name}: {' '.join(self.state_names)}>"


# sequence -> (angles -> DCM, DCM -> angles, (angles, pqr) -> angle rates, Euler 123 -> angles)
_EULER_MAPS: dict[str, tuple[Callable, ...]] = {
    "123": (rotations.euler123_to_dcm, rotations.dcm_to_euler123, rotations.euler123_rates, lambda a: a),
    "121": (rotations.euler121_to_dcm, rotations.dcm_to_euler121, rotations.euler121_rates,
            rotations.euler123_to_euler121),
}


@dataclass(frozen=True, repr=False)
class EulerAngles(AttitudeKind):
    """Three Euler angles (rad) of a sequence in `rotations.SEQUENCES`."""

    name: str
    sequence: str
    state_names: tuple[str, ...]
    singularity: Singularity
    alternate: str | None = None
    unit: str = "rad"
    unit_norm: bool = False

    def dcm(self, att):
        return _EULER_MAPS[self.sequence][0](att)

    def from_dcm(self, R):
        return _EULER_MAPS[self.sequence][1](R)

    def from_euler123(self, angles):
        return _EULER_MAPS[self.sequence][3](angles)

    def rates(self, att, pqr, stabilisation: float = 0.0):
        return _EULER_MAPS[self.sequence][2](att, pqr)

    def singularity_margin(self, att):
        return rotations.singularity_margin(self.dcm(att), self.sequence)

    def continuous(self, A: np.ndarray) -> np.ndarray:
        return np.unwrap(np.asarray(A, float), axis=0)


@dataclass(frozen=True, repr=False)
class Quaternion(AttitudeKind):
    """The attitude quaternion (qw, qx, qy, qz): Hamilton, scalar first, body -> inertial. Any
    nonzero q is accepted (its DCM is that of q/|q|)."""

    name: str = "quaternion"
    state_names: tuple[str, ...] = ("qw", "qx", "qy", "qz")
    sequence: str = ""
    unit: str = ""
    singularity: None = None
    alternate: None = None
    unit_norm: bool = True

    def dcm(self, att):
        return rotations.quat_to_dcm(att)

    def from_dcm(self, R):
        return rotations.dcm_to_quat(R)

    def from_euler123(self, angles):
        return rotations.euler123_to_quat(angles)

    def rates(self, att, pqr, stabilisation: float = 0.0):
        # Zero on the unit sphere; pulls a drifting norm back at rate `stabilisation` (1/s).
        if isinstance(att, (ca.SX, ca.MX)) or isinstance(pqr, (ca.SX, ca.MX)):
            return rotations.quat_rate(att, pqr) + stabilisation * (1 - ca.sumsqr(att)) * att
        q = np.asarray(att, float).ravel()
        return rotations.quat_rate(q, pqr) + stabilisation * (1 - q @ q) * q

    def singularity_margin(self, att):
        return 1.0

    def normalised(self, att):
        if isinstance(att, (ca.SX, ca.MX)):
            return att / ca.norm_2(att)
        q = np.asarray(att, float)
        return q / np.linalg.norm(q, axis=-1, keepdims=True)

    def to_quaternion(self, att):
        return att

    def continuous(self, A: np.ndarray) -> np.ndarray:
        A = np.array(A, float)
        # Flip q_k when it points away from q_{k-1}: the running product of the signs keeps every
        # neighbouring pair in the same hemisphere.
        flips = np.where(np.einsum("ij,ij->i", A[1:], A[:-1]) < 0, -1.0, 1.0)
        A[1:] *= np.cumprod(flips)[:, None]
        return A


EULER123 = EulerAngles(
    "euler123", "123", ("phi", "theta", "psi"),
    Singularity("theta", "±90 deg", "cos theta", "use 123 <-> 121 switching (switching=True) or the quaternion"),
    alternate="euler121")
EULER121 = EulerAngles(
    "euler121", "121", ("phi1", "theta1", "psi1"),
    Singularity("theta1", "0 or ±180 deg, e.g. level", "sin theta1",
                "use euler123 (with switching it flies through theta = ±90 deg) or the quaternion"))
QUATERNION = Quaternion()

KINDS: dict[str, AttitudeKind] = {k.name: k for k in (EULER123, EULER121, QUATERNION)}
"""The attitude kinds by name."""
EULER: dict[str, EulerAngles] = {k.sequence: k for k in (EULER123, EULER121)}
"""The Euler kinds by sequence ("123", "121")."""


def attitude_kind(name: str | AttitudeKind) -> AttitudeKind:
    """The attitude kind called `name` (a kind is returned as is); QuadoptError lists the valid names."""
    if isinstance(name, AttitudeKind):
        return name
    try:
        return KINDS[name]
    except (KeyError, TypeError):
        raise QuadoptError(f"unknown attitude kind '{name}'; valid: {', '.join(KINDS)}") from None
