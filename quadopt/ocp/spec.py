"""Optimal-control problems as data: `problems/*.toml` -> `ProblemSpec` (a frozen, picklable dataclass).

The file format (units in key names, SI unless the key ends in `_deg`)::

    schema_version = 2          # version 1 called `attitude` `model`: it loads, with a notice
    name = "hop"                # free text without '/' or '\\' (identifiers: quadopt.naming)
    description = "10 m hover to hover, minimum time"
    vehicle = "fpv250"          # a name in models/ or a path (relative to the problem file)
    attitude = "euler123"       # "euler123" | "euler121" | "quaternion"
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

    thrust_reserve = 0.15       # optional (top level), in [0, 0.5): share of the rotor thrust range kept
                                # free for a tracking controller at each end, and of each body-rate bound
    gate_margin_m = 0.05        # optional (top level), m >= 0: waypoints are planned within tolerance_m -
                                # gate_margin_m (room for a tracker), accepted at tolerance_m

Every key, its type, unit, bounds and default is declared once below (`quadopt.schema.Field`).
A mistake raises `ProblemError` naming the file, the key and what was expected.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import datafiles, naming
from ..attitude import attitude_kind
from ..errors import ProblemError, QuadoptError
from ..schema import Checker, Field, defaults

SCHEMA_VERSION = 2  # version 1 (the attitude model under the key `model`) still loads, with a notice
MODELS = ("euler123", "euler121", "quaternion")
INPUTS = ("thrust", "omega_sq", "pwm", "wrench")
OBJECTIVE_TERMS = ("time", "energy", "effort")
_POS = {"lo": 0, "lo_open": True}  # a positive number

# The keys of each table, with their defaults (the ProblemSpec defaults below are read from here).
_TOP = (
    Field("schema_version", "integer", what=f"1 or {SCHEMA_VERSION}"),
    Field("name", "string"), Field("description", "string"),
    Field("vehicle", "string", what="a vehicle name (see `quadopt models`) or file path"),
    Field("attitude", "string", default="euler123", choices=MODELS),
    Field("inputs", "string", default="thrust", choices=INPUTS),
    Field("grid", "table", default={}), Field("time", "table", default={"free": True}),
    Field("objective", "table", default={"time": 1.0}),
    Field("initial", "table", what="a table of initial conditions"), Field("final", "table", default={}),
    Field("bounds", "table", default={}), Field("rotation", "table", default={}), Field("guess", "table", default={}),
    Field("waypoints", "array", default=[], what="an array of tables [[waypoints]]"),
    Field("obstacles", "array", default=[], what="an array of tables [[obstacles]]"),
    Field("thrust_reserve", "number", default=0.0, lo=0, hi=0.5, hi_open=True,
          what="a number in [0, 0.5): the share of the thrust range kept for the tracker"),
    Field("gate_margin_m", "number", default=0.0, lo=0, unit="m",
          what="a distance >= 0 (m): waypoints are planned this much inside their tolerance"),
)
_GRID = (
    Field("intervals", "integer", default=100, lo=2),
    Field("integrator", "string", default="rk4"),
    Field("substeps", "integer", default=1, lo=1),
)
_TIME = (
    Field("free", "bool", default=None),  # None: true unless fixed_s or fixed_from is given
    Field("guess_s", "number", default=2.0, unit="s", **_POS),
    Field("min_s", "number", default=0.05, unit="s", **_POS),
    Field("max_s", "number", default=60.0, unit="s", **_POS),
    Field("fixed_s", "number", default=None, unit="s", **_POS),
    Field("fixed_from", "table", default=None),
)
_FIXED_FROM = (
    Field("problem", "string", what="the name of another problem"),
    Field("factor", "number", default=1.0, **_POS),
)
_OBJECTIVE = tuple(Field(t, "number", default=None, lo=0, what="a weight >= 0") for t in OBJECTIVE_TERMS)
_BOUNDARY = (
    Field("hover", "bool", default=False),
    Field("position_m", "vector", default=None, length=3, free_ok=True, unit="m, NED"),
    Field("velocity_m_s", "vector", default=None, length=3, free_ok=True, unit="m/s, body frame"),
    Field("roll_deg", "number", default=None, unit="deg"),
    Field("pitch_deg", "number", default=None, unit="deg"),
    Field("yaw_deg", "number", default=None, unit="deg"),
    Field("yaw_free", "bool", default=False),
    Field("quaternion", "vector", default=None, length=4),
    Field("states", "table", default={}, what="a table of state name = value"),
)
_ROTATION = tuple(Field(k, "number", default=None, unit="deg") for k in ("p_deg", "q_deg", "r_deg"))
_GUESS = (Field("roll_turns", "number", default=0.0), Field("pitch_turns", "number", default=0.0))
_WAYPOINT = (
    Field("position_m", "vector", length=3, unit="m, NED"),
    Field("tolerance_m", "number", default=0.1, unit="m", **_POS),
)
_SPEED = Field("speed_m_s", "number", unit="m/s", **_POS)
_RANGE = Field("range", "vector", length=2, what="a list of 2 numbers [lower, upper]")
OBSTACLE_KINDS = ("sphere", "cylinder")  # cylinder: vertical (along z), infinite height
_OBSTACLE = (
    Field("kind", "string", choices=OBSTACLE_KINDS),
    Field("center_m", "vector", what="see _obstacle"),  # its length depends on the kind
    Field("radius_m", "number", unit="m", **_POS),
    Field("margin_m", "number", default=0.0, unit="m", lo=0),
)
_CENTER = {"sphere": Field("center_m", "vector", length=3, what="a list of 3 numbers [x, y, z] of the centre (m)"),
           "cylinder": Field("center_m", "vector", length=2,
                             what="a list of 2 numbers [x, y] of the vertical axis (no z) (m)")}
_D = {**{f"grid.{k}": v for k, v in defaults(_GRID).items()}, **{f"time.{k}": v for k, v in defaults(_TIME).items()},
      **{f"guess.{k}": v for k, v in defaults(_GUESS).items()}, **defaults(_TOP)}


@dataclass(frozen=True)
class Boundary:
    """Conditions at one end of the flight. `None` means free. Position (m, NED), body velocity u, v, w
    (m/s, body FRD), Euler 123 roll, pitch, yaw (rad) or a quaternion (qw, qx, qy, qz), named states."""

    hover: bool = False
    position_m: tuple | None = None  # 3 entries, each float or None (free)
    velocity_m_s: tuple | None = None  # body velocity (u, v, w)
    euler_rad: tuple | None = None  # (roll, pitch, yaw) rad; yaw may be None when yaw_free
    yaw_free: bool = False
    quaternion: tuple | None = None  # explicit attitude (qw, qx, qy, qz)
    states: tuple = ()  # ((name, value), ...) extra state conditions


@dataclass(frozen=True)
class Waypoint:
    """A point to pass: `position_m` (x, y, z in m, NED) within `tolerance_m` (m)."""
    position_m: tuple
    tolerance_m: float


@dataclass(frozen=True)
class Obstacle:
    """A sphere or a vertical cylinder (axis along NED down) to keep out of: `center_m` (m, NED; a
    cylinder uses x, y), `radius_m` and `margin_m` (m)."""
    kind: str  # "sphere" | "cylinder" (vertical)
    center_m: tuple  # sphere: (x, y, z); cylinder: (x, y) of its vertical axis
    radius_m: float
    margin_m: float = 0.0


@dataclass(frozen=True)
class ProblemSpec:
    """A validated optimal-control problem (picklable: plain data only). SI units, named in the keys:
    times in s (`time_guess_s`, ...), `speed_max_m_s` (m/s, body velocity), `rotation_rad` (rad);
    `bounds` in each state's unit; boundary positions and waypoints in m, NED."""

    name: str
    description: str
    path: str
    vehicle: str  # resolved path or name of the vehicle file
    attitude: str = _D["attitude"]  # the attitude model, one of MODELS
    inputs: str = _D["inputs"]
    intervals: int = _D["grid.intervals"]
    integrator: str = _D["grid.integrator"]
    substeps: int = _D["grid.substeps"]
    free_time: bool = True
    time_guess_s: float = _D["time.guess_s"]
    time_min_s: float = _D["time.min_s"]
    time_max_s: float = _D["time.max_s"]
    time_fixed_s: float | None = None
    time_fixed_from: tuple | None = None  # (problem, factor): resolved at solve time
    objective: tuple = (("time", 1.0),)  # ((term, weight), ...)
    initial: Boundary = field(default_factory=Boundary)
    final: Boundary = field(default_factory=Boundary)
    bounds: tuple = ()  # ((state_name, lower, upper), ...)
    speed_max_m_s: float | None = None
    rotation_rad: tuple = ()  # ((rate_name, total_rad), ...)
    guess_roll_turns: float = _D["guess.roll_turns"]
    guess_pitch_turns: float = _D["guess.pitch_turns"]
    waypoints: tuple = ()
    obstacles: tuple = ()
    thrust_reserve: float = _D["thrust_reserve"]  # share of the thrust range (each end) and rate bounds left to a tracker
    gate_margin_m: float = _D["gate_margin_m"]  # m: waypoints planned within tolerance_m - this, judged at tolerance_m

    @property
    def model(self) -> str:
        """The attitude model: the key `model` of schema_version 1, kept for readers of that name."""
        return self.attitude

    def weight(self, term: str) -> float:
        """The weight of objective term `term` ("time", "energy", "effort"), 0 when the objective has
        none; the terms are time (s), energy (J) and effort (s), see `quadopt.ocp.objectives`."""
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


