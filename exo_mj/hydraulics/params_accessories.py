"""Hydraulic parameters of the elements added to the paper's circuit: the direct-drive (single-stage) servo valve,
the electro-proportional pressure pilot of the load-sensing law, the make-up check valves and the cylinder-port
relief valves. Frozen dataclasses, SI units, every field with its unit, source and allowed range, as in
:mod:`exo_mj.hydraulics.params` (which re-exports them; their TOML sections are ``[direct_drive]``,
``[pressure_pilot]``, ``[makeup_valve]`` and ``[port_relief]``)."""

from __future__ import annotations

import dataclasses
import math

from exo_mj.hydraulics.param_fields import field as _f
from exo_mj.hydraulics.param_fields import nonneg as _nonneg
from exo_mj.hydraulics.param_fields import positive as _pos


@dataclasses.dataclass(frozen=True)
class DirectDriveValve:
    """Single-stage servo valve with a permanent-magnet linear force motor on the spool and an electronic
    spool-position loop (Moog D633/D634 class; ``hydraulics.valve_type = "direct_drive"``): no pilot stage, no
    pilot flow. The metering edges (port width, underlap, discharge, rated stroke, stops, flow force) are those of
    [valve], so the rated flow is the same (docs/sources.md#direct-drive-valve).

    Command x_cmd = x_r i_d / i_N (the amplifier's demand, 100 % = rated stroke); controller
    i_c = sat((c / K_f) x_cmd + K_x (x_cmd - x_s) - K_d v_s, +-i_max); current loop dI/dt = (i_c - I) / tau_i;
    spool m x'' = K_f I - c x - b v - flow force - stops.
    """

    moving_mass: float = _pos(0.10, "kg", "docs/sources.md#direct-drive-valve: armature + spool of a size-03 "
                              "DDV (D L)", "m: spool and force-motor armature", hi=10.0)
    centering_spring: float = _nonneg(1.0e4, "N/m", "docs/sources.md#direct-drive-valve: centring springs, 3 N at "
                                      "rated stroke (D L)", "c: spring that centres the de-energised spool",
                                      hi=1e8)
    damping: float = _nonneg(20.0, "N s/m", "docs/sources.md#direct-drive-valve (D L)",
                             "b: viscous damping of spool and armature in oil", hi=1e5)
    force_constant: float = _pos(25.0, "N/A", "docs/sources.md#direct-drive-valve (D L)",
                                 "K_f: force-motor force per coil current (also its back-EMF, V s/m)", hi=1e4)
    max_current: float = _pos(2.0, "A", "docs/sources.md#direct-drive-valve: driver current limit (D L)",
                              "i_max: the controller's current saturation", hi=100.0)
    current_time_constant: float = _pos(1.0e-3, "s", "docs/sources.md#direct-drive-valve: PWM current loop on "
                                        "the force-motor coil (D L)", "tau_i", hi=0.1)
    position_gain: float = _pos(8.0e3, "A/m", "docs/sources.md#direct-drive-valve: loop stiffness K_f K_x = "
                                "2e5 N/m, the flow-force droop of [valve] at rated flow (D)", "K_x", hi=1e8)
    velocity_gain: float = _nonneg(40.0, "A s/m", "docs/sources.md#direct-drive-valve: fitted to the 12 ms "
                                   "0-100 % step (D)", "K_d", hi=1e6)
    acceleration_feedforward: float = _nonneg(5.7e-3, "s", "docs/sources.md#direct-drive-valve: the valve's own "
                                              "lag, t63 of its 0-100 % step at 210 bar (D)",
                                              "T_a: the servo amplifier's acceleration feed-forward as a lead time, "
                                              "i_d += K_vff T_a a_ref (the amplifier fitted with this valve)", hi=0.1)


@dataclasses.dataclass(frozen=True)
class PressurePilot:
    """Electro-proportional pressure pilot of the remote regulator (paper Fig. 4b; A10VSO DRG/ED class): it sets
    the regulator's spring preload, P_n = p_set F_r, to the pressure a controller commands, with a first-order lag
    and a rate limit (docs/sources.md#pressure-pilot). Used by the load-sensing pressure law."""

    time_constant: float = _pos(0.03, "s", "docs/sources.md#pressure-pilot: proportional pilot relief valve (D L)",
                                "lag of the preload behind the command", hi=10.0)
    rate_limit: float = _pos(3000e5, "Pa/s", "docs/sources.md#pressure-pilot: 20 -> 210 bar in ~65 ms (D L)",
                             "largest rate of change of the setting", hi=1e12)
    min_setting: float = _f(20e5, "Pa", "paper: remote regulator 20-210 bar (Fig. 4b)",
                            "lowest setting the pilot reaches", lo=0.0, hi=210e5)


