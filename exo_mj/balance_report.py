"""The walk's sagittal joint moments per kilogram beside people's (Winter's normative gait moments), from a saved run.

The joint moment of a run is the cylinders' torque at each joint (channel ``joint.<joint>.torque``, N m: MuJoCo's
actuator force at the joint, flexion / dorsiflexion positive, docs/sources.md#sign-conventions), divided by the mass
of the whole system (wearer + exoskeleton + hydraulics + payload): the exoskeleton carries all of it. They are
turned to the convention of the gait literature (internal moments, extensor and plantarflexor positive) and binned
over the gait phase of each leg (the right leg half a cycle later), the start-up ramp left out.

Usage: ``python -m exo_mj.balance_report RUN_DIR [MOMENTS.png [GROUND.png]]``: prints the table, the departure from
the planned pelvis path and, with the world spring on, where in the cycle it pulls and what its force is made of
(:func:`spring_split`); writes the figures (moments beside Winter's; the ground reactions, ZMP and support polygon
over time).
"""

from __future__ import annotations

import sys

import numpy as np

# docs/sources.md#normative-gait-moments: Winter (1991), natural cadence, peaks in N m / kg (extensor, plantarflexor
# positive): (joint, label, sign of the peak, phase window of the peak (fraction of the cycle), range (N m/kg))
WINTER_PEAKS = (
    ("hip", "hip extensor", +1, (0.03, 0.10), (0.6, 1.0)),
    ("hip", "hip flexor", -1, (0.50, 0.55), (0.6, 1.0)),
    ("knee", "knee extensor", +1, (0.10, 0.15), (0.5, 0.8)),
    ("knee", "knee flexor", -1, (0.40, 0.45), (0.3, 0.3)),
    ("ankle", "ankle plantarflexor", +1, (0.45, 0.50), (1.4, 1.6)),
)
BINS = 50
#: spring_split's heel strikes: from STRIKE_WINDOW_S[0] before to STRIKE_WINDOW_S[1] after every sample where the
#: spring's force exceeds STRIKE_FRACTION of the weight: issue 14's peak target (the walk's samples over it are its
#: heel strikes, docs/balance.md#the-learned-pelvis-command-session-13; 0.15 until session 13, which no sample of
#: the walk reaches any more)
STRIKE_FRACTION = 0.06
STRIKE_WINDOW_S = (0.01, 0.04)


def phase_moments(run):
    """Mean moment per kg (N m/kg, literature convention) over BINS gait-phase bins, both legs: dict joint -> (BINS,),
    and the bin centres (fractions of the cycle)."""
    from exo_mj import motion
    from exo_mj import scenario as scn

    sc = scn.load(run.path / "scenario.toml")
    m = sc.motion
    t = run.time
    tau = motion.gait_time(t, m.start_ramp) + m.start_phase * m.stride_time
    steady = (t >= m.start_ramp) & (t >= sc.sim.metrics_skip)
    mass = run.summary["total_weight_N"] / 9.81
    edges = np.linspace(0.0, 1.0, BINS + 1)
    out = {}
    for jt in ("hip", "knee", "ankle"):
        acc = np.zeros(BINS)
        cnt = np.zeros(BINS)
        for side, shift in (("left", 0.0), ("right", 0.5)):
            ph = (tau / m.stride_time + shift) % 1.0
            mom = -run.channel(f"joint.{side}_{jt}.torque") / mass  # flexion + -> extensor / plantarflexor +
            b = np.clip(np.digitize(ph[steady], edges) - 1, 0, BINS - 1)
            acc += np.bincount(b, mom[steady], BINS)
            cnt += np.bincount(b, minlength=BINS)
        out[jt] = acc / np.maximum(cnt, 1)
    return out, 0.5 * (edges[1:] + edges[:-1])


