"""Scenario files: TOML, validated against a schema (types, units, ranges); unknown keys are errors.

A scenario names the motion, the simulation settings, the hydraulics overrides and the outputs. Every key can be
overridden from the command line with ``--set section.key=value`` (value in TOML syntax). The resolved scenario
(defaults filled in, overrides applied) is saved with each run as ``scenario.toml``.
"""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

from exo_mj.errors import InputError, read_toml

REPO_ROOT = Path(__file__).resolve().parent.parent

MODES = ("standup", "walk", "paper_standup", "paper_walk")


def _k(kind, default, unit="", lo=None, hi=None, doc="", choices=None, lo_open=True):
    return dict(kind=kind, default=default, unit=unit, lo=lo, hi=hi, doc=doc, choices=choices, lo_open=lo_open)


# section -> key -> spec. kind: "float", "int", "str", "bool", "floats" (list of float).
SCHEMA = {
    "": {
        "name": _k("str", "run", doc="scenario name (used in the default output directory)"),
        "description": _k("str", "", doc="free text"),
        "mode": _k("str", "standup", doc="what is simulated", choices=MODES),
        "duration": _k("float", 3.0, "s", 0.0, 600.0, "simulated time after the settling phase"),
    },
    "body": {
        "model": _k("str", "models/scene.xml", doc="MJCF scene (relative to the repository root)"),
        "payload": _k("float", -1.0, "kg", -1.0, 200.0, "mass held in the hands; -1 keeps the model's default",
                      lo_open=False),
        "heel_support": _k("float", 0.0, "m", 0.0, 0.6, "rigid heel extension behind each foot plate (0: none)",
                           lo_open=False),
    },
    "motion": {
        "period": _k("float", 3.0, "s", 0.2, 60.0, "stand-up: one rise + knee-bend period (paper: 3 s)"),
        "arm_raise": _k("float", 1.2, "rad", -0.5, 2.5, "stand-up: shoulder flexion at the top of the rise",
                        lo_open=False),
        "elbow_flex": _k("float", 0.5, "rad", 0.0, 2.2, "stand-up: elbow flexion at the top of the rise",
                         lo_open=False),
        "balance_ankle": _k("bool", False, doc="stand-up: dorsiflex the ankles to keep the centre of mass over "
                            "the feet (human-like sit-to-stand) instead of the paper's pure sinusoid"),
        "stride_time": _k("float", 1.6, "s", 0.5, 10.0, "walk: duration of one gait cycle"),
        "arm_swing": _k("float", 0.3, "rad", 0.0, 1.0, "walk: shoulder swing amplitude", lo_open=False),
        "leg_load_amplitude": _k("floats", [1500.0, 1000.0, 1200.0], "N", 0.0, 1e5,
                                 "paper_walk: sine-law load amplitude hip, knee, shin (paper)", lo_open=False),
        "arm_load_amplitude": _k("floats", [1000.0, 1000.0], "N", 0.0, 1e5,
                                 "paper_walk: sine-law load amplitude shoulder, elbow (paper)", lo_open=False),
        "leg_frequency": _k("float", 2.0, "Hz", 0.0, 50.0, "paper_walk: leg load and input frequency (paper: 2 Hz)"),
        "arm_frequency": _k("float", 1.0, "Hz", 0.0, 50.0, "paper_walk: arm load and input frequency (paper: 1 Hz)"),
        "walk_amplitude": _k("float", 0.25, "-", 0.0, 0.5, "paper_walk: rod swing amplitude as a fraction of stroke"),
        "standup_travel": _k("float", 0.6, "-", 0.0, 0.95, "paper_standup: rod travel as a fraction of stroke"),
        "lumped_mass": _k("floats", [], "kg", 0.0, 1e4, "paper modes: moving mass per cylinder "
                          "(empty: from the body's tendon-space inertia at the start posture)", lo_open=False),
    },
    "sim": {
        "body_timestep": _k("float", 5e-4, "s", 0.0, 0.01, "MuJoCo timestep"),
        "hydraulic_substep": _k("float", 2.5e-4, "s", 0.0, 1e-3, "fixed sub-step of the hydraulics (rosw: 250 us "
                                "is converged; rk4 needs about 30 us, the start-up check gives its limit)"),
        "integrator": _k("str", "rosw", doc="hydraulic integrator: rosw = Rosenbrock-W ROS34PW2 with a block "
                         "Jacobian (default), rk4 = classical RK4, merson = adaptive RK-Merson (the paper's)",
                         choices=("rosw", "rk4", "merson")),
        "jacobian_refresh": _k("float", 1.6e-2, "s", 0.0, 1.0, "rosw: largest age of the block Jacobian "
                               "(8 or 16 ms: the stand-up and walk agree within 1e-5 of range)"),
        "merson_rtol": _k("float", 1e-7, "-", 0.0, 1e-2, "RK-Merson relative tolerance"),
        "fidelity": _k("str", "full", doc="hydraulic model level", choices=("full", "reduced")),
        "coupling": _k("str", "mobility", doc="body coupling: rods as local states with MuJoCo's constrained "
                       "tendon-space mobility, or explicit (rod velocity held over the step)",
                       choices=("mobility", "explicit")),
        "mobility_interval": _k("int", 4, "steps", 0, 100, "body steps between refreshes of the constrained "
                                "mobility (1 = every step; 4 stays within 0.15 % of it)"),
        "settle_time": _k("float", 0.3, "s", 0.0, 10.0, "unrecorded settling at the start posture", lo_open=False),
        "record_rate": _k("float", 1000.0, "Hz", 0.0, 1e5, "time-series sampling rate"),
        "metrics_skip": _k("float", 0.2, "s", 0.0, 100.0, "tracking metrics ignore the first seconds",
                           lo_open=False),
    },
    "hydraulics": {
        "params": _k("str", "models/hydraulics.toml", doc="parameter TOML (relative to the repository root)"),
        "pressure_setpoint": _k("float", 210e5, "Pa", 20e5, 210e5, "pump regulator setting (paper: 20-210 bar)",
                                lo_open=False),
        "setpoint_times": _k("floats", [], "s", 0.0, 1e4, "remote regulator (paper Fig. 4b): times of the setpoint "
                             "schedule (empty: constant pressure_setpoint)", lo_open=False),
        "setpoint_values": _k("floats", [], "Pa", 20e5, 210e5, "setpoints at setpoint_times, 20-210 bar, "
                              "linearly interpolated", lo_open=False),
        "amplifier": _k("str", "current", doc="servo amplifier type", choices=("current", "voltage")),
        "loop_gain": _k("float", 15.0, "1/s", 0.0, 1000.0, "position loop gain"),
    },
    "balance": {
        "stiffness": _k("floats", [2.0e4, 2.0e4, 2.0e3], "N/m, N/m, N m/rad", 0.0, 1e8,
                        "wearer's balance spring toward the reference pelvis path (x, z, pitch)", lo_open=False),
        "damping": _k("floats", [2.0e3, 2.0e3, 2.0e2], "N s/m, N s/m, N m s/rad", 0.0, 1e7,
                      "wearer's balance damper (x, z, pitch)", lo_open=False),
    },
    "video": {
        "enabled": _k("bool", True, doc="render video.mp4 after the run"),
        "camera": _k("str", "side"),
        "fps": _k("int", 30, "1/s", 1, 240),
        "width": _k("int", 1280, "px", 16, 3840),
        "height": _k("int", 720, "px", 16, 2160),
    },
}


