"""The figures of the paper report (matplotlib, Agg backend, PNG at 100 dpi), drawn from saved runs.

Forces are plotted in kN, powers in kW, pressures in bar, tracking errors in mm, time in s.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np

from exo_mj import constants as C
from exo_mj.paper.document import MODE_TITLE, fmt_percent
from exo_mj.paper.metrics import PAPER, TRACKING_LIMIT_M, paper_loads, positive_useful_power
from exo_mj.paper.runs import MODE_RUNS, mode_of_run

#: cylinder types, one row of subplots each in :func:`fig_loads`
LOAD_FIGURE_ROWS = ("hip", "knee", "ankle", "shoulder", "elbow")
#: runs whose own displacement plot (RUN/plots/displacement.png) is copied into the report
DISPLACEMENT_RUNS = ("paper_standup", "paper_walk")


def _pyplot():
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path):
    """Save ``fig`` to ``path`` (through a temporary file), close it, return the path."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=100)
    os.replace(tmp, path)
    _pyplot().close(fig)
    return path


def fig_loads(path, mode, prescribed, body):
    """Overlay of the cylinder force histories (kN) of the prescribed and body runs, 10 subplots (type x side),
    with the paper's load."""
    plt = _pyplot()
    fig, axes = plt.subplots(len(LOAD_FIGURE_ROWS), 2, figsize=(11, 12), sharex=False, layout="constrained")
    paper = paper_loads(mode)
    drawn = 0
    for r, typ in enumerate(LOAD_FIGURE_ROWS):
        for col, side in enumerate(C.SIDES):
            c = f"{side}_{typ}_cyl"
            ax = axes[r, col]
            if prescribed is not None:
                ax.plot(prescribed.time, prescribed.channel(f"{c}.force") / 1e3, "C0", lw=1.0,
                        label=f"prescribed ({prescribed.path.name})")
            if body is not None:
                ax.plot(body.time, body.channel(f"{c}.force") / 1e3, "C1", lw=1.0, label=f"body ({body.path.name})")
            if mode == "standup":
                ax.axhline(paper[c]["mean_N"] / 1e3, color="k", ls="--", lw=0.8, label="paper Table 3")
            else:
                for s in (1, -1):
                    ax.axhline(s * paper[c]["peak_N"] / 1e3, color="k", ls="--", lw=0.8,
                               label="paper load amplitude" if s == 1 else None)
            ax.set_title(c, fontsize=9)
            ax.set_ylabel("force [kN]")
            ax.grid(alpha=0.3)
            if r == len(LOAD_FIGURE_ROWS) - 1:
                ax.set_xlabel("time [s]")
            drawn += 1
    assert drawn == len(C.CYLINDERS), drawn
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(f"Cylinder force (+ extends), {MODE_TITLE[mode]}: prescribed load vs body-derived load")
    return _save(fig, path)


def fig_power(path, mode, prescribed, body):
    """Pump power and useful power, kW (paper Figs. 18 / 23), of the prescribed and the body run."""
    plt = _pyplot()
    runs = [(k, r) for k, r in (("prescribed", prescribed), ("body", body)) if r is not None]
    fig, axes = plt.subplots(max(len(runs), 1), 1, figsize=(9, 3.2 * max(len(runs), 1)), squeeze=False,
                             layout="constrained")
    for ax, (k, r) in zip(axes[:, 0], runs):
        t = r.time
        ax.plot(t, r.channel("pump_power") / 1e3, "C3", lw=1.2, label="pump power")
        ax.plot(t, positive_useful_power(r) / 1e3, "C2", lw=1.0, label="useful power (sum of positive)")
        ax.plot(t, r.channel("useful_power") / 1e3, "C2", lw=0.7, ls=":", label="useful power (net)")
        ax.set_title(f"{k}: {r.path.name}, efficiency "
                     f"{fmt_percent(r.summary.get('efficiency', {}).get('positive_work'))}", fontsize=9)
        ax.set_ylabel("power [kW]")
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"Pump and useful power, {MODE_TITLE[mode]} (paper Fig. {18 if mode == 'standup' else 23})")
    return _save(fig, path)


