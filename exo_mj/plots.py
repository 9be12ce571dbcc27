"""Static PNG plots of a saved run (never re-simulates).

Figures follow the paper (Borovin, Kostyuk, Seet 2004): piston displacement
against its reference (Figs. 13-17, 20-22) and pump vs useful power
(Figs. 18, 23), plus diagnostic plots of pressures, spools, forces and currents.
All channels are read in SI units and converted for display only.
"""

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: no display on the CI / render machines

import matplotlib.pyplot as plt  # noqa: E402  (must follow matplotlib.use)
import numpy as np  # noqa: E402

from exo_mj import atomic  # noqa: E402
from exo_mj.runio import load_run  # noqa: E402
from exo_mj.units import BAR, MA, MM  # noqa: E402

DPI = 120


MAX_PLOT_POINTS = 6000  # samples per curve
PNG_COMPRESSION = 1  # zlib level: at the default 6 the encoder took ~15 % of the plots' time, for 11 % smaller files


def make_plots(run_dir, out_dir=None):
    """Write the standard PNG plots of a run.

    Args:
        run_dir: the run directory (see exo_mj.runio).
        out_dir: where to write; default ``RUN_DIR/plots``.

    Returns:
        Paths of the PNGs written, in a fixed order. Plots whose channels are
        absent from the run (e.g. joint torques of a prescribed-load run) are skipped.

    Raises:
        InputError: the run cannot be loaded.
    """
    run = load_run(run_dir)
    out = Path(out_dir) if out_dir is not None else run.path / "plots"
    atomic.make_dir(out, "plots directory")
    n = len(run.time)
    if n > MAX_PLOT_POINTS:
        # long runs: every k-th sample is plenty for a figure and keeps matplotlib's memory and time bounded
        idx = np.arange(0, n, int(np.ceil(n / MAX_PLOT_POINTS)))
        run.channels = {k: v[idx] for k, v in run.channels.items()}
    t = run.time - run.time[0]

    # Each maker returns a Figure, or None when the run lacks its channels.
    makers = [
        ("displacement.png", _displacement),
        ("power.png", _power),
        ("supply_pressure.png", _supply_pressure),
        ("chamber_pressures.png", _chamber_pressures),
        ("spool.png", _spool),
        ("forces.png", _forces),
        ("currents.png", _currents),
        ("joint_angles.png", _joint_angles),
        ("joint_torques.png", _joint_torques),
        ("energy_flow.png", _energy_flow),
    ]
    written = []
    # titles at a fixed height: matplotlib otherwise measures every axis's tick labels to place each title (a
    # sixth of the plots' time here; the same images with the ticks below the axes)
    with matplotlib.rc_context({"axes.titley": 1.0}):
        for name, maker in makers:
            fig = maker(run, t)
            if fig is None:
                continue
            fig.suptitle(f"{fig.get_suptitle()} ({run.summary.get('scenario', run.path.name)})")
            written.append(_save(fig, out / name))
    return written


def _energy_flow(run, t):
    """Sankey diagram of the energy ledger (exo_mj.energy_flow); None without a ledger or pump energy."""
    from exo_mj import energy_flow

    ledger = run.summary.get("energy_ledger_J")
    if not ledger:
        return None
    fig = energy_flow.sankey_figure(ledger, "Where the pump energy goes")
    return fig


def _save(fig, path):
    """Write the figure atomically (readers never see a partial PNG) and close it."""
    try:
        atomic.savefig(fig, path, dpi=DPI, pil_kwargs={"compress_level": PNG_COMPRESSION})
    finally:
        plt.close(fig)
    return path


def _fixed_margins(fig, height_in, right=0.98, wspace=0.2, hspace=0.2):
    """Fixed subplot margins in inches (title 0.6, time axis labels 0.5): matplotlib's constrained layout draws
    every figure twice more to measure it, half of the plots' time."""
    fig.subplots_adjust(left=0.08, right=right, top=1.0 - 0.6 / height_in, bottom=0.5 / height_in, wspace=wspace,
                        hspace=hspace)


def _figure_legend(fig, ax):
    """One legend for all subplots, in the title band (the same lines in every subplot; a legend inside each axes
    hides curves, and placing ten of them "best" costs more than drawing the figure)."""
    fig.legend(*ax.get_legend_handles_labels(), loc="upper right", ncol=4, fontsize=8, frameon=False)


def _grid(n, title):
    """Figure with one subplot per cylinder (two columns), shared time axis."""
    ncols = 1 if n == 1 else 2
    nrows = math.ceil(n / ncols)
    height = 1.0 + 1.9 * nrows
    fig, axes = plt.subplots(nrows, ncols, sharex=True, squeeze=False, figsize=(11, height))
    _fixed_margins(fig, height, wspace=0.22, hspace=0.45)
    fig.suptitle(title)
    flat = axes.ravel()
    for ax in flat[n:]:
        ax.set_visible(False)
    for ax in axes[-1, :]:
        ax.set_xlabel("time (s)")
    # With an odd count the last row has a hidden cell; label the axis above it too.
    if n % ncols:
        flat[n - ncols].set_xlabel("time (s)")
        flat[n - ncols].xaxis.set_tick_params(labelbottom=True)
    return fig, flat[:n]


