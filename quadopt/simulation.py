"""Simulation: integrate a Model from x0 under an input schedule or a feedback law.

The whole loop is one casadi `mapaccum` over a one-step Function, so it runs in the casadi VM or, when
`compiled=True`, in compiled C. For the Euler-123 model, the seed's intra-Euler switching (§2.1) is
part of that step: the state carries a flag saying which sequence its angles use; when |theta| nears
90° the angles are converted to the 121 sequence, and back once safely away (hysteresis). Position,
velocity, rates and the physical attitude are continuous across a switch.
"""

from __future__ import annotations

import collections
import functools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from . import rotations
from .attitude import EULER, SINGULARITY_MARGIN_DEG, attitude_kind
from .csvnames import header as unit_header
from .dynamics import Model, build_model
from .errors import QuadoptError
from .fileio import atomic_write
from .integrators import discretise
from .state_layout import layout_of_names

# Switch 123 -> 121 when |theta| exceeds 75°, back below 60°: the 121 sequence is far from its own
# singularity in between (|sin theta1| >= |cos psi sin theta| ... >= 0.87 there, README, Conventions).
SWITCH_TO_121_MARGIN = math.cos(math.radians(75.0))
SWITCH_TO_123_MARGIN = math.cos(math.radians(60.0))


@dataclass
class Trajectory:
    """A simulated flight. `t` (s, K+1), `x` (K+1, nx) in the model's state order, `u` (K, nu) held
    constant over each step. `sequence[k]` is "123" or "121": the Euler sequence of x[k]'s angles
    (always the model's own for non-switching models)."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    sequence: np.ndarray = field(default_factory=lambda: np.array([]))

    @property
    def switch_times(self) -> np.ndarray:
        """Times (s) at which the Euler sequence changed."""
        if self.sequence.size < 2:
            return np.array([])
        return self.t[1:][self.sequence[1:] != self.sequence[:-1]]

    def position(self) -> np.ndarray:
        """Positions x, y, z of every sample (m, NED), (K+1, 3)."""
        return self.x[:, :3]

    def quaternions(self) -> np.ndarray:
        """Attitude of every sample as a quaternion (body -> inertial, scalar first), (K+1, 4); unit
        for Euler samples, the state itself for quaternion models."""
        layout = layout_of_names(self.state_names)
        att = self.x[:, layout.attitude]
        if not layout.kind.sequence:
            return att
        sequence = self.sequence if self.sequence.size else np.full(len(self.t), layout.kind.sequence)
        out = np.empty((len(self.t), 4))
        for seq in np.unique(sequence):  # a switching flight holds 123 and 121 samples
            rows = sequence == seq
            out[rows] = _attitude_map(EULER[seq].name, rows.sum())(att[rows].T).T
        return out

    def dcm(self) -> np.ndarray:
        """R_v^b (vehicle NED -> body) of every sample, (K+1, 3, 3)."""
        flat = _attitude_map("quat_to_dcm", len(self.t))(self.quaternions().T)
        return np.array(flat).T.reshape(-1, 3, 3).transpose(0, 2, 1)

    def euler123(self) -> np.ndarray:
        """Attitude of every sample as Euler-123 angles (phi, theta, psi), rad, (K+1, 3)."""
        return np.array(_attitude_map("quat_to_euler123", len(self.t))(self.quaternions().T)).T

    def save(self, path: str | os.PathLike) -> Path:
        """Write as `.npz` or `.csv` (by suffix), atomically (`quadopt.fileio.atomic_write`); times in
        seconds, states and inputs in the model's SI units."""
        path = Path(path)
        if path.suffix not in (".npz", ".csv"):
            raise QuadoptError(f"{path}: trajectory files must end in .npz or .csv")
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.suffix == ".npz":
            def write(fh):
                np.savez(fh, t=self.t, x=self.x, u=self.u, state_names=np.array(self.state_names),
                         input_names=np.array(self.input_names), sequence=self.sequence)
        else:
            u_padded = np.vstack([self.u, np.full((1, self.u.shape[1]), np.nan)])
            header = ",".join([*unit_header(["t", *self.state_names, *self.input_names]), "euler_sequence"])
            seq = self.sequence if self.sequence.size else np.full(len(self.t), "")
            lines = [header] + [",".join(f"{v:.17g}" for v in (self.t[k], *self.x[k], *u_padded[k])) + f",{seq[k]}"
                                for k in range(len(self.t))]

            def write(fh):
                fh.write(("\n".join(lines) + "\n").encode())
        atomic_write(path, write)
        return path


