"""``exo-mj paper``: our runs against what the paper (Borovin, Kostyuk, Seet 2004) states.

Runs (or, with ``reuse``, loads) the four scenarios paper_standup, paper_walk, standup and walk into
``OUT/runs/<name>``, plus an RK-Merson twin of paper_standup, a sweep of the pump regulator setting and each of
the four with a load-sensing pump and with load sensing plus direct-drive valves (23 runs in all,
:func:`exo_mj.paper.runs.run_count`), then writes ``OUT/report.md``, ``OUT/report.html`` (self-contained),
``OUT/comparison.json`` and ``OUT/figures/*.png``.

Every number of the report is computed from the saved run bundles (:func:`exo_mj.runio.load_run`), never from
in-memory simulator objects, so a report can be rebuilt from ``OUT/runs`` alone (``reuse=True``).

Modules: :mod:`~exo_mj.paper.runs` (which runs, making or reusing them, provenance), :mod:`~exo_mj.paper.metrics`
(the numbers and their conventions), :mod:`~exo_mj.paper.figures`, :mod:`~exo_mj.paper.document` (explanations,
report text, markdown / html), :mod:`~exo_mj.paper.proposal` (the section "The paper's proposal, tried").
"""

from __future__ import annotations

import json
import time
from pathlib import Path

from exo_mj.paper.document import REPORT_TITLE, explanations, headline, render_html, render_markdown, report_blocks
from exo_mj.paper.figures import write_figures
from exo_mj.paper.metrics import (INTEGRATOR_LIMIT, LOAD_SKIP_S, TRACKING_LIMIT_M, findings, integrator_agreement,
                                  mode_tables, sweep_tables)
from exo_mj.paper.proposal import pressure_control_table, proposal_blocks, proposal_findings
from exo_mj.paper.runs import (MODE_RUNS, complete_records, ensure_all_runs, load_completed_run, log, record_for,
                               source_fingerprint, valve_step, write_text_atomic)
from exo_mj.runio import json_default

__all__ = ["paper_report", "build_report", "headline", "record_for"]


def paper_report(out_dir, runs_dir=None, reuse=False, progress=True):
    """Run (or reuse) the runs, compare with the paper, write report.md/html, comparison.json, figures/*.png
    into ``out_dir`` (runs into ``runs_dir``, default ``out_dir/runs``). Returns the comparison dict (the content
    of comparison.json)."""
    t_start = time.perf_counter()
    out = Path(out_dir)
    runs_dir = Path(runs_dir) if runs_dir is not None else out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    log(progress, f"runs into {runs_dir}")
    fingerprint = source_fingerprint()
    recs, sweep_recs = ensure_all_runs(runs_dir, reuse, progress, fingerprint)
    valve = valve_step(out / "valve_step")
    return build_report(out, recs, sweep_recs, valve, t_start=t_start, fingerprint=fingerprint)


def relative_to_report(path, out):
    """``path`` relative to the report directory ``out`` when inside it, else as given ("" for no path)."""
    if not path:
        return ""
    path = Path(path)
    try:
        return str(path.resolve().relative_to(Path(out).resolve()))
    except ValueError:
        return str(path)


def _integrator_comparison(data, runs_rel):
    """Integrator agreement of paper_standup and its RK-Merson twin; None when either is missing."""
    fixed, merson = data["paper_standup"], data["paper_standup_merson"]
    if fixed is None or merson is None:
        return None
    ia = integrator_agreement(fixed, merson)
    ia["runs"] = [runs_rel["paper_standup"], runs_rel["paper_standup_merson"]]
    ia["integrator"] = fixed.summary.get("hydraulic_integrator", "fixed step")
    return ia


def _conventions():
    """The ``conventions`` entry of comparison.json."""
    return {"load_skip_s": LOAD_SKIP_S, "tracking_limit_m": TRACKING_LIMIT_M, "integrator_limit": INTEGRATOR_LIMIT,
            "efficiency": "positive useful work of all cylinders / pump energy (energy ledger)",
            "rms_tracking_error_m": "worst cylinder", "force_sign": "+ extends (both runs)"}


def walk_moments(run):
    """The body-driven walk's joint moment peaks beside Winter's (exo_mj.balance_report.compare): a list of
    {label, window (fractions of the cycle), winter (N m/kg range), peak_Nm_per_kg}; None without the run."""
    from exo_mj import balance_report

    if run is None:
        return None
    return [{"label": label, "window": list(window), "winter": list(rng), "peak_Nm_per_kg": peak}
            for label, window, rng, peak in balance_report.compare(run)]


def build_report(out_dir, recs, sweep_recs=None, valve=None, t_start=None, fingerprint=None):
    """Write the report from saved runs. ``recs``: run name -> record (keys of :data:`exo_mj.paper.runs.RUNS` and
    the proposal runs ``proposal/<run>_<variant>``; missing names count as not run); ``sweep_recs``: base run ->
    {setting bar: record}; ``valve``: :func:`exo_mj.paper.runs.valve_step` data or None; ``t_start``:
    time.perf_counter() at the start (s).
    Returns the comparison dict (the content of comparison.json)."""
    t_start = time.perf_counter() if t_start is None else t_start
    out = Path(out_dir)
    fig_dir = out / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    recs = complete_records(recs)

    def rel(p):
        return relative_to_report(p, out)

    runs_rel = {n: rel(r["path"]) for n, r in recs.items()}
    data = {n: load_completed_run(r) for n, r in recs.items()}
    sweeps = sweep_tables(sweep_recs, rel)
    modes, loads = mode_tables(data, recs)
    ia = _integrator_comparison(data, runs_rel)
    figs = write_figures(fig_dir, data, recs, sweeps, valve)
    pressure_control = pressure_control_table(data, recs, rel)
    comp = {"modes": modes, "loads": loads, "integrator_agreement": ia, "sweeps": sweeps,
            "findings": findings({m: {"prescribed": modes[m]["prescribed"], "body": modes[m]["body"]}
                                  for m in modes}),
            "explanations": explanations(modes, loads, sweeps, runs_rel, valve,
                                         {n: r["path"] for n, r in recs.items()}),
            "valve_step": valve,
            "pressure_control": pressure_control,
            "pressure_control_findings": proposal_findings(pressure_control),
            "runs": {n: {**r, "path_rel": runs_rel[n]} for n, r in recs.items()},
            "sweep_runs": {b: {str(p): {**r, "path_rel": rel(r["path"])} for p, r in d.items()}
                           for b, d in (sweep_recs or {}).items()},
            "walk_moments": walk_moments(data.get(MODE_RUNS["walk"]["body"])),
            "source_fingerprint": fingerprint,
            "conventions": _conventions()}
    comp["wall_time_s"] = time.perf_counter() - t_start
    blocks = report_blocks(comp, figs, proposal_blocks(comp))
    write_text_atomic(out / "report.md", render_markdown(blocks))
    write_text_atomic(out / "report.html", render_html(blocks, out, REPORT_TITLE))
    write_text_atomic(out / "comparison.json", json.dumps(comp, indent=2, default=json_default, allow_nan=True))
    return comp
