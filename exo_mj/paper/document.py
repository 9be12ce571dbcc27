"""The text of the paper report: the explanations of the differences, the report as a list of blocks, and its
rendering to markdown, to self-contained html and to a terminal summary.

A block is a tuple: ("h", level, text), ("p", text), ("ul", [items]), ("table", head, rows),
("img", path relative to the report, caption) or ("code", text). Texts may hold `code` spans.

Numbers arrive in SI units (N, W, Pa, m, s; efficiencies as fractions) and are shown in kN, kW, bar, mm, %.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import numpy as np

from exo_mj import constants as C
from exo_mj.paper.metrics import (DIFF_LIMIT, LOAD_SKIP_S, PAPER, PAPER_STANDUP_LOAD_N, VARIANTS,
                                  best_lower_setting, ledger_shares)
from exo_mj.paper.runs import MODE_RUNS, mode_of_run
from exo_mj.runio import load_run
from exo_mj.units import BAR

MODE_TITLE = {"standup": "mode 1 (stand-up)", "walk": "mode 2 (walking)"}
REPORT_TITLE = "exo_mj against Borovin, Kostyuk, Seet 2004"

TABLE_B_HEAD = ["mode", "source", "efficiency", "pump mean power", "useful mean power (positive)",
                "RMS tracking, worst", "RMS tracking, mean", "peak chamber p", "min chamber p", "min supply p",
                "max supply p"]


# =============================================================================================================
# number formats ("n/a" for None)
# =============================================================================================================
def fmt_percent(x, nd=1):
    """A fraction as a percentage with ``nd`` decimals."""
    return "n/a" if x is None else f"{x * 100:.{nd}f} %"


def fmt_kw(x):
    """W as kW."""
    return "n/a" if x is None else f"{x / 1e3:.2f} kW"


def fmt_mm(x):
    """m as mm."""
    return "n/a" if x is None else f"{x * 1e3:.2f} mm"


def fmt_bar(x):
    """Pa as bar."""
    return "n/a" if x is None else f"{x / BAR:.1f} bar"


def fmt_kn(x):
    """N as kN (3 decimals, no unit)."""
    return "n/a" if x is None else f"{x / 1e3:.3f}"


def fmt_number(x, fmt="{:.2f}"):
    """x with ``fmt``."""
    return "n/a" if x is None else fmt.format(x)


def fmt_yes_no(holds):
    """True / False / None as yes / no / n/a."""
    return "n/a" if holds is None else ("yes" if holds else "no")


# =============================================================================================================
# rendering
# =============================================================================================================
def render_markdown(blocks):
    """The blocks as a markdown document."""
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


def _html_block(b, base_dir):
    """One block as html; images are read from ``base_dir`` and inlined as base64 PNG."""
    kind = b[0]
    if kind == "h":
        return f"<h{b[1]}>{_inline_md(b[2])}</h{b[1]}>"
    if kind == "p":
        return f"<p>{_inline_md(b[1])}</p>"
    if kind == "ul":
        return "<ul>" + "".join(f"<li>{_inline_md(x)}</li>" for x in b[1]) + "</ul>"
    if kind == "table":
        head = "".join(f"<th>{_inline_md(str(h))}</th>" for h in b[1])
        rows = "".join("<tr>" + "".join(f"<td>{_inline_md(str(c))}</td>" for c in r) + "</tr>" for r in b[2])
        return f"<table><thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>"
    if kind == "img":
        f = Path(base_dir) / b[1]
        if not f.is_file():
            return f"<p><em>missing figure {html.escape(b[1])}</em></p>"
        data = base64.b64encode(f.read_bytes()).decode("ascii")
        return (f'<figure><img alt="{html.escape(b[2])}" src="data:image/png;base64,{data}">'
                f"<figcaption>{_inline_md(b[2])}</figcaption></figure>")
    if kind == "code":
        return f"<pre>{html.escape(b[1])}</pre>"
    return None


def render_html(blocks, base_dir, title):
    """The blocks as one self-contained html page (figures from ``base_dir`` inlined)."""
    body = [h for h in (_html_block(b, base_dir) for b in blocks) if h is not None]
    css = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}"
           "table{border-collapse:collapse;margin:1em 0;font-size:0.9em}td,th{border:1px solid #bbb;padding:3px 6px;"
           "text-align:right}th{background:#eee}td:first-child{text-align:left}img{max-width:100%}"
           "figcaption{font-style:italic;font-size:0.9em}code,pre{background:#f4f4f4}")
    return (f"<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>{html.escape(title)}</title>"
            f"<style>{css}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")


# =============================================================================================================
# Table B and the terminal summary
# =============================================================================================================
def _table_b_row(mode, d, variant):
    """One row of Table B: the paper's statement or one run's numbers (or its failure)."""
    r = d[variant]
    if variant == "paper":
        lo, hi = PAPER[mode]["efficiency_range"]
        eff = (f">= {lo * 100:.0f} %" if hi is None else f"~{r['efficiency'] * 100:.0f} % (30-40 %)")
        return [f"{MODE_TITLE[mode]}", "paper", eff, "n/a", "n/a", "n/a", "n/a", "n/a", "n/a", "n/a",
                "210 bar (setting)"]
    if r is None:
        st = (d.get(variant + "_failure") or {}).get("status") or "failed"
        return [MODE_TITLE[mode], f"{variant} ({MODE_RUNS[mode][variant]})", f"run {st}", "", "", "", "", "", "",
                "", ""]
    return [MODE_TITLE[mode], f"{variant} ({MODE_RUNS[mode][variant]})", fmt_percent(r["efficiency"]),
            fmt_kw(r["pump_mean_power_W"]), fmt_kw(r["useful_mean_power_W"]),
            f"{fmt_mm(r['rms_tracking_error_m'])} ({r['rms_tracking_error_worst_cylinder']})",
            fmt_mm(r["rms_tracking_error_mean_m"]), fmt_bar(r["peak_chamber_pressure_Pa"]),
            fmt_bar(r["min_chamber_pressure_Pa"]),
            f"{fmt_bar(r['min_supply_pressure_Pa'])} ({fmt_bar(r['min_supply_pressure_after_skip_Pa'])} "
            f"after {LOAD_SKIP_S:g} s)",
            fmt_bar(r["max_supply_pressure_Pa"])]


def table_b_rows(modes):
    """Rows of Table B (:data:`TABLE_B_HEAD`): paper, prescribed, body for each mode."""
    return [_table_b_row(mode, d, variant) for mode, d in modes.items() for variant in ("paper", *VARIANTS)]


def headline(comp):
    """A plain-text version of Table B for the terminal."""
    lines = [f"{'mode':<20} {'source':<26} {'efficiency':>11} {'pump':>9} {'useful+':>9} {'RMS worst':>10}"]
    for mode, d in comp["modes"].items():
        for variant in ("paper", *VARIANTS):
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
                             f"{fmt_percent(r['efficiency']):>11} {fmt_kw(r['pump_mean_power_W']):>9} "
                             f"{fmt_kw(r['useful_mean_power_W']):>9} {fmt_mm(r['rms_tracking_error_m']):>10}")
    ia = comp.get("integrator_agreement") or {}
    if ia.get("max_normalised") is not None:
        lines.append(f"{ia.get('integrator', 'fixed step')} vs merson: max normalised difference "
                     f"{ia['max_normalised'] * 100:.3f} % (limit 0.5 %), efficiency differs by "
                     f"{ia['efficiency_relative_diff'] * 100:.3f} %")
    return "\n".join(lines)


# =============================================================================================================
# explanations: a sentence group for every difference > DIFF_LIMIT from the paper, each backed by a saved run
# =============================================================================================================
def _ledger_sentence(r, sh):
    """Where the pump energy of run metrics ``r`` goes (ledger shares ``sh``)."""
    return (f"Its energy ledger puts {fmt_percent(sh['throttling'], 0)} of the pump energy into valve "
            f"throttling and {fmt_percent(sh['pilot'], 0)} into the pilot stages (a constant flow at the "
            f"{fmt_bar(r['pressure_setpoint_Pa'])} supply, whatever the motion); the cylinders see "
            f"peak chamber pressures of {fmt_bar(r['peak_chamber_pressure_Pa'])} while the supply is held "
            f"at {fmt_bar(r['max_supply_pressure_Pa'])}.")


def _table3_pressure_sentence():
    """The cap-side pressure that holding Table 3's loads needs."""
    need = [PAPER_STANDUP_LOAD_N[t] / C.cap_area(t) for t in PAPER_STANDUP_LOAD_N]
    return (f"Holding the Table-3 loads alone needs {min(need) / BAR:.0f}-{max(need) / BAR:.0f} bar "
            f"on the cap side (force / cap area), so most of the 210 bar is dropped across the "
            f"valve edges.")


