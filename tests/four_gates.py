"""The four-gate quaternion flight the waypoint tests share: short enough for the casadi VM, with
gates at varied heights (NED: z down, so z = -2 m is 2 m up). A problem-file table, schema 2."""

FOUR_GATES = {
    "schema_version": 2, "name": "gates", "description": "four gates at varied heights",
    "vehicle": "fpv250", "attitude": "quaternion", "inputs": "thrust",
    "grid": {"intervals": 48, "integrator": "rk4", "substeps": 2},
    "time": {"free": True, "guess_s": 3.0, "min_s": 0.2, "max_s": 30.0},
    "objective": {"time": 1.0},
    "initial": {"hover": True, "position_m": [0.0, 0.0, -1.0], "yaw_deg": 0.0},
    "bounds": {"p_deg": [-600.0, 600.0], "q_deg": [-600.0, 600.0], "r_deg": [-200.0, 200.0]},
    "waypoints": [{"position_m": [4.0, 1.0, -2.0], "tolerance_m": 0.3},
                  {"position_m": [6.0, 4.0, -1.0], "tolerance_m": 0.3},
                  {"position_m": [2.0, 6.0, -2.5], "tolerance_m": 0.3},
                  {"position_m": [-1.0, 3.0, -1.5], "tolerance_m": 0.3}],
}
