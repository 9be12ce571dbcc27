"""``exo-mj paper``: our runs against what the paper (Borovin, Kostyuk, Seet 2004) states.

Runs (or, with ``reuse``, loads) the four scenarios paper_standup, paper_walk, standup and walk into
``OUT/runs/<name>``, plus an RK-Merson twin of paper_standup and a sweep of the pump regulator setting, then
writes ``OUT/report.md``, ``OUT/report.html`` (self-contained), ``OUT/comparison.json`` and ``OUT/figures/*.png``.

Every number of the report is computed from the saved run bundles (:func:`exo_mj.runio.load_run`), never from
in-memory simulator objects, so a report can be rebuilt from ``OUT/runs`` alone (``reuse=True``).

Conventions
-----------
* Loads: the channel ``<cyl>.force`` of both runs, the force the cylinder applies (+ extends). In the prescribed
  runs it balances the prescribed load P_eo (which opposes extension) plus rod inertia and friction; in the body
  runs it is the force the body demands. Load statistics skip the first :data:`LOAD_SKIP_S` seconds (the start
  transient of the prescribed walk, where the reference starts with a velocity the rods do not have).
  ``mean_N`` = sample mean, ``peak_N`` = max |F|, ``rms_N`` = sqrt(mean F^2), all over t >= LOAD_SKIP_S.
* Efficiency: the run's ``efficiency.positive_work`` = (sum over cylinders of the positive useful work) / (pump
  energy), from the energy ledger. The same ratio over part of the period is integrated from the time series
  (``pump_power`` and ``<cyl>.useful_power`` channels, trapezoidal rule).
* ``rms_tracking_error_m`` = the worst cylinder's RMS tracking error (``rms_tracking_error_mean_m`` the mean).
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import shutil
import time
import tomllib
from pathlib import Path

import numpy as np

from exo_mj import constants as C
from exo_mj.runio import json_default, load_run

REPO = Path(__file__).resolve().parent.parent
BAR = 1.0e5

#: run name -> (scenario file relative to the repository, --set overrides)
RUNS = {
    "paper_standup": ("scenarios/paper_standup.toml", []),
    "paper_walk": ("scenarios/paper_walk.toml", []),
    "standup": ("scenarios/standup.toml", []),
    "walk": ("scenarios/walk.toml", []),
    "paper_standup_merson": ("scenarios/paper_standup.toml", ["sim.integrator=\"merson\""]),
}
#: mode -> which run is the prescribed-load reproduction and which the body-driven run
MODE_RUNS = {"standup": {"prescribed": "paper_standup", "body": "standup"},
             "walk": {"prescribed": "paper_walk", "body": "walk"}}
MODE_TITLE = {"standup": "mode 1 (stand-up)", "walk": "mode 2 (walking)"}
#: pump regulator settings of the sweep per base run, bar (210 = the base run itself)
SWEEP_BAR = {"paper_standup": (210, 160, 140, 120, 100), "paper_walk": (210, 160, 120, 100, 80, 60, 40)}
SWEEP_RUNS = tuple(SWEEP_BAR)
TRACKING_LIMIT_M = 2.0e-3
INTEGRATOR_LIMIT = 0.005
DIFF_LIMIT = 0.20
LOAD_SKIP_S = 0.2

#: What the paper states (section 3 and paper-targets.md). None where it gives no number.
PAPER = {
    "standup": {"efficiency": 0.5, "efficiency_range": [0.5, None], "pump_mean_power_W": None,
                "useful_mean_power_W": None, "rms_tracking_error_m": None,
                "statement": "efficiency 'averages 50 % and higher' (Fig. 18); drives trace the input (Figs. 13-17)"},
    "walk": {"efficiency": 0.3, "efficiency_range": [0.3, 0.4], "pump_mean_power_W": None,
             "useful_mean_power_W": None, "rms_tracking_error_m": None,
             "statement": "efficiency 'on the average 30 %' (Fig. 23), 30-40 % over several modes; drives trace "
                          "the input well (Figs. 20-22)"},
}
#: The paper's loads per cylinder type: mode 1 constant (Table 3), mode 2 sine amplitude (section 3).
PAPER_STANDUP_LOAD_N = dict(C.TABLE3_FORCE)
PAPER_WALK_AMPLITUDE_N = {"knee": 1000.0, "ankle": 1200.0, "hip": 1500.0, "shoulder": 1000.0, "elbow": 1000.0}


# =============================================================================================================
# numbers from saved runs
# =============================================================================================================
def paper_loads(mode):
    """The paper's load per cylinder as {cyl: {mean_N, peak_N, rms_N}} (mode 2: a sine of the given amplitude)."""
    out = {}
    for c in C.CYLINDERS:
        typ = C.CYLINDER_TYPE[c]
        if mode == "standup":
            f = PAPER_STANDUP_LOAD_N[typ]
            out[c] = {"mean_N": f, "peak_N": f, "rms_N": f, "law": "constant (Table 3)"}
        else:
            a = PAPER_WALK_AMPLITUDE_N[typ]
            out[c] = {"mean_N": 0.0, "peak_N": a, "rms_N": a / math.sqrt(2.0), "law": "sine amplitude"}
    return out