def _sweep_sentences(rows):
    """What the regulator sweep of a run shows: the best kept lower setting and the dropped ones."""
    txt = []
    best = best_lower_setting(rows)
    dropped = [x for x in rows if not x["kept"]]
    if best is not None:
        rise = (f", {fmt_percent(best['efficiency_rise_half'])} over the rise alone"
                if best.get("efficiency_rise_half") is not None else "")
        txt.append(f"Lowering the regulator setting (the paper's own proposal) raises it: "
                   f"{fmt_percent(best['efficiency'])} at {best['setpoint_bar']:.0f} bar{rise} (run "
                   f"`{best['run_rel']}`, worst RMS tracking {fmt_mm(best['rms_tracking_error_m'])}).")
    if dropped:
        txt.append("Dropped (status not ok or tracking RMS >= 2 mm): " + ", ".join(
            f"{x['setpoint_bar']:.0f} bar ({fmt_percent(x['efficiency'])}, {fmt_mm(x['rms_tracking_error_m'])}, "
            f"{x['status']})" for x in dropped) + ".")
    return txt


def _half_period_sentence(r, run_rel):
    """Mode 1: efficiency over the rise and over the lowering half."""
    rh, lh = r["rise_half"], r.get("lowering_half") or {}
    return (f"Half of mode 1 is lowering, where the loads do the work: over the rise alone "
            f"(t < {r['period_s'] / 2:.2f} s) the efficiency is {fmt_percent(rh['efficiency'])}, over the "
            f"lowering {fmt_percent(lh.get('efficiency'))} (from the time series of `{run_rel}`).")


