"""Optimal-control problems as data: `problems/*.toml` -> `ProblemSpec` (a frozen, picklable dataclass).

The file format (units in key names, SI unless the key ends in `_deg`)::

    schema_version = 1
    name = "hop"
    description = "10 m hover to hover, minimum time"
    vehicle = "fpv250"          # a name in models/ or a path (relative to the problem file)
    model = "euler123"          # "euler123" | "euler121" | "quaternion"
    inputs = "thrust"           # "thrust" | "omega_sq" | "pwm" | "wrench"

    [grid]
    intervals = 100             # N
    integrator = "rk4"          # a name in quadopt.integrators.TABLEAUS
    substeps = 1                # M RK steps per shooting interval

    [time]                      # exactly one of: free = true (with guess_s, min_s, max_s) or fixed_s
    free = true
    guess_s = 2.0
    min_s = 0.1
    max_s = 30.0
    # fixed_s = 2.65
    # fixed_from = { problem = "hop", factor = 2.0 }  # fixed at factor x another problem's optimum

    [objective]                 # weights of a weighted sum; at least one > 0
    time = 1.0                  # final time (s)
    energy = 0.0                # rotor shaft energy / electrical efficiency (J)
    effort = 0.0                # integral of the squared inputs scaled by their range (a smooth surrogate)

    [initial]                   # boundary conditions at t = 0 (same keys for [final])
    hover = true                # at rest: zero velocity and body rates, level attitude
    position_m = [0, 0, 0]      # NED (z is down); omit a component with "free": use `states`
    yaw_deg = 0.0               # or roll_deg / pitch_deg / yaw_deg; yaw_free = true leaves yaw open
    states = { w = 0.0 }        # any state by name (partial conditions)

    [bounds]                    # state boxes by name (rad, m/s, ...), [lower, upper]
    phi = [-1.3, 1.3]
    speed_m_s = 15.0            # |body velocity| <= value (a general constraint)

    [rotation]                  # optional: integral of a body rate over the flight (for flips)
    p_deg = 360.0

    [guess]                     # optional hints for the initial guess
    roll_turns = 1.0            # add this many full rolls to the interpolated attitude

    [[waypoints]], [[obstacles]]   # reserved for the waypoint / obstacle builders (see constraints.py)

    thrust_reserve = 0.15       # optional, in [0, 0.5): share of the rotor thrust range kept free for a
                                # tracking controller at each end, and of each body-rate bound

A mistake raises `ProblemError` naming the file, the key and what was expected.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .. import datafiles
from ..errors import ProblemError, QuadoptError

SCHEMA_VERSION = 1
MODELS = ("euler123", "euler121", "quaternion")
INPUTS = ("thrust", "omega_sq", "pwm", "wrench")
OBJECTIVE_TERMS = ("time", "energy", "effort")
_TOP = {"schema_version", "name", "description", "vehicle", "model", "inputs", "grid", "time",
        "objective", "initial", "final", "bounds", "rotation", "guess", "waypoints", "obstacles",
        "thrust_reserve"}
_GRID = {"intervals", "integrator", "substeps"}
_TIME = {"free", "guess_s", "min_s", "max_s", "fixed_s", "fixed_from"}
_BOUNDARY = {"hover", "position_m", "velocity_m_s", "roll_deg", "pitch_deg", "yaw_deg", "yaw_free",
             "quaternion", "states"}
_ROTATION = {"p_deg", "q_deg", "r_deg"}
_GUESS = {"roll_turns", "pitch_turns"}
_WAYPOINT = {"position_m", "tolerance_m"}
_OBSTACLE = {"kind", "center_m", "radius_m", "margin_m"}
OBSTACLE_KINDS = ("sphere", "cylinder")  # cylinder: vertical (along z), infinite height


@dataclass(frozen=True)
class Boundary:
    """Conditions at one end of the flight. `None` means free."""

    hover: bool = False
    position_m: tuple | None = None  # 3 entries, each float or None (free)
    velocity_m_s: tuple | None = None  # body velocity (u, v, w)
    euler_rad: tuple | None = None  # (roll, pitch, yaw) rad; yaw may be None when yaw_free
    yaw_free: bool = False
    quaternion: tuple | None = None  # explicit attitude (qw, qx, qy, qz)
    states: tuple = ()  # ((name, value), ...) extra state conditions


@dataclass(frozen=True)
class Waypoint:
    position_m: tuple
    tolerance_m: float


@dataclass(frozen=True)
class Obstacle:
    kind: str  # "sphere" | "cylinder" (vertical)
    center_m: tuple  # sphere: (x, y, z); cylinder: (x, y) or (x, y, z) with z ignored
    radius_m: float
    margin_m: float = 0.0


@dataclass(frozen=True)
class ProblemSpec:
    """A validated optimal-control problem (picklable: plain data only)."""

    name: str
    description: str
    path: str
    vehicle: str  # resolved path or name of the vehicle file
    model: str = "euler123"
    inputs: str = "thrust"
    intervals: int = 100
    integrator: str = "rk4"
    substeps: int = 1
    free_time: bool = True
    time_guess_s: float = 2.0
    time_min_s: float = 0.05
    time_max_s: float = 60.0
    time_fixed_s: float | None = None
    time_fixed_from: tuple | None = None  # (problem, factor): resolved at solve time
    objective: tuple = (("time", 1.0),)  # ((term, weight), ...)
    initial: Boundary = field(default_factory=Boundary)
    final: Boundary = field(default_factory=Boundary)
    bounds: tuple = ()  # ((state_name, lower, upper), ...)
    speed_max_m_s: float | None = None
    rotation_rad: tuple = ()  # ((rate_name, total_rad), ...)
    guess_roll_turns: float = 0.0
    guess_pitch_turns: float = 0.0
    waypoints: tuple = ()
    obstacles: tuple = ()
    thrust_reserve: float = 0.0  # share of the thrust range (each end) and rate bounds left to a tracker

    def weight(self, term: str) -> float:
        return dict(self.objective).get(term, 0.0)

    def with_changes(self, **changes) -> "ProblemSpec":
        """A copy with some fields replaced (e.g. `intervals`, `vehicle`)."""
        import dataclasses
        return dataclasses.replace(self, **changes)


# ------------------------------------------------------------------------------------------------
# locating files
# ------------------------------------------------------------------------------------------------
def problems_dirs() -> list[Path]:
    """Folders searched for `NAME.toml`: $QUADOPT_PROBLEMS, ./problems, then the repository's."""
    return datafiles.search_dirs("QUADOPT_PROBLEMS", "problems")