def signal_stats(t, x, t_min=LOAD_SKIP_S):
    """mean, max |x| and RMS of the samples with t >= t_min (all samples if none qualify)."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    m = t >= t_min + t[0]
    if not m.any():
        m = np.ones_like(t, bool)
    v = x[m]
    return {"mean_N": float(v.mean()), "peak_N": float(np.abs(v).max()), "rms_N": float(np.sqrt(np.mean(v ** 2)))}


def _ratio(a, b, scale=None):
    """a / b, None when b is (near) zero relative to ``scale``."""
    if a is None or b is None:
        return None
    s = abs(scale) if scale is not None else abs(b)
    if abs(b) <= 1e-2 * max(s, 1e-12):
        return None
    return float(a / b)


def load_table(prescribed, body, mode):
    """Table A for one mode: {cyl: {prescribed, body, paper, ratio}} from two loaded runs (either may be None)."""
    paper = paper_loads(mode)
    out = {}
    for c in C.CYLINDERS:
        row = {"paper": paper[c]}
        for key, run in (("prescribed", prescribed), ("body", body)):
            row[key] = signal_stats(run.time, run.channel(f"{c}.force")) if run is not None else None
        p, b = row["prescribed"], row["body"]
        row["ratio"] = {"mean": _ratio(b and b["mean_N"], p and p["mean_N"], p and p["rms_N"]),
                        "peak": _ratio(b and b["peak_N"], p and p["peak_N"]),
                        "rms": _ratio(b and b["rms_N"], p and p["rms_N"])} if p and b else None
        out[c] = row
    return out


def _trapz(y, t):
    return float(np.trapezoid(y, t)) if len(t) > 1 else 0.0


def windowed_efficiency(run, t0, t1):
    """(positive useful work, pump energy, their ratio) over t0 <= t - t_start <= t1, from the time series."""
    t = run.time - run.time[0]
    m = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
    if m.sum() < 2:
        return None
    pos = sum(np.maximum(run.channel(f"{c}.useful_power"), 0.0) for c in run.cylinders)
    w_pos = _trapz(pos[m], t[m])
    e_pump = _trapz(run.channel("pump_power")[m], t[m])
    return {"t0_s": float(t0), "t1_s": float(t1), "positive_useful_work_J": w_pos, "pump_energy_J": e_pump,
            "efficiency": w_pos / e_pump if e_pump > 0 else None}


def _scenario_of(run):
    f = Path(run.path) / "scenario.toml"
    try:
        return tomllib.loads(f.read_text()) if f.is_file() else {}
    except (OSError, tomllib.TOMLDecodeError):
        return {}


def mode_metrics(run, mode):
    """Table B numbers of one run (None: the run is missing or failed)."""
    if run is None:
        return None
    s = run.summary
    cyl = s.get("cylinders", {})
    rms = {c: v.get("rms_tracking_error_m") for c, v in cyl.items() if v.get("rms_tracking_error_m") is not None}
    worst = max(rms, key=rms.get) if rms else None
    peaks = [v["peak_pressure_Pa"] for v in cyl.values() if v.get("peak_pressure_Pa") is not None]
    mins = [v["min_pressure_Pa"] for v in cyl.values() if v.get("min_pressure_Pa") is not None]
    eff = s.get("efficiency", {})
    out = {
        "status": s.get("status"),
        "efficiency": eff.get("positive_work"),
        "efficiency_absolute_work": eff.get("absolute_work"),
        "pump_mean_power_W": s.get("pump", {}).get("mean_power_W"),
        "useful_mean_power_W": s.get("useful", {}).get("positive_mean_power_W"),
        "useful_net_mean_power_W": s.get("useful", {}).get("mean_power_W"),
        "rms_tracking_error_m": rms[worst] if worst else None,
        "rms_tracking_error_worst_cylinder": worst,
        "rms_tracking_error_mean_m": float(np.mean(list(rms.values()))) if rms else None,
        "max_tracking_error_m": max((v.get("max_tracking_error_m") or 0.0) for v in cyl.values()) if cyl else None,
        "peak_chamber_pressure_Pa": max(peaks) if peaks else None,
        "min_chamber_pressure_Pa": min(mins) if mins else None,
        "min_supply_pressure_Pa": s.get("pump", {}).get("min_supply_pressure_Pa"),
        "max_supply_pressure_Pa": s.get("pump", {}).get("max_supply_pressure_Pa"),
        "pressure_setpoint_Pa": _scenario_of(run).get("hydraulics", {}).get("pressure_setpoint"),
        "energy_ledger_J": s.get("energy_ledger_J"),
        "balance_rms_fraction_of_weight": (s.get("balance_assistance") or {}).get("rms_fraction_of_weight"),
        "energy_balance_residual": s.get("energy_balance_residual"),
        "sim_time_s": s.get("sim_time_s"),
        "wall_time_s": s.get("wall_time_s"),
        "run": str(run.path),
    }
    t = run.time - run.time[0]
    ps = run.channels.get("supply_pressure")
    out["min_supply_pressure_after_skip_Pa"] = float(ps[t >= LOAD_SKIP_S].min()) \
        if ps is not None and (t >= LOAD_SKIP_S).any() else None
    out["efficiency_timeseries"] = windowed_efficiency(run, 0.0, float(t[-1]))["efficiency"]
    if mode == "standup":
        period = float(_scenario_of(run).get("motion", {}).get("period", 3.0))
        half = 0.5 * period
        out["period_s"] = period
        out["rise_half"] = windowed_efficiency(run, 0.0, min(half, float(t[-1])))
        out["lowering_half"] = windowed_efficiency(run, half, float(t[-1])) if t[-1] > half else None
    return out


def integrator_agreement(fixed, merson):
    """Max |fixed - merson| of cylinder forces, chamber pressures and spool positions, each normalised by the range
    of that quantity over all ten cylinders in the fixed-step run (the production integrator, rosw by default;
    criterion < 0.5 %); also per channel and supply."""
    n = min(len(fixed.time), len(merson.time))
    if np.abs(fixed.time[:n] - merson.time[:n]).max() > 1e-9:
        raise ValueError("fixed-step and merson runs are not sampled at the same times")
    out = {"limit": INTEGRATOR_LIMIT, "quantities": {}}
    groups = {"force": ["force"], "pressure": ["p_a", "p_b"], "spool": ["spool"]}
    for g, suffixes in groups.items():
        a = np.array([fixed.channel(f"{c}.{s}")[:n] for c in fixed.cylinders for s in suffixes])
        b = np.array([merson.channel(f"{c}.{s}")[:n] for c in fixed.cylinders for s in suffixes])
        d = np.abs(a - b)
        rng = float(a.max() - a.min())
        per = d.max(axis=1) / np.maximum(a.max(axis=1) - a.min(axis=1), 1e-300)
        names = [f"{c}.{s}" for c in fixed.cylinders for s in suffixes]
        k = int(np.argmax(d.max(axis=1)))
        out["quantities"][g] = {"max_abs_diff": float(d.max()), "range": rng,
                                "normalised": float(d.max() / rng) if rng > 0 else None,
                                "worst_channel": names[k],
                                "time_of_max_s": float(fixed.time[int(np.argmax(d[k]))]),
                                "worst_per_channel_normalised": float(per.max()),
                                "worst_per_channel": names[int(np.argmax(per))]}
    ps_a, ps_b = fixed.channel("supply_pressure")[:n], merson.channel("supply_pressure")[:n]
    out["quantities"]["supply_pressure"] = {"max_abs_diff": float(np.abs(ps_a - ps_b).max()),
                                            "relative_to_mean": float(np.abs(ps_a - ps_b).max() / ps_a.mean())}
    ea = fixed.summary.get("efficiency", {}).get("positive_work")
    eb = merson.summary.get("efficiency", {}).get("positive_work")
    out["efficiency_fixed"], out["efficiency_merson"] = ea, eb
    out["efficiency_relative_diff"] = abs(ea - eb) / abs(ea) if ea and eb is not None else None
    norm = [q["normalised"] for k, q in out["quantities"].items() if k != "supply_pressure"]
    out["max_normalised"] = max(v for v in norm if v is not None) if norm else None
    out["ok"] = bool(out["max_normalised"] is not None and out["max_normalised"] < INTEGRATOR_LIMIT)
    out["wall_time_s"] = {"fixed": fixed.summary.get("wall_time_s"), "merson": merson.summary.get("wall_time_s")}
    return out


def findings(modes):
    """The paper's qualitative findings, per mode and per variant (prescribed, body): yes/no with numbers."""
    out = {}
    for variant in ("prescribed", "body"):
        e = {m: (modes[m][variant] or {}).get("efficiency") for m in modes}
        for mode in modes:
            r = modes[mode][variant]
            f = {}
            if r is None or r.get("status") != "ok":
                f["traces_input"] = {"holds": None, "note": "run not available"}
                f["efficiency_in_paper_range"] = {"holds": None, "note": "run not available"}
            else:
                rms = r["rms_tracking_error_m"]
                f["traces_input"] = {"holds": bool(rms is not None and rms < TRACKING_LIMIT_M),
                                     "worst_rms_tracking_error_m": rms, "limit_m": TRACKING_LIMIT_M}
                lo, hi = PAPER[mode]["efficiency_range"]
                eff = r["efficiency"]
                f["efficiency_in_paper_range"] = {
                    "holds": bool(eff is not None and eff >= lo and (hi is None or eff <= hi)),
                    "efficiency": eff, "paper_range": [lo, hi]}
            es, ew = e.get("standup"), e.get("walk")
            f["mode1_more_efficient_than_mode2"] = {
                "holds": None if es is None or ew is None else bool(es > ew), "standup": es, "walk": ew}
            out.setdefault(mode, {})[variant] = f
    return out