def _walk_prescribed_sentences(sh, walk_loads):
    """Mode 2 with the paper's sine loads: no net work over a cycle; rod inertia against the load."""
    txt = [f"With the paper's loads taken literally (a sine load in phase with a sine position), load "
           f"and velocity are 90 degrees apart, so the load does no net work over a cycle: the net "
           f"useful work is {fmt_percent(sh['useful_net'])} of the pump energy and the cylinder friction "
           f"alone is {fmt_percent(sh['friction'])}; only the positive quarter-cycles count as useful."]
    ratios = [walk_loads[c]["prescribed"]["rms_N"] / walk_loads[c]["paper"]["rms_N"] for c in walk_loads
              if walk_loads[c]["prescribed"] and walk_loads[c]["paper"]["rms_N"]]
    if ratios:
        txt.append(f"The rod inertia (lumped masses from the body) works against the load: the cylinder "
                   f"force RMS is {min(ratios):.2f}-{max(ratios):.2f} x the paper's load RMS.")
    return txt


def _body_load_sentence(r):
    """Body runs: their loads are not Table 3's."""
    ba = r.get("balance_rms_fraction_of_weight")
    return ("The body-driven loads are not Table 3's constants (Table A): they change sign and are "
            "smaller on average"
            + (f", and the world balance spring on the pelvis carries an RMS {fmt_percent(ba, 0)} of the weight"
               if ba else ", and no world spring holds the body: the feet and the cylinders carry and balance it"
               if ba is not None else "")
            + ", so less of the pump power becomes positive cylinder work.")


def _efficiency_explanation(mode, variant, r, loads, sweeps, runs_rel):
    """The explanation of one run's efficiency, or None when it is within DIFF_LIMIT of the paper's."""
    paper_eff = PAPER[mode]["efficiency"]
    name = MODE_RUNS[mode][variant]
    eff = r["efficiency"]
    if eff is None or abs(eff - paper_eff) <= DIFF_LIMIT * paper_eff:
        return None
    sh = ledger_shares(r)
    txt = [f"{MODE_TITLE[mode]}, {variant} run `{runs_rel[name]}`: efficiency {fmt_percent(eff)} against the "
           f"paper's {paper_eff * 100:.0f} % ({(eff / paper_eff - 1) * 100:+.0f} %)."]
    if sh:
        txt.append(_ledger_sentence(r, sh))
    if mode == "standup" and variant == "prescribed":
        txt.append(_table3_pressure_sentence())
    rows = sweeps.get(name)
    if rows:
        txt += _sweep_sentences(rows)
    if mode == "standup" and r.get("rise_half") and r["rise_half"].get("efficiency") is not None:
        txt.append(_half_period_sentence(r, runs_rel[name]))
    if mode == "walk" and variant == "prescribed" and sh:
        txt += _walk_prescribed_sentences(sh, loads.get("walk", {}))
    if variant == "body":
        txt.append(_body_load_sentence(r))
    return {"mode": mode, "variant": variant, "topic": "efficiency", "ours": eff, "paper": paper_eff,
            "backed_by": [runs_rel[name]] + ([x["run_rel"] for x in (rows or [])]), "text": " ".join(txt)}


