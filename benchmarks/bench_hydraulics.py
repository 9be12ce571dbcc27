"""Hydraulics-only speed: 10 servo valves + 10 cylinders + pump, prescribed loads (the paper's stand-up).

Prints the real-time factor (simulated s per wall s) of the production integrator (ROS34PW2 with the block Jacobian
at 250 us) and of RK4 at its converged 31.25 us for both fidelity levels, the cost of one right-hand-side evaluation
and of one Jacobian refresh, and RK-Merson for reference. Ratios are measured in the same run.
Usage: .venv/bin/python benchmarks/bench_hydraulics.py [--json]
"""

import argparse
import json
import math
import time

import numpy as np

from exo_mj.hydraulics import model as M
from exo_mj.hydraulics.equilibrium import solve_equilibrium
from exo_mj.hydraulics.network import HydraulicSystem

TABLE3 = np.array([4038, 2960, 2960, 4038, 2960, 2960, 4230, 2342, 4230, 2342.0])


def system(fidelity):
    hs = HydraulicSystem(fidelity=fidelity)
    hs.set_prescribed_masses([40.0] * 10)
    strokes = np.array([c.stroke for c in hs.cylinders])
    z0 = 0.2 * strokes
    hs.set_closed_loop(bias_current=solve_equilibrium(hs, z0, TABLE3))
    hs.set_reference(z0 + 0.3 * strokes, amp=0.3 * strokes, omega=2 * math.pi / 3, phase=-math.pi / 2, t0=0.0)
    hs.set_load(TABLE3)
    return hs


def rtf(step, seconds=1.0, dt=1e-3, repeats=3):
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(int(seconds / dt)):
            step(dt)
        best = max(best, seconds / (time.perf_counter() - t0))
    return best


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--substep", type=float, default=2.5e-4, help="ROS34PW2 sub-step, s (scenario default)")
    ap.add_argument("--rk4-substep", type=float, default=3.125e-5, help="RK4 sub-step, s")
    args = ap.parse_args()
    out = {"rosw_substep_s": args.substep, "rk4_substep_s": args.rk4_substep}
    for fid in ("full", "reduced"):
        hs = system(fid)
        hs.step_rosw(1e-3, args.substep)  # compile / load cache
        hs.step_rk4(1e-3, args.rk4_substep)
        out[f"{fid}_rosw_realtime_factor"] = rtf(lambda dt: hs.step_rosw(dt, args.substep))
        out[f"{fid}_rk4_realtime_factor"] = rtf(lambda dt: hs.step_rk4(dt, args.rk4_substep))
        out[f"{fid}_states"] = hs.n_active_states
    hs = system("full")
    y, d, O, OG = hs.y.copy(), np.zeros(hs.nstate), np.zeros((10, M.NO)), np.zeros(M.NOG)
    n = 20000
    t0 = time.perf_counter()
    for _ in range(n):
        M.rhs(0.0, y, hs.G, hs.S, hs.D, hs.U, hs.A, d, O, OG)
    out["rhs_call_from_python_us"] = (time.perf_counter() - t0) / n * 1e6
    steps = out["full_rk4_realtime_factor"]
    out["rhs_inside_compiled_loop_us"] = 1e6 / (steps * 4 / args.rk4_substep)
    n = 2000
    t0 = time.perf_counter()
    for _ in range(n):
        hs.refresh_jacobian(args.substep)
    out["jacobian_refresh_us"] = (time.perf_counter() - t0) / n * 1e6
    hs = system("full")
    hs.step_merson(1e-3)
    out["full_merson_realtime_factor"] = rtf(lambda dt: hs.step_merson(dt), seconds=0.5, repeats=1)
    out["merson_steps_per_ms"] = float(hs.merson_stats[0]) / (hs.t * 1e3)
    out["ratio_rosw_to_rk4"] = out["full_rosw_realtime_factor"] / out["full_rk4_realtime_factor"]
    out["ratio_reduced_to_full_rosw"] = out["reduced_rosw_realtime_factor"] / out["full_rosw_realtime_factor"]
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        for k, v in out.items():
            print(f"{k:32s} {v:.4g}" if isinstance(v, float) else f"{k:32s} {v}")


if __name__ == "__main__":
    main()
