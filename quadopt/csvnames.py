"""CSV column names that carry their unit (`x_m`, `u_m_s`, `phi_rad`, `thrust1_N`, `pwm1_us`, ...), so a
table read by another tool says what its numbers are. The names are the model's state and input
names (`quadopt.dynamics`) with a unit suffix; dimensionless quaternion components keep their name."""

from __future__ import annotations

import re

from . import dynamics

_STATE_UNITS = {**{n: "m" for n in dynamics.POSITION}, **{n: "m_s" for n in dynamics.VELOCITY},
                **{n: "rad_s" for n in dynamics.RATES},
                **{n: "rad" for kind in ("euler123", "euler121") for n in dynamics.ATTITUDE_STATES[kind]},
                **{n: "" for n in dynamics.ATTITUDE_STATES["quaternion"]}}
_UNIT_SUFFIX = {"N": "N", "N*m": "N_m", "(rad/s)^2": "rad2_s2", "us": "us"}


def _input_unit(name: str) -> str:
    for names, unit in dynamics.INPUT_KINDS.values():
        if isinstance(names, tuple):
            if name in names:
                return unit[names.index(name)]
        elif re.fullmatch(names.replace("{i}", r"\d+"), name):
            return unit
    raise KeyError(name)


def column(name: str) -> str:
    """`name` (a state or input name, or `t`) with its unit appended: x -> x_m, thrust1 -> thrust1_N."""
    if name == "t":
        return "t_s"
    unit = _STATE_UNITS[name] if name in _STATE_UNITS else _UNIT_SUFFIX[_input_unit(name)]
    return f"{name}_{unit}" if unit else name


def header(names) -> list[str]:
    """`column` of every name: the CSV header with SI unit suffixes (t_s, x_m, u_m_s, p_rad_s, thrust1_N)."""
    return [column(n) for n in names]