def _failed_run_explanation(mode, variant, fail, runs_rel, path_abs):
    """A run that did not complete, and what its partial bundle shows (the demanded force at divergence)."""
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
    return {"mode": mode, "variant": variant, "topic": "run_failed", "backed_by": [path], "text": txt}


def _valve_explanation(valve):
    """The servo-valve step where its t63 differs by more than DIFF_LIMIT from the reference; else None."""
    bad = []
    for p, a, b in zip(valve["supply_bar"], valve["t63_s"], valve["t90_s"]):
        ref = valve["reference"].get(str(int(round(p))))
        if ref and a and abs(a / ref["t63_s"] - 1) > DIFF_LIMIT:
            bad.append((p, a, ref["t63_s"]))
    if not bad:
        return None
    ps = np.array(valve["supply_bar"], float)
    t63 = np.array(valve["t63_s"], float)
    tref = np.array([valve["reference"][str(int(round(p)))]["t63_s"] for p in ps])
    k_ours = float(np.polyfit(np.log(ps), np.log(t63), 1)[0])
    k_ref = float(np.polyfit(np.log(ps), np.log(tref), 1)[0])
    q = valve.get("pilot_flow_m3s")
    kq = float(np.polyfit(np.log(ps), np.log(q), 1)[0]) if q else None
    return {"mode": None, "variant": "valve", "topic": "valve_step",
            "backed_by": ["valve_step/valve_step.json"],
            "text": "Servo-valve step: t63 differs by more than 20 % from the reference at "
                    + ", ".join(f"{p:.0f} bar ({a * 1e3:.2f} vs {r * 1e3:.2f} ms)" for p, a, r in bad)
                    + f". The reference t63 scales as p^{k_ref:.2f} (a spool speed proportional to the "
                      f"sqrt(p) pilot flow), ours as p^{k_ours:.2f}"
                    + (f" although our pilot flow does scale as p^{kq:.2f}" if kq is not None else "")
                    + ": part of our step time does not shorten with pressure "
                      "(valve_step/valve_step.json)."}


def _load_explanation(mode, table_a, runs_rel):
    """Body against prescribed cylinder force RMS where they differ by more than DIFF_LIMIT; else None."""
    compared = [(c, row["ratio"]["rms"]) for c, row in table_a.items()
                if row["body"] is not None and row["prescribed"] is not None]
    big = [(c, r) for c, r in compared if r is not None and abs(r - 1) > DIFF_LIMIT]
    if not big:
        return None
    body_name = MODE_RUNS[mode]["body"]
    return {"mode": mode, "variant": "body", "topic": "loads",
            "backed_by": [runs_rel[MODE_RUNS[mode]["prescribed"]], runs_rel[body_name]],
            "text": f"{MODE_TITLE[mode]}: the body-derived cylinder force RMS differs by more than 20 % "
                    f"from the prescribed one on {len(big)} of {len(compared)} cylinders (ratio body/prescribed "
                    + ", ".join(f"{c} {r:.2f}" for c, r in big)
                    + "): the body's loads follow the posture, its balance and the foot contacts, the "
                      "paper's are constants (mode 1) or a fixed sine (mode 2)."}


def explanations(modes, loads, sweeps, runs_rel, valve=None, path_abs=None):
    """Sentences for every difference > 20 % from the paper, each naming the run(s) that back it. Returns a list
    of {mode, variant, topic, backed_by, text[, ours, paper]}."""
    path_abs = path_abs or {}
    out = [_efficiency_explanation(mode, v, modes[mode][v], loads, sweeps, runs_rel)
           for mode in modes for v in VARIANTS if modes[mode][v] is not None]
    out += [_failed_run_explanation(mode, v, modes[mode][v + "_failure"], runs_rel, path_abs)
            for mode in modes for v in VARIANTS if modes[mode].get(v + "_failure")]
    if valve is not None:
        out.append(_valve_explanation(valve))
    out += [_load_explanation(mode, table_a, runs_rel) for mode, table_a in loads.items()]
    return [e for e in out if e is not None]


