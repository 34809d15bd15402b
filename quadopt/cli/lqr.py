"""`quadopt lqr --model NAME|FILE [--rate HZ] [--json]`: the hover LQR of a vehicle."""

from __future__ import annotations

import argparse

import json

import numpy as np


def register(sub) -> None:
    """Add `quadopt lqr` to the subcommands `sub`."""
    p = sub.add_parser("lqr", help="hover LQR of a vehicle (Bryson weights from its [control] table)",
                       description="Hover LQR on wrench inputs [T, l, m, n] with the 12 error states "
                                   "x y z u v w att_x att_y att_z p q r; u = u_hover - K delta.",
                       epilog="examples:\n"
                              "  quadopt lqr                              fpv250 at 250 Hz, Bryson weights\n"
                              "  quadopt lqr --model fpv250 --attitude quaternion --rate 500 --json\n"
                              "  quadopt lqr --continuous                 continuous-time design (CARE)",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--model", default="fpv250", help="vehicle name or file (default fpv250)")
    p.add_argument("--attitude", default="euler123", choices=["euler123", "quaternion"],
                   help="attitude model (default euler123)")
    p.add_argument("--rate", type=float, default=250.0, help="control rate in Hz (discrete LQR, exact ZOH; "
                   "default 250); 0 or below is refused")
    p.add_argument("--continuous", action="store_true", help="continuous-time LQR (CARE) instead")
    p.add_argument("--Q", default=None, help="diagonal of Q, 12 comma-separated numbers (default: Bryson)")
    p.add_argument("--R", default=None, help="diagonal of R, 4 comma-separated numbers (default: Bryson)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(handler=_run)


def _diag(text, n, name):
    from ..errors import QuadoptError
    if text is None:
        return None
    try:
        v = [float(s) for s in text.split(",")]
    except ValueError:
        raise QuadoptError(f"--{name}: expected {n} comma-separated numbers, got {text!r}") from None
    if len(v) != n:
        raise QuadoptError(f"--{name}: expected {n} comma-separated numbers, got {len(v)}")
    return np.diag(v)


def _run(args) -> int:
    from ..lqr import ERROR_NAMES, hover_lqr
    from ..vehicle import load_vehicle

    vehicle = load_vehicle(args.model)
    Q, R = _diag(args.Q, 12, "Q"), _diag(args.R, 4, "R")
    res, model, _, _ = hover_lqr(vehicle, None if args.continuous else args.rate, Q, R, args.attitude)
    ev = res.closed_loop_eigenvalues
    out = {"model": vehicle.name, "attitude": args.attitude, "rate_hz": res.rate_hz,
           "error_states": list(ERROR_NAMES), "inputs": list(model.input_names), "K": res.K.tolist(),
           "closed_loop_eigenvalues": [[float(e.real), float(e.imag)] for e in ev],
           "Q": res.Q.tolist(), "R": res.R.tolist(), "riccati_residual": res.riccati_residual}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    kind = "continuous (CARE)" if res.rate_hz is None else f"discrete at {res.rate_hz:g} Hz (DARE, exact ZOH)"
    print(f"{vehicle.name}: hover LQR, {kind}; u = u_hover - K delta, u = [T, l, m, n] (N, N*m)")
    print("K (rows T l m n; columns " + " ".join(ERROR_NAMES) + "):")
    K = np.where(np.abs(res.K) < 1e-9 * np.abs(res.K).max(), 0.0, res.K)  # round-off shown as 0
    for name, row in zip(model.input_names, K):
        print(f"  {name:2s} " + " ".join(f"{v:9.4g}" for v in row))
    print("Q diagonal: " + " ".join(f"{v:.4g}" for v in np.diag(res.Q)))
    print("R diagonal: " + " ".join(f"{v:.4g}" for v in np.diag(res.R)))
    size = "|lambda| max" if res.discrete else "max Re(lambda)"
    worst = np.abs(ev).max() if res.discrete else ev.real.max()
    print(f"closed-loop eigenvalues: {len(ev)}, {size} = {worst:.6f}; Riccati residual {res.riccati_residual:.2e} "
          "(relative to |P|)")
    return 0