# =============================================================================================================
# running
# =============================================================================================================
def _log(progress, msg):
    if progress:
        print(msg, flush=True)


def source_fingerprint():
    """sha256 (16 hex) of the simulator's sources, models and scenarios: tells a reused run made by other code."""
    import hashlib

    h = hashlib.sha256()
    files = sorted(p for p in (REPO / "exo_mj").rglob("*.py") if p.name not in ("compare.py", "cli.py"))
    files += sorted((REPO / "models").glob("*")) + sorted((REPO / "scenarios").glob("*.toml"))
    for f in files:
        if f.is_file():
            h.update(str(f.relative_to(REPO)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


MANIFEST = "paper-manifest.json"


def _manifest(runs_dir):
    f = Path(runs_dir) / MANIFEST
    try:
        return json.loads(f.read_text()) if f.is_file() else {}
    except (OSError, json.JSONDecodeError):
        return {}


def _note_run(runs_dir, name, fingerprint):
    m = _manifest(runs_dir)
    m[name] = {"source_fingerprint": fingerprint, "written": time.strftime("%Y-%m-%d %H:%M:%S")}
    _write_text(Path(runs_dir) / MANIFEST, json.dumps(m, indent=1))


def ensure_run(name, scenario, sets, runs_dir, reuse=False, progress=True, fingerprint=None):
    """Run ``scenario`` (with ``sets``) into ``runs_dir/name`` unless ``reuse`` and a bundle is there.
    Returns a record {name, path, status, reused, error, wall_s}; never raises for a failed simulation."""
    from exo_mj import runner
    from exo_mj import scenario as scn

    path = Path(runs_dir) / name
    rec = {"name": name, "scenario": scenario, "set": list(sets), "path": str(path), "reused": False,
           "error": None, "wall_s": None}
    if reuse and (path / "summary.json").is_file() and (path / "timeseries.npz").is_file():
        try:
            s = json.loads((path / "summary.json").read_text())
            made_by = _manifest(runs_dir).get(name, {}).get("source_fingerprint")
            rec.update(status=s.get("status"), reused=True, error=s.get("error"), source_fingerprint=made_by,
                       stale=None if made_by is None or fingerprint is None else made_by != fingerprint)
            return rec
        except (OSError, json.JSONDecodeError):
            pass
    src = REPO / scenario
    t0 = time.perf_counter()
    try:
        sc = scn.load(src, list(sets) + ["video.enabled=false"])
        sc["_source"] = str(src)
        summary, _, _ = runner.run_scenario(sc, path, force=True, video=False, progress=progress)
        rec.update(status=summary.get("status"), error=summary.get("error"), source_fingerprint=fingerprint,
                   stale=False)
        _note_run(runs_dir, name, fingerprint)
    except Exception as exc:  # a run that cannot start (e.g. no static equilibrium) is reported, not fatal
        rec.update(status="failed", error=f"{type(exc).__name__}: {exc}")
        if path.exists():  # never report a stale bundle of an earlier invocation
            shutil.rmtree(path, ignore_errors=True)
    rec["wall_s"] = time.perf_counter() - t0
    _log(progress, f"  {name}: {rec['status']} ({rec['wall_s']:.1f} s)" + (f" - {rec['error']}" if rec["error"]
                                                                           and rec["status"] != "ok" else ""))
    return rec


def _load(rec):
    if rec is None or rec.get("status") not in ("ok",):
        return None
    return load_run(rec["path"])


# =============================================================================================================
# figures
# =============================================================================================================
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path):
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=100)
    os.replace(tmp, path)
    _plt().close(fig)
    return path


def fig_loads(path, mode, prescribed, body):
    """Overlay of the cylinder force histories of the prescribed and body runs, 10 subplots (type x side)."""
    plt = _plt()
    types = ("hip", "knee", "ankle", "shoulder", "elbow")
    fig, axes = plt.subplots(5, 2, figsize=(11, 12), sharex=False, layout="constrained")
    paper = paper_loads(mode)
    for r, typ in enumerate(types):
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
            if r == 4:
                ax.set_xlabel("time [s]")
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.suptitle(f"Cylinder force (+ extends), {MODE_TITLE[mode]}: prescribed load vs body-derived load")
    return _save(fig, path)


def fig_power(path, mode, prescribed, body):
    """Pump power and useful power (paper Figs. 18 / 23) of the prescribed and the body run."""
    plt = _plt()
    runs = [(k, r) for k, r in (("prescribed", prescribed), ("body", body)) if r is not None]
    fig, axes = plt.subplots(max(len(runs), 1), 1, figsize=(9, 3.2 * max(len(runs), 1)), squeeze=False,
                             layout="constrained")
    for ax, (k, r) in zip(axes[:, 0], runs):
        t = r.time
        pos = sum(np.maximum(r.channel(f"{c}.useful_power"), 0.0) for c in r.cylinders)
        ax.plot(t, r.channel("pump_power") / 1e3, "C3", lw=1.2, label="pump power")
        ax.plot(t, pos / 1e3, "C2", lw=1.0, label="useful power (sum of positive)")
        ax.plot(t, r.channel("useful_power") / 1e3, "C2", lw=0.7, ls=":", label="useful power (net)")
        ax.set_title(f"{k}: {r.path.name}, efficiency {_pct(r.summary.get('efficiency', {}).get('positive_work'))}",
                     fontsize=9)
        ax.set_ylabel("power [kW]")
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"Pump and useful power, {MODE_TITLE[mode]} (paper Fig. {18 if mode == 'standup' else 23})")
    return _save(fig, path)


def fig_sweep(path, sweeps):
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    for i, (name, rows) in enumerate(sweeps.items()):
        mode = "standup" if "standup" in name else "walk"
        p = [r["setpoint_bar"] for r in rows if r["efficiency"] is not None]
        e = [r["efficiency"] * 100 for r in rows if r["efficiency"] is not None]
        a1.plot(p, e, "-", color=f"C{i}", lw=1)
        for r in rows:
            if r["efficiency"] is None:
                continue
            a1.plot(r["setpoint_bar"], r["efficiency"] * 100, "o", color=f"C{i}",
                    mfc=f"C{i}" if r["kept"] else "none")
            if r["rms_tracking_error_m"] is not None:
                a2.plot(r["setpoint_bar"], r["rms_tracking_error_m"] * 1e3, "o", color=f"C{i}",
                        mfc=f"C{i}" if r["kept"] else "none")
        a2.plot([r["setpoint_bar"] for r in rows if r["rms_tracking_error_m"] is not None],
                [r["rms_tracking_error_m"] * 1e3 for r in rows if r["rms_tracking_error_m"] is not None],
                "-", color=f"C{i}", lw=1, label=name)
        a1.axhline(PAPER[mode]["efficiency"] * 100, color=f"C{i}", ls="--", lw=0.8,
                   label=f"{name} (paper {PAPER[mode]['efficiency'] * 100:.0f} %)")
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