def list_problem_files() -> dict[str, list[Path]]:
    """Problem name -> every file of that name in the problem folders, the one used first."""
    return datafiles.list_all(problems_dirs())


def resolve_problem_path(name_or_path: str | os.PathLike) -> Path:
    """The file of a problem name (searched in `problems_dirs()`) or path; ProblemError listing the
    known names otherwise."""
    return datafiles.resolve(name_or_path, problems_dirs(), "problem", ProblemError)


def load_problem(name_or_path: str | os.PathLike) -> ProblemSpec:
    """Load and validate a problem file (a name in `problems/` or a path): a ProblemSpec in SI units,
    positions in the NED frame."""
    path = resolve_problem_path(name_or_path)
    data = datafiles.read_toml(path, ProblemError)
    return parse_problem(data, str(path))


# ------------------------------------------------------------------------------------------------
# validation
# ------------------------------------------------------------------------------------------------
_NOTIFIED: set = set()  # files whose version-1 notice was printed (once per file and process)


def _version(c: Checker, data: dict) -> dict:
    """`data` in the current schema: a version-1 table has its key `model` renamed to `attitude`;
    files mixing the two keys are refused in either version."""
    if not isinstance(data, dict):
        raise c.fail("", "a table of keys")
    version = data.get("schema_version")
    c.check(version in (1, SCHEMA_VERSION) and not isinstance(version, bool), "schema_version",
            f"1 or {SCHEMA_VERSION} (the current version)", repr(version))
    if "model" in data and "attitude" in data:
        raise c.fail("model", "only one of 'model' (schema_version 1) and 'attitude' (schema_version 2): "
                              "both name the attitude model")
    if version == SCHEMA_VERSION:
        c.check("model" not in data, "model", "'attitude' (schema_version 2 renamed 'model' to 'attitude'; the "
                                              "vehicle is the key 'vehicle')")
        return data
    c.check("attitude" not in data, "attitude", "schema_version = 2 for the key 'attitude' (version-1 files "
                                                "call it 'model')")
    if "model" in data:  # checked here, so that a mistake names the key as the file spells it
        c.convert(data["model"], Field("model", "string", choices=MODELS), "model")
    return {("attitude" if k == "model" else k): v for k, v in data.items()}