def list_problems() -> dict[str, Path]:
    """Problem name -> file for every `*.toml` in the problem folders (first folder wins)."""
    return datafiles.list_named(problems_dirs())


def resolve_problem_path(name_or_path: str | os.PathLike) -> Path:
    return datafiles.resolve(name_or_path, problems_dirs(), "problem", ProblemError)


def load_problem(name_or_path: str | os.PathLike) -> ProblemSpec:
    """Load and validate a problem file (a name in `problems/` or a path)."""
    path = resolve_problem_path(name_or_path)
    data = datafiles.read_toml(path, ProblemError)
    return parse_problem(data, str(path))


# ------------------------------------------------------------------------------------------------
# validation
# ------------------------------------------------------------------------------------------------
class _Checker:
    def __init__(self, path: str):
        self.path = path

    def fail(self, key: str, expected: str) -> ProblemError:
        return ProblemError(f"{self.path}: key '{key}': expected {expected}")

    def keys(self, table: Any, allowed: set, prefix: str) -> dict:
        if not isinstance(table, dict):
            raise self.fail(prefix, "a table")
        for k in table:
            if k not in allowed:
                raise self.fail(f"{prefix}.{k}" if prefix else k,
                                f"one of {sorted(allowed)} (unknown key)")
        return table

    def number(self, v, key, check=None, what="a number"):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(key, what)
        if check is not None and not check(v):
            raise self.fail(key, what)
        return float(v)

    def integer(self, v, key, lo=1):
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise self.fail(key, f"an integer >= {lo}")
        return v

    def string(self, v, key, choices=None):
        if not isinstance(v, str) or not v:
            raise self.fail(key, "a non-empty string")
        if choices is not None and v not in choices:
            raise self.fail(key, f"one of {', '.join(choices)}")
        return v

    def boolean(self, v, key):
        if not isinstance(v, bool):
            raise self.fail(key, "true or false")
        return v

    def vector(self, v, key, n, allow_free=False):
        if not isinstance(v, list) or len(v) != n:
            raise self.fail(key, f"a list of {n} numbers" + (' (or "free")' if allow_free else ""))
        out = []
        for i, e in enumerate(v):
            if allow_free and e == "free":
                out.append(None)
            else:
                out.append(self.number(e, f"{key}[{i}]",
                                       what="a number" + (' or "free"' if allow_free else "")))
        return tuple(out)


