"""Initial guesses: straight-line interpolation between the boundary conditions, hover inputs.

- position: linear from the initial to the final position (a free final component keeps the
  initial value);
- attitude: Euler angles interpolated linearly (free yaw: the initial yaw), plus `roll_turns` /
  `pitch_turns` full turns spread over the flight (a flip); quaternion models use the quaternion of
  those interpolated angles, so every guessed node has unit norm;
- body rates: the rates of that interpolated rotation (constant); velocities: the straight-line
  velocity (zero at the fixed ends is not needed: IPOPT starts from the bounds-projected point);
- inputs: hover; final time: `time.guess_s` (or the fixed time).
"""

from __future__ import annotations

import math

import numpy as np

from .. import rotations


def _euler_ends(b, default=(0.0, 0.0, 0.0)):
    if b.quaternion is not None:
        return tuple(np.asarray(rotations.quat_to_euler123(np.array(b.quaternion)), float).ravel())
    if b.euler_rad is None:
        return None
    return tuple(default[i] if v is None else v for i, v in enumerate(b.euler_rad))


def initial_guess(tr, spec) -> None:
    """Write the straight-line guess (module docstring) into `tr.w0`, clipped to the bounds: NED
    positions (m) from the initial to the final position over T (s), their constant velocity (m/s, NED
    components placed in the body u, v, w: exact for a level, north-facing attitude), Euler 123 angles
    (rad) interpolated plus the guessed turns, their angle rates (rad/s) as p, q, r, hover inputs."""
    m, N, lay = tr.model, tr.N, tr.layout
    T = spec.time_guess_s if tr.grid.free else tr.grid.T_fixed
    s = np.linspace(0.0, 1.0, N + 1)
    p0 = np.array([v if v is not None else 0.0 for v in (spec.initial.position_m or (0, 0, 0))])
    pf = np.array([v if v is not None else p0[i] for i, v in enumerate(spec.final.position_m or (None,) * 3)])
    X = np.zeros((m.nx, N + 1))
    X[0:3] = p0[:, None] * (1 - s) + pf[:, None] * s
    X[3:6] = ((pf - p0) / T)[:, None]
    e0 = _euler_ends(spec.initial) or (0.0, 0.0, 0.0)
    ef = _euler_ends(spec.final, e0) or e0
    turns = np.array([spec.guess_roll_turns, spec.guess_pitch_turns, 0.0]) * 2 * math.pi
    ang = np.array(e0)[:, None] * (1 - s) + np.array(ef)[:, None] * s + turns[:, None] * s
    kind, sl = m.attitude_kind, m.layout
    A = np.array([np.asarray(kind.from_euler123(ang[:, k]), float).ravel() for k in range(N + 1)])
    if kind.unit_norm:
        A = kind.continuous(A)  # q and -q: keep the guess continuous
    X[sl.attitude] = A.T
    rates = (np.array(ef) - np.array(e0) + turns) / T
    X[sl.rates] = rates[:, None]
    tr.w0[lay.X] = X
    tr.w0[lay.U] = m.u_hover[:, None]
    tr.w0[lay.time] = tr.grid.values_from_h(np.full(N, T / N))
    # start inside the bounds
    tr.w0[:] = np.clip(tr.w0, tr.lbw, tr.ubw)
