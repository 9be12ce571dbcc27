"""The numbers of the paper comparison, all computed from saved run bundles (:class:`exo_mj.runio.RunData`).

Conventions
-----------
* Loads: the channel ``<cyl>.force`` of both runs of a mode, the force the cylinder applies (N, + extends). In the
  prescribed runs it balances the prescribed load P_eo (which opposes extension) plus rod inertia and friction;
  in the body runs it is the force the body demands. Load statistics skip the first :data:`LOAD_SKIP_S` seconds
  (the start transient of the prescribed walk, where the reference starts with a velocity the rods do not have).
  ``mean_N`` = sample mean, ``peak_N`` = max |F|, ``rms_N`` = sqrt(mean F^2), all over t >= LOAD_SKIP_S.
* Efficiency (dimensionless, 0..1): the run's ``efficiency.positive_work`` = (sum over cylinders of the positive
  useful work) / (pump energy), from the energy ledger. The same ratio over part of the period is integrated from
  the time series (``pump_power`` and ``<cyl>.useful_power`` channels, W, trapezoidal rule).
* ``rms_tracking_error_m`` = the worst cylinder's RMS tracking error, m (``rms_tracking_error_mean_m`` the mean).
* Pressures in Pa, powers in W, energies in J, times in s.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np

from exo_mj import constants as C
from exo_mj.paper.runs import BASE_SETPOINT_BAR, MODE_RUNS, load_completed_run, mode_of_run

#: load statistics ignore t < LOAD_SKIP_S, s
LOAD_SKIP_S = 0.2
#: the drives "trace the input" when the worst cylinder's RMS tracking error is below this, m
TRACKING_LIMIT_M = 2.0e-3
#: the production integrator agrees with RK-Merson when the max normalised difference is below this (0.5 %)
INTEGRATOR_LIMIT = 0.005
#: differences from the paper above this relative size (20 %) get an explanation
DIFF_LIMIT = 0.20
#: the variants of each mode, in report order
VARIANTS = ("prescribed", "body")
#: cylinder channel groups compared between integrators: group -> channel suffixes
INTEGRATOR_GROUPS = {"force": ["force"], "pressure": ["p_a", "p_b"], "spool": ["spool"]}

#: What the paper states (section 3 and docs/sources.md#reported-results). None where it gives no number.
PAPER = {
    "standup": {"efficiency": 0.5, "efficiency_range": [0.5, None], "pump_mean_power_W": None,
                "useful_mean_power_W": None, "rms_tracking_error_m": None,
                "statement": "efficiency 'averages 50 % and higher' (Fig. 18); drives trace the input (Figs. 13-17)"},
    "walk": {"efficiency": 0.3, "efficiency_range": [0.3, 0.4], "pump_mean_power_W": None,
             "useful_mean_power_W": None, "rms_tracking_error_m": None,
             "statement": "efficiency 'on the average 30 %' (Fig. 23), 30-40 % over several modes; drives trace "
                          "the input well (Figs. 20-22)"},
}
#: The paper's loads per cylinder type, N: mode 1 constant (Table 3, :data:`exo_mj.constants.TABLE3_FORCE`).
PAPER_STANDUP_LOAD_N = C.TABLE3_FORCE
#: mode 2 sine amplitude, N (paper section 3; the same numbers are the defaults of scenario.py and in
#: scenarios/paper_walk.toml)
PAPER_WALK_AMPLITUDE_N = {"knee": 1000.0, "ankle": 1200.0, "hip": 1500.0, "shoulder": 1000.0, "elbow": 1000.0}


def paper_claims(mode):
    """What the paper states for ``mode``: {efficiency, pump_mean_power_W, useful_mean_power_W,
    rms_tracking_error_m, efficiency_range, statement} (None where it gives no number)."""
    paper = {k: PAPER[mode][k] for k in ("efficiency", "pump_mean_power_W", "useful_mean_power_W",
                                         "rms_tracking_error_m")}
    paper["efficiency_range"] = PAPER[mode]["efficiency_range"]
    paper["statement"] = PAPER[mode]["statement"]
    return paper


# =============================================================================================================
# Table A: loads
# =============================================================================================================
def paper_loads(mode):
    """The paper's load per cylinder as {cyl: {mean_N, peak_N, rms_N (N), law}} (mode 2: a sine of the given
    amplitude)."""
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
    """mean, max |x| and RMS of the samples with t - t[0] >= t_min (s; all samples if none qualify), as
    {mean_N, peak_N, rms_N} (the unit of ``x``, N for forces)."""
    t = np.asarray(t, float)
    x = np.asarray(x, float)
    m = t >= t_min + t[0]
    if not m.any():
        m = np.ones_like(t, bool)
    v = x[m]
    return {"mean_N": float(v.mean()), "peak_N": float(np.abs(v).max()), "rms_N": float(np.sqrt(np.mean(v ** 2)))}


def ratio_or_none(a, b, scale=None):
    """a / b; None when either is None or b is (near) zero: |b| <= 1 % of |scale| (default |b| itself)."""
    if a is None or b is None:
        return None
    s = abs(scale) if scale is not None else abs(b)
    if abs(b) <= 1e-2 * max(s, 1e-12):
        return None
    return float(a / b)


def load_table(prescribed, body, mode):
    """Table A for one mode: {cyl: {paper, prescribed, body (signal_stats, N), ratio (body / prescribed)}} from two
    loaded runs (either may be None)."""
    paper = paper_loads(mode)
    out = {}
    for c in C.CYLINDERS:
        row = {"paper": paper[c]}
        for key, run in (("prescribed", prescribed), ("body", body)):
            row[key] = signal_stats(run.time, run.channel(f"{c}.force")) if run is not None else None
        p, b = row["prescribed"], row["body"]
        row["ratio"] = {"mean": ratio_or_none(b and b["mean_N"], p and p["mean_N"], p and p["rms_N"]),
                        "peak": ratio_or_none(b and b["peak_N"], p and p["peak_N"]),
                        "rms": ratio_or_none(b and b["rms_N"], p and p["rms_N"])} if p and b else None
        out[c] = row
    assert len(out) == len(C.CYLINDERS) == 10, len(out)
    return out


# =============================================================================================================
# Table B: efficiency, power, tracking, pressures
# =============================================================================================================
def _trapezoid(y, t):
    """Trapezoidal integral of y over t (0 for fewer than two samples)."""
    return float(np.trapezoid(y, t)) if len(t) > 1 else 0.0


def positive_useful_power(run):
    """Sum over the run's cylinders of max(useful power, 0), W, per sample."""
    assert run.cylinders, f"{run.path}: no cylinders"
    return sum(np.maximum(run.channel(f"{c}.useful_power"), 0.0) for c in run.cylinders)


