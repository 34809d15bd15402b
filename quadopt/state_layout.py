"""The named state layout: `x y z | u v w | attitude | p q r` (seed Table 2.1).

Position (m, NED), body velocity (m/s, body FRD), the attitude states of a kind (`quadopt.attitude`)
and the body rates (rad/s, body FRD), in this order for every model. Code asks a layout for the slice
of a group by name instead of writing literal index ranges.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .attitude import KINDS, AttitudeKind, attitude_kind
from .errors import QuadoptError

__all__ = ["POSITION", "VELOCITY", "RATES", "StateLayout", "state_layout", "layout_of_names"]

POSITION = ("x", "y", "z")
VELOCITY = ("u", "v", "w")
RATES = ("p", "q", "r")
GROUPS = ("position", "velocity", "attitude", "rates")


@dataclass(frozen=True)
class StateLayout:
    """Where each group of states sits in a state vector of attitude kind `kind`: position (m, NED),
    body velocity (m/s, body FRD), attitude (the kind's states), body rates (rad/s, body FRD)."""

    kind: AttitudeKind

    @property
    def position(self) -> slice:
        """Slice of the position x, y, z (m, NED)."""
        return slice(0, 3)

    @property
    def velocity(self) -> slice:
        """Slice of the body velocity u, v, w (m/s, body FRD)."""
        return slice(3, 6)

    @property
    def attitude(self) -> slice:
        """Slice of the attitude states (rad for Euler angles, dimensionless quaternion; body FRD
        relative to NED)."""
        return slice(6, 6 + self.kind.size)

    @property
    def rates(self) -> slice:
        """Slice of the body rates p, q, r (rad/s, body FRD)."""
        return slice(6 + self.kind.size, 9 + self.kind.size)

    @property
    def nx(self) -> int:
        """Number of states: 9 plus the attitude kind's size."""
        return 9 + self.kind.size

    @property
    def names(self) -> tuple[str, ...]:
        """State names in order, e.g. `x y z u v w phi theta psi p q r` (m NED, m/s body, rad, rad/s body)."""
        return POSITION + VELOCITY + self.kind.state_names + RATES

    def groups(self) -> dict[str, slice]:
        """Group name -> slice, in state order: position, velocity, attitude, rates."""
        return {g: getattr(self, g) for g in GROUPS}

    def index(self, name: str) -> int:
        """Position of a state by name (QuadoptError lists the valid names)."""
        if name not in self.names:
            raise QuadoptError(f"unknown state '{name}'; valid: {', '.join(self.names)}")
        return self.names.index(name)

    def split(self, x) -> tuple:
        """(position (m, NED), velocity (m/s, body), attitude, rates (rad/s, body)) of a state: a casadi
        column, a numpy vector, or numpy samples (K, nx) split along the last axis."""
        if isinstance(x, (ca.SX, ca.MX, ca.DM)):
            return tuple(x[s] for s in self.groups().values())
        x = np.asarray(x)
        return tuple(x[..., s] for s in self.groups().values())

    def pack(self, position=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0), attitude=None,
             rates=(0.0, 0.0, 0.0)) -> np.ndarray:
        """A numeric state from its groups (SI units); attitude None is level, heading north."""
        x = np.zeros(self.nx)
        x[self.position], x[self.velocity], x[self.rates] = position, velocity, rates
        x[self.attitude] = self.kind.level(0.0) if attitude is None else np.asarray(attitude, float).ravel()
        return x


@functools.lru_cache(maxsize=None)
def _layout(name: str) -> StateLayout:
    return StateLayout(KINDS[name])


def state_layout(kind: str | AttitudeKind) -> StateLayout:
    """The layout of attitude kind `kind` (a name or a kind)."""
    return _layout(attitude_kind(kind).name)


def layout_of_names(state_names) -> StateLayout:
    """The layout whose state names are `state_names` (QuadoptError if no kind has them)."""
    names = tuple(state_names)
    for name in KINDS:
        if _layout(name).names == names:
            return _layout(name)
    raise QuadoptError(f"no attitude kind has the states {' '.join(names)}")
