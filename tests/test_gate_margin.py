"""`gate_margin_m`: waypoints planned that far inside their tolerance (room for a tracker), the
acceptance judged at the tolerance itself."""
import re

import numpy as np
import pytest

from quadopt.errors import ProblemError
from quadopt.ocp.constraints import PASS_MARGIN_M
from quadopt.ocp.solve import build_problem
from quadopt.ocp.spec import load_problem, parse_problem

TOL = 0.5


def _hop_via(margin=None, tol=TOL):
    """The hop forced 3 m east through one waypoint: a min-time flight touches its planned ball."""
    hop = load_problem("hop")
    raw = {"schema_version": 2, "name": "hop-via", "description": "the hop through a waypoint off the line",
           "vehicle": "fpv250", "attitude": "euler123", "inputs": "thrust",
           "grid": {"intervals": 100, "integrator": "rk4", "substeps": 1},
           "time": {"free": True, "guess_s": 2.0, "min_s": 0.1, "max_s": 20.0}, "objective": {"time": 1.0},
           "initial": {"hover": True, "position_m": list(hop.initial.position_m), "yaw_deg": 0.0},
           "final": {"hover": True, "position_m": list(hop.final.position_m)},
           "bounds": {"phi": [-1.3, 1.3], "theta": [-1.3, 1.3]},
           "waypoints": [{"position_m": [5.0, 3.0, 0.0], "tolerance_m": tol}]}
    if margin is not None:
        raw["gate_margin_m"] = margin
    return parse_problem(raw, "p.toml")


def test_the_margin_moves_the_planned_pass_inside_the_tolerance_and_acceptance_keeps_the_tolerance():
    plain = build_problem(_hop_via(), compiled=False).solve()
    inside = build_problem(_hop_via(0.2), compiled=False).solve()
    for sol, margin in ((plain, 0.0), (inside, 0.2)):
        assert sol.success, sol.return_status
        node = sol.X[int(np.cumsum(sol.segment_nodes)[0]), :3]
        # the waypoint lies off the straight hop: the planned ball's constraint is active at its edge
        assert np.linalg.norm(node - [5.0, 3.0, 0.0]) == pytest.approx(TOL - PASS_MARGIN_M - margin, abs=1e-4)
        (p,) = sol.passes
        assert p["passed"] and p["tolerance_m"] == TOL  # judged at the true tolerance
    assert inside.final_time_s > plain.final_time_s  # a smaller ball is a longer detour


def test_bad_margins_name_the_file_and_key():
    assert load_problem("circuit").gate_margin_m == 0.0  # default
    with pytest.raises(ProblemError, match=re.escape("p.toml: key 'gate_margin_m'")):
        _hop_via(-0.1)
    with pytest.raises(ProblemError, match=re.escape("p.toml: key 'gate_margin_m'")):
        _hop_via("5 cm")
    # a margin that leaves no ball to plan in
    with pytest.raises(ProblemError, match=r"p\.toml: key 'waypoints\.tolerance_m': expected > 0\.5 m"):
        build_problem(_hop_via(0.48), compiled=False)
