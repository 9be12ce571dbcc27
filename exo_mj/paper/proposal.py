"""The section "The paper's proposal, tried": each mode run at constant pressure, with a load-sensing pump and with
load sensing plus direct-drive valves, side by side, with sentences computed from the runs.

The variants are scenario overrides (:data:`exo_mj.paper.runs.PROPOSAL_VARIANTS`); the ``constant`` variant of a
mode is the report's own constant-pressure run of it. Every number comes from the saved bundles: ``summary.json``
(pump, efficiency, cylinders, ``energy_ledger_J``) and, for pressures, the ``supply_pressure``, ``<cyl>.p_a`` and
``<cyl>.p_b`` channels.

``comparison.json`` holds the numbers under ``pressure_control.<mode run>.<variant>`` (:func:`variant_metrics`)
and the sentences under ``pressure_control_findings``. A variant whose run is missing or did not complete has
None numbers and its status; the section then reads "n/a" there.
"""

from __future__ import annotations

import numpy as np

from exo_mj.paper.document import MODE_TITLE, fmt_bar, fmt_kw, fmt_mm, fmt_percent
from exo_mj.paper.metrics import PAPER, TRACKING_LIMIT_M
from exo_mj.paper.runs import PROPOSAL_MODES, PROPOSAL_VARIANTS, mode_of_run, proposal_run_name

SECTION_TITLE = "The paper's proposal, tried"
#: variant -> label in the report
VARIANT_LABEL = {"constant": "constant 210 bar", "load_sensing": "load sensing",
                 "load_sensing_direct_drive": "load sensing + direct-drive valves"}
#: variant -> what it adds to the variant before it (the steps the text describes)
STEP_LABEL = {"load_sensing": "Load sensing (against constant pressure)",
              "load_sensing_direct_drive": "Direct-drive valves (against load sensing with servo valves)"}
#: loss flow -> (label, ledger keys summed); the losses between pump and rods (exo_mj.energy_flow groups)
LOSS_FLOWS = {"meter_in": ("meter-in throttling", ("throttling_PA", "throttling_PB")),
              "meter_out": ("meter-out throttling", ("throttling_AT", "throttling_BT")),
              "pilot": ("pilot stages", ("pilot_loss",)),
              "leakage": ("leakage", ("leakage_loss",)),
              "makeup": ("make-up check valves", ("makeup_loss",)),
              "port_relief": ("cylinder-port relief valves", ("port_relief_loss",)),
              "regulator": ("pump regulator", ("regulator_loss",)),
              "relief": ("relief valve", ("relief_loss",))}
#: flows below this share of the pump energy are left out of the sentences
MIN_SHARE = 0.01
#: the numbers every variant entry of comparison.json has (None where not available)
KEYS = ("pump_energy_J", "mean_pump_power_W", "efficiency_positive_work", "mean_supply_pressure_Pa",
        "worst_rms_tracking_m", "worst_max_tracking_m", "pilot_share")


def fmt_kj(x):
    """J as kJ."""
    return "n/a" if x is None else f"{x / 1e3:.2f} kJ"


def paper_efficiency(name):
    """The paper's efficiency for the mode of run ``name`` (0.5 stand-up, 0.3 walking)."""
    return PAPER[mode_of_run(name)]["efficiency"]


# =============================================================================================================
# numbers
# =============================================================================================================
def _time_mean(t, x):
    """Time mean of x over t (trapezoidal; the sample for a single sample)."""
    t, x = np.asarray(t, float), np.asarray(x, float)
    return float(np.trapezoid(x, t) / (t[-1] - t[0])) if len(t) > 1 and t[-1] > t[0] else float(x[0])


def mean_supply_pressure(run):
    """summary pump.mean_supply_pressure_Pa, else the time mean of the ``supply_pressure`` channel (Pa); None
    without either."""
    v = run.summary.get("pump", {}).get("mean_supply_pressure_Pa")
    if v is None and "supply_pressure" in run.channels:
        v = _time_mean(run.time, run.channels["supply_pressure"])
    return v


def mean_highest_chamber_pressure(run):
    """Time mean of the highest cylinder chamber pressure (max over cylinders of p_a, p_b at each sample), Pa: the
    pressure the most loaded drive needs at its port; None without the channels."""
    ch = [run.channels[f"{c}.{s}"] for c in run.cylinders for s in ("p_a", "p_b") if f"{c}.{s}" in run.channels]
    return _time_mean(run.time, np.max(np.array(ch), axis=0)) if ch else None