_CONVERSIONS = {  # name -> (input size, conversion): Euler kinds to quaternions, and two of quaternions
    **{k.name: (3, k.to_quaternion) for k in EULER.values()},
    "quat_to_dcm": (4, lambda q: ca.vec(rotations.quat_to_dcm(q))),
    "quat_to_euler123": (4, rotations.quat_to_euler123),
}


@functools.lru_cache(maxsize=32)
def _attitude_map(name: str, n: int) -> ca.Function:
    """A conversion of _CONVERSIONS as a casadi Function mapped over n samples (columns)."""
    size, convert = _CONVERSIONS[name]
    a = ca.SX.sym("a", size)
    return ca.Function(name, [a], [convert(a)]).map(n)


def _switching_step(model: Model, method: str, substeps: int) -> ca.Function:
    """One step of an Euler model that switches to its alternate sequence (123 -> 121) near its
    singularity and back once safely away: z = [x; flag] (flag 0: own sequence, 1: alternate)."""
    own = model.attitude_kind
    alt = attitude_kind(own.alternate)
    att_slice = model.layout.attitude
    F_own = discretise(model.f, method, substeps)
    F_alt = discretise(build_model(model.vehicle, alt, model.inputs).f, method, substeps)
    z = ca.SX.sym("z", model.nx + 1)
    u = ca.SX.sym("u", model.nu)
    h = ca.SX.sym("h")
    x, flag = z[:model.nx], z[model.nx]
    on_alt = flag > 0.5
    x_next = ca.if_else(on_alt, F_alt(x, u, h), F_own(x, u, h))
    att = x_next[att_slice]
    R = ca.if_else(on_alt, alt.dcm(att), own.dcm(att))
    margin = rotations.singularity_margin(R, own.sequence)
    go_alt = ca.logic_and(ca.logic_not(on_alt), margin < SWITCH_TO_121_MARGIN)
    go_own = ca.logic_and(on_alt, margin > SWITCH_TO_123_MARGIN)
    att_next = ca.if_else(go_alt, alt.from_dcm(R), ca.if_else(go_own, own.from_dcm(R), att))
    flag_next = ca.if_else(go_alt, 1, ca.if_else(go_own, 0, flag))
    z_next = ca.vertcat(x_next[:att_slice.start], att_next, x_next[att_slice.stop:], flag_next)
    return ca.Function("switching_step", [z, u, h], [z_next], ["x", "u", "h"], ["x_next"])


