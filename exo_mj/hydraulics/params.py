"""Hydraulic parameters: frozen dataclasses, SI units, every field with its unit, source and allowed range.

Every field's ``source`` names a public reference or a section of ``docs/sources.md``, which gives the original
reference and, for a derived value, its derivation. Tags (explained in docs/sources.md): V = read in a public
source, R = taken from a public source not checked against its full text, D = derived or designed here. Values
load from and are overridden through a TOML file (``models/hydraulics.toml``) whose keys are the dataclass field
names, e.g.::

    [valve]
    rated_current = 0.030          # A
    [cylinder.knee]
    bore = 0.025                   # m
    [pump]
    shaft_speed = 157.08           # rad/s

Symbols of the paper (Borovin, Kostyuk, Seet 2004) are given in each doc string. The paper's own elements (fluid,
two-stage servo valve, cylinders, pump, supply line, amplifier) are defined here; the elements added to the
paper's circuit (the direct-drive valve, the pressure pilot, the make-up and port relief valves) in
:mod:`exo_mj.hydraulics.params_accessories`, re-exported here; the field helper in
:mod:`exo_mj.hydraulics.param_fields`.
"""

from __future__ import annotations

import dataclasses
import math

from exo_mj import constants as C
from exo_mj.errors import InputError, read_toml
from exo_mj.hydraulics.param_fields import field as _f
from exo_mj.hydraulics.param_fields import nonneg as _nonneg
from exo_mj.hydraulics.param_fields import positive as _pos
from exo_mj.hydraulics.params_accessories import DirectDriveValve, MakeupValve, PortRelief, PressurePilot
from exo_mj.units import BAR

CYLINDER_TYPES = ("hip", "knee", "ankle", "shoulder", "elbow")


@dataclasses.dataclass(frozen=True)
class Fluid:
    """Working fluid HLP 46 (ISO VG 46 mineral oil) and the pressure conventions. Pressures are gauge, tank = 0."""

    density: float = _pos(870.0, "kg/m^3", "docs/sources.md#density-and-viscosity (Hopsan default; V)", "rho",
                          hi=2000.0)
    bulk_modulus: float = _pos(1.2e9, "Pa", "docs/sources.md#bulk-modulus: recommended for manifolds/valves (D)",
                               "B_zh: effective bulk modulus in valve and cylinder chambers", hi=3e9)
    tank_pressure: float = _f(0.0, "Pa", "docs/sources.md#orifice-law: p_t = 0 bar gauge (D)",
                              "p_sl: drain/tank pressure",
                              lo=-1e5, hi=1e6)
    cavitation_pressure: float = _f(-0.95e5, "Pa", "0.05 bar absolute vapour/air-release floor, gauge (D)",
                                    "pressures are floored here; every clamp is counted", lo=-1.0e5, hi=0.0)
    # at least 1 Pa: the drive loop's orifice roots (components.rqroot) start from a single-precision estimate of
    # dp^2 + dp_lam^2, which must stay within its range
    laminar_pressure: float = _f(0.2e5, "Pa", "docs/sources.md#orifice-law: sqrt law regularised below 0.2 bar (D)",
                                 "orifice law turns linear (laminar) below this pressure drop", lo=1.0, hi=5e5)


