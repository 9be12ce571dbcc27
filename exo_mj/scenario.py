"""Scenario files: TOML, validated into a typed, frozen :class:`Scenario` (one dataclass per section).

A scenario names the mode, the motion, the simulation settings, the hydraulics settings, any hydraulic parameter
(``[params]``, the layout of ``models/hydraulics.toml``; ``--set params.cylinder.knee.bore=0.02``) and the
outputs. The
dataclasses below are the schema: each field carries its unit, allowed range and documentation; unknown keys are
errors. Every key can be overridden from the command line with ``--set section.key=value`` (value in TOML
syntax). The resolved scenario (defaults filled in, overrides applied) is saved with each run as
``scenario.toml``, and loading that file gives the same scenario back.

The allowed modes, hydraulic integrators, pressure laws and valve types are the keys of their registries
(:data:`exo_mj.modes.MODES`, :data:`exo_mj.hydraulics.integrators.INTEGRATORS`,
:data:`exo_mj.hydraulics.pressure_control.PRESSURE_LAWS`, :data:`exo_mj.hydraulics.valves.VALVE_TYPES`), so a new
entry there is a new allowed value here.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from exo_mj.antialias import METHODS as ANTIALIAS_METHODS
from exo_mj.errors import InputError, read_toml

REPO_ROOT = Path(__file__).resolve().parent.parent


def _mode_names():
    from exo_mj.modes import MODES

    return tuple(MODES)


def _integrator_names():
    from exo_mj.hydraulics.integrators import INTEGRATORS

    return tuple(INTEGRATORS)


def _pressure_law_names():
    from exo_mj.hydraulics.pressure_control import PRESSURE_LAWS

    return tuple(PRESSURE_LAWS)


def _valve_type_names():
    from exo_mj.hydraulics.valves import VALVE_TYPES

    return tuple(VALVE_TYPES)


def _load_signals():
    from exo_mj.hydraulics.pressure_control import LOAD_SIGNALS

    return LOAD_SIGNALS


def _fidelity_levels():
    from exo_mj.hydraulics.network import FIDELITY_LEVELS

    return FIDELITY_LEVELS


def key(default, unit="", lo=None, hi=None, doc="", choices=None, lo_open=True):
    """A scenario key: its default, unit, range (lo, hi], or [lo, hi] with ``lo_open=False``, and choices (a tuple
    or a function returning one, for registries)."""
    meta = dict(unit=unit, lo=lo, hi=hi, doc=doc, choices=choices, lo_open=lo_open)
    if isinstance(default, list):
        return field(default=tuple(default), metadata=meta)
    return field(default=default, metadata=meta)


class _Section:
    """Common behaviour of the section dataclasses."""

    def as_dict(self):
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v)
                for f in dataclasses.fields(self)}


@dataclass(frozen=True)
class Body(_Section):
    model: str = key("models/scene.xml", doc="MJCF scene (relative to the repository root)")
    payload: float = key(-1.0, "kg", -1.0, 200.0, "mass held in the hands; -1 keeps the model's default",
                         lo_open=False)
    heel_support: float = key(0.0, "m", 0.0, 0.6, "rigid heel extension behind each foot plate (0: none)",
                              lo_open=False)
    contact_impratio: float = key(0.0, "1", 0.0, 100.0, "MuJoCo's impratio of the contacts (0: the model's own, "
                                  "MuJoCo's default 1 in models/exo.xml): the regularisation of each pyramidal "
                                  "cone's rows divided by it, firmer friction and normal; the creep of a loaded foot "
                                  "slows by the factor (docs/balance.md#the-feet-slide)", lo_open=False)


@dataclass(frozen=True)
class Motion(_Section):
    period: float = key(3.0, "s", 0.2, 60.0, "stand-up: one rise + knee-bend period (paper: 3 s)")
    arm_raise: float = key(1.2, "rad", -0.5, 2.5, "stand-up: shoulder flexion at the top of the rise", lo_open=False)
    elbow_flex: float = key(0.5, "rad", 0.0, 2.2, "stand-up: elbow flexion at the top of the rise", lo_open=False)
    balance_ankle: bool = key(False, doc="stand-up: dorsiflex the ankles to keep the centre of mass over the feet "
                              "(human-like sit-to-stand) instead of the paper's pure sinusoid")
    stride_time: float = key(1.6, "s", 0.5, 10.0, "walk: duration of one gait cycle")
    arm_swing: float = key(0.3, "rad", 0.0, 1.0, "walk: shoulder swing amplitude", lo_open=False)
    start_ramp: float = key(0.0, "s", 0.0, 60.0, "walk: the gait starts from rest and reaches its speed over this "
                            "time (smoothstep speed ramp, exo_mj.motion.gait_time); 0: starts at full speed",
                            lo_open=False)
    walk_plan: str = key("kinematic", doc="walk: pelvis pitch and ankles from the kinematic fit (motion.solve_walk) "
                         "or the dynamically consistent plan (zmp: exact contact closure, multibody ZMP inside the "
                         "support; exo_mj.balance) or the preview plan (preview: centre of mass by ZMP preview "
                         "control on the cart-table, legs by inverse kinematics; exo_mj.walk_preview)",
                         choices=("kinematic", "zmp", "preview"))
    start_phase: float = key(0.0, "-", 0.0, 1.0, "walk: gait phase of the left leg at the start (0: left heel "
                             "strike; 0.3: left mid-stance, the right foot in the air)", lo_open=False)
    heel_off: float = key(0.0, "rad", 0.0, 0.4, "walk (zmp plan): the stance heel's pitch asked at the opposite "
                          "heel strike, rising from 40 % of the cycle (terminal-stance heel-off, an unknown of the "
                          "plan kept near this; exo_mj.balance, docs/balance.md); 0: the stance foot flat to the end "
                          "of the single support", lo_open=False)
    walk_export: str = key("periodic", doc="walk (zmp plan): the plan's ankle and knee departure as one periodic "
                           "spline or as two pieces split at the heel strikes (piecewise; always with heel_off)",
                           choices=("periodic", "piecewise"))
    floor_compliance: bool = key(True, doc="walk: the planned pelvis path on MuJoCo's soft floor, lowered by the "
                                 "sink of the soles under the planned ground wrench (2-4 mm at rest, the impacts "
                                 "through the floor's spring-damper; the joints' references unchanged; "
                                 "exo_mj.floor_compliance, docs/balance.md); false: the plan's rigid floor (before "
                                 "session 12)")
    leg_load_amplitude: tuple = key([1500.0, 1000.0, 1200.0], "N", 0.0, 1e5,
                                    "paper_walk: sine-law load amplitude hip, knee, shin (paper)", lo_open=False)
    arm_load_amplitude: tuple = key([1000.0, 1000.0], "N", 0.0, 1e5,
                                    "paper_walk: sine-law load amplitude shoulder, elbow (paper)", lo_open=False)
    leg_frequency: float = key(2.0, "Hz", 0.0, 50.0, "paper_walk: leg load and input frequency (paper: 2 Hz)")
    arm_frequency: float = key(1.0, "Hz", 0.0, 50.0, "paper_walk: arm load and input frequency (paper: 1 Hz)")
    walk_amplitude: float = key(0.25, "-", 0.0, 0.5, "paper_walk: rod swing amplitude as a fraction of stroke")
    standup_travel: float = key(0.6, "-", 0.0, 0.95, "paper_standup: rod travel as a fraction of stroke (0: the "
                                "posture held)", lo_open=False)
    lumped_mass: tuple = key([], "kg", 0.0, 1e4, "paper modes: moving mass per cylinder (empty: from the body's "
                             "tendon-space inertia at the start posture)", lo_open=False)


@dataclass(frozen=True)
class Sim(_Section):
    body_timestep: float = key(5e-4, "s", 0.0, 0.01, "MuJoCo timestep")
    hydraulic_substep: float = key(2.5e-4, "s", 0.0, 1e-3, "fixed sub-step of the hydraulics (rosw: 250 us is "
                                   "converged; rk4 needs about 30 us, the start-up check gives its limit)")
    integrator: str = key("rosw", doc="hydraulic integrator: rosw = Rosenbrock-W ROS34PW2 with a block Jacobian "
                          "(default), rk4 = classical RK4, merson = adaptive RK-Merson (the paper's)",
                          choices=_integrator_names)
    step_tolerance: float = key(3e-4, "-", 0.0, 0.1, "rosw: a pair of sub-steps is one step of twice the sub-step "
                                "where ROS34PW2's embedded error estimate is at most this fraction of the natural "
                                "scale of every state that carries the load, else two sub-steps (0: always the "
                                "sub-steps). 3e-4 keeps the stand-up and the walk as close to RK4 at 31 us as the "
                                "sub-steps alone (docs/integrators.md)", lo_open=False)
    second_pass: str = key("linear", doc="the body's answer to the new cylinder forces within a body step: "
                           "linear = the first constraint solve's response, linear in the force through the "
                           "constraint Hessian of the last mobility refresh, exact while no contact or limit row "
                           "changes state (where one would, the solver runs); solve = MuJoCo's constraint solver "
                           "again (docs/coupling.md, \"The second pass\")", choices=("linear", "solve"))
    jacobian_refresh: float = key(1.6e-2, "s", 0.0, 1.0, "rosw: largest age of the block Jacobian (8 or 16 ms: "
                                  "the stand-up and walk agree within 1e-5 of range)")
    merson_rtol: float = key(1e-7, "-", 0.0, 1e-2, "RK-Merson relative tolerance")
    fidelity: str = key("full", doc="hydraulic model level", choices=_fidelity_levels)
    coupling: str = key("mobility", doc="body coupling: rods as local states with MuJoCo's constrained "
                        "tendon-space mobility, or explicit (rod velocity held over the step)",
                        choices=("mobility", "explicit"))
    mobility_interval: int = key(4, "steps", 0, 100, "body steps between refreshes of the constrained mobility "
                                 "(1 = every step; 4 stays within 1e-3 of range of it, docs/coupling.md)")
    settle_time: float = key(0.3, "s", 0.0, 10.0, "unrecorded settling at the start posture", lo_open=False)
    record_rate: float = key(1000.0, "Hz", 0.0, 1e5, "time-series sampling rate")
    metrics_skip: float = key(0.2, "s", 0.0, 100.0, "tracking metrics ignore the first seconds", lo_open=False)


@dataclass(frozen=True)
class Hydraulics(_Section):
    params: str = key("models/hydraulics.toml", doc="parameter TOML (relative to the repository root)")
    pressure_setpoint: float = key(210e5, "Pa", 20e5, 210e5, "pump regulator setting (paper: 20-210 bar); with "
                                   "load_sensing the highest setting", lo_open=False)
    pressure_control: str = key("constant", doc="supply-pressure law (exo_mj.hydraulics.pressure_control): "
                                "constant = pressure_setpoint, schedule = setpoint_times/values, load_sensing = "
                                "follows the load (docs/pressure-control.md)", choices=_pressure_law_names)
    valve_type: str = key("nozzle_flapper", doc="servo valve of every drive (exo_mj.hydraulics.valves): the "
                          "paper's two-stage nozzle-flapper valve, or a direct-drive valve without pilot flow",
                          choices=_valve_type_names)
    load_signal: str = key("port_pressures", doc="load_sensing: the measured load, pressure transducers at the "
                           "cylinder ports or a load detector (the force of each cylinder)", choices=_load_signals)
    load_margin: float = key(10e5, "Pa", 0.0, 100e5, "load_sensing: margin above the highest required supply "
                             "(docs/pressure-control.md#peak-hold-preview-and-margin)", lo_open=False)
    load_decay_time: float = key(0.03, "s", 0.0, 10.0, "load_sensing: decay time constant of the peak hold "
                                 "(docs/pressure-control.md#peak-hold-preview-and-margin)")
    load_preview: float = key(0.06, "s", 0.0, 1.0, "load_sensing: feed-forward look-ahead along the planned "
                              "reference (0: none)", lo_open=False)
    load_valve_opening: float = key(0.85, "-", 0.0, 1.0, "load_sensing: fraction of the rated stroke at which a "
                                    "drive's demanded flow must pass")
    load_flow_compensation: bool = key(True, doc="load_sensing: scale each position loop's gain with the "
                                       "valve drop the supply leaves (the gains keep their design value)")
    setpoint_times: tuple = key([], "s", 0.0, 1e4, "schedule: times of the remote regulator's setpoint schedule "
                                "(paper Fig. 4b)", lo_open=False)
    setpoint_values: tuple = key([], "Pa", 20e5, 210e5, "setpoints at setpoint_times, 20-210 bar, linearly "
                                 "interpolated", lo_open=False)
    amplifier: str = key("current", doc="servo amplifier type", choices=("current", "voltage"))
    loop_gain: float = key(15.0, "1/s", 0.0, 1000.0, "position loop gain")


@dataclass(frozen=True)
class Balance(_Section):
    # the world spring: a force on the pelvis from a point fixed in the world (no wearer has one), off by default
    # (issue 14; the stand-up used [2e4, 2e4, 2e3] / [2e3, 2e3, 2e2] before, the walk [1e4, 1e4, 2e3] / [1e3, 1e3, 2e2])
    stiffness: tuple = key([0.0, 0.0, 0.0], "N/m, N/m, N m/rad", 0.0, 1e8,
                           "world spring on the pelvis toward the reference pelvis path (x, z, pitch); 0 = off",
                           lo_open=False)
    damping: tuple = key([0.0, 0.0, 0.0], "N s/m, N s/m, N m s/rad", 0.0, 1e7,
                         "world damper on the pelvis (x, z, pitch); 0 = off", lo_open=False)
    # balance feedback on the joint references (exo_mj.balance_feedback; docs/balance.md): 0 gains = off
    ankle_com_gain: float = key(0.0, "rad/m", 0.0, 100.0, "ankle strategy: stance-ankle correction per metre of "
                                "centre-of-mass error relative to the stance foot", lo_open=False)
    ankle_com_rate_gain: float = key(0.0, "rad s/m", 0.0, 10.0, "ankle strategy: per m/s of centre-of-mass rate "
                                     "error", lo_open=False)
    hip_pitch_gain: float = key(0.5, "rad/rad", 0.0, 10.0, "hip strategy: stance-hip correction per radian of "
                                "pelvis pitch error (0.5: the walk's pitch error RMS 0.072 -> 0.062 rad; 3 with "
                                "0.2 s diverges; docs/balance.md#gains)", lo_open=False)
    hip_pitch_rate_gain: float = key(0.0, "rad s/rad", 0.0, 1.0, "hip strategy: per rad/s of pelvis pitch rate "
                                     "error", lo_open=False)
    pelvis_path_gain: float = key(0.0, "1", 0.0, 20.0, "pelvis-path strategy: commanded pelvis pose change per unit "
                                  "of position error against the planned pelvis path (x, z), through the hip, knee "
                                  "and ankle of the feet on the floor (docs/balance.md#the-pelvis-path-feedback)",
                                  lo_open=False)
    pelvis_path_rate_gain: float = key(0.0, "s", 0.0, 1.0, "pelvis-path strategy: per unit of position rate error",
                                       lo_open=False)
    pelvis_path_integral_gain: float = key(0.0, "1/s", 0.0, 100.0, "pelvis-path strategy: per unit of the position "
                                           "error's time integral", lo_open=False)
    swing_hip_pitch_gain: float = key(0.5, "rad/rad", 0.0, 2.0, "swing hip: correction per radian of pelvis pitch "
                                      "error (1: the swing thigh keeps its planned world pitch; 0.5: the walk's heel "
                                      "lands within 1 ms of its planned strike, 4.0 ms late at 0 and 5.7 ms early at "
                                      "1, docs/balance.md#the-swing-hip)", lo_open=False)
    max_correction: float = key(0.1, "rad", 0.0, 0.5, "limit of each feedback correction of a joint reference")
    learned_path: str = key("", doc="walk: a learned pelvis command (.npz of python -m exo_mj.path_learning, "
                            "relative to the repository root) added to the joint references; \"\" = none "
                            "(docs/balance.md#the-learned-pelvis-command)")

    @property
    def feedback_gains(self):
        """(K_x, D_x, K_p, D_p, K_s, D_s, I_s, K_w) of the balance feedback (all 0: no feedback)."""
        return (self.ankle_com_gain, self.ankle_com_rate_gain, self.hip_pitch_gain, self.hip_pitch_rate_gain,
                self.pelvis_path_gain, self.pelvis_path_rate_gain, self.pelvis_path_integral_gain,
                self.swing_hip_pitch_gain)


@dataclass(frozen=True)
class Video(_Section):
    enabled: bool = key(True, doc="render video.mp4 after the run")
    camera: str = key("side", doc="camera of the video", choices=("side", "front", "three_quarter"))
    fps: int = key(30, "1/s", 1, 240)
    width: int = key(1280, "px", 16, 3840)
    height: int = key(720, "px", 16, 2160)
    shadows: bool = key(False, doc="shadows and floor reflection (about 4x slower with software OpenGL)")
    antialias: str = key("fxaa", doc="edge anti-aliasing: fxaa (one sample per pixel, edges smoothed afterwards; "
                         "exo_mj.antialias), msaa (MuJoCo's multisampling, ~2.5x slower a frame with software "
                         "OpenGL) or none (jagged); benchmarks/README.md", choices=ANTIALIAS_METHODS)
    samples: int = key(4, "-", 0, 16, "samples per pixel of antialias = msaa (MuJoCo's default 4)", lo_open=False)


#: Section name -> its dataclass, in file order.
SECTIONS = {"body": Body, "motion": Motion, "sim": Sim, "hydraulics": Hydraulics, "balance": Balance,
            "video": Video}


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Top-level keys are attributes, each section a frozen dataclass attribute
    (``sc.sim.body_timestep``); ``source`` is the file it came from (named by error messages)."""

    name: str = key("run", doc="scenario name (used in the default output directory)")
    description: str = key("", doc="free text")
    mode: str = key("standup", doc="what is simulated", choices=_mode_names)
    duration: float = key(3.0, "s", 0.0, 600.0, "simulated time after the settling phase")
    body: Body = field(default_factory=Body)
    motion: Motion = field(default_factory=Motion)
    sim: Sim = field(default_factory=Sim)
    hydraulics: Hydraulics = field(default_factory=Hydraulics)
    balance: Balance = field(default_factory=Balance)
    video: Video = field(default_factory=Video)
    params: tuple = ()  # hydraulic parameter overrides: sorted ((dotted key, value), ...), see ParamOverrides
    source: str = field(default="<defaults>", compare=False)

    def top_level(self):
        """The top-level keys as a dict."""
        return {name: getattr(self, name) for name in TOP_LEVEL}

    def to_dict(self):
        """Nested plain dict in TOML layout (top-level keys, then one table per section; lists, not tuples)."""
        out = self.top_level()
        for name in SECTIONS:
            out[name] = getattr(self, name).as_dict()
        if self.params:
            out["params"] = nest_params(self.params)
        return out

    def with_overrides(self, overrides):
        """A new Scenario with ``section.key=value`` overrides applied and validated."""
        return _apply_overrides(self.to_dict(), overrides, self.source)