def _notify_version_1(path: str) -> None:
    """The one-line deprecation notice, printed once per file and process, after the file loaded
    (a broken file shows only its error)."""
    if path not in _NOTIFIED:
        _NOTIFIED.add(path)
        print(f"warning: {path}: schema_version = 1 is deprecated: set schema_version = 2 and rename the "
              f"key 'model' to 'attitude'", file=sys.stderr)


def _boundary(c: Checker, table, key: str) -> Boundary:
    t = c.table(table, _BOUNDARY, key)
    hover, pos, vel, yaw_free = t["hover"], t["position_m"], t["velocity_m_s"], t["yaw_free"]
    if hover and vel is not None:
        raise c.fail(f"{key}.velocity_m_s", "no velocity with hover = true (hover means at rest)")
    angles = [t["roll_deg"], t["pitch_deg"], t["yaw_deg"]]
    euler = None
    if any(a is not None for a in angles) or hover:
        euler = tuple(math.radians(a) if a is not None else 0.0 for a in angles)
    if yaw_free:
        if t["yaw_deg"] is not None:
            raise c.fail(f"{key}.yaw_deg", "no yaw_deg together with yaw_free = true")
        euler = (euler or (0.0, 0.0, 0.0))[:2] + (None,)
    quat = t["quaternion"]
    if quat is not None:
        n = math.sqrt(sum(q * q for q in quat))
        if abs(n - 1) > 1e-6:
            raise c.fail(f"{key}.quaternion", f"a unit quaternion (norm is {n:.6g})")
        if any(a is not None for a in angles) or yaw_free:
            raise c.fail(f"{key}.quaternion", "either a quaternion or roll/pitch/yaw angles, not both")
    st = tuple((n, c.convert(v, Field(n, "number"), f"{key}.states.{n}")) for n, v in t["states"].items())
    from ..dynamics import RATES, VELOCITY
    moving = [(n, v) for n, v in st if n in VELOCITY + RATES and v != 0.0]  # zero at hover
    if hover and moving:
        n, v = moving[0]
        raise c.fail(f"{key}.states.{n}", f"0 with hover = true (hover means at rest), got {n} = {v}")
    return Boundary(hover=hover, position_m=pos, velocity_m_s=vel, euler_rad=euler, yaw_free=yaw_free,
                    quaternion=quat, states=st)