@dataclasses.dataclass(frozen=True)
class ServoValve:
    """Two-stage servo valve: torque motor, double nozzle-flapper pilot, spool with feedback rod (paper §2.1).

    Target class: Rexroth 4WS2EM 6, Q_N = 10 l/min at 70 bar valve drop, rated current 30 mA
    (docs/sources.md#servo-valve). Sign convention: positive current -> positive flapper deflection h -> nozzle 1
    closes -> p_y1 rises -> spool x_s > 0 -> supply to chamber A (cylinder extends).
    """

    # (2.1)-(2.2) coil
    coil_resistance: float = _pos(85.0, "ohm",
                                  "Rexroth RE 29583 coil 11, 85 ohm, docs/sources.md#catalogue-class-and-coil (V)",
                                  "R_y", hi=1e4)
    coil_inductance: float = _pos(0.2, "H", "docs/sources.md#catalogue-class-and-coil: typical 0.1-0.3 H (D L)", "L_y",
                                  hi=10.0)
    armature_line_length: float = _pos(5.9e-3, "m", "D: chosen so that C_l(i_N) = K_t (back-EMF consistent with "
                                       "the torque constant)", "l_g: mean line of the armature, in (2.2)", hi=0.1)
    air_gap: float = _pos(0.25e-3, "m", "typical torque-motor air gap 0.2-0.3 mm (D L)",
                          "delta_0; (2.2) uses delta = 3 delta_0", hi=5e-3)
    rated_current: float = _pos(0.030, "A",
                                "Rexroth RE 29583 coil 11, 30 mA, docs/sources.md#catalogue-class-and-coil (V)",
                                "i_N: 100 % spool stroke", hi=1.0)
    current_loop_time_constant: float = _pos(0.1e-3, "s", "current-feedback amplifier, ~1.6 kHz loop (D)",
                                             "first-order lag of the current-controlled amplifier", hi=0.1)
    # (2.3) armature and flapper
    torque_constant: float = _pos(0.368, "N m/A", "docs/sources.md#torque-motor-and-feedback-wire K_t (D M)",
                                  "K_t: P_em*l = K_t*i", hi=100.0)
    armature_stiffness: float = _pos(3.0, "N m/rad",
                                     "docs/sources.md#torque-motor-and-feedback-wire K_a - K_m = 6 - 3 (D L)",
                                     "c_emp: flexure tube minus magnetic spring", hi=1e3)
    armature_inertia: float = _pos(2.0e-7, "kg m^2", "docs/sources.md#torque-motor-and-feedback-wire J_a (D L)", "J_ya",
                                   hi=1e-3)
    armature_damping: float = _nonneg(7.0e-4, "N m s/rad",
                                      "docs/sources.md#torque-motor-and-feedback-wire B_a, zeta ~ 0.4 (D L)", "k_tr",
                                      hi=1.0)
    flapper_length: float = _pos(9.0e-3, "m", "docs/sources.md#torque-motor-and-feedback-wire r (D M)",
                                 "l: pivot to nozzle axis; h = l*phi", hi=0.1)
    feedback_arm: float = _pos(23.0e-3, "m", "docs/sources.md#torque-motor-and-feedback-wire r + b (D M)",
                               "l_oc: pivot to feedback ball; z_ct = l_oc*phi + x_s", hi=0.2)
    feedback_wire_modulus: float = _pos(2.0e11, "Pa",
                                        "spring steel E (textbook), "
                                        "docs/sources.md#torque-motor-and-feedback-wire (R H)", "E_ct", hi=5e11)
    feedback_wire_diameter: float = _pos(0.6214e-3, "m",
                                         "D: gives K_w = 3EJ/l^3 = 1600 N/m "
                                         "(docs/sources.md#torque-motor-and-feedback-wire)",
                                         "feedback rod diameter; J_ct = pi d^4/64", hi=5e-3)
    feedback_wire_length: float = _pos(14.0e-3, "m", "docs/sources.md#torque-motor-and-feedback-wire b (D M)",
                                       "l_cn: free length of the rod", hi=0.1)
    nozzle_force_factor: float = _f(1.045, "-", "paper (2.3): P_gd = (1.03-1.06)(p_y1-p_y2)F_c", "jet force factor",
                                    lo=1.0, hi=1.2)
    flapper_stop_stiffness: float = _pos(1.0e3, "N m/rad", "D: flapper touching a nozzle, stiff contact",
                                         "armature torque per rad beyond |h| = h0", hi=1e7)
    # (2.4) pilot stage
    nozzle_diameter: float = _pos(0.45e-3, "m", "docs/sources.md#pilot-stage d_n (D M)", "d_c; F_c = pi d_c^2/4",
                                  hi=5e-3)
    flapper_gap: float = _pos(35.0e-6, "m", "docs/sources.md#pilot-stage x_f0 (D M)", "h_0: nozzle-flapper gap at null",
                              hi=1e-3)
    inlet_orifice_diameter: float = _pos(0.25e-3, "m", "docs/sources.md#pilot-stage d_0 (D M)", "fixed throttle f_dr",
                                         hi=5e-3)
    inlet_discharge: float = _pos(0.61, "-", "Merritt pi/(pi+2), docs/sources.md#orifice-law (R H)", "mu_dr", hi=1.0)
    nozzle_discharge: float = _pos(0.61, "-", "docs/sources.md#pilot-stage (D M)", "curtain mu in k_c'", hi=1.0)
    control_chamber_volume: float = _pos(1.0e-7, "m^3", "docs/sources.md#pilot-stage V_c (D L)",
                                         "V_yi: each spool-end chamber at null", hi=1e-4)
    # (2.5) spool
    spool_diameter: float = _pos(5.3e-3, "m", "docs/sources.md#spool-and-metering-edges d_s (D M)",
                                 "d_3; F_3 = pi d_3^2/4", hi=0.05)
    spool_mass: float = _pos(3.0e-3, "kg", "docs/sources.md#spool-and-metering-edges m_s (D M)", "m_3", hi=1.0)
    spool_damping: float = _nonneg(3.0, "N s/m", "docs/sources.md#spool-and-metering-edges B_s (D M)", "k_tr3", hi=1e4)
    spool_spring: float = _nonneg(0.0, "N/m", "none in a mechanical-feedback valve (paper's c_pr3 = 0)", "c_pr3",
                                  hi=1e7)
    spool_coulomb_friction: float = _nonneg(0.1, "N", "D L: well below the 0.2 % threshold force", "R_tr3", hi=100.0)
    spool_stop: float = _pos(0.39e-3, "m", "docs/sources.md#spool-and-metering-edges x_max = 1.3 x_r (D L)",
                             "mechanical spool stop", hi=0.01)
    spool_stop_stiffness: float = _pos(1.0e6, "N/m", "D: steel stop, stiff relative to K_w", "", hi=1e10)
    # main stage
    port_width: float = _pos(12.0e-3, "m",
                             "docs/sources.md#rated-flow-and-pressure-drop: w = 10.2 mm sized without flow force; "
                             "+18 % offsets this model's flow-force droop at rated flow "
                             "(tests/test_hydraulics.py::test_rated_flow_within_5_percent_of_10_lpm, D)",
                             "mu_3 pi d_3 k_n3 / mu_3: metering-edge area gradient", hi=0.2)
    spool_discharge: float = _pos(0.61, "-", "Merritt, docs/sources.md#orifice-law (R H)", "mu_3", hi=1.0)
    underlap: float = _nonneg(0.5e-6, "m",
                              "Rexroth overlap E: 0-0.5 % negative (V); 0.5 um (D); "
                              "docs/sources.md#spool-and-metering-edges",
                              "all four edges open by this at null, so the null is well posed", hi=1e-4)
    opening_smoothing: float = _pos(0.05e-6, "m", "D: numerical, << underlap", "positive part smoothed over this",
                                    hi=1e-5)
    flow_force_factor: float = _nonneg(1.0, "-", "steady flow force 2 Cd Cv cos(69 deg) w x dp (Merritt; "
                                       "docs/sources.md#spool-and-metering-edges; R H)",
                                       "multiplies the flow force R_gd3; 0 switches it off", hi=2.0)
    jet_angle: float = _f(69.0 * math.pi / 180.0, "rad",
                          "Merritt, sharp-edged port, docs/sources.md#spool-and-metering-edges (R H)", "", lo=0.0,
                          hi=math.pi / 2)
    # reduced fidelity level (docs/sources.md#reduced-order-valve)
    reduced_time_constant: float = _pos(1.9e-3, "s",
                                        "docs/sources.md#reduced-order-valve fit at 210 bar (D); checked against the "
                                        "full model by tests/test_hydraulics.py::test_reduced_fidelity_against_full",
                                        "tau_v at reference pressure; tau_v ~ p_s^-1/2", hi=1.0)
    reduced_reference_pressure: float = _pos(210e5, "Pa", "docs/sources.md#reduced-order-valve", "", hi=1e8)
    rated_stroke: float = _pos(0.30e-3, "m", "docs/sources.md#rated-flow-and-pressure-drop x_r (D M)",
                               "spool stroke at i_N", hi=0.01)

    @property
    def feedback_stiffness(self):
        """K_w = 3 E J / l^3 (N/m), the paper's P_oc / z_ct."""
        j = math.pi * self.feedback_wire_diameter**4 / 64.0
        return 3.0 * self.feedback_wire_modulus * j / self.feedback_wire_length**3

    @property
    def spool_area(self):
        return math.pi * self.spool_diameter**2 / 4.0

    @property
    def nozzle_area(self):
        return math.pi * self.nozzle_diameter**2 / 4.0

    @property
    def inlet_area(self):
        return math.pi * self.inlet_orifice_diameter**2 / 4.0

    def steady_spool_position(self, current):
        """Paper's steady state x_s = K_t i / (l_oc K_w) (m), blocked ports, no flow force."""
        return self.torque_constant * current / (self.feedback_arm * self.feedback_stiffness)