#: Top-level keys (everything of Scenario that is not a section, the parameter overrides or the source).
TOP_LEVEL = tuple(f.name for f in dataclasses.fields(Scenario)
                  if f.name not in SECTIONS and f.name not in ("params", "source"))

#: Hydraulic parameters that the [hydraulics] section sets (a [params] entry for them would be overridden).
_PARAMS_SET_BY_HYDRAULICS = {"pump.pressure_setpoint": "hydraulics.pressure_setpoint",
                             "amplifier.drive": "hydraulics.amplifier", "amplifier.loop_gain": "hydraulics.loop_gain"}


def flatten_params(table, prefix="params"):
    """Nested [params] table -> sorted ((dotted key without 'params.', value), ...)."""
    items = []
    for k, v in table.items():
        key = f"{prefix}.{k}"
        if isinstance(v, dict):
            items += flatten_params(v, key)
        else:
            items.append((key, v))
    return tuple(sorted(items)) if prefix == "params" else items


def nest_params(items):
    """((``params.a.b``, value), ...) -> {"a": {"b": value}} (the TOML layout of the parameter file)."""
    out = {}
    for key, value in items:
        parts = key.split(".")[1:]
        node = out
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return out


def _check_params(table, source):
    """Validate a [params] table as the parameter file is validated (exo_mj.hydraulics.params: keys, units,
    ranges), errors named ``params.<section>.<key>``. Returns the sorted flat overrides."""
    from exo_mj.hydraulics.params import params_from_dict

    if not isinstance(table, dict):
        raise InputError(source, "params", "must be a table of parameter sections (as in models/hydraulics.toml)")
    items = flatten_params(table)
    for key, _ in items:
        if key.removeprefix("params.") in _PARAMS_SET_BY_HYDRAULICS:
            raise InputError(source, key, f"set by {_PARAMS_SET_BY_HYDRAULICS[key.removeprefix('params.')]} "
                             "in the scenario; set it there")
    try:
        params_from_dict(table, source)
    except InputError as exc:
        raise InputError(source, f"params.{exc.key}", exc.message) from None
    return tuple((k, tuple(v) if isinstance(v, list) else v) for k, v in items)


