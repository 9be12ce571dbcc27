"""The hydraulic network as a Python object: parameter packing, named state layout, stepping, diagnostics.

One pump feeds ``n`` drives (servo valve + cylinder). Drive ``i`` uses the cylinder of joint type
``drive_types[i]``. The state is one flat float64 vector (see :meth:`HydraulicSystem.state_names`, index constants
in :mod:`exo_mj.hydraulics.layout`); the compiled right-hand side is :mod:`exo_mj.hydraulics.model` (composed of
:mod:`exo_mj.hydraulics.components`), the integrators are in :mod:`exo_mj.hydraulics.integrators`.
"""

from __future__ import annotations

import math

import numpy as np

from exo_mj.errors import SimulationDiverged
from exo_mj.hydraulics import layout as M
from exo_mj.hydraulics import model, rosw
from exo_mj.hydraulics.integrators import make_integrator
from exo_mj.hydraulics.params import HydraulicParams
from exo_mj.hydraulics.valves import valve_type as _valve_type

FIDELITY_LEVELS = ("full", "reduced")

DRIVE_STATE_NAMES = ("current", "armature_angle", "armature_rate", "p_y1", "p_y2", "spool", "spool_velocity",
                     "p_a", "p_b", "rod_position", "rod_velocity")
DRIVE_STATE_UNITS = ("A", "rad", "rad/s", "Pa", "Pa", "m", "m/s", "Pa", "Pa", "m", "m/s")
PUMP_STATE_NAMES = ("supply_pressure", "regulator_spool", "regulator_velocity", "control_piston",
                    "control_velocity", "control_pressure")
PUMP_STATE_UNITS = ("Pa", "m", "m/s", "m", "m/s", "Pa")
# States that the reduced fidelity level holds constant.
REDUCED_FROZEN = (M.PHI, M.OMG, M.PY1, M.PY2, M.VS)

DEFAULT_DRIVE_TYPES = ("hip", "knee", "ankle", "hip", "knee", "ankle", "shoulder", "elbow", "shoulder", "elbow")
DEFAULT_DRIVE_NAMES = ("left_hip_cyl", "left_knee_cyl", "left_ankle_cyl", "right_hip_cyl", "right_knee_cyl",
                       "right_ankle_cyl", "left_shoulder_cyl", "left_elbow_cyl", "right_shoulder_cyl",
                       "right_elbow_cyl")


def pack_globals(p: HydraulicParams, fidelity="full", valve_type="nozzle_flapper"):
    """Global parameter vector G (NG,) from the dataclasses; ``valve_type`` a key of VALVE_TYPES."""
    G = np.zeros(M.NG)
    f, pu, sl = p.fluid, p.pump, p.supply
    rho = f.density
    G[M.G_BETA] = f.bulk_modulus
    G[M.G_PT] = f.tank_pressure
    G[M.G_PCAV] = f.cavitation_pressure
    G[M.G_DPLAM] = f.laminar_pressure
    G[M.G_QGEO] = pu.max_flow
    G[M.G_PLEAK] = pu.leakage
    G[M.G_RSW] = pu.swashplate_radius
    G[M.G_YMAX] = pu.control_stroke
    G[M.G_GMAX] = pu.max_angle
    G[M.G_MR] = pu.regulator_spool_mass
    G[M.G_BR] = pu.regulator_damping
    G[M.G_FR] = pu.regulator_area
    G[M.G_CR] = pu.regulator_spring
    G[M.G_KR] = pu.regulator_discharge * pu.regulator_port_width * math.sqrt(2.0 / rho)
    G[M.G_LAPR] = pu.regulator_lap
    G[M.G_EPSR] = pu.regulator_smoothing
    G[M.G_XRSTOP] = pu.regulator_stop
    G[M.G_KBLEED] = pu.regulator_discharge * math.pi * pu.bleed_diameter**2 / 4 * math.sqrt(2.0 / rho)
    G[M.G_AUY] = pu.control_piston_area
    G[M.G_MUY] = pu.control_mass
    G[M.G_BUY] = pu.control_damping
    G[M.G_CUY] = pu.control_spring
    G[M.G_P0UY] = pu.control_preload
    G[M.G_PPO] = pu.control_resistance
    G[M.G_VUY] = pu.control_chamber_volume
    G[M.G_KSTOPY] = pu.control_stop_stiffness
    G[M.G_PRELIEF] = pu.relief_pressure
    G[M.G_KRELIEF] = pu.relief_gain
    G[M.G_VLINE] = sl.volume
    G[M.G_BETALINE] = sl.bulk_modulus
    G[M.G_KSTOPR] = 1.0e6
    G[M.G_FIDELITY] = FIDELITY_LEVELS.index(fidelity)
    G[M.G_COILMODE] = 1.0 if p.amplifier.drive == "voltage" else 0.0
    G[M.G_VALVE] = _valve_type(valve_type).code
    mk = p.makeup_valve
    G[M.G_MKUP] = 1.0 if mk.fitted else 0.0
    G[M.G_MKCRACK] = mk.cracking_pressure
    G[M.G_MKFULL] = mk.full_lift_pressure_drop
    G[M.G_MKK] = mk.flow_gain
    pr = p.port_relief
    G[M.G_PRV] = 1.0 if pr.fitted else 0.0
    G[M.G_PRSET] = pr.setting
    G[M.G_PRFULL] = pr.full_flow_pressure
    G[M.G_PRK] = pr.flow_gain
    return G