def ledger_flows(ledger):
    """Loss flows (J, :data:`LOSS_FLOWS`) plus ``useful_positive`` and ``load_work`` (work of the load on the rods,
    >= 0) from an ``energy_ledger_J`` dict; absent ledger keys count 0."""
    out = {f: float(sum(ledger.get(k, 0.0) for k in keys)) for f, (_, keys) in LOSS_FLOWS.items()}
    pos = ledger.get("useful_work_positive")
    out["useful_positive"] = pos
    out["load_work"] = max(pos - ledger["useful_work"], 0.0) if pos is not None and "useful_work" in ledger else None
    return out


def _worst(cyl, key):
    vals = [v[key] for v in cyl.values() if v.get(key) is not None]
    return max(vals) if vals else None


def variant_metrics(run, rec, rel):
    """The entry ``pressure_control.<mode>.<variant>`` of one run: :data:`KEYS` (J, W, 0..1, Pa, m, m, 0..1) plus
    ``status``, ``error``, ``run`` (report-relative bundle), ``mean_highest_chamber_pressure_Pa``, ``flows_J`` and
    ``shares`` (:func:`ledger_flows`, and as fractions of the pump energy). ``run`` None: numbers None."""
    out = {k: None for k in KEYS}
    out.update(status=rec.get("status") or "missing", error=rec.get("error"), run=rel(rec.get("path") or ""),
               mean_highest_chamber_pressure_Pa=None, flows_J=None, shares=None)
    if run is None:
        return out
    s = run.summary
    ledger = s.get("energy_ledger_J") or {}
    pump = s.get("pump", {})
    e = pump.get("energy_J", ledger.get("pump_energy"))
    T = s.get("sim_time_s") or (float(run.time[-1] - run.time[0]) if len(run.time) > 1 else None)
    cyl = s.get("cylinders", {})
    out.update(status=s.get("status", out["status"]), pump_energy_J=e,
               mean_pump_power_W=pump.get("mean_power_W", e / T if e is not None and T else None),
               efficiency_positive_work=s.get("efficiency", {}).get("positive_work"),
               mean_supply_pressure_Pa=mean_supply_pressure(run),
               worst_rms_tracking_m=_worst(cyl, "rms_tracking_error_m"),
               worst_max_tracking_m=_worst(cyl, "max_tracking_error_m"),
               mean_highest_chamber_pressure_Pa=mean_highest_chamber_pressure(run))
    e_led = ledger.get("pump_energy")
    if e_led:
        flows = ledger_flows(ledger)
        out["flows_J"] = flows
        out["shares"] = {f: (v / e_led if v is not None else None) for f, v in flows.items()}
        out["pilot_share"] = ledger.get("pilot_loss", 0.0) / e_led
    return out


def pressure_control_table(data, recs, rel):
    """mode run -> variant -> :func:`variant_metrics`, for :data:`PROPOSAL_MODES` x :data:`PROPOSAL_VARIANTS`.
    ``data``: run name -> RunData or None; ``recs``: run name -> record (absent: "missing"); ``rel``: bundle path
    -> report-relative path."""
    table = {}
    for name in PROPOSAL_MODES:
        table[name] = {}
        for v in PROPOSAL_VARIANTS:
            rn = proposal_run_name(name, v)
            rec = recs.get(rn) or {"name": rn, "status": "missing", "error": "not run", "path": ""}
            table[name][v] = variant_metrics(data.get(rn), rec, rel)
    assert len(table) == len(PROPOSAL_MODES) and all(len(d) == len(PROPOSAL_VARIANTS) for d in table.values())
    return table


# =============================================================================================================
# sentences
# =============================================================================================================
def _ok(m):
    return m is not None and m["status"] == "ok" and m["efficiency_positive_work"] is not None


def _levels_sentence(name, d):
    """Efficiency of each variant of one mode against the paper's."""
    parts = [f"{fmt_percent(m['efficiency_positive_work'])} {VARIANT_LABEL[v]}" if _ok(m)
             else f"n/a {VARIANT_LABEL[v]} (run {m['status']})" for v, m in d.items()]
    return (f"`{name}` ({MODE_TITLE[mode_of_run(name)]}, paper {paper_efficiency(name) * 100:.0f} %): efficiency "
            + ", ".join(parts) + ".")