def _cyl(joint_type, coulomb, viscous, source):
    """Defaults of one cylinder type: the geometry shared with the body model (constants.CYLINDER_GEOMETRY, the one
    place of the sizes) and its friction."""
    g = C.CYLINDER_GEOMETRY[joint_type]
    return dict(bore=g["bore"], rod_diameter=g["rod"], stroke=g["stroke"], dead_length=g["dead_length"],
                coulomb_friction=coulomb, viscous_friction=viscous, _source=source)


# docs/sources.md#bores-and-rods (ISO 3320 bores) and #friction-and-leakage (friction scaled by seal diameter);
# strokes sized to the body model's lever arms (Table 3) and joint ranges, see models/README.md. With Table 3's lever
# arms (2-2.5x those of the first sizing) the strokes are long, so the shoulder uses 25/12 instead of the first
# sizing's 32/16 (with 32/16 hips and shoulders the stand-up peak would need ~55 l/min); the hip keeps 32/16 because
# walking needs up to 8.6 kN where its moment arm is small (hip extension), beyond the 7.9 kN annulus force of a 25/12
# cylinder at 210 bar.
CYLINDER_DEFAULTS = {
    "knee": _cyl("knee", 150.0, 1000.0, "docs/sources.md#bores-and-rods knee 25/12"),
    "hip": _cyl("hip", 200.0, 1400.0, "docs/sources.md#bores-and-rods hip 32/16"),
    "ankle": _cyl("ankle", 150.0, 1000.0, "docs/sources.md#bores-and-rods ankle 25/12"),
    "shoulder": _cyl("shoulder", 150.0, 1000.0, "docs/sources.md#bores-and-rods 25/12: 86 / 112 bar at the paper's "
                     "4.23 kN"),
    "elbow": _cyl("elbow", 100.0, 700.0, "docs/sources.md#bores-and-rods elbow 20/10"),
}