def _specs(cls):
    return {f.name: dict(f.metadata, kind=f.type, default=f.default) for f in dataclasses.fields(cls)
            if f.metadata}


#: section -> key -> spec (kind, default, unit, lo, hi, doc, choices, lo_open); "" is the top level.
SCHEMA = {"": _specs(Scenario), **{name: _specs(cls) for name, cls in SECTIONS.items()}}


def choices_of(spec):
    """The allowed values of a str key (a registry's keys where the choices are a function), or None."""
    c = spec["choices"]
    return c() if callable(c) else c


def _check(source, key, spec, value):
    kind = spec["kind"]
    if kind == "str":
        if not isinstance(value, str):
            raise InputError(source, key, f"must be a string, got {type(value).__name__}")
        allowed = choices_of(spec)
        if allowed and value not in allowed:
            raise InputError(source, key, f"{value!r} is not allowed; one of {', '.join(allowed)}")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise InputError(source, key, f"must be true or false, got {value!r}")
        return value
    if kind == "tuple":
        if not isinstance(value, (list, tuple)):
            raise InputError(source, key, f"must be a list of numbers in {spec['unit']}")
        return tuple(_check(source, f"{key}[{i}]", dict(spec, kind="float"), v) for i, v in enumerate(value))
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


def _section(cls, name, table, source):
    if not isinstance(table, dict):
        raise InputError(source, name, "must be a table")
    specs = SCHEMA[name]
    values = {}
    for k, v in table.items():
        if k not in specs:
            raise InputError(source, f"{name}.{k}", f"unknown key; allowed: {', '.join(specs)}")
        values[k] = _check(source, f"{name}.{k}", specs[k], v)
    return cls(**values)