def _per_cylinder(run, t, title, ylabel, series):
    """One subplot per cylinder; `series` is a list of (suffix, label, scale, style) per line.

    A cylinder lacking all of the channels is left out; None if none has any.
    """
    cyls = [c for c in run.cylinders if any(f"{c}.{s[0]}" in run.channels for s in series)]
    if not cyls:
        return None
    fig, axes = _grid(len(cyls), title)
    for ax, cyl in zip(axes, cyls):
        for suffix, label, scale, style in series:
            key = f"{cyl}.{suffix}"
            if key in run.channels:
                ax.plot(t, run.channels[key] * scale, style, label=label, lw=1.2)
        ax.set_title(cyl, fontsize=9)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    if len(series) > 1:
        _figure_legend(fig, axes[0])
    return fig


def _displacement(run, t):
    """Piston displacement and its reference, mm, both relative to the same minimum.

    One common offset (the smaller minimum of length and reference) keeps the
    tracking error between the two curves exact.
    """
    cyls = [c for c in run.cylinders if f"{c}.length" in run.channels]
    if not cyls:
        return None
    fig, axes = _grid(len(cyls), "Piston displacement")
    for ax, cyl in zip(axes, cyls):
        length = run.channels[f"{cyl}.length"]
        ref = run.channels.get(f"{cyl}.reference_length")
        base = length.min() if ref is None else min(length.min(), ref.min())
        if ref is not None:
            ax.plot(t, (ref - base) / MM, "k--", lw=1.0, label="reference")
        ax.plot(t, (length - base) / MM, "C0", lw=1.2, label="actual")
        ax.set_title(cyl, fontsize=9)
        ax.set_ylabel("x (mm)")
        ax.grid(True, alpha=0.3)
    _figure_legend(fig, axes[0])
    return fig


def _single(title, ylabel, right=0.97):
    fig, ax = plt.subplots(figsize=(9, 4.5))
    _fixed_margins(fig, 4.5, right=right)
    fig.suptitle(title)
    ax.set_xlabel("time (s)")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    return fig, ax


def _power(run, t):
    """Pump (hydraulic) power vs useful mechanical power, kW."""
    lines = [("pump_power", "pump power", "C3"), ("useful_power", "useful power (sum F v)", "C0")]
    present = [line for line in lines if line[0] in run.channels]
    if not present:
        return None
    fig, ax = _single("Power", "power (kW)")
    for key, label, color in present:
        ax.plot(t, run.channels[key] / 1e3, color, lw=1.2, label=label)
    ax.legend()
    return fig


def _supply_pressure(run, t):
    """Supply pressure and its setpoint, bar."""
    if "supply_pressure" not in run.channels:
        return None
    fig, ax = _single("Supply pressure", "pressure (bar)")
    ax.plot(t, run.channels["supply_pressure"] / BAR, "C0", lw=1.2, label="supply pressure")
    if "pressure_setpoint" in run.channels:
        ax.plot(t, run.channels["pressure_setpoint"] / BAR, "k--", lw=1.0, label="setpoint")
    ax.legend()
    return fig


def _chamber_pressures(run, t):
    return _per_cylinder(
        run, t, "Chamber pressures", "p (bar)", [("p_a", "p_a", 1 / BAR, "C0"), ("p_b", "p_b", 1 / BAR, "C1")]
    )


def _spool(run, t):
    return _per_cylinder(run, t, "Valve spool displacement", "spool (mm)", [("spool", "spool", 1 / MM, "C2")])


def _forces(run, t):
    return _per_cylinder(run, t, "Cylinder force (+ pushes rod out)", "F (kN)", [("force", "force", 1e-3, "C3")])


def _currents(run, t):
    return _per_cylinder(run, t, "Valve coil current", "i (mA)", [("current", "current", 1 / MA, "C4")])


def _per_joint(run, t, suffix, title, ylabel, scale):
    """All joints' `suffix` channel on one axes; None if no joint has it."""
    joints = [j for j in run.joints() if f"joint.{j}.{suffix}" in run.channels]
    if not joints:
        return None
    fig, ax = _single(title, ylabel, right=0.80)  # room for the legend outside the axes
    for j in joints:
        ax.plot(t, run.channels[f"joint.{j}.{suffix}"] * scale, lw=1.2, label=j)
    ax.legend(fontsize=7, ncol=2 if len(joints) > 5 else 1, loc="center left", bbox_to_anchor=(1.01, 0.5))
    return fig


def _joint_angles(run, t):
    return _per_joint(run, t, "angle", "Joint angles", "angle (deg)", 180.0 / np.pi)


def _joint_torques(run, t):
    return _per_joint(run, t, "torque", "Joint torques", "torque (N m)", 1.0)