def defaults():
    return {sec: {k: copy.deepcopy(s["default"]) for k, s in keys.items()} for sec, keys in SCHEMA.items()}


def _check(source, key, spec, value):
    kind = spec["kind"]
    if kind == "str":
        if not isinstance(value, str):
            raise InputError(source, key, f"must be a string, got {type(value).__name__}")
        if spec["choices"] and value not in spec["choices"]:
            raise InputError(source, key, f"{value!r} is not allowed; one of {', '.join(spec['choices'])}")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise InputError(source, key, f"must be true or false, got {value!r}")
        return value
    if kind == "floats":
        if not isinstance(value, list):
            raise InputError(source, key, f"must be a list of numbers in {spec['unit']}")
        return [_check(source, f"{key}[{i}]", dict(spec, kind="float"), v) for i, v in enumerate(value)]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(source, key, f"must be a number in {spec['unit'] or '-'}, got {type(value).__name__}")
    if kind == "int":
        if isinstance(value, float) and not value.is_integer():
            raise InputError(source, key, f"must be an integer, got {value!r}")
        value = int(value)
    else:
        value = float(value)
    lo, hi = spec["lo"], spec["hi"]
    rng = f"allowed {'(' if spec['lo_open'] else '['}{lo:g}, {hi:g}] {spec['unit']}".rstrip()
    if not math.isfinite(value):
        raise InputError(source, key, f"must be finite; {rng}")
    if (lo is not None and (value < lo or (spec["lo_open"] and value == lo))) or (hi is not None and value > hi):
        raise InputError(source, key, f"{value:g} out of range; {rng}")
    return value