def _time(c: Checker, table, name: str) -> dict:
    """The [time] table: free (guess_s in [min_s, max_s]) or fixed (fixed_s or fixed_from)."""
    tt = c.table(table, _TIME, "time")
    fixed = tt["fixed_s"] is not None or tt["fixed_from"] is not None
    free = (not fixed) if tt["free"] is None else tt["free"]
    if free == fixed:
        raise c.fail("time", "either free = true or one of fixed_s / fixed_from")
    if tt["fixed_s"] is not None and tt["fixed_from"] is not None:
        raise c.fail("time.fixed_from", "only one of fixed_s and fixed_from")
    t_guess, t_min, t_max = tt["guess_s"], tt["min_s"], tt["max_s"]
    if not t_min < t_max:
        raise c.fail("time.max_s", f"a number greater than time.min_s = {t_min} (inconsistent bounds)")
    if free and not t_min <= t_guess <= t_max:
        raise c.fail("time.guess_s", f"a number in [min_s, max_s] = [{t_min}, {t_max}]", t_guess)
    fixed_from = None
    if tt["fixed_from"] is not None:
        ff = c.table(tt["fixed_from"], _FIXED_FROM, "time.fixed_from")
        fixed_from = (ff["problem"], ff["factor"])
        if fixed_from[0] == name:
            raise c.fail("time.fixed_from.problem", "another problem than this one")
        _check_reference(c, fixed_from[0])
    if tt["fixed_s"] is not None:
        t_guess = tt["fixed_s"]
    return dict(free_time=free, time_guess_s=t_guess, time_min_s=t_min, time_max_s=t_max,
                time_fixed_s=tt["fixed_s"], time_fixed_from=fixed_from)


