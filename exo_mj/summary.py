"""The summary of a run (``summary.json``) and its few printed lines."""

from __future__ import annotations

import numpy as np

from exo_mj import constants as C
from exo_mj.errors import SimulationDiverged
from exo_mj.units import BAR


def summarize(sc, mode, result, wall, status):
    """summary.json of a finished (or stopped) run: tracking, forces, pressures, pump, efficiency, the energy ledger
    and the mode's own entries (:attr:`exo_mj.modes.Mode.summarize`)."""
    rec, hs, info, error = result
    ch = rec.channels()
    t = ch["time"]
    skip = t >= sc.sim.metrics_skip
    books = hs.ledger()
    per = hs.per_drive_ledger()
    cyl = {}
    abs_work = 0.0
    for i, c in enumerate(C.CYLINDERS):
        e = (ch[f"{c}.length"] - ch[f"{c}.reference_length"])[skip]
        f = ch[f"{c}.force"]
        p = np.maximum(ch[f"{c}.p_a"], ch[f"{c}.p_b"])
        pw = ch[f"{c}.useful_power"]
        aw = float(np.trapezoid(np.abs(pw), t)) if len(t) > 1 else 0.0
        abs_work += aw
        cyl[c] = {"rms_tracking_error_m": float(np.sqrt(np.mean(e**2))) if e.size else None,
                  "max_tracking_error_m": float(np.abs(e).max()) if e.size else None,
                  "peak_force_N": float(np.abs(f).max()) if f.size else None,
                  "mean_force_N": float(f.mean()) if f.size else None,
                  "rms_force_N": float(np.sqrt(np.mean(f**2))) if f.size else None,
                  "peak_pressure_Pa": float(p.max()) if p.size else None,
                  "min_pressure_Pa": float(np.minimum(ch[f"{c}.p_a"], ch[f"{c}.p_b"]).min()) if p.size else None,
                  "useful_work_J": float(per[c]["useful_work"]),
                  "positive_work_J": float(per[c]["useful_work_positive"]),
                  "absolute_work_J": aw,
                  "throttling_loss_J": float(per[c]["throttling"])}
    T = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    e_pump = books["pump_energy"]
    summary = {
        "scenario": sc.name, "mode": sc.mode, "status": status,
        "pressure_control": sc.hydraulics.pressure_control, "valve_type": sc.hydraulics.valve_type,
        "model": info.get("model"),
        "sim_time_s": T, "wall_time_s": wall,
        "realtime_factor": T / info["loop_wall_time_s"] if info.get("loop_wall_time_s") else None,
        "realtime_factor_note": "simulated time / wall time of the time-stepping loop (setup, the start-up "
                                "stability check, the equilibrium solve and the settling phase excluded)",
        "setup_wall_time_s": info.get("setup_wall_time_s"),
        "compile_wall_time_s": info.get("compile_wall_time_s"),
        "compile_note": "compiling (or loading from numba's cache) the kernels, before the time loop, on a copy of "
                        "the run; part of setup_wall_time_s",
        "body_timestep_s": sc.sim.body_timestep if info.get("model") else None,
        "hydraulic_substep_s": sc.sim.hydraulic_substep, "hydraulic_integrator": sc.sim.integrator,
        "jacobian_refresh_s": sc.sim.jacobian_refresh if sc.sim.integrator == "rosw" else None,
        "hydraulic_steps": _hydraulic_steps(sc, hs),
        "mobility_method": info.get("mobility_method"),
        "second_pass": info.get("second_pass"),
        "hydraulic_states": info["hydraulic_states"], "fidelity": sc.sim.fidelity,
        "coupling": sc.sim.coupling if info.get("model") else "prescribed loads (rods as ODE states)",
        "cylinders": cyl,
        "pump": {"energy_J": e_pump, "mean_power_W": e_pump / T if T else None,
                 "mean_supply_pressure_Pa": (float(np.trapezoid(ch["supply_pressure"], t)) / T if T
                                             else float(ch["supply_pressure"][0])),
                 "min_supply_pressure_Pa": float(ch["supply_pressure"].min()),
                 "max_supply_pressure_Pa": float(ch["supply_pressure"].max()),
                 "mean_setting_Pa": (float(np.trapezoid(ch["pressure_setpoint"], t)) / T if T
                                     else float(ch["pressure_setpoint"][0]))},
        "pressure_law": info.get("pressure_law"),
        "useful": {"energy_J": books["useful_work"], "mean_power_W": books["useful_work"] / T if T else None,
                   "positive_work_J": books["useful_work_positive"],
                   "positive_mean_power_W": books["useful_work_positive"] / T if T else None},
        "efficiency": {"positive_work": books["useful_work_positive"] / e_pump if e_pump > 0 else None,
                       "absolute_work": abs_work / e_pump if e_pump > 0 else None},
        "energy_ledger_J": {k: float(v) for k, v in books.items()},
        "pilot_share": books["pilot_loss"] / e_pump if e_pump > 0 else None,
        "energy_balance_residual": books["relative_residual"],
        "clamp_events": int(hs.clamps.sum()),
        "warnings": info.get("warnings", {}),
        "total_weight_N": info.get("total_weight_N"),
        "stability": info.get("stability"),
        "reference": info.get("reference"),
    }
    summary.update(mode.summarize(ch, info))
    if info.get("model") and ch.get("qpos") is not None and len(t) > 2:
        from exo_mj import balance_analysis

        # floor contacts, ZMP margin, foot loads: recomputed from the recorded state (what a saved run allows too)
        summary["ground"] = balance_analysis.summarize(balance_analysis.run_model(sc), ch, skip=sc.sim.metrics_skip)
        ba = summary.get("balance_assistance")
        if ba and info.get("total_weight_N"):
            ba["peak_fraction_of_weight"] = ba["peak_N"] / info["total_weight_N"]
    if error is not None:
        exc = error[1]
        summary["error"] = str(exc) if str(exc) else error[0]
        if isinstance(exc, SimulationDiverged):
            summary["divergence"] = {"time_s": exc.time_s, "state": exc.state, "drive": exc.drive,
                                     "value": exc.value, "reason": exc.reason}
    return summary


