"""The numbers a study keeps per run (a *record*), their aggregation over several scenarios, and the CSV files.

A record is a small JSON-able dict: ``status`` ("ok", "diverged", "failed"; "interrupted" / "lost" for a run that
did not finish, never stored), ``reason`` (the error, or None), the metrics of :data:`METRICS` (None unless
"ok") and the timings ``wall_time_s`` (s, the whole run in its worker: start-up, time loop, bundle) and
``setup_wall_time_s`` (s, the run's start-up as summary.json reports it).

CSV floats are written with ``repr``, so a value reads back bit for bit and the same results give the same file.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from exo_mj import atomic

#: metric -> (unit, how several scenarios combine, preferred direction)
METRICS = {
    "pump.energy_J": ("J", "sum", "minimize"),
    "pump.mean_power_W": ("W", "time-weighted mean", "minimize"),
    "useful.positive_work_J": ("J", "sum", "maximize"),
    "efficiency.positive_work": ("-", "sum of positive work / sum of pump energy", "maximize"),
    "worst_rms_tracking_m": ("m", "max", "minimize"),
    "worst_max_tracking_m": ("m", "max", "minimize"),
    "peak_pressure_Pa": ("Pa", "max", "minimize"),
    "mean_supply_pressure_Pa": ("Pa", "time-weighted mean", "minimize"),
    "force_clip_steps": ("steps", "sum", "minimize"),
    "sim_time_s": ("s", "sum", "minimize"),
}
#: metric columns of results.csv, after the varied keys and ``status``
CSV_METRICS = ("pump.energy_J", "efficiency.positive_work", "worst_rms_tracking_m", "worst_max_tracking_m",
               "peak_pressure_Pa", "mean_supply_pressure_Pa", "force_clip_steps")
#: timing columns, last in every CSV (they differ from run to run; everything before them does not)
TIMING_COLUMNS = ("wall_time_s", "setup_wall_time_s")
FINAL = ("ok", "diverged", "failed")  # statuses a record file keeps (a resumed study does not rerun them)


def _mean_supply_pressure(summary, bundle):
    """pump.mean_supply_pressure_Pa of the summary, else the mean of the bundle's ``supply_pressure`` channel
    (uniform samples: the time average), Pa."""
    v = summary.get("pump", {}).get("mean_supply_pressure_Pa")
    if v is not None:
        return float(v)
    f = Path(bundle) / "timeseries.npz"
    try:
        with np.load(f, allow_pickle=False) as z:
            return float(np.mean(z["supply_pressure"]))
    except (OSError, KeyError, ValueError):
        return None


def _force_clips(summary):
    """Body steps at which a cylinder force was clipped to the MJCF ctrlrange (0 if none or no body)."""
    return int(sum(v for k, v in summary.get("warnings", {}).items() if "ctrlrange" in k and isinstance(v, int)))


def _num(v):
    return None if v is None else float(v)


def metrics(summary, bundle):
    """The :data:`METRICS` of an ok run from its summary.json dict (and its bundle directory), Python numbers."""
    return {k: (v if k == "force_clip_steps" else _num(v)) for k, v in _metrics(summary, bundle).items()}


def _metrics(summary, bundle):
    cyl = summary["cylinders"].values()
    rms = [c["rms_tracking_error_m"] for c in cyl if c["rms_tracking_error_m"] is not None]
    mx = [c["max_tracking_error_m"] for c in cyl if c["max_tracking_error_m"] is not None]
    pk = [c["peak_pressure_Pa"] for c in cyl if c["peak_pressure_Pa"] is not None]
    return {"pump.energy_J": summary["pump"]["energy_J"], "pump.mean_power_W": summary["pump"]["mean_power_W"],
            "useful.positive_work_J": summary["useful"]["positive_work_J"],
            "efficiency.positive_work": summary["efficiency"]["positive_work"],
            "worst_rms_tracking_m": max(rms) if rms else None, "worst_max_tracking_m": max(mx) if mx else None,
            "peak_pressure_Pa": max(pk) if pk else None,
            "mean_supply_pressure_Pa": _mean_supply_pressure(summary, bundle),
            "force_clip_steps": _force_clips(summary), "sim_time_s": summary["sim_time_s"]}


def aggregate(records):
    """The metrics of several runs (one trial over several scenarios) combined as :data:`METRICS` says; None
    for all when any run is not ok."""
    if any(r["status"] != "ok" for r in records):
        return {k: None for k in METRICS}
    out = {}
    T = sum(r["sim_time_s"] for r in records)
    for k, (_, how, _) in METRICS.items():
        vals = [r[k] for r in records]
        if any(v is None for v in vals):
            out[k] = None
        elif how == "sum":
            out[k] = sum(vals)
        elif how == "max":
            out[k] = max(vals)
        elif how == "time-weighted mean":
            out[k] = sum(v * r["sim_time_s"] for v, r in zip(vals, records)) / T if T > 0 else None
    e = out["pump.energy_J"]
    out["efficiency.positive_work"] = out["useful.positive_work_J"] / e if e and out["useful.positive_work_J"] \
        is not None else None
    return out


def cell(v):
    """A CSV cell: '' for None, repr for floats, TOML-like for bools and lists, the text for strings."""
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple)):
        from exo_mj.study.spec import toml_literal

        return toml_literal(list(v))
    return str(v)


def write_csv(path, header, rows):
    """Write a CSV (header + rows of cells) atomically; newline-terminated lines, no quoting unless needed."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow([cell(v) for v in row])
    atomic.write_text(path, buf.getvalue())


def read_csv(path):
    """(header, rows) of a CSV written by :func:`write_csv` (cells as text)."""
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    return rows[0], rows[1:]


def read_record(path):
    """The record stored at ``path`` (JSON), or None when it is missing, unreadable or not final."""
    try:
        rec = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return rec if isinstance(rec, dict) and rec.get("status") in FINAL else None