def _bounds(c: Checker, table, attitude: str) -> tuple[tuple, float | None]:
    """((state, lower, upper), ...) in SI units (`_deg` keys converted) and the speed bound."""
    bounds, speed = [], None
    for k, v in c.keys(table, _known_bound_names(attitude), "bounds").items():
        if k == "speed_m_s":
            speed = c.convert(v, _SPEED, "bounds.speed_m_s")
            continue
        lo, hi = c.convert(v, _RANGE, f"bounds.{k}")
        if not lo <= hi:
            raise c.fail(f"bounds.{k}", f"[lower, upper] with lower <= upper (got [{lo}, {hi}]: inconsistent bounds)")
        state = k[:-4] if k.endswith("_deg") else k
        if any(n == state for n, _, _ in bounds):
            raise c.fail(f"bounds.{k}", f"one bound per state (bounds.{state} and bounds.{state}_deg both given)")
        if k.endswith("_deg"):
            lo, hi = math.radians(lo), math.radians(hi)
        bounds.append((state, lo, hi))
    return tuple(bounds), speed


def _obstacle(c: Checker, o, key: str) -> Obstacle:
    t = c.keys(o, {f.key for f in _OBSTACLE}, key)
    kind = c.value(t, _OBSTACLE[0], key)
    return Obstacle(kind, c.value(t, _CENTER[kind], key), c.value(t, _OBSTACLE[2], key),
                    c.value(t, _OBSTACLE[3], key))


def parse_problem(data: dict, path: str = "<dict>") -> ProblemSpec:
    """Validate a parsed problem table (format in the module docstring; schema_version 1 or 2): keys in
    SI units named by their suffix (`_s`, `_m`, `_m_s`, `_rad`; `_deg` converted to rad), positions NED."""
    c = Checker(path, ProblemError)
    top = c.table(_version(c, data), _TOP)
    name = top["name"]
    c.check(naming.name_error(name) is None, "name", naming.name_error(name), repr(name))
    vehicle = _resolve_vehicle(c, top["vehicle"], path)
    attitude = top["attitude"]

    grid = c.table(top["grid"], _GRID, "grid")
    try:
        from ..integrators import get_tableau
        get_tableau(grid["integrator"])
    except (ValueError, KeyError, QuadoptError) as e:
        raise c.fail("grid.integrator", f"a known integrator ({e})") from None
    time = _time(c, top["time"], name)

    obj = c.table(top["objective"], _OBJECTIVE, "objective")
    weights = tuple((k, w) for k, w in obj.items() if w is not None)
    if not any(w > 0 for _, w in weights):
        raise c.fail("objective", f"at least one positive weight among {', '.join(OBJECTIVE_TERMS)}")
    if (not time["free_time"] and dict(weights).get("time", 0) > 0
            and all(w == 0 for k, w in weights if k != "time")):
        raise c.fail("objective.time", "a free final time (time is fixed, so minimum time is meaningless)")

    initial = _boundary(c, top["initial"], "initial")
    final = _boundary(c, top["final"], "final")
    bounds, speed = _bounds(c, top["bounds"], attitude)

    rot = c.table(top["rotation"], _ROTATION, "rotation")
    rotation = tuple((k[0], math.radians(v)) for k, v in rot.items() if v is not None)
    if rotation and attitude != "quaternion":
        raise c.fail("rotation", 'attitude = "quaternion" (large rotations need the quaternion model)')
    guess = c.table(top["guess"], _GUESS, "guess")

    waypoints = []
    for i, w in enumerate(top["waypoints"]):
        wp = c.table(w, _WAYPOINT, f"waypoints[{i}]")
        waypoints.append(Waypoint(wp["position_m"], wp["tolerance_m"]))
    obstacles = [_obstacle(c, o, f"obstacles[{i}]") for i, o in enumerate(top["obstacles"])]

    spec = ProblemSpec(
        name=name, description=top["description"], path=path, vehicle=vehicle, attitude=attitude,
        inputs=top["inputs"], intervals=grid["intervals"], integrator=grid["integrator"],
        substeps=grid["substeps"], **time, objective=weights, initial=initial, final=final,
        bounds=bounds, speed_max_m_s=speed, rotation_rad=rotation, guess_roll_turns=guess["roll_turns"],
        guess_pitch_turns=guess["pitch_turns"], waypoints=tuple(waypoints), obstacles=tuple(obstacles),
        thrust_reserve=top["thrust_reserve"], gate_margin_m=top["gate_margin_m"])
    _check_states(c, spec)
    if data.get("schema_version") == 1:
        _notify_version_1(path)
    return spec