def valve_flow_gain(p: HydraulicParams, pressure_drop):
    """Flow per unit spool displacement for a valve drop (both edges together) of pressure_drop (Pa), m^2/s."""
    v = p.valve
    return v.spool_discharge * v.port_width * math.sqrt(pressure_drop / p.fluid.density)


def pack_drives(p: HydraulicParams, drive_types, supply_pressure=None, valve_type="nozzle_flapper"):
    """Drive parameter matrix D (n, ND). Amplifier gains are set for the given supply pressure (Pa); the valve
    type's own parameters (VALVE_TYPES[valve_type].pack) go into the valve-type block D[:, D_VT:]."""
    vt = _valve_type(valve_type)
    v, amp, rho = p.valve, p.amplifier, p.fluid.density
    ps = supply_pressure if supply_pressure is not None else p.pump.pressure_setpoint
    D = np.zeros((len(drive_types), M.ND))
    for i, jt in enumerate(drive_types):
        c = p.cylinders[jt]
        d = D[i]
        d[M.D_R] = v.coil_resistance
        d[M.D_L] = v.coil_inductance
        d[M.D_CL] = v.coil_inductance * (v.armature_line_length / (3.0 * v.air_gap)) ** 2
        d[M.D_TAUC] = v.current_loop_time_constant
        d[M.D_KT] = v.torque_constant
        d[M.D_CARM] = v.armature_stiffness
        d[M.D_JA] = v.armature_inertia
        d[M.D_BA] = v.armature_damping
        d[M.D_LF] = v.flapper_length
        d[M.D_LOC] = v.feedback_arm
        d[M.D_KW] = v.feedback_stiffness
        d[M.D_ANHD] = v.nozzle_force_factor * v.nozzle_area
        d[M.D_KFSTOP] = v.flapper_stop_stiffness * v.flapper_length  # N/m at the nozzle
        d[M.D_KAP] = v.inlet_discharge * v.inlet_area * math.sqrt(2.0 / rho)
        d[M.D_KC] = v.nozzle_discharge * math.pi * v.nozzle_diameter * math.sqrt(2.0 / rho)
        d[M.D_H0] = v.flapper_gap
        d[M.D_EPSH] = 0.02 * v.flapper_gap
        d[M.D_VC] = v.control_chamber_volume
        d[M.D_AS] = v.spool_area
        d[M.D_MS] = v.spool_mass
        d[M.D_BS] = v.spool_damping
        d[M.D_CS] = v.spool_spring
        d[M.D_FCS] = v.spool_coulomb_friction
        d[M.D_XSTOP] = v.spool_stop
        d[M.D_KSSTOP] = v.spool_stop_stiffness
        d[M.D_KV] = v.spool_discharge * v.port_width * math.sqrt(2.0 / rho)
        d[M.D_U0] = v.underlap
        d[M.D_EPSX] = v.opening_smoothing
        d[M.D_KFF] = v.flow_force_factor * 2.0 * v.spool_discharge * 0.98 * math.cos(v.jet_angle) * v.port_width
        d[M.D_TAUV] = v.reduced_time_constant
        d[M.D_PREF] = v.reduced_reference_pressure
        d[M.D_XRATED] = v.rated_stroke
        d[M.D_IN] = v.rated_current
        d[M.D_AA] = c.area_a
        d[M.D_AB] = c.area_b
        d[M.D_V0A] = c.dead_volume_a
        d[M.D_V0B] = c.dead_volume_b
        d[M.D_STROKE] = c.stroke
        d[M.D_BV] = c.viscous_friction
        d[M.D_FC] = c.coulomb_friction
        d[M.D_VF] = c.friction_velocity
        d[M.D_CLEAK] = c.leakage
        d[M.D_KSTOP] = c.stop_stiffness
        d[M.D_BSTOP] = c.stop_damping
        # Position loop (Fig. 10). Velocity gain of valve + cylinder at half the supply across the valve:
        # K_q = dv/di = x_r / i_N * flow gain / A. K_p = loop_gain / K_q; feed-forward 1/K_q per m/s.
        area = 0.5 * (c.area_a + c.area_b)
        kq = v.rated_stroke / v.rated_current * valve_flow_gain(p, 0.5 * ps) / area  # (m/s)/A
        d[M.D_KP] = amp.loop_gain / kq
        d[M.D_KVFF] = amp.feedforward / kq
        d[M.D_ISAT] = amp.saturation * v.rated_current
        if vt.pack is not None:
            vt.pack(p, d)
    return D