def plan_departure(run):
    """How far the body departs from its planned pelvis path: (pitch error RMS (rad), largest |x error| (m)), the
    reference regenerated from the run's scenario (the same gait, dt and duration as the run)."""
    from exo_mj import balance_analysis, motion
    from exo_mj import scenario as scn

    sc = scn.load(run.path / "scenario.toml")
    model = balance_analysis.run_model(sc)
    dt = sc.sim.body_timestep
    ref = motion.GAITS[sc.mode](model, sc.motion, dt, sc.duration + dt)
    t = run.time
    pitch = np.interp(t, ref.t, ref.qpos[:, 2])
    x = np.interp(t, ref.t, ref.qpos[:, 0])
    return float(np.sqrt(np.mean((run.qpos[:, 2] - pitch) ** 2))), float(np.abs(run.qpos[:, 0] - x).max())


def compare(run):
    """Rows (label, window, Winter range, this run's peak in the window (N m/kg)) for :data:`WINTER_PEAKS`."""
    mom, centres = phase_moments(run)
    rows = []
    for jt, label, sign, (a, b), rng in WINTER_PEAKS:
        win = (centres >= a - 0.05) & (centres <= b + 0.05)  # the window widened by 5 % of the cycle each side
        peak = float((sign * mom[jt][win]).max())
        rows.append((label, (a, b), rng, peak))
    return rows


def spring_by_phase(run, bins=10):
    """Where the world spring pulls (docs/balance.md#where-the-spring-pulls): (walk, rows), rows (from, to, mean x,
    largest |x|, mean z, largest |z|) of the spring force (N, channels ``balance_force_x``, ``_z``) per bin of the
    half cycle (fraction of the cycle from a heel strike; both steps alike, after the start ramp) in a walk
    (walk True), per bin of the run's time (s) otherwise. None when the spring is off."""
    from exo_mj import motion
    from exo_mj import scenario as scn

    fx, fz = run.channel("balance_force_x"), run.channel("balance_force_z")
    if not (np.any(fx) or np.any(fz)):
        return None
    sc = scn.load(run.path / "scenario.toml")
    t = run.time
    if sc.mode == "walk":
        m = sc.motion
        ph = ((motion.gait_time(t, m.start_ramp) + m.start_phase * m.stride_time) / m.stride_time) % 0.5
        x, keep, edges = ph, t >= m.start_ramp, np.linspace(0.0, 0.5, bins + 1)
    else:
        x, keep, edges = t, np.ones(t.size, bool), np.linspace(t[0], t[-1] + 1e-12, bins + 1)
    rows = []
    for a, b in zip(edges[:-1], edges[1:]):
        sel = keep & (x >= a) & (x < b)
        if sel.any():
            rows.append((float(a), float(b), float(fx[sel].mean()), float(np.abs(fx[sel]).max()),
                         float(fz[sel].mean()), float(np.abs(fz[sel]).max())))
    return sc.mode == "walk", rows


def spring_parts(t, dt, ref_xz, q_xz, gains, force, weight_n):
    """The world spring's force on the pelvis split into its parts, each a fraction of the weight.

    Args:
        t: (n,) sample times (s), increasing. dt: the body step (s), the reference's time grid (sample k at k dt).
        ref_xz: (nt, 2) the planned pelvis x, z on that grid (m). q_xz: (n, 2) the body's pelvis x, z at t (m).
        gains: (2, 2) [[k_x, k_z], [c_x, c_z]], stiffness (N/m) and damping (N s/m). force: (n, 2) the recorded
            spring force x, z (N). weight_n: the weight (N).
    Returns a dict: ``rms``, ``rms_x``, ``rms_z`` of the force; ``x_stiffness``, ``x_damper``: RMS of k_x e_x and
    c_x e_x' (e = reference - body; the reference's rate as the spring takes it, a forward difference on its grid,
    the body's a central difference of the samples, second order at the ends); ``z_mean``; ``strike_time_share`` and
    ``strike_share_of_mean_square``: the heel strikes (STRIKE_*) in time and in the force's mean square;
    ``rms_outside_strikes``; ``residual``: RMS of force - k e - c e' over both axes (the rate estimates' error).
    """
    t = np.asarray(t, float)
    k = np.minimum(np.round(t / dt).astype(int), len(ref_xz) - 2)
    e = ref_xz[k] - q_xz
    e_rate = (ref_xz[k + 1] - ref_xz[k]) / dt - np.gradient(q_xz, t, axis=0, edge_order=2)
    stiff, damp = gains[0] * e, gains[1] * e_rate
    f2 = (force ** 2).sum(axis=1)
    strong = t[np.sqrt(f2) > STRIKE_FRACTION * weight_n]
    strike = np.zeros(t.size, bool)
    for ts in strong:
        strike |= (t > ts - STRIKE_WINDOW_S[0]) & (t < ts + STRIKE_WINDOW_S[1])

    def rms(v):
        return float(np.sqrt(np.mean(v ** 2))) / weight_n

    return {"rms": float(np.sqrt(f2.mean())) / weight_n, "rms_x": rms(force[:, 0]), "rms_z": rms(force[:, 1]),
            "x_stiffness": rms(stiff[:, 0]), "x_damper": rms(damp[:, 0]),
            "z_mean": float(force[:, 1].mean()) / weight_n,
            "strike_time_share": float(strike.mean()),
            "strike_share_of_mean_square": float(f2[strike].sum() / f2.sum()) if f2.sum() > 0 else 0.0,
            "rms_outside_strikes": float(np.sqrt(f2[~strike].mean())) / weight_n if (~strike).any() else 0.0,
            "residual": float(np.sqrt(np.mean(((force - stiff - damp) ** 2).sum(axis=1)))) / weight_n}