# =============================================================================================================
# report document: a list of blocks rendered to markdown and to self-contained html
# =============================================================================================================
def _pct(x, nd=1):
    return "n/a" if x is None else f"{x * 100:.{nd}f} %"


def _kw(x):
    return "n/a" if x is None else f"{x / 1e3:.2f} kW"


def _mm(x):
    return "n/a" if x is None else f"{x * 1e3:.2f} mm"


def _bar(x):
    return "n/a" if x is None else f"{x / BAR:.1f} bar"


def _kn(x):
    return "n/a" if x is None else f"{x / 1e3:.3f}"


def _num(x, fmt="{:.2f}"):
    return "n/a" if x is None else fmt.format(x)


def _yn(h):
    return "n/a" if h is None else ("yes" if h else "no")


def render_markdown(blocks):
    out = []
    for b in blocks:
        kind = b[0]
        if kind == "h":
            out.append("#" * b[1] + " " + b[2])
        elif kind == "p":
            out.append(b[1])
        elif kind == "ul":
            out.append("\n".join(f"- {x}" for x in b[1]))
        elif kind == "table":
            head, rows = b[1], b[2]
            out.append("| " + " | ".join(head) + " |\n|" + "|".join("---" for _ in head) + "|\n"
                       + "\n".join("| " + " | ".join(str(c) for c in r) + " |" for r in rows))
        elif kind == "img":
            out.append(f"![{b[2]}]({b[1]})\n\n*{b[2]}*")
        elif kind == "code":
            out.append("```\n" + b[1] + "\n```")
    return "\n\n".join(out) + "\n"


def _inline_md(text):
    """Escape text for html; `code` spans become <code>."""
    parts = html.escape(text).split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


def render_html(blocks, base_dir, title):
    body = []
    for b in blocks:
        kind = b[0]
        if kind == "h":
            body.append(f"<h{b[1]}>{_inline_md(b[2])}</h{b[1]}>")
        elif kind == "p":
            body.append(f"<p>{_inline_md(b[1])}</p>")
        elif kind == "ul":
            body.append("<ul>" + "".join(f"<li>{_inline_md(x)}</li>" for x in b[1]) + "</ul>")
        elif kind == "table":
            head = "".join(f"<th>{_inline_md(str(h))}</th>" for h in b[1])
            rows = "".join("<tr>" + "".join(f"<td>{_inline_md(str(c))}</td>" for c in r) + "</tr>" for r in b[2])
            body.append(f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
        elif kind == "img":
            f = Path(base_dir) / b[1]
            if f.is_file():
                data = base64.b64encode(f.read_bytes()).decode("ascii")
                body.append(f'<figure><img alt="{html.escape(b[2])}" src="data:image/png;base64,{data}">'
                            f"<figcaption>{_inline_md(b[2])}</figcaption></figure>")
            else:
                body.append(f"<p><em>missing figure {html.escape(b[1])}</em></p>")
        elif kind == "code":
            body.append(f"<pre>{html.escape(b[1])}</pre>")
    css = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}"
           "table{border-collapse:collapse;margin:1em 0;font-size:0.9em}td,th{border:1px solid #bbb;padding:3px 6px;"
           "text-align:right}th{background:#eee}td:first-child{text-align:left}img{max-width:100%}"
           "figcaption{font-style:italic;font-size:0.9em}code,pre{background:#f4f4f4}")
    return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>"
            f"<style>{css}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


def table_b_rows(modes):
    rows = []
    for mode, d in modes.items():
        for variant in ("paper", "prescribed", "body"):
            r = d[variant]
            if variant == "paper":
                lo, hi = PAPER[mode]["efficiency_range"]
                eff = (f">= {lo * 100:.0f} %" if hi is None else f"~{r['efficiency'] * 100:.0f} % (30-40 %)")
                rows.append([f"{MODE_TITLE[mode]}", "paper", eff, "n/a", "n/a", "n/a", "n/a", "n/a", "n/a",
                             "n/a", "210 bar (setting)"])
                continue
            if r is None:
                st = (d.get(variant + "_failure") or {}).get("status") or "failed"
                rows.append([MODE_TITLE[mode], f"{variant} ({MODE_RUNS[mode][variant]})", f"run {st}", "", "", "",
                             "", "", "", "", ""])
                continue
            rows.append([MODE_TITLE[mode], f"{variant} ({MODE_RUNS[mode][variant]})", _pct(r["efficiency"]),
                         _kw(r["pump_mean_power_W"]), _kw(r["useful_mean_power_W"]),
                         f"{_mm(r['rms_tracking_error_m'])} ({r['rms_tracking_error_worst_cylinder']})",
                         _mm(r["rms_tracking_error_mean_m"]), _bar(r["peak_chamber_pressure_Pa"]),
                         _bar(r["min_chamber_pressure_Pa"]),
                         f"{_bar(r['min_supply_pressure_Pa'])} ({_bar(r['min_supply_pressure_after_skip_Pa'])} "
                         f"after {LOAD_SKIP_S:g} s)",
                         _bar(r["max_supply_pressure_Pa"])])
    return rows


TABLE_B_HEAD = ["mode", "source", "efficiency", "pump mean power", "useful mean power (positive)",
                "RMS tracking, worst", "RMS tracking, mean", "peak chamber p", "min chamber p", "min supply p",
                "max supply p"]


def headline(comp):
    """A plain-text version of Table B for the terminal."""
    lines = [f"{'mode':<20} {'source':<26} {'efficiency':>11} {'pump':>9} {'useful+':>9} {'RMS worst':>10}"]
    for mode, d in comp["modes"].items():
        for variant in ("paper", "prescribed", "body"):
            r = d[variant]
            if variant == "paper":
                eff = ">= 50 %" if mode == "standup" else "~30 %"
                lines.append(f"{MODE_TITLE[mode]:<20} {'paper':<26} {eff:>11} {'':>9} {'':>9} {'':>10}")
            elif r is None:
                st = (d.get(variant + "_failure") or {}).get("status") or "failed"
                lines.append(f"{MODE_TITLE[mode]:<20} {variant + ' (' + MODE_RUNS[mode][variant] + ')':<26} "
                             f"{st:>11}")
            else:
                lines.append(f"{MODE_TITLE[mode]:<20} {variant + ' (' + MODE_RUNS[mode][variant] + ')':<26} "
                             f"{_pct(r['efficiency']):>11} {_kw(r['pump_mean_power_W']):>9} "
                             f"{_kw(r['useful_mean_power_W']):>9} {_mm(r['rms_tracking_error_m']):>10}")
    ia = comp.get("integrator_agreement") or {}
    if ia.get("max_normalised") is not None:
        lines.append(f"{ia.get('integrator', 'fixed step')} vs merson: max normalised difference {ia['max_normalised'] * 100:.3f} % "
                     f"(limit 0.5 %), efficiency differs by {ia['efficiency_relative_diff'] * 100:.3f} %")
    return "\n".join(lines)