def validate(data, source):
    """Check a nested dict (TOML layout) against the schema and return the :class:`Scenario`, defaults filled in.

    Raises InputError naming ``source``, the key and what is allowed."""
    source = str(source)
    if not isinstance(data, dict):
        raise InputError(source, "<root>", "must be a table")
    top, sections = {}, {}
    for k, v in data.items():
        if k in SECTIONS:
            sections[k] = _section(SECTIONS[k], k, v, source)
        elif k == "params":
            top["params"] = _check_params(v, source)
        elif k in SCHEMA[""]:
            top[k] = _check(source, k, SCHEMA[""][k], v)
        else:
            raise InputError(source, k, f"unknown key; allowed: "
                             f"{', '.join(list(TOP_LEVEL) + list(SECTIONS) + ['params'])}")
    sc = Scenario(**top, **sections, source=source)
    _check_consistency(sc)
    return sc


def _check_consistency(sc):
    """Rules between keys."""
    hy, sim = sc.hydraulics, sc.sim
    if len(hy.setpoint_times) != len(hy.setpoint_values):
        raise InputError(sc.source, "hydraulics.setpoint_values", f"needs one value per setpoint_times entry "
                         f"({len(hy.setpoint_times)}), got {len(hy.setpoint_values)}")
    if any(b <= a for a, b in zip(hy.setpoint_times, hy.setpoint_times[1:])):
        raise InputError(sc.source, "hydraulics.setpoint_times", "must be strictly increasing")
    if (hy.pressure_control == "schedule") != bool(hy.setpoint_times):
        raise InputError(sc.source, "hydraulics.setpoint_times" if hy.setpoint_times else "hydraulics.pressure_control",
                         "a setpoint schedule needs pressure_control = \"schedule\" and setpoint_times/values, "
                         "and one comes with the other")
    if sim.hydraulic_substep > sim.body_timestep:
        raise InputError(sc.source, "sim.hydraulic_substep", f"must not exceed sim.body_timestep "
                         f"({sim.body_timestep:g} s)")