def spring_split(run):
    """:func:`spring_parts` of a saved run with the world spring on (None when it is off), over the samples after
    the walk's start ramp and the scenario's ``sim.metrics_skip``, with the lower sole's height (m; the floor at 0)
    added: ``sole_median_m``, ``sole_p05_m``, ``sole_p95_m`` (balance_analysis.sole_heights)."""
    from exo_mj import balance_analysis, motion
    from exo_mj import scenario as scn

    force = np.stack([run.channel("balance_force_x"), run.channel("balance_force_z")], axis=1)
    if not np.any(force):
        return None
    sc = scn.load(run.path / "scenario.toml")
    model = balance_analysis.run_model(sc)
    dt = sc.sim.body_timestep
    ref = motion.GAITS[sc.mode](model, sc.motion, dt, sc.duration + dt)
    root = [model.jnt_qposadr[model.joint(j).id] for j in ("root_x", "root_z")]
    t = run.time
    keep = t >= max(sc.sim.metrics_skip, sc.motion.start_ramp if sc.mode == "walk" else 0.0)
    gains = np.array([sc.balance.stiffness[:2], sc.balance.damping[:2]], float)
    parts = spring_parts(t[keep], dt, ref.qpos[:, root], run.qpos[keep][:, root], gains, force[keep],
                         balance_analysis.weight(model))
    sole = balance_analysis.sole_heights(model, run.qpos[keep]).min(axis=1)
    parts.update(sole_median_m=float(np.median(sole)), sole_p05_m=float(np.percentile(sole, 5)),
                 sole_p95_m=float(np.percentile(sole, 95)))
    return parts


