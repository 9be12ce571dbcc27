"""Hydraulic bench commands: valve step (paper Fig. 12), valve frequency response, pump step. Data + PNG + JSON."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from exo_mj import atomic
from exo_mj.hydraulics import experiments as E
from exo_mj.units import BAR, LPM

# catalogue-class reference curve of the default valve, % of final spool position
# (docs/sources.md#step-response-reference)
REFERENCE_STEP_MS = (0.5, 1, 2, 3, 4, 5, 6, 8, 10, 12, 15)
REFERENCE_STEP_PCT = {70: (6.5, 23.4, 43.7, 59.1, 70.0, 78.0, 83.8, 91.1, 95.0, 97.0, 98.4),
                      140: (9.2, 32.4, 56.4, 72.7, 82.5, 88.8, 92.7, 96.8, 98.4, 99.1, 99.4),
                      210: (11.3, 39.1, 64.5, 80.3, 88.5, 93.4, 96.1, 98.5, 99.2, 99.5, 99.6)}


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: the direct-drive valve's catalogue figure: 0-100 % step in about 12 ms (docs/sources.md#direct-drive-valve)
DIRECT_DRIVE_STEP_MS = 12.0
#: how long the step is recorded, s, per valve type (the direct-drive valve is slower)
STEP_DURATION_S = {"nozzle_flapper": 0.02, "direct_drive": 0.05}


def valve_step_report(out_dir, supply_pressures_bar=(70, 140, 210), params=None, valve_type="nozzle_flapper"):
    """Run the valve step at each pressure; write valve_step.json and valve_step.png. Returns the JSON dict."""
    out_dir = Path(out_dir)
    atomic.make_dir(out_dir)
    duration = STEP_DURATION_S.get(valve_type, 0.05)
    results = [E.valve_step(p * BAR, params=params, valve_type=valve_type, duration=duration)
               for p in supply_pressures_bar]
    q_rated, _ = E.rated_flow(params=params, valve_type=valve_type)
    data = {"valve_type": valve_type, "supply_pressures_Pa": [r["supply_pressure_Pa"] for r in results],
            "t63_s": [r["t63_s"] for r in results], "t90_s": [r["t90_s"] for r in results],
            "rated_flow_m3s": q_rated, "pilot_flow_m3s": [r["pilot_flow_m3s"] for r in results],
            "pilot_power_W": [r["pilot_power_W"] for r in results],
            "final_spool_m": [r["final_spool_m"] for r in results],
            "notes": "current step 0 -> i_N, blocked ports; rated flow at 70 bar valve drop, A and B joined"}
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for r in results:
        line, = ax.plot(r["time"] * 1e3, r["fraction"] * 100, label=f"exo_mj {r['supply_pressure_Pa'] / BAR:.0f} bar")
        ref = REFERENCE_STEP_PCT.get(int(round(r["supply_pressure_Pa"] / BAR))) if valve_type == "nozzle_flapper" \
            else None
        if ref:
            ax.plot(REFERENCE_STEP_MS, ref, "o", color=line.get_color(), mfc="none",
                    label=f"reference (docs/sources.md#step-response-reference), {r['supply_pressure_Pa'] / BAR:.0f} bar")
    if valve_type == "direct_drive":
        ax.axvline(DIRECT_DRIVE_STEP_MS, color="gray", ls=":",
                   label="catalogue 0-100 % step time (docs/sources.md#direct-drive-valve)")
    ax.set_xlabel("time after current step [ms]")
    ax.set_ylabel("spool displacement [% of final]")
    ax.set_title("Servo-valve spool step response (paper Fig. 12)" if valve_type == "nozzle_flapper"
                 else f"Spool step response, {valve_type.replace('_', '-')} valve")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    atomic.savefig(fig, out_dir / "valve_step.png", dpi=110)
    plt.close(fig)
    atomic.write_text(out_dir / "valve_step.json", json.dumps(data, indent=2))
    return data


def format_valve_step(data):
    lines = [f"valve type {data.get('valve_type', 'nozzle_flapper')}",
             "supply [bar]  t63 [ms]  t90 [ms]  pilot flow [l/min]  pilot loss [W]"]
    for p, a, b, q, w in zip(data["supply_pressures_Pa"], data["t63_s"], data["t90_s"], data["pilot_flow_m3s"],
                             data["pilot_power_W"]):
        lines.append(f"{p / BAR:12.0f}  {a * 1e3:8.2f}  {b * 1e3:8.2f}  {q / LPM:18.3f}  {w:14.1f}")
    lines.append(f"rated flow at 70 bar valve drop: {data['rated_flow_m3s'] / LPM:.2f} l/min")
    return "\n".join(lines)


def valve_freq_report(out_dir, supply_pressure_bar=210.0, params=None, valve_type="nozzle_flapper",
                      amplitude_fraction=0.10):
    """Frequency response of one valve (blocked ports) at +-amplitude_fraction of the rated input; writes
    valve_freq.json and valve_freq.png. Returns the JSON dict."""
    out_dir = Path(out_dir)
    atomic.make_dir(out_dir)
    freqs = np.array([5, 10, 20, 35, 50, 65, 80, 100, 130, 160, 200, 250, 300, 400])
    amp, ph = E.valve_frequency_response(supply_pressure_bar * BAR, freqs, params=params, valve_type=valve_type,
                                         amplitude_fraction=amplitude_fraction)
    f3, f90 = E.bode_corners(freqs, amp, ph)
    data = {"valve_type": valve_type, "supply_pressure_Pa": supply_pressure_bar * BAR,
            "amplitude_fraction": amplitude_fraction, "frequency_Hz": freqs.tolist(),
            "amplitude_dB": (20 * np.log10(amp)).tolist(), "phase_deg": ph.tolist(),
            "f_minus3dB_Hz": f3, "f_minus90deg_Hz": f90,
            "notes": f"+-{100 * amplitude_fraction:g} % of rated current, blocked ports; amplitude relative to 5 Hz"}
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    a1.semilogx(freqs, data["amplitude_dB"], "o-")
    a1.axhline(-3, color="gray", ls=":")
    a1.set_ylabel("amplitude [dB]")
    a1.set_title(f"{valve_type.replace('_', '-')} valve, +-{100 * amplitude_fraction:g} % at "
                 f"{supply_pressure_bar:.0f} bar: -3 dB {f3:.0f} Hz, -90 deg {f90:.0f} Hz")
    a2.semilogx(freqs, ph, "o-")
    a2.axhline(-90, color="gray", ls=":")
    a2.set_ylabel("phase [deg]")
    a2.set_xlabel("frequency [Hz]")
    for a in (a1, a2):
        a.grid(alpha=0.3, which="both")
    atomic.savefig(fig, out_dir / "valve_freq.png", dpi=110)
    plt.close(fig)
    atomic.write_text(out_dir / "valve_freq.json", json.dumps(data, indent=2))
    return data


def pump_step_report(out_dir, setpoint_bar=210.0, load_flow_lpm=15.0, params=None):
    out_dir = Path(out_dir)
    atomic.make_dir(out_dir)
    r = E.pump_step(setpoint_bar * BAR, load_flow_lpm * LPM, params=params)
    data = {k: r[k] for k in ("setpoint_Pa", "load_flow_m3s", "dip_Pa", "recovery_time_s", "steady_state_error_Pa",
                              "final_pressure_Pa", "pre_step_pressure_Pa")}
    plt = _plt()
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    a1.plot(r["time"] * 1e3, r["supply_pressure"] / BAR)
    a1.axhline(setpoint_bar, color="gray", ls=":", label="setpoint")
    a1.set_ylabel("supply pressure [bar]")
    a1.legend()
    a1.set_title(f"Pump step in load flow 0 -> {load_flow_lpm:.1f} l/min: dip {r['dip_Pa'] / BAR:.1f} bar, "
                 f"recovery {r['recovery_time_s'] * 1e3:.0f} ms")
    a2.plot(r["time"] * 1e3, r["pump_flow"] / LPM)
    a2.set_ylabel("pump flow [l/min]")
    a2.set_xlabel("time [ms]")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    atomic.savefig(fig, out_dir / "pump_step.png", dpi=110)
    plt.close(fig)
    atomic.write_text(out_dir / "pump_step.json", json.dumps(data, indent=2))
    return data
