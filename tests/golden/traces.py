"""What the golden traces hold: the cases, their channels and the comparison tolerance (one place for the
generator and the test)."""

import numpy as np

DURATION_S = 0.4  # s simulated per case (after the settling phase of body runs)
DECIMATE = 10  # keep every 10th sample of the 1 kHz record: 100 Hz

#: Relative tolerance per channel, as a fraction of the channel's range over the trace. The runs are
#: deterministic: on one machine and library version they repeat bit for bit, so what the tolerance allows is the
#: round-off of a different floating-point evaluation order (compiler, fused multiply-add, numba version). 1e-9 of
#: range is about 1e7 ulp of the largest value, far below any physical change (a 1 % force error is 1e-2).
RELATIVE_TOLERANCE = 1e-9
#: paper_walk's, larger: its prescribed loads make the step-size choice reject 474 of its 800 double-step trials
#: in the 0.4 s, so many accept / reject decisions sit near the threshold, and last-bit differences between CPUs
#: (vector width of the compiled kernels, numpy's run-time kernels) change some of them.
#: Measured: 3.5e-9 of range (pump power; supply pressure 1.6e-9) between the machine that wrote the trace and an
#: AMD Zen 3 (AVX2) one, where the other cases agree within 1e-9; 1e-7 is still 1e4 below a 0.1 % model change.
STEP_CHOICE_TOLERANCE = 1e-7

_DRIVE_CHANNELS = ("supply_pressure", "pump_flow", "pump_power", "useful_power", "left_knee_cyl.force",
                   "left_knee_cyl.p_a", "left_knee_cyl.p_b", "left_hip_cyl.spool", "left_hip_cyl.current",
                   "right_shoulder_cyl.length", "right_ankle_cyl.force", "left_elbow_cyl.velocity")

CASES = {
    "paper_standup": {"scenario": "scenarios/paper_standup.toml", "channels": _DRIVE_CHANNELS},
    "paper_walk": {"scenario": "scenarios/paper_walk.toml", "channels": _DRIVE_CHANNELS,
                   "tolerance": STEP_CHOICE_TOLERANCE},
    "standup": {"scenario": "scenarios/standup.toml",
                "channels": _DRIVE_CHANNELS + ("joint.left_knee.angle", "joint.left_hip.torque", "pelvis_height")},
}


def select(channels, names):
    """The time channel and ``names`` from a run's channels, every DECIMATE-th sample. Raises KeyError if one is
    missing (a golden trace never silently drops a channel)."""
    return {name: np.asarray(channels[name])[::DECIMATE] for name in ("time", *names)}