def simulate(model: Model, x0, duration_s: float | None, step_s, inputs=None, control_law=None,
             reference=None, method: str = "rk4", substeps: int = 1, switching: bool = True,
             compiled: bool = True) -> Trajectory:
    """Integrate `model` from `x0` for `duration_s` seconds with steps of `step_s` seconds.

    step_s: a step length (s), or an array of per-step lengths (then duration_s may be None).

    inputs: None (hover inputs), an array (nu,) held constant, an array (K, nu) with one row per
        step, or a callable t -> u (evaluated at each step's start).
    control_law: a casadi Function `(x, x_ref, u_ref[, p]) -> u` (the one control-law convention,
        docs/CONTRACTS.md), evaluated inside the loop at each step's start and held over the step
        (zero-order hold; overrides `inputs`). x and x_ref are in the model's state order, u_ref and
        u in its input kind; the optional `p` carries per-step law data (e.g. a gain K_k, flattened).
        For the switching Euler model it receives the state in the active sequence's angles.
    reference: with a control law, an array (K, nx + nu [+ np]): row k is [x_ref_k, u_ref_k, p_k]
        at step k; None means hover at the origin, x_ref = `model.x_hover()`, u_ref = `model.u_hover`
        (laws without `p` only).
    switching: for Euler-123 models, switch to the 121 sequence near theta = ±90° (seed §2.1).
        A start within SINGULARITY_MARGIN_DEG (1 deg) of a singularity the model cannot leave
        (euler121, or euler123 without switching) raises QuadoptError: the first step would be NaN.
    compiled: run the whole loop (steps, switching, feedback) as compiled C through the
        quadopt.codegen cache; False, or no C compiler (warned once), runs it in the casadi VM with
        identical results.
    """
    steps = _step_lengths(duration_s, step_s)
    n_steps = steps.size
    x0 = np.asarray(x0, float).ravel()
    if x0.size != model.nx:
        raise QuadoptError(f"x0 has {x0.size} entries; the model has {model.nx}: {' '.join(model.state_names)}")
    t = np.concatenate([[0.0], np.cumsum(steps)])
    u_seq = _input_schedule(model, inputs, t[:-1])

    kind = model.attitude_kind
    use_switching = switching and kind.alternate is not None
    if not use_switching:
        _refuse_singular_start(model, x0)
    ref = _reference_rows(model, control_law, reference, n_steps)
    loop = _rollout(model, method, substeps, n_steps, use_switching, control_law, ref.shape[1], compiled)
    z0 = _switching_start(model, x0) if use_switching else x0
    z_all, u_all = loop(z0, u_seq.T, t[:-1], steps[None, :], ref.T)
    z_all = np.hstack([z0[:, None], z_all.full()]).T
    if use_switching:
        sequence = np.where(z_all[:, -1] > 0.5, attitude_kind(kind.alternate).sequence, kind.sequence)
        x_all = z_all[:, :-1]
    else:
        sequence = np.full(n_steps + 1, kind.sequence)
        x_all = z_all
    return Trajectory(t=t, x=x_all, u=u_all.full().T, state_names=model.state_names,
                      input_names=model.input_names, sequence=sequence)


def _reference_rows(model: Model, law, reference, n_steps: int) -> np.ndarray:
    """The per-step rows [x_ref, u_ref, p] for `law`, checked against its signature."""
    if law is None:
        if reference is not None:
            raise QuadoptError("a reference needs a control_law (x, x_ref, u_ref[, p]) -> u")
        return np.zeros((n_steps, 0))
    sizes = [law.numel_in(i) for i in range(law.n_in())]
    if law.n_in() not in (3, 4) or sizes[:3] != [model.nx, model.nx, model.nu] or law.numel_out(0) != model.nu:
        raise QuadoptError(f"control_law {law.name()!r} must be (x[{model.nx}], x_ref[{model.nx}], "
                           f"u_ref[{model.nu}][, p]) -> u[{model.nu}]; it takes {sizes}")
    width = sum(sizes[1:])
    if reference is None:
        if law.n_in() == 4:
            raise QuadoptError(f"control_law {law.name()!r} takes per-step data p: give a reference")
        return np.tile(np.concatenate([model.x_hover(), model.u_hover]), (n_steps, 1))
    ref = np.asarray(reference, float)
    if ref.ndim == 1:
        ref = np.tile(ref, (n_steps, 1))
    if ref.shape != (n_steps, width):
        raise QuadoptError(f"reference must have shape ({n_steps}, {width}) (rows [x_ref, u_ref, p]), got {ref.shape}")
    return ref


def _switching_start(model: Model, x0: np.ndarray) -> np.ndarray:
    """[x0; flag] for the switching loop: a start already inside the alternate band (|theta| > 75 deg)
    begins in the alternate (121) angles, as the loop would after one step, so no step is taken near
    the own (123) singularity."""
    own, att = model.attitude_kind, model.layout.attitude
    if float(own.singularity_margin(x0[att])) >= SWITCH_TO_121_MARGIN:
        return np.append(x0, 0.0)
    z0 = np.append(x0, 1.0)
    z0[att] = np.asarray(attitude_kind(own.alternate).from_dcm(own.dcm(x0[att])), float).ravel()
    return z0


