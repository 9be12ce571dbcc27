"""Coupled stand-up speed against a MuJoCo-only run of the same model and motion, measured in one process.

* coupled: scenarios/standup.toml as `exo-mj run` does it (full hydraulics, mobility coupling), recording on;
* MuJoCo only: the same model with the 10 tendon motors turned into MuJoCo's built-in position actuators
  (kp, kv on the cylinder lengths), tracking the same reference at the same body timestep.
Prints the median real-time factors of --repeats alternating pairs and their ratio (and every pair), for the
stand-up and (under "walk") two strides of the walk; --json prints one JSON object. --profile adds where one body step's time goes, each part timed alone at the same state.
Usage: .venv/bin/python benchmarks/bench_coupled.py [--json] [--profile] [--repeats N] [--no-walk]
"""

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from exo_mj import body, motion  # noqa: E402
from exo_mj.modes.body_runs import build_body_simulation, simulate_body  # noqa: E402
from exo_mj import scenario as scn  # noqa: E402


def coupled(sc):
    rec, hs, info, err = simulate_body(sc)
    assert err is None, err
    return sc.duration / info["loop_wall_time_s"], info


def mujoco_only(sc):
    spec = body.load_spec(scn.resolve_path(sc.body.model), payload_kg=sc.body.payload,
                          heel_support_m=sc.body.heel_support)
    for act in spec.actuators:
        act.set_to_position(kp=2.0e5, kv=2.0e3)  # stiff position servo on the cylinder length (N/m, N s/m)
    model = body.compile_fused(spec)  # the same fused model as the coupled run
    dt = sc.sim.body_timestep
    model.opt.timestep = dt
    data = mujoco.MjData(model)
    T = sc.duration
    ref = motion.GAITS[sc.mode](model, sc.motion, dt, T + dt)  # the reference `exo-mj run` uses
    data.qpos[:] = ref.qpos[0]
    mujoco.mj_forward(model, data)
    n = int(round(T / dt))
    t0 = time.perf_counter()
    for k in range(n):
        data.ctrl[:] = ref.lengths[k + 1]
        mujoco.mj_step(model, data)
    return T / (time.perf_counter() - t0)


def breakdown(sc, n=2000):
    """Where one body step's time goes: each part timed alone, n times, at the same state 0.5 s into the stand-up
    (state restored between parts); 'glue' is the whole step minus the parts. Microseconds per body step."""
    model, _, sim = build_body_simulation(sc)  # exactly as `exo-mj run` builds it
    s = sc.sim
    dt = s.body_timestep
    sim.prepare()
    sim.settle(s.settle_time)
    for _ in range(1000):
        sim.step()
    d, hs = sim.data, sim.hs
    saved = (d.qpos.copy(), d.qvel.copy(), d.ctrl.copy(), hs.y.copy(), hs.t)

    def restore():
        d.qpos[:], d.qvel[:], d.ctrl[:], hs.y[:] = saved[:4]
        hs.t = saved[4]
        mujoco.mj_forward(model, d)

    def per_call(fn, calls=n):
        restore()
        fn()
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        return (time.perf_counter() - t0) / calls * 1e6

    out = {"MuJoCo mj_forward": per_call(lambda: mujoco.mj_forward(model, d)),
           "MuJoCo mj_forwardSkip (new force) + mj_implicit": per_call(
               lambda: (mujoco.mj_forwardSkip(model, d, mujoco.mjtStage.mjSTAGE_VEL, 0), mujoco.mj_implicit(model, d))),
           "mobility refresh (per step, 1 in mobility_interval)": per_call(sim._refresh_mobility) / s.mobility_interval,
           "hydraulics (compiled sub-steps, Jacobian refreshes included)": per_call(
               lambda: hs.step(dt, s.hydraulic_substep, s.integrator))}
    restore()
    t0 = time.perf_counter()
    for _ in range(n):
        sim.step()
    total = (time.perf_counter() - t0) / n * 1e6
    out["glue (balance, rod sync, force write, checks, Python)"] = total - sum(out.values())
    out["whole body step"] = total
    return out


def measure(sc, repeats):
    """Median real-time factors of ``repeats`` alternating coupled / MuJoCo-only pairs of the scenario ``sc``, after
    one warm-up run (numba cache, MuJoCo), and every pair."""
    coupled(sc)
    pairs = []
    for _ in range(repeats):  # alternate, so the VM's load drifts hit both alike
        rtf, info = coupled(sc)
        pairs.append((rtf, mujoco_only(sc)))
    rtf = statistics.median(p[0] for p in pairs)
    rtf_mj = statistics.median(p[1] for p in pairs)
    return {"realtime_factor": rtf, "mujoco_only_realtime_factor": rtf_mj, "ratio_to_mujoco_only": rtf / rtf_mj,
            "realtime_factor_all_runs": [p[0] for p in pairs], "mujoco_only_all_runs": [p[1] for p in pairs],
            "ratio_per_pair": [p[0] / p[1] for p in pairs], "duration_s": sc.duration,
            "body_timestep_s": sc.sim.body_timestep, "hydraulic_substep_s": sc.sim.hydraulic_substep,
            "hydraulic_integrator": sc.sim.integrator, "setup_wall_time_s": info["setup_wall_time_s"],
            "compile_wall_time_s": info["compile_wall_time_s"]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--profile", action="store_true", help="add the per-part breakdown of one body step")
    ap.add_argument("--repeats", type=int, default=5, help="coupled / MuJoCo-only pairs, alternating (median)")
    ap.add_argument("--no-walk", action="store_true", help="the stand-up only")
    args = ap.parse_args()
    sc = scn.load("scenarios/standup.toml")
    out = measure(sc, args.repeats)
    if not args.no_walk:
        out["walk"] = measure(scn.load("scenarios/walk.toml", ["duration=3.6"]), args.repeats)  # two strides
    if args.profile:
        out["breakdown_us_per_body_step"] = breakdown(sc)
    print(json.dumps(out, indent=1) if args.json else "\n".join(f"{k}: {v}" for k, v in out.items()))


if __name__ == "__main__":
    main()