def parse_override(text):
    """'section.key=value' -> (section, key, value); value parsed as TOML, else taken as a string."""
    if "=" not in text:
        raise InputError("command line", "--set", f"{text!r} is not KEY=VALUE")
    name, raw = text.split("=", 1)
    name = name.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    parts = name.split(".")
    if len(parts) == 1:
        return "", parts[0], value
    if parts[0] == "params" and len(parts) >= 3:
        return "params", ".".join(parts[1:]), value
    if len(parts) == 2:
        return parts[0], parts[1], value
    raise InputError("command line", name, "keys are 'key', 'section.key' or 'params.<section>.<key>'")


def _apply_overrides(nested, overrides, source):
    if not overrides:
        return validate(nested, source)
    for text in overrides:
        sec, k, value = parse_override(text)
        if sec == "params":
            node = nested.setdefault("params", {})
            *path, last = k.split(".")
            for part in path:
                node = node.setdefault(part, {})
                if not isinstance(node, dict):
                    raise InputError("command line", f"--set {text}", f"params.{part} is a value, not a table")
            node[last] = value
        elif sec:
            if sec not in SECTIONS:
                raise InputError("command line", f"--set {text}", f"unknown section {sec!r}; allowed: "
                                 f"{', '.join(SECTIONS)}")
            nested.setdefault(sec, {})[k] = value
        else:
            nested[k] = value
    sc = validate(nested, f"{source} (with --set)")
    return dataclasses.replace(sc, source=str(source))


