"""``python -m exo_mj.path_learning SCENARIO --out FILE``: learn the walk's pelvis command (exo_mj/learned_path.py
says what it is) from the world spring's pull over a few runs of the scenario with the spring on."""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from exo_mj import learned_path as lp
from exo_mj.errors import InputError


def _spring_sets():
    k, c = lp.LEARNING_SPRING
    return [f"balance.stiffness=[{k[0]},{k[1]},{k[2]}]", f"balance.damping=[{c[0]},{c[1]},{c[2]}]"]


def figure(first, last, t, command, history, path):
    """The world spring's force (N) over time in the first and the last run (saved bundles), and the learned command
    (mm), written to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    from exo_mj import atomic

    fig = Figure(figsize=(10, 5.4), dpi=100)
    axes = [fig.add_subplot(3, 1, i + 1) for i in range(3)]
    for run, h, label, color in ((first, history[0], "plan alone", "C7"), (last, history[-1], "learned", "C0")):
        for ax, ch, part in ((axes[0], "balance_force_x", "x_rms"), (axes[1], "balance_force_z", "z_rms")):
            ax.plot(run.time, run.channel(ch), color=color, lw=0.7,
                    label=f"{label}: {100 * h[part]:.2f} % of the weight RMS")
    axes[2].plot(t, 1e3 * command, "C0", lw=0.8)
    for ax, ylabel in zip(axes, ("spring x (N)", "spring z (N)", "command x (mm)")):
        ax.set_ylabel(ylabel, fontsize=8)
        ax.tick_params(labelsize=8)
        ax.grid(True, alpha=0.3)
    for ax in axes[:2]:
        ax.legend(fontsize=8, frameon=False, ncol=2, loc="upper right")
    axes[2].set_xlabel("time (s)", fontsize=8)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.09, top=0.97, hspace=0.25)
    atomic.savefig(fig, Path(path), dpi=100)
    return path


def learn(scenario_path, out, iterations=lp.ITERATIONS, overrides=(), report=print, figure_path=None):
    """Learn a command for the scenario (spring on, ``learned_path.LEARNING_SPRING``) over ``iterations`` runs after
    the first and write it to ``out`` (the command that gave the last run), and ``figure_path`` (PNG; None: none).
    ``report(line)`` gets one line per run.
    Returns the history: per run, the spring's force RMS and peak (fractions of the weight) and its x and z RMS."""
    from exo_mj import body, motion, runio, runner, solve_cache
    from exo_mj import scenario as scn

    none = ['balance.learned_path=""']  # the scenario's own command, if any, is not learned on
    base = scn.load(scenario_path, list(overrides) + none)
    if base.mode != "walk":
        raise InputError(scenario_path, "mode", f"the pelvis command is learned for the walk, not {base.mode!r}")
    model = body.load_run_model(scn.resolve_path(base.body.model), base.body)
    dt = base.sim.body_timestep
    # the runs' own reference (what build_body_simulation reads), through the same cache
    ref = solve_cache.reference(model, base.mode, base.motion, dt, base.duration + dt, motion.GAITS[base.mode])
    command = np.zeros(len(ref.t))
    history = []
    with tempfile.TemporaryDirectory(prefix="exo_mj-learn-") as tmp:
        cmd_file = Path(tmp) / "command.npz"
        for j in range(iterations + 1):
            sets = list(overrides) + _spring_sets() + none
            if j:
                lp.save(cmd_file, ref.t, command, ref, model, base, history)
                sets.append(f"balance.learned_path=\"{cmd_file}\"")
            sc = scn.load(scenario_path, sets)
            summary, run_dir, code = runner.run_scenario(sc, Path(tmp) / f"run{j}", video=False, progress=False,
                                                         plots=False)
            if code:
                raise InputError(scenario_path, "balance.learned_path", f"run {j} of the learning "
                                 f"{summary['status']}: {summary.get('error', '')}")
            run = runio.load_run(run_dir)
            fx, fz = run.channel("balance_force_x"), run.channel("balance_force_z")
            weight = summary["total_weight_N"]
            f = np.hypot(fx, fz)
            history.append({"rms": float(np.sqrt(np.mean(f**2)) / weight), "peak": float(f.max() / weight),
                            "x_rms": float(np.sqrt(np.mean(fx**2)) / weight),
                            "z_rms": float(np.sqrt(np.mean(fz**2)) / weight)})
            h = history[-1]
            report(f"run {j}/{iterations}: world spring {100 * h['rms']:.2f} % of the weight RMS "
                   f"(x {100 * h['x_rms']:.2f} %, z {100 * h['z_rms']:.2f} %), peak {100 * h['peak']:.1f} %")
            if j == 0:
                first = run
            if j < iterations:
                command = lp.update(command, ref.t, np.interp(ref.t, run.time, fx), lp.LEARNING_SPRING[0][0])
        if figure_path:
            figure(first, run, ref.t, command, history, figure_path)
    lp.save(out, ref.t, command, ref, model, base, history)
    return history


def main(argv=None):
    """``python -m exo_mj.path_learning SCENARIO --out FILE [--iterations N] [--set key=value ...]``."""
    ap = argparse.ArgumentParser(prog="python -m exo_mj.path_learning", description=__doc__)
    ap.add_argument("scenario")
    ap.add_argument("--out", required=True, help="the command file to write (.npz)")
    ap.add_argument("--iterations", type=int, default=lp.ITERATIONS,
                    help=f"learning runs after the first (default {lp.ITERATIONS})")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="scenario override")
    ap.add_argument("--figure", metavar="PNG", help="also plot the spring's force before and after, and the command")
    args = ap.parse_args(argv)
    try:
        if not 1 <= args.iterations <= 50:
            raise InputError("command line", "--iterations", f"{args.iterations}; allowed 1-50")
        learn(args.scenario, args.out, args.iterations, args.set, figure_path=args.figure)
    except InputError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 2
    print(f"learned pelvis command: {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())