def figure(run, path):
    """Hip, knee and ankle moment per kg over the cycle, Winter's peak ranges as bars at their phases."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    mom, centres = phase_moments(run)
    fig = Figure(figsize=(10, 3.2), dpi=100)
    for i, jt in enumerate(("hip", "knee", "ankle")):
        ax = fig.add_subplot(1, 3, i + 1)
        ax.plot(100 * centres, mom[jt], "C0", lw=1.5, label="exo_mj walk (whole system)")
        for j, label, sign, (a, b), (lo, hi) in WINTER_PEAKS:
            if j == jt:
                ax.fill_between([100 * a, 100 * b], sign * lo, sign * hi if hi > lo else sign * hi + 0.02 * sign,
                                color="C3", alpha=0.5, lw=0, label="Winter peak range" if sign > 0 or jt == "knee"
                                else None)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_title(f"{jt}: + {'plantarflexor' if jt == 'ankle' else 'extensor'}", fontsize=9)
        ax.set_xlabel("gait cycle (%)", fontsize=8)
        ax.tick_params(labelsize=8)
        if i == 0:
            ax.set_ylabel("moment (N m / kg)", fontsize=8)
    handles, labels = fig.axes[0].get_legend_handles_labels()
    fig.legend(handles[:2], labels[:2], loc="upper center", ncol=2, fontsize=8, frameon=False)
    fig.subplots_adjust(left=0.07, right=0.98, bottom=0.16, top=0.82, wspace=0.3)
    fig.savefig(path)
    return path


def ground_figure(run, path):
    """Vertical ground reaction of each foot (fraction of the weight) and the ZMP in its support polygon (m) over
    time, recomputed from the bundle (exo_mj.balance_analysis)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from exo_mj import balance_analysis
    from exo_mj import scenario as scn

    model = balance_analysis.run_model(scn.load(run.path / "scenario.toml"))
    gr = balance_analysis.reactions_from_channels(model, dict(run.channels, qpos=run.qpos))
    w = balance_analysis.weight(model)
    fig = Figure(figsize=(10, 4.2), dpi=100)
    ax = fig.add_subplot(2, 1, 1)
    for f, side in enumerate(("left", "right")):
        ax.plot(gr.t, gr.foot[:, f, 1] / w, lw=0.8, label=f"{side} foot")
    ax.set_ylabel("vertical force / weight", fontsize=8)
    ax.legend(fontsize=8, frameon=False, ncol=2)
    ax2 = fig.add_subplot(2, 1, 2, sharex=ax)
    x0 = run.channel("pelvis_x")
    ax2.fill_between(gr.t, gr.hull[:, 0] - x0, gr.hull[:, 1] - x0, color="C2", alpha=0.35, lw=0,
                     label="support polygon")
    ax2.plot(gr.t, gr.zmp_x - x0, "k", lw=0.8, label="ZMP")
    ax2.set_ylabel("x - pelvis x (m)", fontsize=8)
    ax2.set_xlabel("time (s)", fontsize=8)
    ax2.legend(fontsize=8, frameon=False, ncol=2)
    for a in (ax, ax2):
        a.tick_params(labelsize=8)
        a.grid(True, alpha=0.3)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.12, top=0.97, hspace=0.12)
    fig.savefig(path)
    return path


def main(argv=None):
    from exo_mj.runio import load_run

    argv = sys.argv[1:] if argv is None else argv
    run = load_run(argv[0])
    for label, (a, b), (lo, hi), peak in compare(run):
        print(f"{label:22s} {100 * a:3.0f}-{100 * b:3.0f} %  Winter {lo:.1f}-{hi:.1f}  this run {peak:5.2f} N m/kg")
    pitch, dx = plan_departure(run)
    print(f"departure from the planned pelvis path: pitch RMS {pitch:.3f} rad, largest x {dx:.3f} m")
    spring = spring_by_phase(run)
    if spring:
        walk, rows = spring
        unit, scale = ("% of the cycle from a heel strike", 100.0) if walk else ("s", 1.0)
        print(f"world spring force (N) per bin ({unit}): mean x, largest |x|, mean z, largest |z|")
        for a, b, mx, px, mz, pz in rows:
            print(f"  {scale * a:5.1f}-{scale * b:5.1f}  {mx:7.1f} {px:7.1f} {mz:7.1f} {pz:7.1f}")
        p = spring_split(run)
        print(f"world spring force, % of the weight (RMS): {100 * p['rms']:.2f}; x {100 * p['rms_x']:.2f} (stiffness "
              f"{100 * p['x_stiffness']:.2f}, damper {100 * p['x_damper']:.2f}), z {100 * p['rms_z']:.2f} (its mean "
              f"{100 * p['z_mean']:.2f}); heel strikes (over {100 * STRIKE_FRACTION:.0f} %) "
              f"{100 * p['strike_share_of_mean_square']:.0f} % of the mean "
              f"square in {100 * p['strike_time_share']:.1f} % of the time, outside them "
              f"{100 * p['rms_outside_strikes']:.2f}; recomposition residual {100 * p['residual']:.2f}")
        print(f"lower sole below the floor: median {-1e3 * p['sole_median_m']:.2f} mm "
              f"(5-95 %: {-1e3 * p['sole_p95_m']:.2f}-{-1e3 * p['sole_p05_m']:.2f} mm)")
    if len(argv) > 1:
        print(figure(run, argv[1]))
    if len(argv) > 2:
        print(ground_figure(run, argv[2]))


if __name__ == "__main__":
    main()