def _hydraulic_steps(sc, hs):
    """The ROS34PW2 steps of the recorded run (sim.step_tolerance): how many of one sub-step and of two, and the
    trials of two rejected by the error estimate; None for the other integrators."""
    if sc.sim.integrator != "rosw":
        return None
    single, double, rejected = (int(v) for v in hs.step_stats)
    return {"step_tolerance": sc.sim.step_tolerance, "single_substep": single, "double_substep": double,
            "rejected_double": rejected,
            "share_of_time_in_double_steps": 2 * double / (single + 2 * double) if single + double else None}


def format_summary(s, out):
    lines = [f"{s['scenario']} ({s['mode']}): status {s['status']}, {s['sim_time_s']:.2f} s simulated, "
             f"{s['realtime_factor'] or 0:.2f}x real time in the time loop ({s['wall_time_s']:.1f} s wall with "
             f"start-up), {s['hydraulic_states']} hydraulic states"]
    if s.get("compile_wall_time_s") is not None:
        lines.append(f"  start-up {s['setup_wall_time_s']:.1f} s, of which {s['compile_wall_time_s']:.1f} s compiling "
                     "the kernels (numba; cached after the first run)")
    lines.append(f"  {s['valve_type']} valves, {s['pressure_control']} supply pressure: mean "
                 f"{s['pump']['mean_supply_pressure_Pa'] / BAR:.1f} bar, pilot loss "
                 f"{(s['pilot_share'] or 0) * 100:.1f} % of the pump energy")
    lines.append(f"  pump: mean power {(s['pump']['mean_power_W'] or 0) / 1e3:.2f} kW, min supply "
                 f"{s['pump']['min_supply_pressure_Pa'] / BAR:.1f} bar; efficiency (positive work) "
                 f"{(s['efficiency']['positive_work'] or 0) * 100:.1f} %, ledger residual "
                 f"{s['energy_balance_residual'] * 100:.3f} %")
    rms = [c["rms_tracking_error_m"] for c in s["cylinders"].values() if c["rms_tracking_error_m"] is not None]
    if rms:
        lines.append(f"  tracking: worst RMS {max(rms) * 1e3:.2f} mm, worst max "
                     f"{max(c['max_tracking_error_m'] for c in s['cylinders'].values()) * 1e3:.2f} mm")
    ba = s.get("balance_assistance", {})
    if ba.get("rms_N") is not None:
        lines.append(f"  balance assistance: RMS {ba['rms_N']:.0f} N ({ba['rms_fraction_of_weight'] * 100:.1f} % of "
                     f"the weight {s['total_weight_N']:.0f} N), peak {ba['peak_N']:.0f} N")
    gr = s.get("ground")
    if gr and gr["zmp"]["min_margin_m"] is not None:
        lines.append(f"  ground: ZMP inside the support polygon {gr['zmp']['inside_share'] * 100:.1f} % of the time, "
                     f"least margin {_mm(gr['zmp']['min_margin_m'])} mm{_near_edge(gr['zmp'])}; foot peaks "
                     f"{gr['feet']['left']['peak_fraction_of_weight']:.2f} / "
                     f"{gr['feet']['right']['peak_fraction_of_weight']:.2f} x weight; pelvis >= "
                     f"{gr['pelvis_min_fraction_of_standing_height'] * 100:.0f} % of standing height; "
                     f"other bodies on the floor: {', '.join(gr['other_contacts']['bodies']) or 'none'}"
                     f"{_slides(gr['feet'])}")
    if s["warnings"]:
        lines.append(f"  warnings: {s['warnings']}")
    lines.append(f"  results: {out}")
    return "\n".join(lines)


def _mm(metres):
    """``metres`` in mm with one decimal, without a "-0.0" for a margin of -1e-7 m (a ZMP on the polygon's edge)."""
    v = round(metres * 1e3, 1)
    return f"{v + 0.0 if v else 0.0:.1f}"


def _slides(feet):
    """"; feet slid up to L / R mm in one stance" (exo_mj.balance_analysis.foot_slides), or "" without it."""
    if "slide_max_m" not in feet["left"]:
        return ""
    return (f"; feet slid up to {_mm(feet['left']['slide_max_m'])} / {_mm(feet['right']['slide_max_m'])} mm in one "
            f"stance")


def _near_edge(zmp):
    """", within 10 mm of an edge N % of the time" (exo_mj.balance_analysis.NEAR_EDGE_M), or "" without it."""
    share = zmp.get("near_edge_share")
    return "" if share is None else f", within 10 mm of an edge {share * 100:.0f} % of the time"