# =============================================================================================================
# explanations (each backed by a saved run)
# =============================================================================================================
def _ledger_shares(m):
    L = (m or {}).get("energy_ledger_J") or {}
    e = L.get("pump_energy")
    if not e:
        return None
    thr = sum(L.get(k, 0.0) for k in ("throttling_PA", "throttling_AT", "throttling_PB", "throttling_BT"))
    return {"throttling": thr / e, "pilot": L.get("pilot_loss", 0.0) / e, "leakage": L.get("leakage_loss", 0.0) / e,
            "regulator": L.get("regulator_loss", 0.0) / e, "friction": L.get("cylinder_friction_work", 0.0) / e,
            "useful_net": L.get("useful_work", 0.0) / e}


def explanations(modes, loads, sweeps, runs_rel, valve=None, path_abs=None):
    """Sentences for every difference > 20 % from the paper, each naming the run(s) that back it."""
    out = []
    path_abs = path_abs or {}
    for mode in modes:
        paper_eff = PAPER[mode]["efficiency"]
        for variant in ("prescribed", "body"):
            r = modes[mode][variant]
            name = MODE_RUNS[mode][variant]
            if r is None:
                continue
            eff = r["efficiency"]
            if eff is None or abs(eff - paper_eff) <= DIFF_LIMIT * paper_eff:
                continue
            sh = _ledger_shares(r)
            txt = [f"{MODE_TITLE[mode]}, {variant} run `{runs_rel[name]}`: efficiency {_pct(eff)} against the "
                   f"paper's {paper_eff * 100:.0f} % ({(eff / paper_eff - 1) * 100:+.0f} %)."]
            if sh:
                txt.append(f"Its energy ledger puts {_pct(sh['throttling'], 0)} of the pump energy into valve "
                           f"throttling and {_pct(sh['pilot'], 0)} into the pilot stages (a constant flow at the "
                           f"{_bar(r['pressure_setpoint_Pa'])} supply, whatever the motion); the cylinders see "
                           f"peak chamber pressures of {_bar(r['peak_chamber_pressure_Pa'])} while the supply is held "
                           f"at {_bar(r['max_supply_pressure_Pa'])}.")
            if mode == "standup" and variant == "prescribed":
                need = [PAPER_STANDUP_LOAD_N[t] / C.cap_area(t) for t in PAPER_STANDUP_LOAD_N]
                txt.append(f"Holding the Table-3 loads alone needs {min(need) / BAR:.0f}-{max(need) / BAR:.0f} bar "
                           f"on the cap side (force / cap area), so most of the 210 bar is dropped across the "
                           f"valve edges.")
            rows = sweeps.get(name)
            if rows:
                kept = [x for x in rows if x["kept"]]
                best = max(kept, key=lambda x: x["efficiency"] or 0) if kept else None
                dropped = [x for x in rows if not x["kept"]]
                if best is not None and best["setpoint_bar"] < 210:
                    rise = (f", {_pct(best['efficiency_rise_half'])} over the rise alone"
                            if best.get("efficiency_rise_half") is not None else "")
                    txt.append(f"Lowering the regulator setting (the paper's own proposal) raises it: "
                               f"{_pct(best['efficiency'])} at {best['setpoint_bar']:.0f} bar{rise} (run "
                               f"`{best['run_rel']}`, worst RMS tracking {_mm(best['rms_tracking_error_m'])}).")
                if dropped:
                    txt.append("Dropped (status not ok or tracking RMS >= 2 mm): " + ", ".join(
                        f"{x['setpoint_bar']:.0f} bar ({_pct(x['efficiency'])}, {_mm(x['rms_tracking_error_m'])}, "
                        f"{x['status']})" for x in dropped) + ".")
            if mode == "standup" and r.get("rise_half") and r["rise_half"].get("efficiency") is not None:
                rh, lh = r["rise_half"], r.get("lowering_half") or {}
                txt.append(f"Half of mode 1 is lowering, where the loads do the work: over the rise alone "
                           f"(t < {r['period_s'] / 2:.2f} s) the efficiency is {_pct(rh['efficiency'])}, over the "
                           f"lowering {_pct(lh.get('efficiency'))} (from the time series of `{runs_rel[name]}`).")
            if mode == "walk" and variant == "prescribed" and sh:
                txt.append(f"With the paper's loads taken literally (a sine load in phase with a sine position), load "
                           f"and velocity are 90 degrees apart, so the load does no net work over a cycle: the net "
                           f"useful work is {_pct(sh['useful_net'])} of the pump energy and the cylinder friction "
                           f"alone is {_pct(sh['friction'])}; only the positive quarter-cycles count as useful.")
                L = loads.get("walk", {})
                ratios = [L[c]["prescribed"]["rms_N"] / L[c]["paper"]["rms_N"] for c in L
                          if L[c]["prescribed"] and L[c]["paper"]["rms_N"]]
                if ratios:
                    txt.append(f"The rod inertia (lumped masses from the body) works against the load: the cylinder "
                               f"force RMS is {min(ratios):.2f}-{max(ratios):.2f} x the paper's load RMS.")
            if variant == "body":
                ba = r.get("balance_rms_fraction_of_weight")
                txt.append("The body-driven loads are not Table 3's constants (Table A): they change sign and are "
                           "smaller on average"
                           + (f", and the wearer's balance spring carries an RMS {_pct(ba, 0)} of the weight"
                              if ba is not None else "")
                           + ", so less of the pump power becomes positive cylinder work.")
            out.append({"mode": mode, "variant": variant, "topic": "efficiency", "ours": eff, "paper": paper_eff,
                        "backed_by": [runs_rel[name]] + ([x["run_rel"] for x in (rows or [])]), "text": " ".join(txt)})
    # runs that did not complete: what the partial bundle shows
    for mode in modes:
        for variant in ("prescribed", "body"):
            fail = modes[mode].get(variant + "_failure")
            if not fail:
                continue
            name = fail["run"]
            txt = f"{MODE_TITLE[mode]}, {variant} run `{name}` did not complete ({fail['status']}): {fail['error']}."
            path = runs_rel.get(name)
            part = None
            try:
                part = load_run(Path(path_abs[name])) if path_abs.get(name) else None
            except Exception:
                part = None
            if part is not None:
                dv = part.summary.get("divergence") or {}
                c = dv.get("drive")
                if c and f"{c}.force" in part.channels:
                    f = part.channels[f"{c}.force"]
                    typ = C.CYLINDER_TYPE.get(c)
                    cap = C.max_extend_force(typ) if typ else None
                    k = int(np.argmax(np.abs(f)))
                    txt += (f" In the partial bundle `{path}` the body demands up to {abs(f[k]) / 1e3:.1f} kN from "
                            f"{c} (at t = {part.time[k]:.3f} s)"
                            + (f", beyond its cap-side force at 210 bar ({cap / 1e3:.1f} kN)" if cap else "")
                            + f"; warnings: {part.summary.get('warnings') or 'none'}.")
            out.append({"mode": mode, "variant": variant, "topic": "run_failed", "backed_by": [path], "text": txt})
    # servo-valve step against the reference curve
    if valve is not None:
        bad = []
        for p, a, b in zip(valve["supply_bar"], valve["t63_s"], valve["t90_s"]):
            ref = valve["reference"].get(str(int(round(p))))
            if ref and a and abs(a / ref["t63_s"] - 1) > DIFF_LIMIT:
                bad.append((p, a, ref["t63_s"]))
        if bad:
            ps = np.array(valve["supply_bar"], float)
            t63 = np.array(valve["t63_s"], float)
            tref = np.array([valve["reference"][str(int(round(p)))]["t63_s"] for p in ps])
            k_ours = float(np.polyfit(np.log(ps), np.log(t63), 1)[0])
            k_ref = float(np.polyfit(np.log(ps), np.log(tref), 1)[0])
            q = valve.get("pilot_flow_m3s")
            kq = float(np.polyfit(np.log(ps), np.log(q), 1)[0]) if q else None
            out.append({"mode": None, "variant": "valve", "topic": "valve_step",
                        "backed_by": ["valve_step/valve_step.json"],
                        "text": "Servo-valve step: t63 differs by more than 20 % from the reference at "
                                + ", ".join(f"{p:.0f} bar ({a * 1e3:.2f} vs {r * 1e3:.2f} ms)" for p, a, r in bad)
                                + f". The reference t63 scales as p^{k_ref:.2f} (a spool speed proportional to the "
                                  f"sqrt(p) pilot flow), ours as p^{k_ours:.2f}"
                                + (f" although our pilot flow does scale as p^{kq:.2f}" if kq is not None else "")
                                + ": part of our step time does not shorten with pressure "
                                  "(valve_step/valve_step.json)."})
    # loads: prescribed vs paper (should agree) and body vs prescribed (differ)
    for mode, L in loads.items():
        big = []
        for c, row in L.items():
            if row["body"] is None or row["prescribed"] is None:
                continue
            r = row["ratio"]["rms"]
            if r is not None and abs(r - 1) > DIFF_LIMIT:
                big.append((c, r))
        if big:
            body_name = MODE_RUNS[mode]["body"]
            out.append({"mode": mode, "variant": "body", "topic": "loads",
                        "backed_by": [runs_rel[MODE_RUNS[mode]["prescribed"]], runs_rel[body_name]],
                        "text": f"{MODE_TITLE[mode]}: the body-derived cylinder force RMS differs by more than 20 % "
                                f"from the prescribed one on {len(big)} of 10 cylinders (ratio body/prescribed "
                                + ", ".join(f"{c} {r:.2f}" for c, r in big)
                                + "): the body's loads follow the posture, the wearer's balance assistance and the "
                                  "foot contacts, the paper's are constants (mode 1) or a fixed sine (mode 2)."})
    return out