@dataclasses.dataclass(frozen=True)
class Cylinder:
    """Double-acting cylinder, paper (2.6) and (3.1). z = 0 fully retracted; chamber A = cap side, B = annulus."""

    bore: float = _pos(0.025, "m", "docs/sources.md#bores-and-rods (D, ISO 3320)", "piston diameter; F_gd = pi D^2/4",
                       hi=0.5)
    rod_diameter: float = _pos(0.012, "m", "docs/sources.md#bores-and-rods (D, ISO 3320)", "F_um = pi (D^2 - d^2)/4",
                               hi=0.5)
    stroke: float = _pos(0.22, "m", "sized to the body's joint ranges (models/README.md, D)", "", hi=2.0)
    dead_length: float = _pos(0.10, "m", "end caps, gland and rod eyes (D)",
                              "retracted pin-to-pin length = stroke + dead_length", hi=2.0)
    dead_volume_a: float = _pos(5.0e-6, "m^3",
                                "docs/sources.md#dead-volumes-and-rod-mass: 5 cm^3 per side, valve on cylinder (D)",
                                "V_gd at z = 0, cap side incl. passages", hi=1e-2)
    dead_volume_b: float = _pos(5.0e-6, "m^3", "docs/sources.md#dead-volumes-and-rod-mass (D)",
                                "annulus side at z = stroke", hi=1e-2)
    rod_mass: float = _pos(0.5, "kg", "docs/sources.md#dead-volumes-and-rod-mass: piston + rod 0.3-0.8 kg (D)",
                           "m_gd of the piston and rod (prescribed-load mode only)", hi=100.0)
    viscous_friction: float = _nonneg(1000.0, "N s/m",
                                      "docs/sources.md#friction-and-leakage, scaled from HyL 700 N s/m (D)",
                                      "k_tr.gd", hi=1e6)
    coulomb_friction: float = _nonneg(150.0, "N", "docs/sources.md#friction-and-leakage, scaled from HyL 100 N (D)",
                                      "smoothed: F_c v / sqrt(v^2 + v_f^2)", hi=1e5)
    friction_velocity: float = _pos(0.01, "m/s",
                                    "docs/sources.md#friction-and-leakage: Stribeck velocity 0.01-0.02 (D)", "",
                                    hi=1.0)
    leakage: float = _nonneg(1.7e-13, "m^3/(s Pa)", "HyL scripts, docs/sources.md#friction-and-leakage (V H)",
                             "internal leakage A -> B", hi=1e-9)
    stop_stiffness: float = _pos(1.0e7, "N/m",
                                 "Project Chrono ChHydraulicCylinder::EvalForce end damper, "
                                 "docs/sources.md#end-stops (V)", "", hi=1e11)
    stop_damping: float = _nonneg(5.0e3, "N s/m",
                                  "Project Chrono ChHydraulicCylinder::EvalForce end damper, "
                                  "docs/sources.md#end-stops (V)", "", hi=1e8)

    @property
    def area_a(self):
        return math.pi * self.bore**2 / 4.0

    @property
    def area_b(self):
        return math.pi * (self.bore**2 - self.rod_diameter**2) / 4.0

    @property
    def retracted_length(self):
        return self.stroke + self.dead_length

    def max_force(self, pressure):
        """Cap-side force (N) at the given pressure (Pa): the extend force limit."""
        return self.area_a * pressure


