"""Coupled stand-up speed against a MuJoCo-only run of the same model and motion, measured in one process.

* coupled: scenarios/standup.toml as `exo-mj run` does it (full hydraulics, mobility coupling), recording on;
* MuJoCo only: the same model with the 10 tendon motors turned into MuJoCo's built-in position actuators
  (kp, kv on the cylinder lengths), tracking the same reference at the same body timestep.
Prints the real-time factors and their ratio; --json prints one JSON object. --profile adds where the time goes.
Usage: .venv/bin/python benchmarks/bench_coupled.py [--json] [--profile]
"""

import argparse
import cProfile
import json
import os
import pstats
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from exo_mj import body, motion, runner  # noqa: E402
from exo_mj import scenario as scn  # noqa: E402


def coupled(sc):
    rec, hs, info, err = runner.simulate_body(sc)
    assert err is None, err
    return sc[""]["duration"] / info["loop_wall_time_s"], info


def mujoco_only(sc):
    spec = body.load_spec(scn.resolve_path(sc["body"]["model"]), payload_kg=sc["body"]["payload"],
                          heel_support_m=sc["body"]["heel_support"])
    for act in spec.actuators:
        act.set_to_position(kp=2.0e5, kv=2.0e3)  # stiff position servo on the cylinder length (N/m, N s/m)
    model = spec.compile()
    dt = sc["sim"]["body_timestep"]
    model.opt.timestep = dt
    data = mujoco.MjData(model)
    T = sc[""]["duration"]
    ref = motion.standup(model, dt, T + dt, period=sc["motion"]["period"], arm_raise=sc["motion"]["arm_raise"],
                         elbow_flex=sc["motion"]["elbow_flex"])
    data.qpos[:] = ref.qpos[0]
    mujoco.mj_forward(model, data)
    n = int(round(T / dt))
    t0 = time.perf_counter()
    for k in range(n):
        data.ctrl[:] = ref.lengths[k + 1]
        mujoco.mj_step(model, data)
    return T / (time.perf_counter() - t0)


def profile(sc):
    pr = cProfile.Profile()
    pr.enable()
    runner.simulate_body(sc)
    pr.disable()
    st = pstats.Stats(pr)
    groups = {"hydraulics (compiled sub-steps)": ("advance_rk4",), "MuJoCo (forward, FD mobility, integrate)":
              ("mj_forward", "mj_forwardSkip", "mj_implicit", "mj_check", "mju_sparse2dense"),
              "recording": ("_record_hydraulics", "__call__"), "start-up (equilibrium, stability check)":
              ("eigvals", "solve_equilibrium", "jacobian")}
    total = st.total_tt
    out = {}
    for name, keys in groups.items():
        out[name] = sum(v[2] for (f, _, func), v in st.stats.items() if any(k in func for k in keys)) / total
    out["glue and other (Python)"] = 1.0 - sum(out.values())
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--profile", action="store_true")
    args = ap.parse_args()
    sc = scn.load("scenarios/standup.toml")
    sc["_source"] = "scenarios/standup.toml"
    coupled(sc)  # warm-up: numba cache, MuJoCo
    rtf, info = coupled(sc)
    rtf_mj = mujoco_only(sc)
    out = {"realtime_factor": rtf, "mujoco_only_realtime_factor": rtf_mj, "ratio_to_mujoco_only": rtf / rtf_mj,
           "body_timestep_s": sc["sim"]["body_timestep"], "hydraulic_substep_s": sc["sim"]["hydraulic_substep"],
           "setup_wall_time_s": info["setup_wall_time_s"]}
    if args.profile:
        out["time_fractions"] = profile(sc)
    print(json.dumps(out, indent=1) if args.json else "\n".join(f"{k}: {v}" for k, v in out.items()))


if __name__ == "__main__":
    main()
