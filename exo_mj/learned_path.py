"""The walk's learned pelvis command: a feedforward on the joint references, learned by iterative learning control
from the world spring's pull, so that the body follows its planned path on MuJoCo's floor (issue 14;
docs/balance.md, "The learned pelvis command").

The walk's plan (exo_mj.balance) is dynamically consistent on a rigid floor, and its pelvis path is moved onto the
compliant one (exo_mj.floor_compliance); the closed-loop body still departs from it by millimetres once per step
(the leading foot's bounce, the trailing toe's push-off, the stance foot's roll on the soft floor). With the former
wearer's world spring switched on (``LEARNING_SPRING``, issue 14's comparison settings) that departure is the
spring's force, and it repeats from run to run, the simulation being deterministic. P-type iterative learning control
(Arimoto et al. 1984; Bristow, Tharayil and Alleyne 2006, docs/sources.md#balance-planning) learns a pelvis command
u (x, m) over the run's time from it:

    u_{j+1}(t) = Q[u_j(t) + GAIN F_x,j(t) / k_x],

F_x the spring's horizontal force of run j, k_x its stiffness (so F_x / k_x is the departure plus the damper's
share), Q a zero-phase low-pass (second-order Butterworth at ``CUTOFF_HZ`` run forward and backward, the standard
robustness filter of the method), faded in over ``FADE_IN_S`` from the start posture. The command moves the pelvis
relative to the feet on the floor through the pelvis-path strategy's leg inverse, each leg by the command's change
since its foot touched down (exo_mj.balance_feedback.pelvis_command_lengths), and enters the cylinders' reference
lengths (their rate as well, so the servos' rate feedforward carries it). Only x is learned: z through the legs
diverged at gains of 0.5-0.6 and gained 0.06 points at 0.2 (session 14: diverged at 0.3 with Q at 2 Hz), the pitch
diverged (docs/balance.md), and the vertical path is the floor model's.

``python -m exo_mj.path_learning scenarios/walk.toml --out models/learned/walk.npz`` learns it
(exo_mj/path_learning.py, about 15 s a run); ``[balance] learned_path`` applies one in a run, spring on or off (this
module). The file holds the command on the reference's time grid (``t``, ``pelvis_x``), the planned pelvis path it
was learned on (``plan_x``, ``plan_z``), the motion settings it is valid for and each run's spring force
(``history``).
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from exo_mj.errors import InputError

#: the world spring the command is learned under: issue 14's comparison settings ((x, z, pitch) stiffness N/m, N/m,
#: N m/rad; damping N s/m, N s/m, N m s/rad), the former wearer's balance spring of the walk
LEARNING_SPRING = ((1e4, 1e4, 2e3), (1e3, 1e3, 2e2))
GAIN = 0.6  # learning gain per run (of the departure; the best run within 4-6 runs, not tuned further)
CUTOFF_HZ = 3.0  # Q filter's cut-off (Hz): 2 Hz stops x at 1.8 %, 5.5 Hz lets z grow to 1.5 % (docs/balance.md)
FADE_IN_S = 0.2  # s, smoothstep from the start posture (the posture is solved for the plan's lengths)
ITERATIONS = 4  # after 4 the RMS still falls (1.74, 1.67, 1.62 %) but the peak grows with the vertical part
# (5.24, 5.7, 6.2 %; issue 14's target is 6 %), docs/balance.md#the-result
#: the motion settings a command is learned for (its timing along the gait)
MOTION_KEYS = ("stride_time", "start_phase", "start_ramp", "walk_plan", "heel_off", "walk_export", "floor_compliance")


def update(command, t, force_x, stiffness_x, gain=GAIN, cutoff_hz=CUTOFF_HZ, fade_in_s=FADE_IN_S):
    """One learning step (module docstring): the next command (nt,) (m) from this one and the spring's x force
    (nt,) (N) of the run it gave, on the reference grid t (nt,) (s; uniform)."""
    from scipy.signal import butter, filtfilt

    dt = float(t[1] - t[0])
    b, a = butter(2, cutoff_hz * 2.0 * dt)
    raw = command + gain * force_x / stiffness_x
    w = np.clip((t - t[0]) / fade_in_s, 0.0, 1.0)
    return filtfilt(b, a, raw) * (w * w * (3.0 - 2.0 * w))


def _periodic_time(t, t_end, stride):
    """t (s) mapped into the learned span [.., t_end]: beyond its end, the last stride again."""
    return np.where(t <= t_end, t, t_end - stride + np.mod(t - t_end, stride))


def load(path, sc, ref):
    """The command (nt, 2) (x, z; m) of the file ``path`` on the reference ``ref``'s grid, for scenario ``sc``;
    InputError where the file is missing or unreadable or was learned for other motion settings."""
    from exo_mj import scenario as scn

    if sc.mode != "walk":
        raise InputError(sc.source, "balance.learned_path", f"learned for the walk; this scenario is {sc.mode!r}")
    p = scn.resolve_path(path)
    if not p.is_file():
        raise InputError(sc.source, "balance.learned_path", f"file not found: {p}")
    try:
        with np.load(p) as z:
            t, ux = z["t"], z["pelvis_x"]
            meta = json.loads(str(z["meta"]))
    except (OSError, ValueError, KeyError) as exc:
        raise InputError(sc.source, "balance.learned_path", f"not a learned pelvis command ({exc})") from None
    for key in MOTION_KEYS:
        want, have = meta["motion"][key], getattr(sc.motion, key)
        if want != have:
            raise InputError(sc.source, "balance.learned_path", f"learned for motion.{key} = {want!r}, this "
                             f"scenario has {have!r}; learn one for it (python -m exo_mj.path_learning SCENARIO --out "
                             f"FILE) or run without one (balance.learned_path = \"\")")
    tt = _periodic_time(ref.t, t[-1], sc.motion.stride_time)
    return np.stack([np.interp(tt, t, ux), np.zeros(len(ref.t))], axis=1)


def apply(sim, model, ref, command, length_range):
    """Add the command's length changes to what the servos are commanded (sim._ref_lengths, and the balance
    feedback's planned lengths, which it rewrites from), 1 mm inside the strokes ``length_range`` (10, 2) (m)."""
    from exo_mj import balance_feedback

    delta = balance_feedback.pelvis_command_lengths(model, ref, command)
    lo, hi = length_range[:, 0] + 1e-3, length_range[:, 1] - 1e-3
    sim._ref_lengths[:] = np.clip(sim._ref_lengths + delta, lo, hi)
    fb = sim.reference_feedback
    if fb is not None:  # its args[0] are the lengths it adds its corrections to
        fb.args[0][:] = np.clip(fb.args[0] + delta, lo, hi)


def save(path, t, command_x, ref, model, sc, history):
    """Write a command file (module docstring) atomically."""
    from exo_mj import atomic

    root = [model.jnt_qposadr[model.joint(j).id] for j in ("root_x", "root_z")]
    meta = {"scenario": sc.name, "motion": {k: getattr(sc.motion, k) for k in MOTION_KEYS},
            "body_timestep_s": sc.sim.body_timestep, "gain": GAIN, "cutoff_Hz": CUTOFF_HZ,
            "fade_in_s": FADE_IN_S, "spring": LEARNING_SPRING, "history": history,
            "units": {"t": "s", "pelvis_x": "m", "plan_x": "m", "plan_z": "m"}}
    buf = io.BytesIO()
    np.savez(buf, t=t, pelvis_x=command_x, plan_x=ref.qpos[:, root[0]], plan_z=ref.qpos[:, root[1]],
             meta=np.array(json.dumps(meta)))
    atomic.write_bytes_to(Path(path), lambda f: f.write(buf.getvalue()))