@dataclasses.dataclass(frozen=True)
class Pump:
    """Variable-displacement axial-piston pump with pressure regulator (Rexroth A10VSO 18 DR), paper (4.1)-(4.6)."""

    displacement: float = _pos(18e-6, "m^3/rev",
                               "Rexroth RD 92711, A10VSO 18, docs/sources.md#pump-catalogue-data (R H)",
                               "q_n at gamma_max", hi=1e-3)
    shaft_speed: float = _pos(3000 * 2 * math.pi / 60, "rad/s", "docs/sources.md#shaft-speed: 1500 rpm gives 27 l/min, "
                              "short of the ~45 l/min peak of the stand-up; 3000 rpm (<= 3300 rpm max, RD 92711) (D)",
                              "omega_n", hi=1000.0)
    leakage: float = _nonneg(1e-12, "m^3/(s Pa)",
                             "Hopsan pressure-controlled pump C_lp, docs/sources.md#regulator-dynamics (V)",
                             "internal leakage; delivered flow = geometric - leakage*p", hi=1e-9)
    pressure_setpoint: float = _f(210e5, "Pa", "paper: 210 bar; remote regulator 20-210 bar (Fig. 4b)",
                                  "p_set: sets the regulator spring preload P_n = p_set*F_3.ogd", lo=20e5, hi=210e5)
    swashplate_radius: float = _pos(0.040, "m", "D: A10VSO 18 class geometry", "R in (4.2)", hi=1.0)
    control_stroke: float = _pos(0.012, "m", "D: gives gamma_max = atan(12/40) = 16.7 deg", "y_max in (4.2)", hi=0.2)
    # (4.5) regulator spool
    regulator_spool_mass: float = _pos(0.02, "kg", "D: 6 mm spool with spring seat", "m_3.ogd", hi=10.0)
    regulator_damping: float = _nonneg(20.0, "N s/m", "D: clearance damping plus damping orifice", "k_tr.ogd", hi=1e5)
    regulator_area: float = _pos(1.2566e-5, "m^2", "D: 4 mm measuring piston", "F_3.ogd", hi=1e-2)
    regulator_spring: float = _pos(1.68e4, "N/m",
                                   "D: 0.3 mm opening at 4 bar = A10VSO DR droop (RD 92711, R L; "
                                   "docs/sources.md#pump-catalogue-data)",
                                   "c_pr.ogd", hi=1e8)
    regulator_port_width: float = _pos(2.0e-3, "m", "D: gives ~30 ms de-stroke (docs/sources.md#regulator-dynamics)",
                                       "mu pi k_n per unit opening / mu", hi=0.1)
    regulator_discharge: float = _pos(0.61, "-", "Merritt, docs/sources.md#orifice-law (R H)",
                                      "mu_3 of the regulator edges", hi=1.0)
    regulator_lap: float = _nonneg(0.0, "m", "critical lap (D)", "overlap of the regulator edges", hi=1e-3)
    regulator_smoothing: float = _pos(1.0e-6, "m", "D: numerical", "positive part smoothed over this", hi=1e-4)
    regulator_stop: float = _pos(1.0e-3, "m", "D", "regulator spool travel each way", hi=0.05)
    bleed_diameter: float = _nonneg(0.5e-3, "m", "D: control-chamber bleed; damps the regulator loop "
                                    "(docs/sources.md#control-chamber-and-bleed)", "", hi=5e-3)
    # (4.6) control piston and swashplate
    control_piston_area: float = _pos(2.0e-4, "m^2", "D: 16 mm control piston", "F_uy", hi=0.1)
    control_mass: float = _pos(0.5, "kg", "D: piston plus swashplate reduced to the piston", "m_uy", hi=100.0)
    control_damping: float = _nonneg(500.0, "N s/m", "D", "k_tr.uy", hi=1e6)
    control_spring: float = _nonneg(2.0e4, "N/m", "D: full de-stroke at ~22 bar control pressure", "c_pr.uy", hi=1e8)
    control_preload: float = _nonneg(200.0, "N", "D", "P_nn1", hi=1e5)
    control_resistance: float = _nonneg(0.0, "N", "D: neglected", "P_po, resistance of the regulating element",
                                        hi=1e5)
    control_chamber_volume: float = _pos(5.0e-6, "m^3", "docs/sources.md#control-chamber-and-bleed (D)",
                                         "V_uy at y = 0", hi=1e-2)
    control_stop_stiffness: float = _pos(1.0e7, "N/m", "D", "", hi=1e11)
    # relief valve
    relief_pressure: float = _pos(230e5, "Pa", "docs/sources.md#relief-valve (D)", "cracking pressure", hi=5e7)
    relief_gain: float = _pos(4.5e-11, "m^3/(s Pa)", "D: full pump flow at 100 bar over cracking", "", hi=1e-6)

    @property
    def max_angle(self):
        return math.atan(self.control_stroke / self.swashplate_radius)

    @property
    def max_flow(self):
        """Geometric flow at gamma_max (m^3/s)."""
        return self.displacement * self.shaft_speed / (2 * math.pi)