def _boundary(c: _Checker, table, key: str) -> Boundary:
    if table is None:
        return Boundary()
    t = c.keys(table, _BOUNDARY, key)
    hover = c.boolean(t.get("hover", False), f"{key}.hover")
    pos = c.vector(t["position_m"], f"{key}.position_m", 3, allow_free=True) if "position_m" in t else None
    vel = c.vector(t["velocity_m_s"], f"{key}.velocity_m_s", 3, allow_free=True) if "velocity_m_s" in t else None
    if hover and vel is not None:
        raise c.fail(f"{key}.velocity_m_s", "no velocity with hover = true (hover means at rest)")
    yaw_free = c.boolean(t.get("yaw_free", False), f"{key}.yaw_free")
    angles = [t.get("roll_deg"), t.get("pitch_deg"), t.get("yaw_deg")]
    euler = None
    if any(a is not None for a in angles) or hover:
        names = ("roll_deg", "pitch_deg", "yaw_deg")
        euler = tuple(math.radians(c.number(a, f"{key}.{n}")) if a is not None else 0.0
                      for a, n in zip(angles, names))
    if yaw_free:
        if t.get("yaw_deg") is not None:
            raise c.fail(f"{key}.yaw_deg", "no yaw_deg together with yaw_free = true")
        euler = (euler or (0.0, 0.0, 0.0))[:2] + (None,)
    quat = None
    if "quaternion" in t:
        quat = c.vector(t["quaternion"], f"{key}.quaternion", 4)
        n = math.sqrt(sum(q * q for q in quat))
        if abs(n - 1) > 1e-6:
            raise c.fail(f"{key}.quaternion", f"a unit quaternion (norm is {n:.6g})")
        if any(a is not None for a in angles) or yaw_free:
            raise c.fail(f"{key}.quaternion", "either a quaternion or roll/pitch/yaw angles, not both")
    states = t.get("states", {})
    if not isinstance(states, dict):
        raise c.fail(f"{key}.states", "a table of state name = value")
    st = tuple((n, c.number(v, f"{key}.states.{n}")) for n, v in states.items())
    from ..dynamics import RATES, VELOCITY
    moving = [(n, v) for n, v in st if n in VELOCITY + RATES and v != 0.0]  # zero at hover
    if hover and moving:
        n, v = moving[0]
        raise c.fail(f"{key}.states.{n}", f"0 with hover = true (hover means at rest), got {n} = {v}")
    return Boundary(hover=hover, position_m=pos, velocity_m_s=vel, euler_rad=euler, yaw_free=yaw_free,
                    quaternion=quat, states=st)