# =============================================================================================================
# the report
# =============================================================================================================
def paper_report(out_dir, runs_dir=None, reuse=False, progress=True):
    """Run (or reuse) the runs, compare with the paper, write report.md/html, comparison.json, figures/*.png.
    Returns the comparison dict (the content of comparison.json)."""
    t_start = time.perf_counter()
    out = Path(out_dir)
    runs_dir = Path(runs_dir) if runs_dir is not None else out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    _log(progress, f"runs into {runs_dir}")
    fp = source_fingerprint()
    recs = {n: ensure_run(n, s, sets, runs_dir, reuse, progress, fp) for n, (s, sets) in RUNS.items()}
    sweep_recs = {}
    for base in SWEEP_RUNS:
        sweep_recs[base] = {}
        for p in SWEEP_BAR[base]:
            if p == 210:
                sweep_recs[base][p] = recs[base]
            else:
                sweep_recs[base][p] = ensure_run(f"sweep/{base}_p{p}", RUNS[base][0],
                                                 [f"hydraulics.pressure_setpoint={p * BAR:.1f}"], runs_dir, reuse,
                                                 progress, fp)
    valve = valve_step(out / "valve_step")
    return build_report(out, recs, sweep_recs, valve, t_start=t_start, fingerprint=fp)


def valve_step(out_dir):
    """The servo-valve step at 70/140/210 bar (paper Fig. 12) with the reference curve's t63/t90."""
    from exo_mj import benches

    vs = benches.valve_step_report(out_dir, (70, 140, 210))
    ref = {}
    for p, curve in benches.REFERENCE_STEP_PCT.items():
        ref[str(p)] = {"t63_s": float(np.interp(63.0, curve, benches.REFERENCE_STEP_MS)) * 1e-3,
                       "t90_s": float(np.interp(90.0, curve, benches.REFERENCE_STEP_MS)) * 1e-3}
    return {"supply_bar": [p / BAR for p in vs["supply_pressures_Pa"]], "t63_s": vs["t63_s"], "t90_s": vs["t90_s"],
            "pilot_flow_m3s": vs.get("pilot_flow_m3s"), "reference": ref,
            "png_source": str(Path(out_dir) / "valve_step.png"), "png": "figures/valve_step.png"}


def record_for(name, path, scenario="", sets=()):
    """A run record (as :func:`ensure_run` returns) for an existing bundle, or a 'missing' one."""
    path = Path(path)
    rec = {"name": name, "scenario": scenario, "set": list(sets), "path": str(path), "reused": True,
           "error": None, "wall_s": None, "status": "missing"}
    f = path / "summary.json"
    if f.is_file():
        s = json.loads(f.read_text())
        rec.update(status=s.get("status"), error=s.get("error"))
    else:
        rec["error"] = "no bundle"
    return rec