def windowed_efficiency(run, t0, t1):
    """{t0_s, t1_s, positive_useful_work_J, pump_energy_J, efficiency} over t0 <= t - t_start <= t1 (s), from the
    time series; None with fewer than two samples in the window."""
    t = run.time - run.time[0]
    m = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
    if m.sum() < 2:
        return None
    w_pos = _trapezoid(positive_useful_power(run)[m], t[m])
    e_pump = _trapezoid(run.channel("pump_power")[m], t[m])
    return {"t0_s": float(t0), "t1_s": float(t1), "positive_useful_work_J": w_pos, "pump_energy_J": e_pump,
            "efficiency": w_pos / e_pump if e_pump > 0 else None}


def saved_scenario(run):
    """The bundle's scenario.toml as a dict ({} when missing or unreadable)."""
    f = Path(run.path) / "scenario.toml"
    try:
        return tomllib.loads(f.read_text()) if f.is_file() else {}
    except (OSError, tomllib.TOMLDecodeError):
        return {}


def _tracking_and_pressures(cyl):
    """From summary["cylinders"]: worst / mean RMS and max tracking error (m), extreme chamber pressures (Pa)."""
    rms = {c: v.get("rms_tracking_error_m") for c, v in cyl.items() if v.get("rms_tracking_error_m") is not None}
    worst = max(rms, key=rms.get) if rms else None
    peaks = [v["peak_pressure_Pa"] for v in cyl.values() if v.get("peak_pressure_Pa") is not None]
    mins = [v["min_pressure_Pa"] for v in cyl.values() if v.get("min_pressure_Pa") is not None]
    return {
        "rms_tracking_error_m": rms[worst] if worst else None,
        "rms_tracking_error_worst_cylinder": worst,
        "rms_tracking_error_mean_m": float(np.mean(list(rms.values()))) if rms else None,
        "max_tracking_error_m": max((v.get("max_tracking_error_m") or 0.0) for v in cyl.values()) if cyl else None,
        "peak_chamber_pressure_Pa": max(peaks) if peaks else None,
        "min_chamber_pressure_Pa": min(mins) if mins else None,
    }