def _flow_changes(a, b):
    """Loss flows sorted by their change from variant ``a`` to ``b`` (J, most reduced first), above MIN_SHARE of
    a's pump energy."""
    fa, fb = a["flows_J"], b["flows_J"]
    d = [(f, fb[f] - fa[f]) for f in LOSS_FLOWS]
    return sorted([x for x in d if abs(x[1]) >= MIN_SHARE * a["pump_energy_J"]], key=lambda x: x[1])


def step_sentence(name, va, a, vb, b):
    """What changed from variant ``va`` (metrics ``a``) to ``vb`` (``b``) of run ``name``: efficiency toward or
    away from the paper's, supply pressure against the highest chamber pressure, the largest loss changes (kJ),
    the pilot share, the tracking."""
    target = paper_efficiency(name)
    ea, eb = a["efficiency_positive_work"], b["efficiency_positive_work"]
    toward = "toward" if abs(eb - target) < abs(ea - target) else "away from"
    txt = (f"{STEP_LABEL[vb]}, `{name}`: efficiency {fmt_percent(ea)} -> {fmt_percent(eb)} "
           f"({(eb - ea) * 100:+.1f} points, {toward} the paper's {target * 100:.0f} %); pump energy "
           f"{fmt_kj(a['pump_energy_J'])} -> {fmt_kj(b['pump_energy_J'])}; mean supply pressure "
           f"{fmt_bar(a['mean_supply_pressure_Pa'])} -> {fmt_bar(b['mean_supply_pressure_Pa'])} against a mean "
           f"highest chamber pressure of {fmt_bar(b['mean_highest_chamber_pressure_Pa'])}")
    if a["flows_J"] and b["flows_J"]:
        ch = _flow_changes(a, b)[:3]
        if ch:
            txt += "; largest loss changes: " + ", ".join(f"{LOSS_FLOWS[f][0]} {dv / 1e3:+.2f} kJ" for f, dv in ch)
        txt += (f"; meter-in + meter-out throttling {fmt_percent(a['shares']['meter_in'] + a['shares']['meter_out'])}"
                f" -> {fmt_percent(b['shares']['meter_in'] + b['shares']['meter_out'])} of the pump energy, pilot "
                f"share {fmt_percent(a['pilot_share'])} -> {fmt_percent(b['pilot_share'])}")
    txt += (f"; worst RMS tracking {fmt_mm(a['worst_rms_tracking_m'])} -> {fmt_mm(b['worst_rms_tracking_m'])} "
            f"(limit {TRACKING_LIMIT_M * 1e3:.0f} mm).")
    return txt


def remaining_sentence(name, v, m):
    """What keeps the best-equipped completed variant ``v`` of run ``name`` below the paper's efficiency: the
    largest loss shares, the supply margin over the highest chamber pressure, the load's work on the rods."""
    target = paper_efficiency(name)
    eff = m["efficiency_positive_work"]
    head = (f"`{name}` with {VARIANT_LABEL[v]}: {fmt_percent(eff)}, "
            + ("at or above" if eff >= target else f"{(target - eff) * 100:.1f} points below")
            + f" the paper's {target * 100:.0f} %.")
    if not m["shares"]:
        return head
    sh = m["shares"]
    big = sorted(((f, sh[f]) for f in LOSS_FLOWS if sh[f] >= MIN_SHARE), key=lambda x: -x[1])
    txt = [head]
    if big:
        txt.append("The pump energy still goes " + ", ".join(f"{fmt_percent(s)} into {LOSS_FLOWS[f][0]}"
                                                          for f, s in big)
                   + f", {fmt_percent(sh['useful_positive'])} into positive rod work.")
    ps, ph = m["mean_supply_pressure_Pa"], m["mean_highest_chamber_pressure_Pa"]
    if ps is not None and ph is not None:
        txt.append(f"The supply stays on average {fmt_bar(ps - ph)} above the highest chamber pressure "
                   f"({fmt_bar(ps)} against {fmt_bar(ph)}), and every other drive throttles down from that supply "
                   "to its own load.")
    if sh.get("load_work") is not None and sh["load_work"] >= MIN_SHARE:
        txt.append(f"The load does work on the rods worth {fmt_percent(sh['load_work'])} of the pump energy "
                   "(lowering, braking), which is throttled as well and counts as no useful work.")
    return " ".join(txt)