def parse_problem(data: dict, path: str = "<dict>") -> ProblemSpec:
    """Validate a parsed problem table (format in the module docstring)."""
    c = _Checker(path)
    c.keys(data, _TOP, "")
    if data.get("schema_version") != SCHEMA_VERSION:
        raise c.fail("schema_version", f"the integer {SCHEMA_VERSION}")
    name = c.string(data.get("name"), "name")
    description = c.string(data.get("description"), "description")
    if "vehicle" not in data:
        raise c.fail("vehicle", "a vehicle name (see `quadopt models`) or file path (missing)")
    vehicle = _resolve_vehicle(c, c.string(data["vehicle"], "vehicle"), path)
    model = c.string(data.get("model", "euler123"), "model", MODELS)
    inputs = c.string(data.get("inputs", "thrust"), "inputs", INPUTS)

    grid = c.keys(data.get("grid", {}), _GRID, "grid")
    intervals = c.integer(grid.get("intervals", 100), "grid.intervals", lo=2)
    integrator = c.string(grid.get("integrator", "rk4"), "grid.integrator")
    try:
        from ..integrators import get_tableau
        get_tableau(integrator)
    except (ValueError, KeyError, QuadoptError) as e:
        raise c.fail("grid.integrator", f"a known integrator ({e})") from None
    substeps = c.integer(grid.get("substeps", 1), "grid.substeps")

    tt = c.keys(data.get("time", {"free": True}), _TIME, "time")
    fixed = "fixed_s" in tt or "fixed_from" in tt
    free = c.boolean(tt.get("free", not fixed), "time.free")
    if free == fixed:
        raise c.fail("time", "either free = true or one of fixed_s / fixed_from")
    if "fixed_s" in tt and "fixed_from" in tt:
        raise c.fail("time.fixed_from", "only one of fixed_s and fixed_from")
    positive = (lambda v: v > 0)
    t_guess = c.number(tt.get("guess_s", 2.0), "time.guess_s", positive, "a positive number")
    t_min = c.number(tt.get("min_s", 0.05), "time.min_s", positive, "a positive number")
    t_max = c.number(tt.get("max_s", 60.0), "time.max_s", positive, "a positive number")
    if not t_min < t_max:
        raise c.fail("time.max_s", f"a number greater than time.min_s = {t_min} (inconsistent bounds)")
    if free and not t_min <= t_guess <= t_max:
        raise c.fail("time.guess_s", f"a number in [min_s, max_s] = [{t_min}, {t_max}]")
    t_fixed = c.number(tt["fixed_s"], "time.fixed_s", positive, "a positive number") if "fixed_s" in tt else None
    fixed_from = None
    if "fixed_from" in tt:
        ff = c.keys(tt["fixed_from"], {"problem", "factor"}, "time.fixed_from")
        if "problem" not in ff:
            raise c.fail("time.fixed_from.problem", "the name of another problem (missing)")
        fixed_from = (c.string(ff["problem"], "time.fixed_from.problem"),
                      c.number(ff.get("factor", 1.0), "time.fixed_from.factor", positive, "a positive number"))
        if fixed_from[0] == name:
            raise c.fail("time.fixed_from.problem", "another problem than this one")
    if t_fixed is not None:
        t_guess = t_fixed

    obj = c.keys(data.get("objective", {"time": 1.0}), set(OBJECTIVE_TERMS), "objective")
    weights = tuple((k, c.number(v, f"objective.{k}", lambda w: w >= 0, "a weight >= 0"))
                    for k, v in obj.items())
    if not any(w > 0 for _, w in weights):
        raise c.fail("objective", f"at least one positive weight among {', '.join(OBJECTIVE_TERMS)}")
    if not free and dict(weights).get("time", 0) > 0 and all(w == 0 for k, w in weights if k != "time"):
        raise c.fail("objective.time", "a free final time (time is fixed, so minimum time is meaningless)")

    initial = _boundary(c, data.get("initial"), "initial")
    final = _boundary(c, data.get("final"), "final")
    if "initial" not in data:
        raise c.fail("initial", "a table of initial conditions (missing)")

    bounds, speed = [], None
    for k, v in c.keys(data.get("bounds", {}), _known_bound_names(model), "bounds").items():
        if k == "speed_m_s":
            speed = c.number(v, "bounds.speed_m_s", positive, "a positive number")
            continue
        lo, hi = c.vector(v, f"bounds.{k}", 2)
        if not lo <= hi:
            raise c.fail(f"bounds.{k}", f"[lower, upper] with lower <= upper (got [{lo}, {hi}]: inconsistent bounds)")
        state = k[:-4] if k.endswith("_deg") else k
        if any(n == state for n, _, _ in bounds):
            raise c.fail(f"bounds.{k}", f"one bound per state (bounds.{state} and bounds.{state}_deg both given)")
        if k.endswith("_deg"):
            lo, hi = math.radians(lo), math.radians(hi)
        bounds.append((state, lo, hi))

    rot = c.keys(data.get("rotation", {}), _ROTATION, "rotation")
    rotation = tuple((k[0], math.radians(c.number(v, f"rotation.{k}"))) for k, v in rot.items())
    if rotation and model != "quaternion":
        raise c.fail("rotation", 'model = "quaternion" (large rotations need the quaternion model)')
    guess = c.keys(data.get("guess", {}), _GUESS, "guess")
    roll_turns = c.number(guess.get("roll_turns", 0.0), "guess.roll_turns")
    pitch_turns = c.number(guess.get("pitch_turns", 0.0), "guess.pitch_turns")

    waypoints = []
    wps = data.get("waypoints", [])
    if not isinstance(wps, list):
        raise c.fail("waypoints", "an array of tables [[waypoints]]")
    for i, w in enumerate(wps):
        key = f"waypoints[{i}]"
        c.keys(w, _WAYPOINT, key)
        if "position_m" not in w:
            raise c.fail(f"{key}.position_m", "a list of 3 numbers (missing)")
        waypoints.append(Waypoint(c.vector(w["position_m"], f"{key}.position_m", 3),
                                  c.number(w.get("tolerance_m", 0.1), f"{key}.tolerance_m", positive,
                                           "a positive number")))
    obstacles = []
    obs = data.get("obstacles", [])
    if not isinstance(obs, list):
        raise c.fail("obstacles", "an array of tables [[obstacles]]")
    for i, o in enumerate(obs):
        key = f"obstacles[{i}]"
        c.keys(o, _OBSTACLE, key)
        kind = c.string(o.get("kind"), f"{key}.kind", OBSTACLE_KINDS)
        n = 3 if kind == "sphere" else 2
        if "center_m" not in o:
            raise c.fail(f"{key}.center_m", f"a list of {n} numbers (missing)")
        obstacles.append(Obstacle(kind, c.vector(o["center_m"], f"{key}.center_m", n),
                                  c.number(o.get("radius_m"), f"{key}.radius_m", positive, "a positive number"),
                                  c.number(o.get("margin_m", 0.0), f"{key}.margin_m", lambda v: v >= 0,
                                           "a number >= 0")))

    spec = ProblemSpec(
        name=name, description=description, path=path, vehicle=vehicle, model=model, inputs=inputs,
        intervals=intervals, integrator=integrator, substeps=substeps, free_time=free,
        time_guess_s=t_guess, time_min_s=t_min, time_max_s=t_max, time_fixed_s=t_fixed,
        time_fixed_from=fixed_from, objective=weights, initial=initial, final=final,
        bounds=tuple(bounds), speed_max_m_s=speed, rotation_rad=rotation, guess_roll_turns=roll_turns,
        guess_pitch_turns=pitch_turns, waypoints=tuple(waypoints), obstacles=tuple(obstacles),
        thrust_reserve=c.number(data.get("thrust_reserve", 0.0), "thrust_reserve", lambda v: 0 <= v < 0.5,
                                "a number in [0, 0.5): the share of the thrust range kept for the tracker"))
    _check_states(c, spec)
    return spec