def build_report(out_dir, recs, sweep_recs=None, valve=None, t_start=None, fingerprint=None):
    """Write the report from saved runs. ``recs``: run name -> record (keys of :data:`RUNS`; missing names count
    as not run); ``sweep_recs``: base run -> {setting bar: record}; ``valve``: :func:`valve_step` data or None."""
    t_start = time.perf_counter() if t_start is None else t_start
    out = Path(out_dir)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    recs = {n: recs.get(n) or {"name": n, "scenario": RUNS[n][0], "set": RUNS[n][1], "path": "", "reused": False,
                               "error": "not run", "wall_s": None, "status": "missing"} for n in RUNS} | \
        {n: r for n, r in recs.items() if n not in RUNS}

    def rel(p):
        if not p:
            return ""
        p = Path(p)
        try:
            return str(p.resolve().relative_to(out.resolve()))
        except ValueError:
            return str(p)

    runs_rel = {n: rel(r["path"]) for n, r in recs.items()}
    data = {n: _load(r) for n, r in recs.items()}

    sweeps = {}
    for base, by_p in (sweep_recs or {}).items():
        rows = []
        for p, rec in sorted(by_p.items(), reverse=True):
            run = _load(rec)
            m = mode_metrics(run, "standup" if "standup" in base else "walk") if run is not None else None
            row = {"setpoint_bar": float(p), "status": rec["status"], "run": rec["path"], "run_rel": rel(rec["path"]),
                   "efficiency": m and m["efficiency"], "pump_mean_power_W": m and m["pump_mean_power_W"],
                   "useful_mean_power_W": m and m["useful_mean_power_W"],
                   "rms_tracking_error_m": m and m["rms_tracking_error_m"],
                   "min_supply_pressure_Pa": m and m["min_supply_pressure_Pa"],
                   "peak_chamber_pressure_Pa": m and m["peak_chamber_pressure_Pa"]}
            if m and "rise_half" in m:
                row["efficiency_rise_half"] = (m["rise_half"] or {}).get("efficiency")
            row["kept"] = bool(rec["status"] == "ok" and m and m["rms_tracking_error_m"] is not None
                               and m["rms_tracking_error_m"] < TRACKING_LIMIT_M)
            rows.append(row)
        sweeps[base] = rows

    modes, loads = {}, {}
    for mode, pair in MODE_RUNS.items():
        pr, bo = data[pair["prescribed"]], data[pair["body"]]
        paper = {k: PAPER[mode][k] for k in ("efficiency", "pump_mean_power_W", "useful_mean_power_W",
                                             "rms_tracking_error_m")}
        paper["efficiency_range"] = PAPER[mode]["efficiency_range"]
        paper["statement"] = PAPER[mode]["statement"]
        modes[mode] = {"paper": paper, "prescribed": mode_metrics(pr, mode), "body": mode_metrics(bo, mode)}
        for v in ("prescribed", "body"):
            if modes[mode][v] is None:
                r = recs[pair[v]]
                modes[mode][v + "_failure"] = {"run": r["name"], "status": r["status"], "error": r["error"]}
        loads[mode] = load_table(pr, bo, mode)

    ia = None
    if data["paper_standup"] is not None and data["paper_standup_merson"] is not None:
        ia = integrator_agreement(data["paper_standup"], data["paper_standup_merson"])
        ia["runs"] = [runs_rel["paper_standup"], runs_rel["paper_standup_merson"]]
        ia["integrator"] = data["paper_standup"].summary.get("hydraulic_integrator", "fixed step")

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
    for n in ("paper_standup", "paper_walk"):
        src = Path(recs[n]["path"] or ".") / "plots" / "displacement.png"
        if data[n] is not None and src.is_file():
            shutil.copyfile(src, fig_dir / f"displacement_{n}.png")
            figs[f"displacement_{n}"] = fig_dir / f"displacement_{n}.png"

    fnd = findings({m: {"prescribed": modes[m]["prescribed"], "body": modes[m]["body"]} for m in modes})
    expl = explanations(modes, loads, sweeps, runs_rel, valve, {n: r["path"] for n, r in recs.items()})
    comp = {"modes": modes, "loads": loads, "integrator_agreement": ia, "sweeps": sweeps, "findings": fnd,
            "explanations": expl, "valve_step": valve,
            "runs": {n: {**r, "path_rel": runs_rel[n]} for n, r in recs.items()},
            "sweep_runs": {b: {str(p): {**r, "path_rel": rel(r["path"])} for p, r in d.items()}
                           for b, d in (sweep_recs or {}).items()},
            "source_fingerprint": fingerprint,
            "conventions": {"load_skip_s": LOAD_SKIP_S, "tracking_limit_m": TRACKING_LIMIT_M,
                            "integrator_limit": INTEGRATOR_LIMIT,
                            "efficiency": "positive useful work of all cylinders / pump energy (energy ledger)",
                            "rms_tracking_error_m": "worst cylinder", "force_sign": "+ extends (both runs)"}}
    comp["wall_time_s"] = time.perf_counter() - t_start
    blocks = report_blocks(comp, figs, out)
    _write_text(out / "report.md", render_markdown(blocks))
    _write_text(out / "report.html", render_html(blocks, out, "exo_mj against Borovin, Kostyuk, Seet 2004"))
    _write_text(out / "comparison.json", json.dumps(comp, indent=2, default=json_default, allow_nan=True))
    return comp