def load(path, overrides=()):
    """Load, validate and override a scenario file. Returns the :class:`Scenario` (its ``source`` is ``path``)."""
    raw = read_toml(path, "scenario file")
    validate(raw, str(path))  # errors in the file itself name the file alone
    return _apply_overrides(raw, list(overrides), str(path))


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(v)


def dumps(sc):
    """TOML text of a resolved scenario, with units as comments."""
    def line(specs, k, v):
        unit = specs[k]["unit"]
        return f"{k} = {_toml_value(v)}" + (f"  # {unit}" if unit else "")

    lines = [line(SCHEMA[""], k, v) for k, v in sc.top_level().items()]
    for name in SECTIONS:
        lines.append(f"\n[{name}]")
        lines += [line(SCHEMA[name], k, v) for k, v in getattr(sc, name).as_dict().items()]
    if sc.params:
        from exo_mj.hydraulics.params import unit_of

        lines.append("\n[params]  # hydraulic parameter overrides (units as in models/hydraulics.toml)")
        for key, value in sc.params:
            unit = unit_of(key.removeprefix("params."))
            lines.append(f"{key.removeprefix('params.')} = {_toml_value(value)}" + (f"  # {unit}" if unit else ""))
    return "\n".join(lines) + "\n"


def resolve_path(p):
    """Paths in scenarios are relative to the repository root (absolute paths pass through)."""
    p = Path(p)
    return p if p.is_absolute() else REPO_ROOT / p