def _plot_sweep(ax_eff, ax_track, i, name, rows):
    """One sweep (rows of :func:`exo_mj.paper.metrics.sweep_row`): efficiency (%) and worst RMS tracking (mm)
    against the setting (bar); hollow markers for dropped settings."""
    mode = mode_of_run(name)
    p = [r["setpoint_bar"] for r in rows if r["efficiency"] is not None]
    e = [r["efficiency"] * 100 for r in rows if r["efficiency"] is not None]
    ax_eff.plot(p, e, "-", color=f"C{i}", lw=1)
    for r in rows:
        if r["efficiency"] is None:
            continue
        ax_eff.plot(r["setpoint_bar"], r["efficiency"] * 100, "o", color=f"C{i}",
                    mfc=f"C{i}" if r["kept"] else "none")
        if r["rms_tracking_error_m"] is not None:
            ax_track.plot(r["setpoint_bar"], r["rms_tracking_error_m"] * 1e3, "o", color=f"C{i}",
                          mfc=f"C{i}" if r["kept"] else "none")
    ax_track.plot([r["setpoint_bar"] for r in rows if r["rms_tracking_error_m"] is not None],
                  [r["rms_tracking_error_m"] * 1e3 for r in rows if r["rms_tracking_error_m"] is not None],
                  "-", color=f"C{i}", lw=1, label=name)
    ax_eff.axhline(PAPER[mode]["efficiency"] * 100, color=f"C{i}", ls="--", lw=0.8,
                   label=f"{name} (paper {PAPER[mode]['efficiency'] * 100:.0f} %)")


def fig_sweep(path, sweeps):
    """Efficiency and worst RMS tracking against the pump regulator setting, one line per swept run."""
    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    for i, (name, rows) in enumerate(sweeps.items()):
        _plot_sweep(a1, a2, i, name, rows)
    a1.set_xlabel("pump regulator setting [bar]")
    a1.set_ylabel("efficiency (positive useful work / pump energy) [%]")
    a1.set_title("Efficiency vs regulator setting (hollow: dropped)", fontsize=9)
    a2.axhline(TRACKING_LIMIT_M * 1e3, color="k", ls="--", lw=0.8, label="2 mm limit")
    a2.set_xlabel("pump regulator setting [bar]")
    a2.set_ylabel("worst RMS tracking error [mm]")
    a2.set_title("Tracking vs regulator setting", fontsize=9)
    for a in (a1, a2):
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
        a.invert_xaxis()
    return _save(fig, path)


def write_figures(fig_dir, data, recs, sweeps, valve):
    """Draw or copy every figure of the report into ``fig_dir``. ``data``: run name -> RunData or None; ``recs``:
    run records; ``sweeps``: sweep tables; ``valve``: valve-step data or None. Returns figure key -> path."""
    fig_dir = Path(fig_dir)
    figs = {}
    if valve is not None and Path(valve["png_source"]).is_file():
        shutil.copyfile(valve["png_source"], fig_dir / "valve_step.png")
        figs["valve_step"] = fig_dir / "valve_step.png"
    for mode, pair in MODE_RUNS.items():
        pr, bo = data[pair["prescribed"]], data[pair["body"]]
        if pr is not None or bo is not None:
            figs[f"loads_{mode}"] = fig_loads(fig_dir / f"loads_{mode}.png", mode, pr, bo)
            figs[f"power_{mode}"] = fig_power(fig_dir / f"power_{mode}.png", mode, pr, bo)
    if sweeps:
        figs["efficiency_sweep"] = fig_sweep(fig_dir / "efficiency_sweep.png", sweeps)
    walk = data.get(MODE_RUNS["walk"]["body"])
    if walk is not None:  # the joint moments beside Winter's (issue 14)
        from exo_mj import balance_report
        figs["walk_moments"] = balance_report.figure(walk, fig_dir / "walk_moments.png")
    for n in DISPLACEMENT_RUNS:
        src = Path(recs[n]["path"] or ".") / "plots" / "displacement.png"
        if data[n] is not None and src.is_file():
            shutil.copyfile(src, fig_dir / f"displacement_{n}.png")
            figs[f"displacement_{n}"] = fig_dir / f"displacement_{n}.png"
    return figs