def _known_bound_names(model: str) -> set:
    from ..dynamics import ATTITUDE_STATES, POSITION, RATES, VELOCITY
    names = set(POSITION + VELOCITY + ATTITUDE_STATES[model] + RATES)
    if model != "quaternion":
        names |= {n + "_deg" for n in ATTITUDE_STATES[model] + RATES}
    else:
        names |= {n + "_deg" for n in RATES}
    return names | {"speed_m_s"}


def _check_states(c: Checker, spec: ProblemSpec) -> None:
    """State names in boundary conditions must exist in the chosen model; initial must be complete
    enough and consistent with the bounds."""
    from ..dynamics import POSITION, RATES, VELOCITY
    kind = attitude_kind(spec.attitude)
    names = POSITION + VELOCITY + kind.state_names + RATES
    for which, b in (("initial", spec.initial), ("final", spec.final)):
        for n, _ in b.states:
            if n not in names:
                raise c.fail(f"{which}.states.{n}", f"a state of the {spec.attitude} model: {', '.join(names)}")
        if not kind.unit_norm and b.quaternion is not None:
            raise c.fail(f"{which}.quaternion", 'attitude = "quaternion" (or give roll/pitch/yaw_deg)')
    bounds = {n: (lo, hi) for n, lo, hi in spec.bounds}
    for which, b in (("initial", spec.initial), ("final", spec.final)):
        values = dict(b.states)
        if b.position_m:
            values.update({n: v for n, v in zip(POSITION, b.position_m) if v is not None})
        att = attitude_states(kind, b.euler_rad) if b.euler_rad and not kind.unit_norm else None
        if att is not None:  # angle states (a quaternion's components are not bounded by name)
            values.update({n: float(v) for n, v in zip(kind.state_names, att) if math.isfinite(v)})
        for n, v in values.items():
            if n in bounds and not bounds[n][0] <= v <= bounds[n][1]:
                raise c.fail(f"{which}", f"conditions inside [bounds]: {n} = {v:.6g} is outside "
                             f"[{bounds[n][0]:.6g}, {bounds[n][1]:.6g}] (inconsistent bounds)")


def attitude_states(kind, euler_rad):
    """A boundary attitude (roll, pitch, yaw) rad, None = free, in the states of attitude kind `kind`
    (`quadopt.attitude`), as an array with NaN where free; None when a free angle leaves no state
    free on its own (the quaternion, or euler121, whose angles all depend on the yaw)."""
    e = np.array([np.nan if v is None else v for v in euler_rad], float)
    a = np.asarray(kind.from_euler123(e), float).ravel()
    if np.isnan(e).any() and not np.array_equal(np.isnan(a), np.isnan(e)):
        return None
    return a


def _check_reference(c: Checker, other: str) -> None:
    """The problem named by time.fixed_from must exist (it is solved only when this one is built)."""
    try:
        resolve_problem_path(other)
    except ProblemError as e:
        raise c.fail("time.fixed_from.problem", f"the name of an existing problem ({e})") from None


def _resolve_vehicle(c: Checker, name: str, problem_path: str) -> str:
    """The vehicle file a problem names (a relative path is read next to the problem file), loaded
    once here so that a broken vehicle is reported against this file's `vehicle` key."""
    from ..errors import VehicleError
    from ..vehicle import load_vehicle, resolve_vehicle_path
    candidate = Path(name)
    if not candidate.is_absolute() and (candidate.suffix == ".toml" or os.sep in name) and problem_path != "<dict>":
        rel = Path(problem_path).parent / candidate
        if datafiles.is_file(rel):
            name = str(rel)
    try:
        path = str(resolve_vehicle_path(name))
        load_vehicle(path)
    except VehicleError as e:
        raise c.fail("vehicle", f"an existing vehicle that loads ({e})") from None
    return path