def mode_metrics(run, mode):
    """Table B numbers of one run (None: the run is missing or failed). Units: W, m, Pa, J, s; efficiencies 0..1.
    In mode 1 also the efficiency over the rise and the lowering half of the period (``rise_half``,
    ``lowering_half``: :func:`windowed_efficiency`)."""
    if run is None:
        return None
    s = run.summary
    cyl = s.get("cylinders", {})
    assert cyl, f"{run.path}: summary.json lists no cylinders"
    eff = s.get("efficiency", {})
    tracking = _tracking_and_pressures(cyl)
    out = {
        "status": s.get("status"),
        "efficiency": eff.get("positive_work"),
        "efficiency_absolute_work": eff.get("absolute_work"),
        "pump_mean_power_W": s.get("pump", {}).get("mean_power_W"),
        "useful_mean_power_W": s.get("useful", {}).get("positive_mean_power_W"),
        "useful_net_mean_power_W": s.get("useful", {}).get("mean_power_W"),
        **tracking,
        "min_supply_pressure_Pa": s.get("pump", {}).get("min_supply_pressure_Pa"),
        "max_supply_pressure_Pa": s.get("pump", {}).get("max_supply_pressure_Pa"),
        "pressure_setpoint_Pa": saved_scenario(run).get("hydraulics", {}).get("pressure_setpoint"),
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
        period = float(saved_scenario(run).get("motion", {}).get("period", 3.0))
        half = 0.5 * period
        out["period_s"] = period
        out["rise_half"] = windowed_efficiency(run, 0.0, min(half, float(t[-1])))
        out["lowering_half"] = windowed_efficiency(run, half, float(t[-1])) if t[-1] > half else None
    return out


def ledger_shares(metrics):
    """Shares of the pump energy in the energy ledger of one run's :func:`mode_metrics` (fractions 0..1):
    throttling, pilot, leakage, regulator, friction, useful_net; None without a pump energy."""
    L = (metrics or {}).get("energy_ledger_J") or {}
    e = L.get("pump_energy")
    if not e:
        return None
    thr = sum(L.get(k, 0.0) for k in ("throttling_PA", "throttling_AT", "throttling_PB", "throttling_BT"))
    return {"throttling": thr / e, "pilot": L.get("pilot_loss", 0.0) / e, "leakage": L.get("leakage_loss", 0.0) / e,
            "regulator": L.get("regulator_loss", 0.0) / e, "friction": L.get("cylinder_friction_work", 0.0) / e,
            "useful_net": L.get("useful_work", 0.0) / e}


def mode_tables(data, recs):
    """Table B and Table A of every mode from the loaded runs ``data`` (run name -> RunData or None) and their
    records. Returns (modes: mode -> {paper, prescribed, body[, <variant>_failure]}, loads: mode -> Table A)."""
    modes, loads = {}, {}
    for mode, pair in MODE_RUNS.items():
        pr, bo = data[pair["prescribed"]], data[pair["body"]]
        modes[mode] = {"paper": paper_claims(mode), "prescribed": mode_metrics(pr, mode),
                       "body": mode_metrics(bo, mode)}
        for v in VARIANTS:
            if modes[mode][v] is None:
                r = recs[pair[v]]
                modes[mode][v + "_failure"] = {"run": r["name"], "status": r["status"], "error": r["error"]}
        loads[mode] = load_table(pr, bo, mode)
    assert len(modes) == len(loads) == len(MODE_RUNS) == 2, (list(modes), list(loads))
    return modes, loads


# =============================================================================================================
# the sweep of the regulator setting
# =============================================================================================================
def sweep_row(setpoint_bar, rec, mode, rel):
    """One row of the sweep table: the run of ``rec`` at ``setpoint_bar`` (bar); ``rel`` maps a bundle path to the
    report-relative one. ``kept``: status ok and worst RMS tracking < :data:`TRACKING_LIMIT_M`."""
    run = load_completed_run(rec)
    m = mode_metrics(run, mode) if run is not None else None
    row = {"setpoint_bar": float(setpoint_bar), "status": rec["status"], "run": rec["path"],
           "run_rel": rel(rec["path"]),
           "efficiency": m and m["efficiency"], "pump_mean_power_W": m and m["pump_mean_power_W"],
           "useful_mean_power_W": m and m["useful_mean_power_W"],
           "rms_tracking_error_m": m and m["rms_tracking_error_m"],
           "min_supply_pressure_Pa": m and m["min_supply_pressure_Pa"],
           "peak_chamber_pressure_Pa": m and m["peak_chamber_pressure_Pa"]}
    if m and "rise_half" in m:
        row["efficiency_rise_half"] = (m["rise_half"] or {}).get("efficiency")
    row["kept"] = bool(rec["status"] == "ok" and m and m["rms_tracking_error_m"] is not None
                       and m["rms_tracking_error_m"] < TRACKING_LIMIT_M)
    return row


def sweep_tables(sweep_recs, rel):
    """base run -> sweep rows (:func:`sweep_row`), highest setting first, from {base: {setting bar: record}}."""
    sweeps = {}
    for base, by_p in (sweep_recs or {}).items():
        mode = mode_of_run(base)
        rows = [sweep_row(p, rec, mode, rel) for p, rec in sorted(by_p.items(), reverse=True)]
        assert len(rows) == len(by_p) > 0, (base, len(rows))
        sweeps[base] = rows
    return sweeps


def best_lower_setting(rows):
    """The kept sweep row of highest efficiency if its setting is below the base setting, else None."""
    kept = [x for x in rows if x["kept"]]
    best = max(kept, key=lambda x: x["efficiency"] or 0) if kept else None
    return best if best is not None and best["setpoint_bar"] < BASE_SETPOINT_BAR else None


# =============================================================================================================
# integrator agreement
# =============================================================================================================
def _group_agreement(fixed, merson, n, suffixes):
    """Max |fixed - merson| over the first ``n`` samples of the channels ``<cyl>.<suffix>`` of all cylinders,
    normalised by the range of the group over all channels in the fixed-step run and per channel (SI units)."""
    names = [f"{c}.{s}" for c in fixed.cylinders for s in suffixes]
    assert len(names) == len(fixed.cylinders) * len(suffixes) > 0, names
    a = np.array([fixed.channel(k)[:n] for k in names])
    b = np.array([merson.channel(k)[:n] for k in names])
    d = np.abs(a - b)
    rng = float(a.max() - a.min())
    per = d.max(axis=1) / np.maximum(a.max(axis=1) - a.min(axis=1), 1e-300)
    k = int(np.argmax(d.max(axis=1)))
    return {"max_abs_diff": float(d.max()), "range": rng,
            "normalised": float(d.max() / rng) if rng > 0 else None,
            "worst_channel": names[k],
            "time_of_max_s": float(fixed.time[int(np.argmax(d[k]))]),
            "worst_per_channel_normalised": float(per.max()),
            "worst_per_channel": names[int(np.argmax(per))]}


def integrator_agreement(fixed, merson):
    """Max |fixed - merson| of cylinder forces, chamber pressures and spool positions, each normalised by the range
    of that quantity over all ten cylinders in the fixed-step run (the production integrator, rosw by default;
    criterion < :data:`INTEGRATOR_LIMIT` = 0.5 %); also per channel and supply pressure (Pa), and the relative
    efficiency difference."""
    n = min(len(fixed.time), len(merson.time))
    assert n >= 2, n
    if np.abs(fixed.time[:n] - merson.time[:n]).max() > 1e-9:
        raise ValueError("fixed-step and merson runs are not sampled at the same times")
    out = {"limit": INTEGRATOR_LIMIT, "quantities": {}}
    for g, suffixes in INTEGRATOR_GROUPS.items():
        out["quantities"][g] = _group_agreement(fixed, merson, n, suffixes)
    ps_a, ps_b = fixed.channel("supply_pressure")[:n], merson.channel("supply_pressure")[:n]
    out["quantities"]["supply_pressure"] = {"max_abs_diff": float(np.abs(ps_a - ps_b).max()),
                                            "relative_to_mean": float(np.abs(ps_a - ps_b).max() / ps_a.mean())}
    ea = fixed.summary.get("efficiency", {}).get("positive_work")
    eb = merson.summary.get("efficiency", {}).get("positive_work")
    out["efficiency_fixed"], out["efficiency_merson"] = ea, eb
    out["efficiency_relative_diff"] = abs(ea - eb) / abs(ea) if ea and eb is not None else None
    norm = [q["normalised"] for k, q in out["quantities"].items() if k != "supply_pressure"]
    assert len(norm) == len(INTEGRATOR_GROUPS), norm
    out["max_normalised"] = max(v for v in norm if v is not None) if norm else None
    out["ok"] = bool(out["max_normalised"] is not None and out["max_normalised"] < INTEGRATOR_LIMIT)
    out["wall_time_s"] = {"fixed": fixed.summary.get("wall_time_s"), "merson": merson.summary.get("wall_time_s")}
    return out


# =============================================================================================================
# the paper's qualitative findings
# =============================================================================================================
def _run_findings(metrics, mode):
    """Findings (1) drives trace the input and (3) efficiency in the paper's range for one run's metrics."""
    if metrics is None or metrics.get("status") != "ok":
        return {"traces_input": {"holds": None, "note": "run not available"},
                "efficiency_in_paper_range": {"holds": None, "note": "run not available"}}
    rms = metrics["rms_tracking_error_m"]
    lo, hi = PAPER[mode]["efficiency_range"]
    eff = metrics["efficiency"]
    return {"traces_input": {"holds": bool(rms is not None and rms < TRACKING_LIMIT_M),
                             "worst_rms_tracking_error_m": rms, "limit_m": TRACKING_LIMIT_M},
            "efficiency_in_paper_range": {"holds": bool(eff is not None and eff >= lo and (hi is None or eff <= hi)),
                                          "efficiency": eff, "paper_range": [lo, hi]}}


def findings(modes):
    """The paper's qualitative findings, per mode and per variant (prescribed, body): yes/no (None: no run) with
    numbers. ``modes``: mode -> {prescribed, body: mode_metrics or None}."""
    assert modes, "no modes to judge"
    out = {}
    for variant in VARIANTS:
        e = {m: (modes[m][variant] or {}).get("efficiency") for m in modes}
        for mode in modes:
            f = _run_findings(modes[mode][variant], mode)
            es, ew = e.get("standup"), e.get("walk")
            f["mode1_more_efficient_than_mode2"] = {
                "holds": None if es is None or ew is None else bool(es > ew), "standup": es, "walk": ew}
            out.setdefault(mode, {})[variant] = f
    assert sum(len(v) for v in out.values()) == len(modes) * len(VARIANTS)
    return out