class HydraulicSystem:
    """Pump + n drives, stepped by the compiled integrators.

    Args:
        params: HydraulicParams.
        drive_types: joint type per drive (default: the exoskeleton's 10 cylinders).
        drive_names: names per drive (the MuJoCo actuator names).
        fidelity: "full" (the paper's equations) or "reduced" (first-order spool, quasi-static pilot); a valve type
            without a pilot stage is the same at both levels.
        valve_type: a key of :data:`exo_mj.hydraulics.valves.VALVE_TYPES` ("nozzle_flapper", the paper's valve,
            or "direct_drive").
    """

    def __init__(self, params=None, drive_types=DEFAULT_DRIVE_TYPES, drive_names=None, fidelity="full",
                 valve_type="nozzle_flapper"):
        if fidelity not in FIDELITY_LEVELS:
            raise ValueError(f"fidelity must be one of {FIDELITY_LEVELS}")
        self.valve = _valve_type(valve_type)
        self.valve_type = valve_type
        self.params = params or HydraulicParams()
        self.drive_types = tuple(drive_types)
        self.drive_names = tuple(drive_names or (DEFAULT_DRIVE_NAMES if len(drive_types) == 10 else
                                                 [f"drive{i}" for i in range(len(drive_types))]))
        self.fidelity = fidelity
        self.n = len(self.drive_types)
        self.nstate = M.NPUMP + M.NDRV * self.n
        self.G = pack_globals(self.params, fidelity, valve_type)
        self.D = pack_drives(self.params, self.drive_types, valve_type=valve_type)
        self.S = np.zeros(M.NS)
        self.S[M.S_PSET] = self.params.pump.pressure_setpoint
        self.U = np.zeros((self.n, M.NU))
        self.A = np.zeros((self.n, self.n))
        self.y = np.zeros(self.nstate)
        self.t = 0.0
        # scratch and accumulators, allocated once
        self.work = np.zeros((8, self.nstate))
        self.O = np.zeros((self.n, M.NO))
        self.OG = np.zeros(M.NOG)
        self.O4 = np.zeros((self.n, M.NO))
        self.OG4 = np.zeros(M.NOG)
        self.avg = np.zeros((self.n, M.NO))
        self.avg_g = np.zeros(M.NOG)
        self.ledger_d = np.zeros((self.n, M.NO))
        self.ledger_g = np.zeros(M.NOG)
        self.clamps = np.zeros(2 + 4 * self.n, dtype=np.int64)
        self.merson_stats = np.zeros(3, dtype=np.int64)
        # ROS34PW2: block Jacobian, its factored W = I - gamma h J_b, and when to refresh them
        n = self.n
        self.jac_pump = np.zeros((M.NPUMP, M.NPUMP))
        self.jac_drive = np.zeros((n, M.NDRV, M.NDRV))
        self.jac_supply = np.zeros((n, M.NDRV))
        self._winv_pump = np.zeros((M.NPUMP, M.NPUMP))
        self._winv_drive = np.zeros(rosw.winv_drive_size(n))  # the drive blocks' inverses in lanes (rosw.WX_*)
        # the step-size choice (rosw.advance_rosw_paired): W^-1 for steps of 2h, the outputs at a step's start, the
        # counts of the steps taken (rosw.ST_*); step_tolerance 0: always sub-steps of h (the scenario sets it)
        self._winv_pump2 = np.zeros((M.NPUMP, M.NPUMP))
        self._winv_drive2 = np.zeros(rosw.winv_drive_size(n))
        self._O0 = np.zeros((n, M.NO))
        self._OG0 = np.zeros(M.NOG)
        self.step_stats = np.zeros(3, dtype=np.int64)
        self._winv_stale = np.zeros(2, dtype=np.int64)  # W^-1 for h, for 2h out of date (rosw.update_inverses)
        self.step_tolerance = 0.0
        self._tmp = np.zeros(M.NDRV)
        self._jac_scratch = np.zeros((3, self.nstate))
        self.jacobian_refresh = 1.6e-2  # s: largest age of the block Jacobian (ROS34PW2)
        self.jacobian_refreshes = 0
        self._jac_time = -np.inf
        self._rosw_h = None  # the sub-step the inverse blocks of W were built for
        self._integrators = {}  # those of the step_* methods
        # make-up and port relief valves: the chamber-pressure states, the pressure below which a make-up valve is
        # open (None: neither kind fitted; -inf: no make-up valves), the pressure above which a port relief is open
        # (inf: none fitted), which chambers have a valve open
        mk, pr = self.params.makeup_valve, self.params.port_relief
        pt = self.params.fluid.tank_pressure
        self._mk_idx = np.array([self.drive_index(i, k) for i in range(self.n) for k in (M.PA, M.PB)])
        self._mk_open_below = pt - mk.cracking_pressure if mk.fitted else (-np.inf if pr.fitted else None)
        self._pr_open_above = pt + pr.setting if pr.fitted else np.inf
        self._mk_open = np.zeros(2 * self.n, dtype=bool)
        self.set_prescribed_masses([c.rod_mass for c in self.cylinders])
        self.y[:] = self.rest_state()
        self._fd_scale = self.default_atol() * 1e7  # natural magnitude of each state, for the Jacobian probes
        self._inv_scale = self.error_weights()  # for the step-size choice's error estimate

    # ------------------------------------------------------------------ layout
    @property
    def cylinders(self):
        return [self.params.cylinders[jt] for jt in self.drive_types]

    def drive_index(self, i, k):
        """Index in y of state k (a model constant such as M.PA) of drive i."""
        return M.NPUMP + M.NDRV * i + k

    def state_names(self):
        names = [f"pump.{s}" for s in PUMP_STATE_NAMES]
        for name in self.drive_names:
            names += [f"{name}.{s}" for s in DRIVE_STATE_NAMES]
        return names

    def state_units(self):
        return list(PUMP_STATE_UNITS) + list(DRIVE_STATE_UNITS) * self.n

    def frozen_drive_states(self):
        """The drive states (layout constants) held constant by the valve type and the fidelity level."""
        if not self.valve.has_pilot:
            return self.valve.frozen
        return REDUCED_FROZEN if self.fidelity == "reduced" else self.valve.frozen

    def active_state_mask(self):
        """True for the states the current fidelity level and valve type integrate."""
        mask = np.ones(self.nstate, dtype=bool)
        for i in range(self.n):
            for k in self.frozen_drive_states():
                mask[self.drive_index(i, k)] = False
        return mask

    @property
    def n_active_states(self):
        return int(self.active_state_mask().sum())

    def pressure_state_indices(self):
        idx = [M.PS, M.PUY]
        for i in range(self.n):
            idx += [self.drive_index(i, k) for k in (M.PY1, M.PY2, M.PA, M.PB)]
        return np.array(idx)

    # ------------------------------------------------------------------ inputs
    def set_prescribed_masses(self, masses):
        """Prescribed-load mode: rods are independent masses (kg), A = diag(1/m)."""
        self.A[:, :] = 0.0
        for i, m in enumerate(masses):
            self.A[i, i] = 1.0 / m

    def block_rods(self):
        """Hold every rod still (A = 0): blocked-load tests."""
        self.A[:, :] = 0.0
        self.U[:, M.U_ABIAS] = 0.0

    def set_pressure_setpoint(self, p_set):
        self.S[M.S_PSET] = p_set

    def set_reference(self, c0, c1=0.0, amp=0.0, omega=0.0, phase=0.0, t0=None):
        """Rod position reference per drive: z_ref(t) = c0 + c1 (t - t0) + amp sin(omega t + phase) (m)."""
        self.U[:, M.U_C0] = c0
        self.U[:, M.U_C1] = c1
        self.U[:, M.U_A] = amp
        self.U[:, M.U_W] = omega
        self.U[:, M.U_PH] = phase
        self.S[M.S_T0] = self.t if t0 is None else t0

    def reference_at(self, t):
        """Rod position reference (n,) in m at time t (s), as the amplifier sees it."""
        U = self.U
        return U[:, M.U_C0] + U[:, M.U_C1] * (t - self.S[M.S_T0]) + U[:, M.U_A] * np.sin(U[:, M.U_W] * t + U[:, M.U_PH])

    def set_load(self, l0, l1=0.0, amp=0.0, omega=0.0, phase=0.0):
        """External load P_eo per drive (N, opposing extension when positive): l0 + l1 (t - t0) + amp sin(...)."""
        self.U[:, M.U_L0] = l0
        self.U[:, M.U_L1] = l1
        self.U[:, M.U_LA] = amp
        self.U[:, M.U_LW] = omega
        self.U[:, M.U_LPH] = phase

    def set_open_loop_current(self, current):
        """Position loop off; demanded current per drive (A)."""
        self.U[:, M.U_KPON] = 0.0
        self.U[:, M.U_IBIAS] = current

    def set_closed_loop(self, bias_current=0.0):
        self.U[:, M.U_KPON] = 1.0
        self.U[:, M.U_IBIAS] = bias_current

    # ------------------------------------------------------------------ state
    def rest_state(self):
        """A plausible state before equilibrium: supply at the setpoint, pilots at half supply, rods mid-stroke."""
        y = np.zeros(self.nstate)
        ps = self.S[M.S_PSET]
        y[M.PS] = ps
        for i, c in enumerate(self.cylinders):
            b = M.NPUMP + M.NDRV * i
            y[b + M.PY1] = y[b + M.PY2] = 0.5 * ps
            y[b + M.PA] = 0.5 * ps * c.area_b / (c.area_a + c.area_b) * 2 * 0.5
            y[b + M.PB] = y[b + M.PA] * c.area_a / c.area_b
            y[b + M.Z] = 0.5 * c.stroke
        y[M.Y] = 0.5 * self.params.pump.control_stroke
        return y

    def evaluate(self, t=None, y=None):
        """dy/dt, drive outputs O (n, NO) and global outputs OG at (t, y); copies."""
        # contiguous, as every compiled caller passes it: a strided y would compile a second specialisation of the
        # right-hand side (~15 s; scipy's finite-difference Jacobians hand over columns of a matrix)
        y = self.y if y is None else np.ascontiguousarray(y, dtype=float)
        t = self.t if t is None else t
        dydt = np.zeros(self.nstate)
        O = np.zeros((self.n, M.NO))
        OG = np.zeros(M.NOG)
        model.rhs(t, y, self.G, self.S, self.D, self.U, self.A, dydt, O, OG)
        return dydt, O, OG

    def rhs_function(self):
        """f(t, y) -> dy/dt for scipy (allocates; reference use only)."""
        G, S, D, U, A = self.G, self.S, self.D, self.U, self.A
        O = np.zeros((self.n, M.NO))
        OG = np.zeros(M.NOG)

        def f(t, y):
            y = np.ascontiguousarray(y, dtype=float)  # see evaluate: one compiled specialisation
            dydt = np.empty_like(y)
            model.rhs(t, y, G, S, D, U, A, dydt, O, OG)
            return dydt

        return f

    # ------------------------------------------------------------------ stepping
    def make_integrator(self, name, substep=None, **settings):
        """An integrator of this system from :data:`exo_mj.hydraulics.integrators.INTEGRATORS` ("rosw", "rk4",
        "merson"): ``INTEGRATORS[name](self, substep=substep, **settings)``; its ``advance(dt)`` steps the system."""
        return make_integrator(self, name, substep, **settings)

    def _integrator(self, name, substep):
        """The integrator kept for the step_* methods below, one per (name, substep)."""
        key = (name, substep)
        integ = self._integrators.get(key)
        if integ is None:
            integ = self._integrators[key] = make_integrator(self, name, substep)
        return integ

    def step_rk4(self, dt, h):
        """Advance by dt (s) with RK4 sub-steps of about h (s); returns the average drive outputs over dt."""
        return self._integrator("rk4", h).advance(dt)

    def step_rosw(self, dt, h):
        """Advance by dt (s) with ROS34PW2 (Rosenbrock-W, order 3) sub-steps of about h (s); returns the average
        drive outputs over dt.

        The block Jacobian is refreshed when it is ``jacobian_refresh`` (s) old and whenever the sub-step changes
        (a W-method keeps its order with any W; the refresh keeps W close to the stiff modes).
        """
        integ = self._integrator("rosw", h)
        integ.jacobian_refresh = self.jacobian_refresh
        if self._mk_open_below is not None and self._makeup_switched():
            self._jac_time = -np.inf  # refresh now
        return integ.advance(dt)

    def _makeup_switched(self):
        """True if a make-up or port relief valve opened or closed since the last call. An open valve changes the
        chamber's row of the Jacobian (the quasi-static poppet holds the chamber: its rate no longer falls with its
        pressure), and a W far from the present Jacobian costs the W-method its accuracy: W is rebuilt."""
        return rosw.makeup_switched(self.y, self._mk_idx, self._mk_open, self._mk_open_below, self._pr_open_above)

    def refresh_jacobian(self, h, invert=True):
        """Block Jacobian at the present state and the inverse blocks of W = I - gamma h J_b for sub-step h (s) and
        for 2h (the step-size choice's double steps); ``invert`` False leaves the inverses to the integrator, which
        computes only those it uses (rosw.update_inverses)."""
        f0, yp, fp = self._jac_scratch
        rosw.block_jacobian(self.t, self.y, self.G, self.S, self.D, self.U, self.A, self._fd_scale, f0, yp, fp,
                         self.O, self.OG, self.jac_pump, self.jac_drive, self.jac_supply)
        if invert:
            rosw.invert_ws(h, self.jac_pump, self.jac_drive, self._winv_pump, self._winv_drive, self._winv_pump2,
                           self._winv_drive2)
            self._winv_stale[:] = 0
        else:
            self._winv_stale[:] = 1
        self._rosw_h = h
        self._jac_time = self.t
        self.jacobian_refreshes += 1

    def block_jacobian_matrix(self):
        """The block Jacobian J_b of the last refresh as a dense (nstate, nstate) matrix (for analysis)."""
        Jb = np.zeros((self.nstate, self.nstate))
        Jb[:M.NPUMP, :M.NPUMP] = self.jac_pump
        for i in range(self.n):
            b = self.drive_index(i, 0)
            Jb[b:b + M.NDRV, b:b + M.NDRV] = self.jac_drive[i]
            Jb[b:b + M.NDRV, M.PS] = self.jac_supply[i]
        return Jb

    def step(self, dt, h, integrator="rosw"):
        """Advance by dt (s) with the fixed-step integrator named (``rosw`` or ``rk4``), sub-step about h (s)."""
        if integrator not in ("rosw", "rk4"):
            raise ValueError(f"fixed-step integrator must be 'rosw' or 'rk4', not {integrator!r}")
        return self.step_rosw(dt, h) if integrator == "rosw" else self.step_rk4(dt, h)

    def step_merson(self, dt, rtol=1e-7, atol=None, h0=1e-6, hmax=1e-4):
        """Advance by dt with adaptive RK-Merson (the paper's method); the step size carries over between calls
        (h0 is the first one)."""
        integ = self._integrators.get("merson")
        if integ is None:
            integ = self._integrators["merson"] = make_integrator(self, "merson", h0=h0)
        integ.rtol = rtol
        integ.atol = self.default_atol() * (rtol / 1e-7) if atol is None else atol
        integ.hmax = hmax
        return integ.advance(dt)

    def natural_scale(self):
        """Each state's natural magnitude (nstate,), SI: the supply setting for pressures, the rated current and
        stroke for the valve, 1 mm / 0.1 m / 0.1-0.5 m/s for displacements, lengths and speeds."""
        scale = np.empty(self.nstate)
        ps = self.params.pump.pressure_setpoint
        scale[:M.NPUMP] = (ps, 1e-3, 1e-1, 1e-2, 1.0, ps)
        v = self.params.valve
        drv = np.array((v.rated_current, 1e-3, 10.0, ps, ps, v.rated_stroke, 0.1, ps, ps, 0.1, 0.5))
        for i in range(self.n):
            scale[M.NPUMP + M.NDRV * i: M.NPUMP + M.NDRV * (i + 1)] = drv
        return scale

    def error_weights(self):
        """Weights (nstate,) of the step-size choice's error estimate (rosw.error_estimate): 1 / natural scale on
        the states that carry the load (the pump's, each drive's chamber pressures and rod position and speed), 0
        on the pilot stage (coil, armature, pilot chambers, spool). The pilot stage's modes are stiff at the
        sub-step (1.6-10 kHz); ROS34PW2 damps them (R(inf) = 0), its embedded solution does not (R^(inf) = -0.48),
        so there the estimate measures how far those modes are from their quasi-steady state, not an error of
        the step (docs/integrators.md)."""
        w = 1.0 / self.natural_scale()
        for i in range(self.n):
            for k in (M.I_, M.PHI, M.OMG, M.PY1, M.PY2, M.XS, M.VS):
                w[self.drive_index(i, k)] = 0.0
        return w

    def default_atol(self):
        """Absolute tolerances per state: 1e-7 of each state's natural scale."""
        return 1e-7 * self.natural_scale()

    def _raise_diverged(self, t):
        names = self.state_names()
        bad = np.flatnonzero(~np.isfinite(self.y))
        k = int(bad[0]) if bad.size else 0
        name = names[k]
        drive = name.split(".")[0] if not name.startswith("pump.") else None
        raise SimulationDiverged(t, name, self.y[k], drive=drive, reason="non-finite state")

    def reset_ledger(self):
        self.ledger_d[:] = 0.0
        self.ledger_g[:] = 0.0
        self.clamps[:] = 0
        self.step_stats[:] = 0

    # ------------------------------------------------------------------ diagnostics
    def ledger(self):
        """Energy books (J) since the last reset: pump energy, useful work and every loss, and the residual."""
        Ld, Lg = self.ledger_d, self.ledger_g
        out = {
            "pump_energy": Lg[M.OG_PPUMP],
            "useful_work": Ld[:, M.O_PUSE].sum(),
            "useful_work_positive": Ld[:, M.O_PUSEPOS].sum(),
            "throttling_PA": Ld[:, M.O_PPA].sum(),
            "throttling_AT": Ld[:, M.O_PAT].sum(),
            "throttling_PB": Ld[:, M.O_PPB].sum(),
            "throttling_BT": Ld[:, M.O_PBT].sum(),
            "pilot_loss": Ld[:, M.O_PPILOT].sum(),
            "leakage_loss": Ld[:, M.O_PLEAK].sum(),
            "relief_loss": Lg[M.OG_PRELIEF],
            "regulator_loss": Lg[M.OG_PREG],
            "external_flow_load": Lg[M.OG_PLOAD],
            "compression_storage": Ld[:, M.O_PCOMP].sum() + Lg[M.OG_PCOMPSUP] + Lg[M.OG_PCOMPREG],
            "cylinder_friction_work": Ld[:, M.O_PFRIC].sum(),
            "makeup_loss": Ld[:, M.O_PMU].sum(),
            "port_relief_loss": Ld[:, M.O_PPR].sum(),
        }
        sinks = (out["useful_work"] + out["throttling_PA"] + out["throttling_AT"] + out["throttling_PB"]
                 + out["throttling_BT"] + out["pilot_loss"] + out["leakage_loss"] + out["relief_loss"]
                 + out["regulator_loss"] + out["compression_storage"] + out["external_flow_load"]
                 + out["makeup_loss"] + out["port_relief_loss"])
        out["residual"] = out["pump_energy"] - sinks
        out["relative_residual"] = out["residual"] / max(abs(out["pump_energy"]), 1e-30)
        return out

    def per_drive_ledger(self):
        Ld = self.ledger_d
        return {name: {"useful_work": Ld[i, M.O_PUSE], "useful_work_positive": Ld[i, M.O_PUSEPOS],
                       "throttling": Ld[i, M.O_PPA] + Ld[i, M.O_PAT] + Ld[i, M.O_PPB] + Ld[i, M.O_PBT],
                       "throttling_edges": {"PA": Ld[i, M.O_PPA], "AT": Ld[i, M.O_PAT], "PB": Ld[i, M.O_PPB],
                                            "BT": Ld[i, M.O_PBT]},
                       "pilot_loss": Ld[i, M.O_PPILOT], "leakage_loss": Ld[i, M.O_PLEAK]}
                for i, name in enumerate(self.drive_names)}

    def stored_energy(self, y=None):
        """Compressive energy sum V p^2 / (2 beta) over all nodes (J), for reporting."""
        y = self.y if y is None else y
        beta = self.params.fluid.bulk_modulus
        e = self.params.supply.volume * y[M.PS] ** 2 / (2 * self.params.supply.bulk_modulus)
        pu = self.params.pump
        e += (pu.control_chamber_volume + pu.control_piston_area * y[M.Y]) * y[M.PUY] ** 2 / (2 * beta)
        v = self.params.valve
        for i, c in enumerate(self.cylinders):
            b = M.NPUMP + M.NDRV * i
            z = min(max(y[b + M.Z], 0.0), c.stroke)
            va = c.dead_volume_a + c.area_a * z
            vb = c.dead_volume_b + c.area_b * (c.stroke - z)
            e += (va * y[b + M.PA] ** 2 + vb * y[b + M.PB] ** 2) / (2 * beta)
            if self.fidelity == "full" and self.valve.has_pilot:
                v1 = v.control_chamber_volume + v.spool_area * y[b + M.XS]
                v2 = v.control_chamber_volume - v.spool_area * y[b + M.XS]
                e += (v1 * y[b + M.PY1] ** 2 + v2 * y[b + M.PY2] ** 2) / (2 * beta)
        return e

    def jacobian(self, t=None, y=None, rel=1e-7):
        """Finite-difference Jacobian d(dy/dt)/dy (nstate, nstate) at (t, y), central differences."""
        y0 = (self.y if y is None else np.asarray(y, dtype=float)).copy()
        t = self.t if t is None else t
        scale = self.default_atol() / 1e-7
        J = np.zeros((self.nstate, self.nstate))
        for k in range(self.nstate):
            dk = rel * max(abs(y0[k]), scale[k])
            yp = y0.copy()
            yp[k] += dk
            ym = y0.copy()
            ym[k] -= dk
            J[:, k] = (self.evaluate(t, yp)[0] - self.evaluate(t, ym)[0]) / (2 * dk)
        return J