def _known_bound_names(model: str) -> set:
    from ..dynamics import ATTITUDE_STATES, POSITION, RATES, VELOCITY
    names = set(POSITION + VELOCITY + ATTITUDE_STATES[model] + RATES)
    if model != "quaternion":
        names |= {n + "_deg" for n in ATTITUDE_STATES[model] + RATES}
    else:
        names |= {n + "_deg" for n in RATES}
    return names | {"speed_m_s"}


def _check_states(c: _Checker, spec: ProblemSpec) -> None:
    """State names in boundary conditions must exist in the chosen model; initial must be complete
    enough and consistent with the bounds."""
    from ..dynamics import ATTITUDE_STATES, POSITION, RATES, VELOCITY
    names = POSITION + VELOCITY + ATTITUDE_STATES[spec.model] + RATES
    for which, b in (("initial", spec.initial), ("final", spec.final)):
        for n, _ in b.states:
            if n not in names:
                raise c.fail(f"{which}.states.{n}", f"a state of the {spec.model} model: {', '.join(names)}")
        if spec.model != "quaternion" and b.quaternion is not None:
            raise c.fail(f"{which}.quaternion", 'model = "quaternion" (or give roll/pitch/yaw_deg)')
    bounds = {n: (lo, hi) for n, lo, hi in spec.bounds}
    for which, b in (("initial", spec.initial), ("final", spec.final)):
        values = dict(b.states)
        if b.position_m:
            values.update({n: v for n, v in zip(POSITION, b.position_m) if v is not None})
        if b.euler_rad and spec.model == "euler123":
            values.update({n: v for n, v in zip(ATTITUDE_STATES["euler123"], b.euler_rad) if v is not None})
        for n, v in values.items():
            if n in bounds and not bounds[n][0] <= v <= bounds[n][1]:
                raise c.fail(f"{which}", f"conditions inside [bounds]: {n} = {v:.6g} is outside "
                             f"[{bounds[n][0]:.6g}, {bounds[n][1]:.6g}] (inconsistent bounds)")


def _resolve_vehicle(c: _Checker, name: str, problem_path: str) -> str:
    from ..errors import VehicleError
    from ..vehicle import resolve_vehicle_path
    candidate = Path(name)
    if not candidate.is_absolute() and (candidate.suffix == ".toml" or os.sep in name) and problem_path != "<dict>":
        rel = Path(problem_path).parent / candidate
        if rel.is_file():
            return str(rel)
    try:
        return str(resolve_vehicle_path(name))
    except VehicleError as e:
        raise c.fail("vehicle", f"an existing vehicle ({e})") from None