def _write_text(path, text):
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def report_blocks(comp, figs, out):
    modes, loads, sweeps = comp["modes"], comp["loads"], comp["sweeps"]
    runs = comp["runs"]
    B = [("h", 1, "exo_mj against the paper (Borovin, Kostyuk, Seet 2004, Keldysh preprint 79)"),
         ("p", "Reproduce with `exo-mj paper --out DIR` (add `--runs` to rebuild the report from the runs already in "
               "DIR/runs). Every number below is computed from the saved run bundles listed at the end. "
               "Efficiency = positive useful work of the ten cylinders / pump energy. Forces: the cylinder force "
               "channel `<cyl>.force` of both runs (+ extends); in the prescribed runs it balances the paper's load "
               "P_eo plus rod inertia and friction.")]
    stale = [r["name"] for r in list(runs.values()) + [x for d in comp.get("sweep_runs", {}).values()
                                                          for x in d.values()] if r.get("stale")]
    if stale:
        B.append(("p", "WARNING: these reused runs were made by other simulator sources than the current ones "
                       "(source fingerprint differs; rerun without `--runs`): " + ", ".join(f"`{n}`" for n in stale)))
    failed = [f"`{n}`: {r['status']} - {r['error']}" for n, r in runs.items() if r["status"] != "ok"]
    if failed:
        B.append(("p", "Runs that did not complete (their columns read n/a / run failed):"))
        B.append(("ul", failed))

    # findings
    B.append(("h", 2, "The paper's qualitative findings"))
    rows = []
    for mode, fv in comp["findings"].items():
        for variant, f in fv.items():
            t = f["traces_input"]
            e = f["efficiency_in_paper_range"]
            m12 = f["mode1_more_efficient_than_mode2"]
            lo, hi = PAPER[mode]["efficiency_range"]
            rng = f">= {lo * 100:.0f} %" if hi is None else f"{lo * 100:.0f}-{hi * 100:.0f} %"
            rows.append([MODE_TITLE[mode], variant,
                         f"{_yn(t['holds'])} (worst RMS {_mm(t.get('worst_rms_tracking_error_m'))} vs < 2 mm)",
                         f"{_yn(m12['holds'])} (mode 1 {_pct(m12['standup'])}, mode 2 {_pct(m12['walk'])})",
                         f"{_yn(e['holds'])} ({_pct(e.get('efficiency'))} vs {rng})"])
    B.append(("table", ["mode", "run", "(1) drives trace the input", "(2) mode 1 more efficient than mode 2",
                        "(3) efficiency in the paper's range"], rows))

    # table B
    B.append(("h", 2, "Table B: power, efficiency, tracking and pressures per mode"))
    B.append(("table", TABLE_B_HEAD, table_b_rows(modes)))
    extra = []
    for mode in modes:
        for v in ("prescribed", "body"):
            r = modes[mode][v]
            if r and r.get("rise_half"):
                extra.append(f"{MODE_TITLE[mode]}, {v}: efficiency over the rise (t < {r['period_s'] / 2:.2f} s) "
                             f"{_pct(r['rise_half']['efficiency'])}, over the lowering "
                             f"{_pct((r.get('lowering_half') or {}).get('efficiency'))}; whole run from the time "
                             f"series {_pct(r['efficiency_timeseries'])} (ledger {_pct(r['efficiency'])}); net useful "
                             f"mean power {_kw(r['useful_net_mean_power_W'])}.")
            elif r:
                extra.append(f"{MODE_TITLE[mode]}, {v}: whole run from the time series "
                             f"{_pct(r['efficiency_timeseries'])} (ledger {_pct(r['efficiency'])}); net useful mean "
                             f"power {_kw(r['useful_net_mean_power_W'])}.")
    B.append(("ul", extra))
    for mode in modes:
        if f"power_{mode}" in figs:
            B.append(("img", f"figures/power_{mode}.png", f"Pump and useful power, {MODE_TITLE[mode]}"))

    # explanations
    B.append(("h", 2, "Where we differ from the paper by more than 20 %, and why"))
    B.append(("ul", [e["text"] for e in comp["explanations"]] or ["no difference above 20 %"]))
    B.append(("h", 3, "Sweep of the pump regulator setting (hydraulics.pressure_setpoint)"))
    rows = []
    for base, rs in sweeps.items():
        for r in rs:
            rows.append([base, f"{r['setpoint_bar']:.0f}", r["status"], _pct(r["efficiency"]),
                         _pct(r.get("efficiency_rise_half")) if "standup" in base else "",
                         _kw(r["pump_mean_power_W"]), _mm(r["rms_tracking_error_m"]),
                         _bar(r["min_supply_pressure_Pa"]), "yes" if r["kept"] else "no", f"`{r['run_rel']}`"])
    B.append(("table", ["run", "setting [bar]", "status", "efficiency", "efficiency, rise half", "pump mean power",
                        "worst RMS tracking", "min supply p", "kept", "bundle"], rows))
    B.append(("p", "Kept: status ok and worst RMS tracking < 2 mm. Reproduce one point with `exo-mj run "
                   "scenarios/paper_standup.toml --set hydraulics.pressure_setpoint=120e5 --out DIR --no-video`."))
    if "efficiency_sweep" in figs:
        B.append(("img", "figures/efficiency_sweep.png", "Efficiency and tracking against the regulator setting"))

    # table A
    B.append(("h", 2, "Table A: prescribed loads against body-derived loads"))
    B.append(("p", f"Cylinder force statistics over t >= {LOAD_SKIP_S} s, kN (mean, peak = max |F|, RMS). "
                   "Paper: Table 3 constants in mode 1; sine amplitude A in mode 2 (mean 0, peak A, RMS A/sqrt 2). "
                   "Ratio = body / prescribed (mean ratio left out where the prescribed mean is ~0)."))
    for mode, L in loads.items():
        B.append(("h", 3, f"{MODE_TITLE[mode]}: {MODE_RUNS[mode]['prescribed']} vs {MODE_RUNS[mode]['body']}"))
        rows = []
        for c, row in L.items():
            p, b, pa, ra = row["prescribed"] or {}, row["body"] or {}, row["paper"], row["ratio"] or {}
            rows.append([c, f"{_kn(pa['mean_N'])} / {_kn(pa['peak_N'])} / {_kn(pa['rms_N'])}",
                         f"{_kn(p.get('mean_N'))} / {_kn(p.get('peak_N'))} / {_kn(p.get('rms_N'))}",
                         f"{_kn(b.get('mean_N'))} / {_kn(b.get('peak_N'))} / {_kn(b.get('rms_N'))}",
                         f"{_num(ra.get('mean'))} / {_num(ra.get('peak'))} / {_num(ra.get('rms'))}"])
        B.append(("table", ["cylinder", "paper mean/peak/RMS", "prescribed (ours) mean/peak/RMS",
                            "body mean/peak/RMS", "ratio body/prescribed mean/peak/RMS"], rows))
        if f"loads_{mode}" in figs:
            B.append(("img", f"figures/loads_{mode}.png", f"Load histories, {MODE_TITLE[mode]}"))
    for n in ("paper_standup", "paper_walk"):
        if f"displacement_{n}" in figs:
            B.append(("img", f"figures/displacement_{n}.png",
                      f"Piston displacement against the input, {n} (paper Figs. "
                      f"{'13-17' if n == 'paper_standup' else '20-22'})"))

    # integrator
    B.append(("h", 2, "Integrator agreement: the production integrator against RK-Merson (paper_standup)"))
    ia = comp["integrator_agreement"]
    if ia is None:
        B.append(("p", "not available (a run failed)"))
    else:
        rows = [[q, f"{v['max_abs_diff']:.4g}", f"{v['range']:.4g}", _pct(v["normalised"], 4),
                 f"{v['worst_channel']} at {v['time_of_max_s']:.3f} s",
                 f"{_pct(v['worst_per_channel_normalised'], 4)} ({v['worst_per_channel']})"]
                for q, v in ia["quantities"].items() if q != "supply_pressure"]
        B.append(("table", ["quantity", "max abs diff (SI)", "range over 10 cylinders", "normalised (limit 0.5 %)",
                            "where", "worst single channel / its own range"], rows))
        B.append(("p", f"Max normalised difference {_pct(ia['max_normalised'], 4)}: "
                       f"{'within' if ia['ok'] else 'OUTSIDE'} the 0.5 % requirement. Efficiency "
                       f"{ia.get('integrator', 'fixed step')} {_pct(ia['efficiency_fixed'], 3)}, merson {_pct(ia['efficiency_merson'], 3)}, relative "
                       f"difference {_pct(ia['efficiency_relative_diff'], 4)}. Supply pressure max difference "
                       f"{ia['quantities']['supply_pressure']['max_abs_diff'] / BAR:.4f} bar. Runs `{ia['runs'][0]}`"
                       f" and `{ia['runs'][1]}` (`--set sim.integrator=merson`)."))

    # valve
    B.append(("h", 2, "Servo-valve step (paper Fig. 12) against the catalogue-class reference"))
    v = comp["valve_step"]
    if v is None:
        B.append(("p", "not run"))
        v = {"supply_bar": [], "t63_s": [], "t90_s": [], "reference": {}}
    rows = []
    for p, a, b in zip(v["supply_bar"], v["t63_s"], v["t90_s"]):
        ref = v["reference"].get(str(int(round(p))), {})
        rows.append([f"{p:.0f}", _num(a and a * 1e3), _num(ref.get("t63_s") and ref["t63_s"] * 1e3),
                     _num(b and b * 1e3), _num(ref.get("t90_s") and ref["t90_s"] * 1e3)])
    B.append(("table", ["supply [bar]", "t63 ours [ms]", "t63 reference [ms]", "t90 ours [ms]",
                        "t90 reference [ms]"], rows))
    B.append(("p", "Reference: hydraulics-data.md §1.5 curve (exo_mj.benches.REFERENCE_STEP_PCT), t63/t90 "
                   "interpolated. Reproduce with `exo-mj valve-step --out DIR`."))
    if "valve_step" in figs:
        B.append(("img", "figures/valve_step.png", "Spool step response against the reference curves"))

    # runs
    B.append(("h", 2, "Runs"))
    allruns = list(runs.values()) + [r for d in comp.get("sweep_runs", {}).values() for p, r in d.items()
                                     if r["name"] not in runs]
    rows = [[r["name"], r["scenario"], " ".join(f"--set {s}" for s in r["set"]) or "-", r["status"],
             "yes" if r["reused"] else "no",
             {True: "older", False: "current", None: "unknown"}[r.get("stale")],
             _num(r["wall_s"], "{:.1f} s"), f"`{r['path_rel']}`"] for r in allruns]
    B.append(("table", ["run", "scenario", "overrides", "status", "reused", "sources", "wall", "bundle"], rows))
    B.append(("p", f"Simulator source fingerprint: `{comp.get('source_fingerprint')}` (sha256 of exo_mj/, models/, "
                   "scenarios/; runs/paper-manifest.json records the one each run was made with)."))
    B.append(("p", f"Report built in {comp['wall_time_s']:.0f} s."))
    return B