@dataclasses.dataclass(frozen=True)
class SupplyLine:
    """Pressure line from the pump to the ten valves, paper (4.3): K_cz = V / B."""

    volume: float = _pos(0.5e-3, "m^3", "docs/sources.md#supply-line: 0.5 l hose (D L)", "", hi=0.1)
    bulk_modulus: float = _pos(0.7e9, "Pa", "docs/sources.md#bulk-modulus: 0.7 GPa hose-dominated (D)", "", hi=3e9)


@dataclasses.dataclass(frozen=True)
class Amplifier:
    """Servo amplifier of the position loop (paper Fig. 10): i_d = sat(i_bias + K_p e + K_ff v_ref, +-i_N)."""

    drive: str = _f("current", "-", "makers require current feedback (docs/sources.md#current-controlled-amplifier)",
                    "'current' (current-controlled) or 'voltage' (paper's (2.1), U = R i_d)",
                    choices=("current", "voltage"))
    loop_gain: float = _pos(15.0, "1/s", "D: 25 1/s excites a growing 10 Hz arm mode (shoulder + elbow with payload)",
                            "position loop gain; K_p = loop_gain * A_A / K_q", hi=1e4)
    feedforward: float = _nonneg(1.0, "-", "D: full velocity feed-forward", "fraction of v_ref fed forward", hi=2.0)
    saturation: float = _pos(1.0, "-", "paper: saturation at rated current", "fraction of rated current", hi=2.0)