# =============================================================================================================
# the report, section by section
# =============================================================================================================
def _intro_blocks(comp):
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
    return B


def _findings_blocks(comp):
    rows = []
    for mode, fv in comp["findings"].items():
        for variant, f in fv.items():
            t = f["traces_input"]
            e = f["efficiency_in_paper_range"]
            m12 = f["mode1_more_efficient_than_mode2"]
            lo, hi = PAPER[mode]["efficiency_range"]
            rng = f">= {lo * 100:.0f} %" if hi is None else f"{lo * 100:.0f}-{hi * 100:.0f} %"
            rows.append([MODE_TITLE[mode], variant,
                         f"{fmt_yes_no(t['holds'])} (worst RMS {fmt_mm(t.get('worst_rms_tracking_error_m'))} "
                         f"vs < 2 mm)",
                         f"{fmt_yes_no(m12['holds'])} (mode 1 {fmt_percent(m12['standup'])}, mode 2 "
                         f"{fmt_percent(m12['walk'])})",
                         f"{fmt_yes_no(e['holds'])} ({fmt_percent(e.get('efficiency'))} vs {rng})"])
    return [("h", 2, "The paper's qualitative findings"),
            ("table", ["mode", "run", "(1) drives trace the input", "(2) mode 1 more efficient than mode 2",
                       "(3) efficiency in the paper's range"], rows)]


def _efficiency_note(mode, variant, r):
    """Whole-run efficiency from the time series (mode 1: per half period) beside the ledger's."""
    if r.get("rise_half"):
        return (f"{MODE_TITLE[mode]}, {variant}: efficiency over the rise (t < {r['period_s'] / 2:.2f} s) "
                f"{fmt_percent(r['rise_half']['efficiency'])}, over the lowering "
                f"{fmt_percent((r.get('lowering_half') or {}).get('efficiency'))}; whole run from the time "
                f"series {fmt_percent(r['efficiency_timeseries'])} (ledger {fmt_percent(r['efficiency'])}); net "
                f"useful mean power {fmt_kw(r['useful_net_mean_power_W'])}.")
    return (f"{MODE_TITLE[mode]}, {variant}: whole run from the time series "
            f"{fmt_percent(r['efficiency_timeseries'])} (ledger {fmt_percent(r['efficiency'])}); net useful mean "
            f"power {fmt_kw(r['useful_net_mean_power_W'])}.")


def _table_b_blocks(comp, figs):
    modes = comp["modes"]
    B = [("h", 2, "Table B: power, efficiency, tracking and pressures per mode"),
         ("table", TABLE_B_HEAD, table_b_rows(modes)),
         ("ul", [_efficiency_note(mode, v, modes[mode][v]) for mode in modes for v in VARIANTS
                 if modes[mode][v]])]
    for mode in modes:
        if f"power_{mode}" in figs:
            B.append(("img", f"figures/power_{mode}.png", f"Pump and useful power, {MODE_TITLE[mode]}"))
    return B


def _moments_blocks(comp, figs):
    """The body-driven walk's joint moment peaks per kg beside Winter's normative ranges (issue 14)."""
    rows = comp.get("walk_moments")
    B = [("h", 2, "The walk's joint moments beside people's")]
    if not rows:
        return B + [("p", "not available (the body-driven walk did not run)")]
    B.append(("table", ["peak", "phase window (% of the cycle)", "Winter (N m/kg)", "this walk (N m/kg)", "inside"],
              [[r["label"], f"{100 * r['window'][0]:.0f}-{100 * r['window'][1]:.0f}",
                f"{r['winter'][0]:.1f}-{r['winter'][1]:.1f}", f"{r['peak_Nm_per_kg']:.2f}",
                "yes" if r["winter"][0] <= r["peak_Nm_per_kg"] <= r["winter"][1] else "no"] for r in rows]))
    B.append(("p", "The cylinders' torque at each joint per kilogram of the whole system (wearer, exoskeleton, "
                   "hydraulics, payload), extensor and plantarflexor positive, both legs binned over the gait "
                   "phase after the start ramp; the peak within the window widened by 5 % of the cycle each "
                   "side. Winter (1991), natural cadence: docs/sources.md#normative-gait-moments; discussion: "
                   "docs/balance.md#joint-moments-beside-peoples. Reproduce with `python -m exo_mj.balance_report "
                   "RUN_DIR`."))
    if "walk_moments" in figs:
        B.append(("img", "figures/walk_moments.png", "Hip, knee and ankle moments of the walk beside Winter's "
                                                     "peak ranges"))
    return B