def _refuse_singular_start(model: Model, x0: np.ndarray) -> None:
    """QuadoptError for a start within SINGULARITY_MARGIN_DEG of a singularity the loop cannot leave."""
    kind = model.attitude_kind
    att = x0[model.layout.attitude]
    if kind.singularity is None or not kind.near_singularity(att, SINGULARITY_MARGIN_DEG):
        return
    s = kind.singularity
    value = math.degrees(att[kind.state_names.index(s.angle)])
    raise QuadoptError(
        f"x0: {s.angle} = {value:.3g} deg is within {SINGULARITY_MARGIN_DEG:g} deg of the {kind.name} singularity "
        f"({s.angle} = {s.where}: the angle rates divide by {s.divisor}, NaN at the singularity itself); "
        f"start away from it, or {s.avoid}")


_ROLLOUTS: collections.OrderedDict = collections.OrderedDict()  # small LRU of built loops


def _rollout(model: Model, method: str, substeps: int, n_steps: int, use_switching: bool, law,
             n_ref: int, compiled: bool) -> ca.Function:
    """The whole simulation loop as one Function (z0, U, t, h, R) -> (Z, U_applied), built once per
    model and settings (kept in a small LRU; the key holds the model so its id stays unique)."""
    key = (id(model), method, substeps, n_steps, use_switching, id(law), n_ref, compiled)
    if key in _ROLLOUTS:
        _ROLLOUTS.move_to_end(key)
        return _ROLLOUTS[key][0]
    step = _switching_step(model, method, substeps) if use_switching else discretise(model.f, method, substeps)
    z = ca.SX.sym("z", model.nx + (1 if use_switching else 0))
    uk = ca.SX.sym("uk", model.nu)
    tk = ca.SX.sym("tk")
    h = ca.SX.sym("h")
    r = ca.SX.sym("r", n_ref)
    if law is None:
        u_applied = uk
    else:
        nx, nu = model.nx, model.nu
        extra = [r[nx + nu:]] if law.n_in() == 4 else []
        u_applied = law(z[:nx], r[:nx], r[nx:nx + nu], *extra)
    one = ca.Function("advance", [z, uk, tk, h, r], [step(z, u_applied, h), u_applied])
    # mapaccum feeds output 0 back as input 0 and stacks every output over the steps.
    loop = one.mapaccum("rollout", n_steps, [0], [0])
    if compiled:
        from .codegen import compile_function

        loop = compile_function(loop, derivatives="none")
    _ROLLOUTS[key] = (loop, model, law)
    if len(_ROLLOUTS) > 16:
        _ROLLOUTS.popitem(last=False)
    return loop


def _step_lengths(duration_s, step_s) -> np.ndarray:
    """Per-step lengths (s): `step_s` repeated over `duration_s`, or `step_s` itself if an array."""
    if np.ndim(step_s) == 1:
        steps = np.asarray(step_s, float)
        if steps.size == 0 or np.any(steps <= 0):
            raise QuadoptError("step_s must hold at least one step, all > 0")
        if duration_s is not None and not math.isclose(steps.sum(), duration_s, rel_tol=1e-9):
            raise QuadoptError(f"the steps sum to {steps.sum()} s, not duration_s = {duration_s}")
        return steps
    if duration_s is None or step_s <= 0 or duration_s <= 0:
        raise QuadoptError(f"duration_s and step_s must be > 0, got {duration_s}, {step_s}")
    n_steps = int(round(duration_s / step_s))
    if n_steps < 1 or not math.isclose(n_steps * step_s, duration_s, rel_tol=1e-9, abs_tol=1e-12):
        raise QuadoptError(f"duration_s = {duration_s} is not a whole number of steps of {step_s}")
    return np.full(n_steps, float(step_s))


def _input_schedule(model: Model, inputs, times: np.ndarray) -> np.ndarray:
    if inputs is None:
        return np.tile(model.u_hover, (len(times), 1))
    if callable(inputs):
        return np.array([np.asarray(inputs(tk), float).ravel() for tk in times])
    arr = np.asarray(inputs, float)
    if arr.ndim == 1 and arr.size == model.nu:
        return np.tile(arr, (len(times), 1))
    if arr.shape == (len(times), model.nu):
        return arr
    raise QuadoptError(f"inputs must have shape ({model.nu},) or ({len(times)}, {model.nu}), got {arr.shape}")