@dataclasses.dataclass(frozen=True)
class HydraulicParams:
    """All hydraulic parameters. ``cylinders`` maps joint type -> Cylinder."""

    fluid: Fluid = dataclasses.field(default_factory=Fluid)
    valve: ServoValve = dataclasses.field(default_factory=ServoValve)
    pump: Pump = dataclasses.field(default_factory=Pump)
    supply: SupplyLine = dataclasses.field(default_factory=SupplyLine)
    amplifier: Amplifier = dataclasses.field(default_factory=Amplifier)
    direct_drive: DirectDriveValve = dataclasses.field(default_factory=DirectDriveValve)
    pressure_pilot: PressurePilot = dataclasses.field(default_factory=PressurePilot)
    makeup_valve: MakeupValve = dataclasses.field(default_factory=MakeupValve)
    port_relief: PortRelief = dataclasses.field(default_factory=PortRelief)
    cylinders: dict = dataclasses.field(default_factory=lambda: default_cylinders())

    def replace(self, **kw):
        return dataclasses.replace(self, **kw)


def default_cylinders():
    out = {}
    for name, d in CYLINDER_DEFAULTS.items():
        kw = {k: v for k, v in d.items() if not k.startswith("_")}
        out[name] = Cylinder(**kw)
    return out


SECTIONS = {"fluid": Fluid, "valve": ServoValve, "pump": Pump, "supply": SupplyLine, "amplifier": Amplifier,
            "direct_drive": DirectDriveValve, "pressure_pilot": PressurePilot, "makeup_valve": MakeupValve,
            "port_relief": PortRelief}


def _check_value(cls, name, value, source, key):
    fld = {f.name: f for f in dataclasses.fields(cls)}[name]
    meta = fld.metadata
    if meta.get("choices"):
        if any(isinstance(c, bool) for c in meta["choices"]) and not isinstance(value, bool):
            raise InputError(source, key, f"must be true or false, got {value!r}")
        if value not in meta["choices"]:
            raise InputError(source, key, f"must be one of {list(meta['choices'])}, got {value!r}")
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(source, key, f"must be a number in {meta['unit']}, got {type(value).__name__} {value!r}")
    value = float(value)
    lo, hi = meta.get("lo"), meta.get("hi")
    rng = f"allowed {'(' if meta.get('lo_open') else '['}{lo:g}, {hi:g}] {meta['unit']}"
    if meta["unit"] == "Pa":
        rng += f" = [{lo / BAR:g}, {hi / BAR:g}] bar"
    if not math.isfinite(value):
        raise InputError(source, key, f"must be finite; {rng}")
    if lo is not None and (value < lo or (meta.get("lo_open") and value == lo)):
        raise InputError(source, key, f"{value:g} out of range; {rng}")
    if hi is not None and value > hi:
        raise InputError(source, key, f"{value:g} out of range; {rng}")
    return value


def _build(cls, table, source, prefix, base=None):
    if not isinstance(table, dict):
        raise InputError(source, prefix, "must be a table")
    names = {f.name for f in dataclasses.fields(cls)}
    kw = {}
    for k, v in table.items():
        if k not in names:
            raise InputError(source, f"{prefix}.{k}", f"unknown key; allowed: {', '.join(sorted(names))}")
        kw[k] = _check_value(cls, k, v, source, f"{prefix}.{k}")
    obj = dataclasses.replace(base, **kw) if base is not None else cls(**kw)
    return obj


def validate(params, source="parameters"):
    """Cross-field checks (rod < bore, ...). Raises InputError."""
    for name, c in params.cylinders.items():
        if c.rod_diameter >= c.bore:
            raise InputError(source, f"cylinder.{name}.rod_diameter",
                             f"{c.rod_diameter:g} m must be smaller than the bore {c.bore:g} m")
    v = params.valve
    if v.spool_stop <= v.rated_stroke:
        raise InputError(source, "valve.spool_stop", "must exceed valve.rated_stroke")
    if v.opening_smoothing >= max(v.underlap, 1e-9) * 0.5 and v.underlap > 0:
        raise InputError(source, "valve.opening_smoothing", "must be below half the underlap")
    mk = params.makeup_valve
    if mk.full_lift_pressure_drop <= mk.cracking_pressure:
        raise InputError(source, "makeup_valve.full_lift_pressure_drop", "must exceed makeup_valve.cracking_pressure")
    if mk.fitted and params.fluid.tank_pressure - mk.cracking_pressure <= params.fluid.cavitation_pressure:
        raise InputError(source, "makeup_valve.cracking_pressure", "must leave the return pressure minus it above "
                         "fluid.cavitation_pressure (the valves would never open)")
    p = params.pump
    pr = params.port_relief
    if pr.fitted and pr.setting <= p.pressure_setpoint:
        raise InputError(source, "port_relief.setting", f"{pr.setting:g} Pa must be above pump.pressure_setpoint "
                         f"({p.pressure_setpoint:g} Pa): the valves would vent every loaded chamber in normal work")
    if p.relief_pressure <= p.pressure_setpoint:
        raise InputError(source, "pump.relief_pressure", "must be above pump.pressure_setpoint")
    return params