def _differences_blocks(comp, figs):
    B = [("h", 2, "Where we differ from the paper by more than 20 %, and why"),
         ("ul", [e["text"] for e in comp["explanations"]] or ["no difference above 20 %"]),
         ("h", 3, "Sweep of the pump regulator setting (hydraulics.pressure_setpoint)")]
    rows = []
    for base, rs in comp["sweeps"].items():
        for r in rs:
            rows.append([base, f"{r['setpoint_bar']:.0f}", r["status"], fmt_percent(r["efficiency"]),
                         fmt_percent(r.get("efficiency_rise_half")) if mode_of_run(base) == "standup" else "",
                         fmt_kw(r["pump_mean_power_W"]), fmt_mm(r["rms_tracking_error_m"]),
                         fmt_bar(r["min_supply_pressure_Pa"]), "yes" if r["kept"] else "no", f"`{r['run_rel']}`"])
    B.append(("table", ["run", "setting [bar]", "status", "efficiency", "efficiency, rise half", "pump mean power",
                        "worst RMS tracking", "min supply p", "kept", "bundle"], rows))
    B.append(("p", "Kept: status ok and worst RMS tracking < 2 mm. Reproduce one point with `exo-mj run "
                   "scenarios/paper_standup.toml --set hydraulics.pressure_setpoint=120e5 --out DIR --no-video`."))
    if "efficiency_sweep" in figs:
        B.append(("img", "figures/efficiency_sweep.png", "Efficiency and tracking against the regulator setting"))
    return B


def _three_stats(stats, kind):
    """"mean / peak / RMS" of one Table A cell (kN, or plain ratios for kind "ratio")."""
    if kind == "ratio":
        return f"{fmt_number(stats.get('mean'))} / {fmt_number(stats.get('peak'))} / {fmt_number(stats.get('rms'))}"
    return f"{fmt_kn(stats.get('mean_N'))} / {fmt_kn(stats.get('peak_N'))} / {fmt_kn(stats.get('rms_N'))}"


def _table_a_blocks(comp, figs):
    B = [("h", 2, "Table A: prescribed loads against body-derived loads"),
         ("p", f"Cylinder force statistics over t >= {LOAD_SKIP_S} s, kN (mean, peak = max |F|, RMS). "
               "Paper: Table 3 constants in mode 1; sine amplitude A in mode 2 (mean 0, peak A, RMS A/sqrt 2). "
               "Ratio = body / prescribed (mean ratio left out where the prescribed mean is ~0).")]
    for mode, L in comp["loads"].items():
        B.append(("h", 3, f"{MODE_TITLE[mode]}: {MODE_RUNS[mode]['prescribed']} vs {MODE_RUNS[mode]['body']}"))
        rows = [[c, _three_stats(row["paper"], "force"), _three_stats(row["prescribed"] or {}, "force"),
                 _three_stats(row["body"] or {}, "force"), _three_stats(row["ratio"] or {}, "ratio")]
                for c, row in L.items()]
        B.append(("table", ["cylinder", "paper mean/peak/RMS", "prescribed (ours) mean/peak/RMS",
                            "body mean/peak/RMS", "ratio body/prescribed mean/peak/RMS"], rows))
        if f"loads_{mode}" in figs:
            B.append(("img", f"figures/loads_{mode}.png", f"Load histories, {MODE_TITLE[mode]}"))
    for n in ("paper_standup", "paper_walk"):
        if f"displacement_{n}" in figs:
            B.append(("img", f"figures/displacement_{n}.png",
                      f"Piston displacement against the input, {n} (paper Figs. "
                      f"{'13-17' if n == 'paper_standup' else '20-22'})"))
    return B