@dataclasses.dataclass(frozen=True)
class MakeupValve:
    """Make-up (anti-cavitation) check valves: one from the return line into each cylinder chamber, the standard
    element of cylinders under overrunning loads (docs/sources.md#make-up-check-valves). A chamber that the load
    would draw below the return pressure minus the cracking drop is fed from the return line instead of
    cavitating. Datasheet model (``components.makeup_flow``): closed below the cracking drop, the poppet's area
    rising linearly to full lift, an orifice after that."""

    fitted: bool = _f(True, "-", "docs/sources.md#make-up-check-valves: standard hardware on cylinders under "
                      "overrunning loads (V H); the paper's model has none (its runs never need them)",
                      "true: a make-up check valve at every cylinder chamber", choices=(True, False))
    cracking_pressure: float = _nonneg(0.2e5, "Pa", "docs/sources.md#make-up-check-valves: 3 psi spring, the "
                                       "lowest of the Rexroth inline check valves (V H)",
                                       "drop at which the poppet lifts", hi=5e5)
    full_lift_pressure_drop: float = _pos(0.5e5, "Pa", "docs/sources.md#make-up-check-valves (D M)",
                                          "drop at which the poppet reaches full lift", hi=20e5)
    full_lift_flow: float = _pos(20.0 / 60000.0, "m^3/s", "docs/sources.md#make-up-check-valves: a size-6 check "
                                 "valve (D M); twice the largest make-up demand of the drives",
                                 "flow at full lift (20 l/min); Q = k sqrt(dp) beyond", hi=1e-2)

    @property
    def flow_gain(self):
        """Flow gain at full lift, k_f = Q_f / sqrt(dp_f) (m^3/s per sqrt(Pa))."""
        return self.full_lift_flow / math.sqrt(self.full_lift_pressure_drop)


@dataclasses.dataclass(frozen=True)
class PortRelief:
    """Cylinder-port (shock) relief valves: one from each cylinder chamber to the return line, the standard element
    that protects a closed-centre servo drive from the pressure peaks of impact loads, which the pump's relief on
    the supply line cannot see (docs/sources.md#cylinder-port-relief-valves). A direct-acting poppet relief
    cartridge; datasheet model (``components.port_relief_flow``): closed up to the setting, the opening area linear
    up to the rated flow at setting + override, an orifice after that. Pressures above the return line."""

    fitted: bool = _f(True, "-", "docs/sources.md#cylinder-port-relief-valves: work-port (cross-port) reliefs "
                      "protect cylinders from overpressure (V H); the paper's model has none",
                      "true: a port relief valve at every cylinder chamber", choices=(True, False))
    setting: float = _pos(260e5, "Pa", "docs/sources.md#cylinder-port-relief-valves: 13 % above the 230 bar pump "
                          "relief; full flow below the cylinders' 375 bar proof pressure (D)",
                          "cracking pressure above the return line", hi=420e5)
    override: float = _pos(20e5, "Pa", "docs/sources.md#cylinder-port-relief-valves: a direct-acting poppet's "
                           "limited pressure rise, ~8 % of the setting (D M)",
                           "pressure rise from the setting to the rated flow", hi=100e5)
    rated_flow: float = _pos(30.0 / 60000.0, "m^3/s", "docs/sources.md#cylinder-port-relief-valves: size-08 "
                             "direct-acting cartridge class, 30-35 l/min (V M); ~10x the walk's largest vented flow",
                             "flow at setting + override (30 l/min); Q = k sqrt(dp) beyond", hi=1e-2)

    @property
    def full_flow_pressure(self):
        """Pressure above the return line at the rated flow, p_f = setting + override (Pa)."""
        return self.setting + self.override

    @property
    def flow_gain(self):
        """Flow gain at full lift, k_f = Q_rated / sqrt(p_f) (m^3/s per sqrt(Pa))."""
        return self.rated_flow / math.sqrt(self.full_flow_pressure)