def params_from_dict(data, source="parameters", base=None):
    """Build HydraulicParams from a nested dict (TOML layout), overriding ``base`` (defaults if None)."""
    base = base or HydraulicParams()
    if not isinstance(data, dict):
        raise InputError(source, "<root>", "must be a table")
    kw = {}
    for sec, value in data.items():
        if sec in SECTIONS:
            kw[sec] = _build(SECTIONS[sec], value, source, sec, base=getattr(base, sec))
        elif sec == "cylinder":
            if not isinstance(value, dict):
                raise InputError(source, "cylinder", "must be a table of joint types")
            cyls = dict(base.cylinders)
            for jt, tab in value.items():
                if jt not in CYLINDER_TYPES:
                    raise InputError(source, f"cylinder.{jt}", f"unknown joint type; allowed: {', '.join(CYLINDER_TYPES)}")
                cyls[jt] = _build(Cylinder, tab, source, f"cylinder.{jt}", base=cyls[jt])
            kw["cylinders"] = cyls
        else:
            raise InputError(source, sec, f"unknown section; allowed: {', '.join(list(SECTIONS) + ['cylinder'])}")
    return validate(dataclasses.replace(base, **kw), source)


def load_params(path=None, overrides=None):
    """Load parameters from a TOML file (defaults for missing keys), then apply ``overrides`` (nested dict)."""
    params = HydraulicParams()
    if path is not None:
        params = params_from_dict(read_toml(path, "file"), str(path), params)
    if overrides:
        params = params_from_dict(overrides, "overrides", params)
    return params


def unit_of(dotted_key):
    """The unit of a parameter named ``section.name`` or ``cylinder.<type>.name`` ("" if unknown)."""
    *sec, name = dotted_key.split(".")
    cls = Cylinder if sec[:1] == ["cylinder"] else SECTIONS.get(".".join(sec))
    for f in dataclasses.fields(cls) if cls else ():
        if f.name == name:
            return f.metadata["unit"]
    return ""


def describe(params=None):
    """Rows (section, name, value, unit, source, doc) for every parameter, for ``exo-mj params``."""
    params = params or HydraulicParams()
    rows = []

    def add(section, obj):
        for f in dataclasses.fields(obj):
            rows.append((section, f.name, getattr(obj, f.name), f.metadata["unit"], f.metadata["source"],
                         f.metadata["doc"]))

    for sec in SECTIONS:
        add(sec, getattr(params, sec))
    for jt in CYLINDER_TYPES:
        add(f"cylinder.{jt}", params.cylinders[jt])
    return rows


def to_toml(params=None):
    """TOML text of every parameter, one commented line each (unit and source), loadable by :func:`load_params`."""
    params = params or HydraulicParams()
    out = ["# exo_mj hydraulic parameters (SI units). Generated by `exo-mj params --toml`; every key is optional:",
           "# a missing key keeps its built-in default. Sources and derivations: docs/sources.md (tags V/R/D "
           "explained there)."]

    def block(header, obj):
        out.append(f"\n[{header}]")
        for f in dataclasses.fields(obj):
            v = getattr(obj, f.name)
            if isinstance(v, bool):
                val = "true" if v else "false"
            else:
                val = f'"{v}"' if isinstance(v, str) else repr(float(v))
            out.append(f"{f.name} = {val}  # {f.metadata['unit']}; {f.metadata['source']}")

    for sec in SECTIONS:
        block(sec, getattr(params, sec))
    for jt in CYLINDER_TYPES:
        block(f"cylinder.{jt}", params.cylinders[jt])
    return "\n".join(out) + "\n"