def _integrator_blocks(comp):
    B = [("h", 2, "Integrator agreement: the production integrator against RK-Merson (paper_standup)")]
    ia = comp["integrator_agreement"]
    if ia is None:
        B.append(("p", "not available (a run failed)"))
        return B
    rows = [[q, f"{v['max_abs_diff']:.4g}", f"{v['range']:.4g}", fmt_percent(v["normalised"], 4),
             f"{v['worst_channel']} at {v['time_of_max_s']:.3f} s",
             f"{fmt_percent(v['worst_per_channel_normalised'], 4)} ({v['worst_per_channel']})"]
            for q, v in ia["quantities"].items() if q != "supply_pressure"]
    B.append(("table", ["quantity", "max abs diff (SI)", "range over 10 cylinders", "normalised (limit 0.5 %)",
                        "where", "worst single channel / its own range"], rows))
    B.append(("p", f"Max normalised difference {fmt_percent(ia['max_normalised'], 4)}: "
                   f"{'within' if ia['ok'] else 'OUTSIDE'} the 0.5 % requirement. Efficiency "
                   f"{ia.get('integrator', 'fixed step')} {fmt_percent(ia['efficiency_fixed'], 3)}, merson "
                   f"{fmt_percent(ia['efficiency_merson'], 3)}, relative "
                   f"difference {fmt_percent(ia['efficiency_relative_diff'], 4)}. Supply pressure max difference "
                   f"{ia['quantities']['supply_pressure']['max_abs_diff'] / BAR:.4f} bar. Runs `{ia['runs'][0]}`"
                   f" and `{ia['runs'][1]}` (`--set sim.integrator=merson`)."))
    return B


def _valve_blocks(comp, figs):
    B = [("h", 2, "Servo-valve step (paper Fig. 12) against the catalogue-class reference")]
    v = comp["valve_step"]
    if v is None:
        B.append(("p", "not run"))
        v = {"supply_bar": [], "t63_s": [], "t90_s": [], "reference": {}}
    rows = []
    for p, a, b in zip(v["supply_bar"], v["t63_s"], v["t90_s"]):
        ref = v["reference"].get(str(int(round(p))), {})
        rows.append([f"{p:.0f}", fmt_number(a and a * 1e3), fmt_number(ref.get("t63_s") and ref["t63_s"] * 1e3),
                     fmt_number(b and b * 1e3), fmt_number(ref.get("t90_s") and ref["t90_s"] * 1e3)])
    B.append(("table", ["supply [bar]", "t63 ours [ms]", "t63 reference [ms]", "t90 ours [ms]",
                        "t90 reference [ms]"], rows))
    B.append(("p", "Reference: docs/sources.md#step-response-reference curve (exo_mj.benches.REFERENCE_STEP_PCT), "
                   "t63/t90 interpolated. Reproduce with `exo-mj valve-step --out DIR`."))
    if "valve_step" in figs:
        B.append(("img", "figures/valve_step.png", "Spool step response against the reference curves"))
    return B


def _runs_blocks(comp):
    runs = comp["runs"]
    allruns = list(runs.values()) + [r for d in comp.get("sweep_runs", {}).values() for p, r in d.items()
                                     if r["name"] not in runs]
    rows = [[r["name"], r["scenario"], " ".join(f"--set {s}" for s in r["set"]) or "-", r["status"],
             "yes" if r["reused"] else "no",
             {True: "older", False: "current", None: "unknown"}[r.get("stale")],
             fmt_number(r["wall_s"], "{:.1f} s"), f"`{r['path_rel']}`"] for r in allruns]
    return [("h", 2, "Runs"),
            ("table", ["run", "scenario", "overrides", "status", "reused", "sources", "wall", "bundle"], rows),
            ("p", f"Simulator source fingerprint: `{comp.get('source_fingerprint')}` (sha256 of exo_mj/, models/, "
                  "scenarios/; runs/paper-manifest.json records the one each run was made with)."),
            ("p", f"Report built in {comp['wall_time_s']:.0f} s.")]


def report_blocks(comp, figs, proposal=()):
    """The report as blocks, from the comparison dict (comparison.json) and the figures written (key -> path);
    ``proposal``: the blocks of "The paper's proposal, tried" (:func:`exo_mj.paper.proposal.proposal_blocks`),
    placed after the regulator sweep."""
    return (_intro_blocks(comp) + _findings_blocks(comp) + _table_b_blocks(comp, figs) + _moments_blocks(comp, figs)
            + _differences_blocks(comp, figs) + list(proposal) + _table_a_blocks(comp, figs) + _integrator_blocks(comp)
            + _valve_blocks(comp, figs) + _runs_blocks(comp))