def validate(data, source):
    """Check a nested dict against SCHEMA and return the full scenario with defaults filled in."""
    if not isinstance(data, dict):
        raise InputError(source, "<root>", "must be a table")
    out = defaults()
    for key, value in data.items():
        if key in SCHEMA and key != "":
            if not isinstance(value, dict):
                raise InputError(source, key, "must be a table")
            for k2, v2 in value.items():
                if k2 not in SCHEMA[key]:
                    raise InputError(source, f"{key}.{k2}", f"unknown key; allowed: {', '.join(SCHEMA[key])}")
                out[key][k2] = _check(source, f"{key}.{k2}", SCHEMA[key][k2], v2)
        elif key in SCHEMA[""]:
            out[""][key] = _check(source, key, SCHEMA[""][key], value)
        else:
            allowed = list(SCHEMA[""]) + [s for s in SCHEMA if s]
            raise InputError(source, key, f"unknown key; allowed: {', '.join(allowed)}")
    hy = out["hydraulics"]
    if len(hy["setpoint_times"]) != len(hy["setpoint_values"]):
        raise InputError(source, "hydraulics.setpoint_values", f"needs one value per setpoint_times entry "
                         f"({len(hy['setpoint_times'])}), got {len(hy['setpoint_values'])}")
    if any(b <= a for a, b in zip(hy["setpoint_times"], hy["setpoint_times"][1:])):
        raise InputError(source, "hydraulics.setpoint_times", "must be strictly increasing")
    sim = out["sim"]
    if sim["hydraulic_substep"] > sim["body_timestep"]:
        raise InputError(source, "sim.hydraulic_substep", f"must not exceed sim.body_timestep "
                         f"({sim['body_timestep']:g} s)")
    return out


def parse_override(text):
    """'section.key=value' -> (section, key, value); value parsed as TOML, else taken as a string."""
    if "=" not in text:
        raise InputError("command line", "--set", f"{text!r} is not KEY=VALUE")
    key, raw = text.split("=", 1)
    key = key.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    parts = key.split(".")
    if len(parts) == 1:
        return "", parts[0], value
    if len(parts) == 2:
        return parts[0], parts[1], value
    raise InputError("command line", key, "keys are 'key' or 'section.key'")


def load(path, overrides=()):
    """Load, validate and override a scenario file. Returns the resolved nested dict ('' = top level)."""
    raw = read_toml(path, "scenario file")
    sc = validate(raw, str(path))
    if not overrides:
        return sc
    nested = to_toml_dict(sc)
    for text in overrides:
        sec, key, value = parse_override(text)
        if sec:
            if not isinstance(nested.get(sec), dict):
                raise InputError("command line", f"--set {text}", f"unknown section {sec!r}; allowed: "
                                 f"{', '.join(s for s in SCHEMA if s)}")
            nested[sec][key] = value
        else:
            nested[key] = value
    return validate(nested, f"{path} (with --set)")


def to_toml_dict(sc):
    out = dict(sc[""])
    for sec, vals in sc.items():
        if sec:
            out[sec] = dict(vals)
    return out


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def dumps(sc):
    """TOML text of a resolved scenario, with units as comments."""
    lines = []
    for k, v in sc[""].items():
        lines.append(f"{k} = {_toml_value(v)}" + (f"  # {SCHEMA[''][k]['unit']}" if SCHEMA[""][k]["unit"] else ""))
    for sec, vals in sc.items():
        if not sec:
            continue
        lines.append(f"\n[{sec}]")
        for k, v in vals.items():
            unit = SCHEMA[sec][k]["unit"]
            lines.append(f"{k} = {_toml_value(v)}" + (f"  # {unit}" if unit else ""))
    return "\n".join(lines) + "\n"


def resolve_path(p):
    """Paths in scenarios are relative to the repository root (absolute paths pass through)."""
    p = Path(p)
    return p if p.is_absolute() else REPO_ROOT / p