def _failed_sentences(name, d):
    """One sentence per variant of run ``name`` that did not complete."""
    return [f"`{name}`, {VARIANT_LABEL[v]}: run {m['status']}" + (f" ({m['error']})" if m["error"] else "")
            + f"; its numbers read n/a{' (bundle `' + m['run'] + '`)' if m['run'] else ''}."
            for v, m in d.items() if not _ok(m)]


def proposal_findings(table):
    """The sentences of the section, per mode run: levels, each step between completed consecutive variants, what
    keeps the best completed variant below the paper, failures. Returns a list of {mode, topic, backed_by, text}."""
    out = []
    for name, d in table.items():
        variants = list(d)
        out.append({"mode": name, "topic": "levels", "backed_by": [m["run"] for m in d.values() if m["run"]],
                    "text": _levels_sentence(name, d)})
        for va, vb in zip(variants, variants[1:]):
            if _ok(d[va]) and _ok(d[vb]):
                out.append({"mode": name, "topic": f"step_{vb}", "backed_by": [d[va]["run"], d[vb]["run"]],
                            "text": step_sentence(name, va, d[va], vb, d[vb])})
        done = [v for v in variants if _ok(d[v])]
        if done:
            v = done[-1]
            out.append({"mode": name, "topic": "remaining", "backed_by": [d[v]["run"]],
                        "text": remaining_sentence(name, v, d[v])})
        out += [{"mode": name, "topic": "run_failed", "backed_by": [], "text": t} for t in _failed_sentences(name, d)]
    return out


# =============================================================================================================
# report blocks
# =============================================================================================================
def _row(name, v, m):
    ok = _ok(m)
    cells = ([fmt_kj(m["pump_energy_J"]), fmt_kw(m["mean_pump_power_W"]), fmt_percent(m["efficiency_positive_work"]),
              fmt_bar(m["mean_supply_pressure_Pa"]), fmt_mm(m["worst_rms_tracking_m"]),
              fmt_mm(m["worst_max_tracking_m"]), fmt_percent(m["pilot_share"])] if ok else ["n/a"] * len(KEYS))
    return [name, VARIANT_LABEL[v], m["status"], *cells, f"`{m['run']}`" if m["run"] else "-"]


def _share_row(name, v, m):
    sh = m["shares"] if _ok(m) else None
    if not sh:
        return [name, VARIANT_LABEL[v]] + ["n/a"] * (len(LOSS_FLOWS) + 3)
    return ([name, VARIANT_LABEL[v], fmt_percent(sh["useful_positive"])]
            + [fmt_percent(sh[f]) for f in LOSS_FLOWS] + [fmt_percent(sh["load_work"]),
                                                           fmt_bar(m["mean_highest_chamber_pressure_Pa"])])


def proposal_blocks(comp):
    """The section as report blocks (:mod:`exo_mj.paper.document`), from comparison.json's ``pressure_control``
    and ``pressure_control_findings``; empty when the comparison has no such entry."""
    table = comp.get("pressure_control")
    if not table:
        return []
    sets = "; ".join(f"{VARIANT_LABEL[v]}: " + (" ".join(f"`--set {s}`" for s in sets) or "the report's own run")
                     for v, sets in PROPOSAL_VARIANTS.items())
    B = [("h", 2, SECTION_TITLE),
         ("p", "The paper proposes lowering the supply pressure to what the loads need and valves without a "
               "permanent pilot flow. Each mode run with a pump that follows the load (load sensing) and with load "
               f"sensing plus direct-drive valves, beside the constant-pressure run ({sets}). Efficiency = positive "
               "useful work / pump energy; pilot share = pilot loss / pump energy (energy ledger)."),
         ("table", ["run", "variant", "status", "pump energy", "mean pump power", "efficiency", "mean supply p",
                    "worst RMS tracking", "worst max tracking", "pilot share", "bundle"],
          [_row(n, v, m) for n, d in table.items() for v, m in d.items()]),
         ("h", 3, "Where the pump energy goes (shares of the pump energy, energy ledger)"),
         ("table", ["run", "variant", "positive rod work"] + [LOSS_FLOWS[f][0] for f in LOSS_FLOWS]
          + ["load work on the rods", "mean highest chamber p"],
          [_share_row(n, v, m) for n, d in table.items() for v, m in d.items()]),
         ("h", 3, "What moved the efficiency toward the paper's, and what keeps it below"),
         ("ul", [f["text"] for f in comp.get("pressure_control_findings") or []] or ["no completed runs"])]
    return B
