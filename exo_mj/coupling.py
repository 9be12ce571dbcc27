"""The one place where the MuJoCo body and the hydraulics meet.

Each body step of length dt:

1. read the cylinder lengths and velocities from the tendons (after MuJoCo's forward pass; both passes of a step
   skip MuJoCo's sensors, which the run does not read, so ``MjData.sensordata`` is not kept current);
2. ``mobility`` coupling (default): the constrained tendon-space mobility A = dL''/dF (10 x 10, 1/kg) of the
   body, A = J_ten H^-1 J_ten^T with H = M + J_efc^T D J_efc over the constraint rows in the quadratic state (the
   Hessian of MuJoCo's Newton solver: contacts and limits included), or by finite differences of MuJoCo's forward
   dynamics (``mobility_method="fd"``, and the fallback for elliptic cones or other solvers), and the tendon
   accelerations a_0 at the force applied now; inside the hydraulic sub-steps the rods are then local states with
   L'' = a_0 + A (F - F_0), so the stiff oil springs are integrated with the hydraulics, not by the body step
   (docs/sources.md#coupling-stability). ``explicit`` coupling holds the rod velocity over the step instead; it is stable
   only for omega_h dt << 1.
3. advance all hydraulic states through their sub-steps in one compiled call;
4. apply the impulse-averaged cylinder forces through the tendon actuators and integrate: the constraint solution's
   response to the new force, linear at the first pass's constraint states (``second_pass="linear"``: H^-1 dtau
   with the Hessian factor of the mobility refresh, exact while no row changes state; a refresh comes wherever the
   rows or their states differ from the factor's), or MuJoCo's solver again (``mj_forwardSkip`` at the velocity
   stage, ``"solve"``, and wherever the linear response would change a row's state), then ``mj_implicit``.

The per-step array work (balance spring, rod sync, force write, finiteness check) runs in the compiled kernels of
``exo_mj.coupling_kernels`` on the MjData arrays in place. :meth:`CoupledSimulation.step` is one body step from
Python; settling and the recorded run go by default through the compiled loop of :mod:`exo_mj.fast_loop` (the
same kernels and MuJoCo calls, no Python per body step, identical results; see ``stepping``).

The wearer's own balancing is a soft spring-damper on the pelvis dofs toward the reference pelvis path; its force is
recorded as "balance assistance".
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from exo_mj import body
from exo_mj import constants as C
from exo_mj import coupling_kernels as K
from exo_mj.errors import SimulationDiverged
from exo_mj.hydraulics import model as M
from exo_mj.hydraulics.equilibrium import solve_equilibrium
from exo_mj.hydraulics.network import HydraulicSystem

FD_FORCE = 50.0  # N, finite-difference probe of the mobility (well inside the linear range of the contacts)
MOBILITY_METHODS = ("auto", "hessian", "fd")
STEPPINGS = ("auto", "fast", "python")
SECOND_PASSES = ("linear", "solve")
ACTIVE_SET_ROWS = 4096  # constraint rows the linear second pass keeps track of (more: the solver runs)
_STAGE_NONE, _STAGE_VEL = mujoco.mjtStage.mjSTAGE_NONE, mujoco.mjtStage.mjSTAGE_VEL
# the MuJoCo calls of every body step, looked up once
_mj_checkPos, _mj_checkVel, _mj_checkAcc = mujoco.mj_checkPos, mujoco.mj_checkVel, mujoco.mj_checkAcc
_mj_forward, _mj_forwardSkip, _mj_implicit = mujoco.mj_forward, mujoco.mj_forwardSkip, mujoco.mj_implicit
_mj_fwdActuation = mujoco.mj_fwdActuation
# the kernels test efc_state against this value
assert int(mujoco.mjtConstraintState.mjCNSTRSTATE_QUADRATIC) == K.CNSTRSTATE_QUADRATIC


class CoupledSimulation:
    """MuJoCo body + hydraulic network.

    Args:
        model: MjModel of the scene (its timestep is replaced by ``dt``).
        params: HydraulicParams. reference: :class:`exo_mj.motion.Reference` on the body time grid.
        dt: body timestep (s). h: hydraulic sub-step (s). fidelity: "full" or "reduced".
        coupling: "mobility" or "explicit". balance_k, balance_c: (3,) pelvis spring / damper (x, z, pitch).
        mobility_interval: body steps between refreshes of the mobility A (a0 is measured every step; 4 is the
            scenario default; with the linear second pass a refresh also comes wherever the constraint rows or
            their states differ from those of the last one: docs/coupling.md, "The second pass").
        mobility_method: how A (10 x 10, 1/kg) is obtained: "hessian" (from the Newton solver's constraint Hessian,
            needs pyramidal cones, the Newton solver, no noslip and plain tendon motors), "fd" (finite differences
            of the forward dynamics, 50 N probes, 10 extra ``mj_forwardSkip``), or "auto" (default: "hessian" where
            the model allows it, else "fd").
        integrator: hydraulic fixed-step method, "rosw" (ROS34PW2, default) or "rk4" (see ``HydraulicSystem.step``).
        jacobian_refresh: largest age (s) of the hydraulics' block Jacobian (Rosenbrock-W), None: its default.
        step_tolerance: the hydraulics' step-size choice (Rosenbrock-W; ``HydraulicSystem.step_tolerance``): 0 (here
            the default) always sub-steps of h; the scenario's default is 3e-4.
        valve_type: the drives' servo valve, a key of :data:`exo_mj.hydraulics.valves.VALVE_TYPES`.
        stepping: "auto" (default: the compiled loop of :mod:`exo_mj.fast_loop` where it supports the run, else
            the Python step, reason in ``stepping_reason``), "fast" (the compiled loop, ValueError where it cannot)
            or "python" (:meth:`step` per body step). Both give the same result, bit for bit where the kernels come
            from the cache (see :mod:`exo_mj.fast_loop`).
        second_pass: how the body answers the new cylinder forces within the step: "linear" (default) the first
            constraint solve's response, linear in the force through the Hessian factor of the last mobility
            refresh (K.linear_response), where the Hessian mobility applies and no constraint row changes state;
            else, and always with "solve", MuJoCo's constraint solver runs again. ``second_pass_stats``: the
            linear passes and the extra mobility refreshes so far.

    Attribute ``pressure_law``: None (the setting stays where it is) or a law of
    :data:`exo_mj.hydraulics.pressure_control.PRESSURE_LAWS`, updated once per body step (the control rate), after
    the rod sync and before the hydraulic sub-steps.

    Attribute ``reference_feedback``: None or an object with ``kernel`` (a numba-compiled function) and ``args`` (a
    tuple of arrays it owns), called once per body step after ``mj_forward`` and before the rod sync as
    ``kernel(k, settle, dt, qpos, qvel, subtree_com, xpos, ref_lengths, *args)``: it may rewrite rows k and k + 1 of
    ``ref_lengths`` ((nt, 10) m, the sim's own copy of the reference cylinder lengths) from the measured state (a
    balance controller running at the control rate); MjData's arrays are read only.
    """

    def __init__(self, model, params, reference, dt, h, fidelity="full", coupling="mobility",
                 balance_k=(2e4, 2e4, 2e3), balance_c=(2e3, 2e3, 2e2), pressure_setpoint=None,
                 mobility_interval=4, mobility_method="auto", integrator="rosw", jacobian_refresh=None,
                 valve_type="nozzle_flapper", stepping="auto", step_tolerance=0.0, second_pass="linear"):
        self.model = model
        model.opt.timestep = dt
        self.data = mujoco.MjData(model)
        d = self.data
        self.dt = dt
        self.h = h
        self.coupling = coupling
        self.ref = reference
        self.ten = body.cylinder_ids(model)
        self.act = np.array([model.actuator(n).id for n in C.CYLINDERS])
        if not np.array_equal(self.act, np.arange(10)):
            raise ValueError("actuators must be in drive order (constants.CYLINDERS)")
        self.hs = HydraulicSystem(params, drive_types=[C.CYLINDER_TYPE[n] for n in C.CYLINDERS],
                                  drive_names=C.CYLINDERS, fidelity=fidelity, valve_type=valve_type)
        self.pressure_law = None
        if pressure_setpoint is not None:
            self.hs.set_pressure_setpoint(pressure_setpoint)
        self.integrator = integrator
        advance = {"rosw": self.hs.step_rosw, "rk4": self.hs.step_rk4}
        if integrator not in advance:
            raise ValueError(f"integrator must be one of {tuple(advance)}, got {integrator!r}")
        self._advance_hydraulics = advance[integrator]  # (dt, h) -> average outputs, bound once
        self._couple = coupling == "mobility"
        if jacobian_refresh is not None:
            self.hs.jacobian_refresh = jacobian_refresh
        self.hs.step_tolerance = float(step_tolerance)
        # MuJoCo's tendon limits are the end stops in the coupled mode
        self.hs.D[:, M.D_KSTOP] = 0.0
        self.hs.D[:, M.D_BSTOP] = 0.0
        self.l_min = np.array([c.retracted_length for c in self.hs.cylinders])
        self.root_dofs = np.array([model.jnt_dofadr[model.joint(n).id] for n in C.ROOT_JOINTS])
        self.root_qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in C.ROOT_JOINTS])
        self.joint_dofs = np.array([model.jnt_dofadr[model.joint(j).id] for j in C.JOINTS])
        self.joint_qadr = np.array([model.jnt_qposadr[model.joint(j).id] for j in C.JOINTS])
        self.kb = np.asarray(balance_k, float)
        self.cb = np.asarray(balance_c, float)
        self._kbc = np.array([self.kb, self.cb])
        self.force = np.zeros(10)
        self.balance = np.zeros(3)
        nv = model.nv
        self._jac = np.zeros((10, nv))  # cylinder-tendon Jacobian (m per unit dof)
        self._jac_prev = np.zeros((10, nv))
        self._have_jac_prev = False
        self.A = np.zeros((10, 10))
        self._qacc0 = np.zeros(nv)
        self._dqacc = np.zeros((nv, 10))
        self._H = np.zeros((nv, nv))
        self._Y = np.zeros((nv, 10))
        self._h_factor = False  # _H holds the Cholesky factor of the last mobility refresh's Hessian
        if second_pass not in SECOND_PASSES:
            raise ValueError(f"second_pass must be one of {SECOND_PASSES}, got {second_pass!r}")
        self.second_pass = second_pass
        self._qfrc_prev, self._qn, self._dq_lin = np.zeros(nv), np.zeros(nv), np.zeros(nv)
        self._G = np.zeros((10, nv))  # accelerations per unit cylinder force at the last refresh (m/s^2 / N)
        self._gear = model.actuator_gear[self.act, 0].copy()
        self._force_prev = np.zeros(10)
        self._active_set = np.zeros(1 + 3 * ACTIVE_SET_ROWS, dtype=np.int64)  # rows and states of the factor
        self.second_pass_stats = np.zeros(2, dtype=np.int64)  # linear second passes, extra mobility refreshes
        self._efc_dense = np.zeros(0)  # grown on demand, for a sparse efc_J only
        self._no_map = np.zeros(0, dtype=np.int32)  # efc rows in their own order (no islands)
        self._idx_z = np.array([M.NPUMP + M.NDRV * i + M.Z for i in range(10)])
        self._idx_v = np.array([M.NPUMP + M.NDRV * i + M.V for i in range(10)])
        self.ctrl_lo = model.actuator_ctrlrange[self.act, 0].copy()
        self.ctrl_hi = model.actuator_ctrlrange[self.act, 1].copy()
        self._ctrl_range = np.array([self.ctrl_lo, self.ctrl_hi])
        self.ctrl_clips = 0
        self.time = 0.0  # reference time (s); negative during settling
        self.mobility_interval = int(mobility_interval)  # body steps between refreshes of A
        self._steps = 0
        # fixed-size MjData/MjModel arrays, looked up once (the views stay valid for the MjData's life)
        self._qpos, self._qvel, self._qacc = d.qpos, d.qvel, d.qacc
        self._qfrc_applied, self._ctrl = d.qfrc_applied, d.ctrl
        self._ten_J, self._ten_length, self._ten_velocity, self._M = d.ten_J, d.ten_length, d.ten_velocity, d.M
        self._lay = K.make_layout(self.ten, self._idx_z, self._idx_v,
                                  (model.ten_J_rownnz, model.ten_J_rowadr, model.ten_J_colind),
                                  (model.M_rownnz, model.M_rowadr, model.M_colind), self.root_qadr, self.root_dofs,
                                  (M.U_ABIAS, M.U_C0, M.U_C1, M.S_T0, M.O_FNET, M.U_C2),
                                  np.rint(self.hs.D[:, M.D_TAFF] / dt).astype(np.int64))
        self._efc_sparse = bool(mujoco.mj_isSparse(model))
        self._ref_qpos = np.ascontiguousarray(reference.qpos, dtype=float)
        # the sim's own copy: a reference feedback (below) rewrites rows k, k + 1 during the run
        self._ref_lengths = np.array(reference.lengths, dtype=float, order="C")
        self.reference_feedback = None
        self._ref_last = len(reference.t) - 2
        self._mob_scale = model.actuator_gear[self.act, 0] * model.actuator_gainprm[self.act, 0]
        if mobility_method not in MOBILITY_METHODS:
            raise ValueError(f"mobility_method must be one of {MOBILITY_METHODS}, got {mobility_method!r}")
        why = self._hessian_unsupported()
        if mobility_method == "hessian" and why:
            raise ValueError(f"mobility_method='hessian' is not available for this model: {why}; use 'fd'")
        self.mobility_method = "fd" if mobility_method == "fd" or why else "hessian"
        if stepping not in STEPPINGS:
            raise ValueError(f"stepping must be one of {STEPPINGS}, got {stepping!r}")
        self.stepping = stepping
        self.stepping_reason = ""
        self._fast = None  # the FastStepper, built on first use (see _fast_stepper)

    # ------------------------------------------------------------------ the fast path
    def uses_fast_path(self):
        """Whether the body steps of :meth:`settle` and of the recorded run (exo_mj.modes.body_runs) go through
        the compiled loop (see ``stepping``); sets ``stepping_reason`` where the Python path runs instead."""
        if self.stepping == "python":
            self.stepping_reason = "stepping='python'"
            return False
        from exo_mj.fast_loop import unsupported

        why = unsupported(self)
        if why and self.stepping == "fast":
            raise ValueError(f"stepping='fast' is not available for this run: {why}")
        self.stepping_reason = why
        return not why

    def _fast_stepper(self):
        """The FastStepper of the present pressure law and reference feedback (rebuilt when either changes)."""
        from exo_mj.fast_loop import FastStepper

        key = (id(self.pressure_law), id(self.reference_feedback))
        if self._fast is None or self._fast_key != key:
            self._fast = FastStepper(self)
            self._fast_key = key
        return self._fast

    def _hessian_unsupported(self):
        """Why the constraint-Hessian mobility does not apply to this model ('' if it does)."""
        m = self.model
        if m.opt.cone != mujoco.mjtCone.mjCONE_PYRAMIDAL:
            return "elliptic cones (the cone states have non-diagonal Hessian blocks)"
        if m.opt.solver != mujoco.mjtSolver.mjSOL_NEWTON:
            return "solver is not Newton"
        if m.opt.noslip_iterations > 0:
            return "noslip post-processing changes the accelerations"
        a = self.act
        if (np.any(m.actuator_trntype[a] != mujoco.mjtTrn.mjTRN_TENDON) or np.any(m.actuator_trnid[a, 0] != self.ten)
                or np.any(m.actuator_dyntype[a] != mujoco.mjtDyn.mjDYN_NONE)
                or np.any(m.actuator_gaintype[a] != mujoco.mjtGain.mjGAIN_FIXED)
                or np.any(m.actuator_forcelimited[a])):
            return "the cylinder actuators are not plain tendon motors (force = gain x ctrl on the cylinder tendon)"
        return ""

    # ------------------------------------------------------------------ setup
    def start(self, settle_time=0.0):
        """Place the body at the reference start, solve the hydraulic equilibrium, settle at rest."""
        self.prepare()
        self.settle(settle_time)

    def prepare(self):
        """Place the body at the reference start and solve the hydraulic static equilibrium that holds it."""
        d, m = self.data, self.model
        q0, l0 = self.ref.at(0.0)
        d.qpos[:] = q0
        d.qvel[:] = 0.0
        mujoco.mj_forward(m, d)
        tau = body.static_joint_torques(m, qpos=q0)
        arms = body.moment_arms(m, d)
        loads = np.array([tau[C.CYLINDER_JOINT[n]] for n in C.CYLINDERS]) / arms
        # hold no more than the supply can: half the supply on the loaded side (a start posture the feet-as-base
        # statics cannot split well, e.g. heel and toe contact in walk_start, settles during the settling phase)
        ps = self.hs.S[M.S_PSET]
        cap = np.array([0.5 * ps * c.area_a for c in self.hs.cylinders])
        ann = np.array([0.5 * ps * c.area_b for c in self.hs.cylinders])
        loads = np.clip(loads, -ann, cap)
        hs = self.hs
        hs.block_rods()
        z = d.ten_length[self.ten] - self.l_min
        i_d = solve_equilibrium(hs, z, loads)
        hs.U[:, M.U_L0] = 0.0  # the body is the load from now on
        # the amplifier's null bias holds the static load with zero position error (a servo null adjustment)
        hs.set_closed_loop(bias_current=i_d)
        hs.set_reference(z)
        self.force[:] = loads
        d.ctrl[self.act] = loads
        mujoco.mj_forward(m, d)
        # the rod mobility at the start posture (for the start-up stability check); J here is the first J_prev
        if self.coupling == "mobility":
            self._refresh_mobility()
        K.tendon_jacobian(self._ten_J, self._lay, self._jac_prev)
        self._have_jac_prev = True
        hs.A[:, :] = self.A if self.coupling == "mobility" else 0.0

    def settle(self, settle_time):
        """Hold the start reference for ``settle_time`` (s), unrecorded, then reset the books."""
        hs = self.hs
        hs.reset_ledger()
        self.time = -settle_time
        if self.uses_fast_path():
            self._fast_stepper().settle_steps()
        while self.time < -1e-12:
            self.step(settle=True)
        hs.reset_ledger()
        hs.clamps[:] = 0
        self.second_pass_stats[:] = 0
        self.time = 0.0

    # ------------------------------------------------------------------ mobility
    def _refresh_mobility(self):
        """Refresh self.A (10 x 10, 1/kg) at the present forward pass; returns the accelerations (nv,) at the
        applied force (MjData.qacc, or its saved copy where the finite-difference probes overwrite it)."""
        self._h_factor = False
        if self.mobility_method == "hessian" and self._mobility_hessian(self.A):
            # the factor serves the linear second pass while the constraint rows stay these
            self._h_factor = not self._efc_sparse and K.active_set(*self._rows()[1:5], self._active_set, True)
            if self._h_factor:
                K.force_response(self._H, self._Y, self._gear, self._G)
            return self._qacc
        return self._mobility_fd(self.A)

    def _rows(self):
        """(efc_J, efc_type, efc_id, row_state, row_efc, efc_aref) of the last solve: dense efc_J, and the states as
        the island solver left them (see _mobility_hessian)."""
        d = self.data
        if d.nisland:
            return d.efc_J, d.efc_type, d.efc_id, d.iefc_state, d.map_iefc2efc, d.efc_aref
        return d.efc_J, d.efc_type, d.efc_id, d.efc_state, self._no_map, d.efc_aref

    def _mobility_hessian(self, out):
        """A = J_ten H^-1 J_ten^T (10 x 10, 1/kg) into ``out`` from the constraint Hessian of the last forward pass
        (exo_mj.coupling_kernels.hessian_mobility). Returns False where H is not positive definite."""
        m, d = self.model, self.data
        nefc = d.nefc
        efc_J = d.efc_J
        if self._efc_sparse and nefc:
            nv = m.nv
            if self._efc_dense.size < nefc * nv:
                self._efc_dense = np.zeros(2 * nefc * nv)
            efc_J = self._efc_dense[:nefc * nv]
            mujoco.mju_sparse2dense(efc_J.reshape(nefc, nv), d.efc_J, d.efc_J_rownnz, d.efc_J_rowadr,
                                    d.efc_J_colind)
        # with islands (MuJoCo >= 3.2) the solver runs on the iefc_* arrays and d.efc_state is not brought up to
        # date (MuJoCo 4.0.1: rows with force -D jar != 0 left at SATISFIED), so take the states it really used
        if d.nisland:
            return K.hessian_mobility(self._ten_J, self._lay, self._jac, self._mob_scale, self._M, efc_J, d.iefc_D,
                                      d.iefc_state, d.map_iefc2efc, self._H, self._Y, out)
        return K.hessian_mobility(self._ten_J, self._lay, self._jac, self._mob_scale, self._M, efc_J, d.efc_D,
                                  d.efc_state, self._no_map, self._H, self._Y, out)

    def _mobility_fd(self, out, probe=FD_FORCE, central=False):
        """A = dL''/dF (10 x 10, 1/kg) into ``out`` by finite differences of the forward dynamics (``probe`` N on
        each actuator in turn, one-sided or central). Returns a copy (nv,) of the accelerations at the applied
        force; MjData.qacc and the efc arrays are left at the last probe."""
        m, d = self.model, self.data
        K.tendon_jacobian(self._ten_J, self._lay, self._jac)
        qacc0 = self._qacc0
        qacc0[:] = d.qacc
        dq = self._dqacc
        for j in range(10):
            a = self.act[j]
            base = d.ctrl[a]
            d.ctrl[a] = base + probe
            mujoco.mj_forwardSkip(m, d, _STAGE_VEL, 1)
            dq[:, j] = d.qacc
            if central:
                d.ctrl[a] = base - probe
                mujoco.mj_forwardSkip(m, d, _STAGE_VEL, 1)
                dq[:, j] -= d.qacc
            d.ctrl[a] = base
        if central:
            dq /= 2.0
        else:
            dq -= qacc0[:, None]
        np.matmul(self._jac, dq, out=out)
        out /= probe
        return qacc0

    def measure_mobility(self, method="hessian", probe=FD_FORCE, central=False):
        """The mobility (10 x 10, 1/kg) at the present forward pass by ``method`` ("hessian" or "fd"), without
        touching self.A; call right after ``mj_forward``. "fd" leaves MjData at its last probe."""
        out = np.zeros((10, 10))
        if method == "hessian":
            if self._hessian_unsupported() or not self._mobility_hessian(out):
                raise ValueError("the constraint-Hessian mobility is not available here")
        else:
            self._mobility_fd(out, probe=probe, central=central)
        return out

    # ------------------------------------------------------------------ one body step
    def _ref_index(self, t):
        """Index of the reference sample at time t (the reference is sampled on the body's time grid)."""
        return min(max(int(round(t / self.dt)), 0), self._ref_last)

    def step(self, settle=False):
        """Advance body and hydraulics by one body step (during settling the reference is held at t = 0)."""
        m, d, hs = self.model, self.data, self.hs
        t = self.time
        k = 0 if settle else self._ref_index(t)
        K.balance_force(self._ref_qpos, k, self.dt, self._lay, self._kbc, self._qpos, self._qvel, self._qfrc_applied,
                        self.balance)
        _mj_checkPos(m, d)
        _mj_checkVel(m, d)
        _mj_forwardSkip(m, d, _STAGE_NONE, 1)  # mj_forward without the sensors: the run reads the tendons itself
        couple = self._couple
        qacc0 = self._qacc
        refresh = couple and self._steps % self.mobility_interval == 0
        linear = couple and self.second_pass == "linear"
        if linear and not refresh and self._h_factor:
            if not K.active_set(*self._rows()[1:5], self._active_set, False):
                refresh = True  # the factor is that of other constraint rows or states
                self.second_pass_stats[1] += 1
        if refresh:
            qacc0 = self._refresh_mobility()
        self._steps += 1
        fb = self.reference_feedback
        if fb is not None and not settle:
            fb.kernel(k, settle, self.dt, self._qpos, self._qvel, d.subtree_com, d.xpos, self._ref_lengths, *fb.args)
        K.sync_rods(self.dt, k, settle, couple, hs.t, self._have_jac_prev, self._lay, self._ten_J, self._ten_length,
                    self._ten_velocity, self._qvel, qacc0, self.l_min, self._ref_lengths, self._jac, self._jac_prev,
                    self.A, self.force, hs.y, hs.U, hs.A, hs.S)
        self._have_jac_prev = True
        if self.pressure_law is not None:
            self.pressure_law.update(t, k, settle)
        avg = self._advance_hydraulics(self.dt, self.h)
        self.ctrl_clips += K.apply_force(avg, self._lay, self._ctrl_range, self.force, self._ctrl)
        # the positions and velocities are those of mj_forward above: the constraint solution's linear response to
        # the new force, or actuation, acceleration and a constraint solve with it; then integrate (what mj_step
        # would do, without a second full pass)
        if not (linear and self._h_factor and self._linear_second_pass()):
            _mj_forwardSkip(m, d, _STAGE_VEL, 1)
        _mj_checkAcc(m, d)
        _mj_implicit(m, d)
        bad = K.first_nonfinite(self._qpos, self._qvel)
        if bad >= 0:
            raise SimulationDiverged(t, f"body.qpos[{bad}]", float(d.qpos[bad]), reason="non-finite body state")
        self.time = t + self.dt

    def _linear_second_pass(self):
        """The second pass as the first solve's linear response to the new cylinder forces, at the constraint
        states of the first pass (K.linear_response; exact while no row changes state, up to the age of the
        factor). Returns False, MjData's constraint solution untouched, where a row would change state."""
        d = self.data
        self._qfrc_prev[:] = d.qfrc_actuator
        self._force_prev[:] = d.actuator_force[:10]
        _mj_fwdActuation(self.model, d)
        efc_J, _, _, row_state, row_efc, efc_aref = self._rows()
        if not K.linear_response(self._G, self._force_prev, d.actuator_force, self._qacc, efc_J, efc_aref, row_state,
                                 row_efc, d.ne, d.nf, self._qn, self._dq_lin):
            return False
        K.apply_linear_response(self._lay, self._M, self._qfrc_prev, d.qfrc_actuator, self._dq_lin, d.qfrc_smooth,
                                d.qfrc_constraint, self._qacc)
        self.second_pass_stats[0] += 1
        return True

    # ------------------------------------------------------------------ measurements
    def reference_lengths(self):
        return self.ref.lengths[self._ref_index(self.time)]

    def joint_torques(self):
        """Actuator torques at the 10 joints (N m) from the applied cylinder forces."""
        return self.data.qfrc_actuator[self.joint_dofs]

    def mujoco_warnings(self):
        out = {}
        for i, w in enumerate(self.data.warning):
            if w.number:
                out[mujoco.mjtWarning(i).name] = int(w.number)
        return out

    def total_weight(self):
        return float(sum(self.model.body_mass) * -self.model.opt.gravity[2])

    def natural_frequencies(self):
        """Hydraulic natural frequencies omega_h (rad/s) per cylinder at the present state, from k_h and A."""
        p = self.hs.params.fluid
        out = np.empty(10)
        for i, c in enumerate(self.hs.cylinders):
            z = min(max(self.hs.y[self.hs.drive_index(i, M.Z)], 0.0), c.stroke)
            va = c.dead_volume_a + c.area_a * z
            vb = c.dead_volume_b + c.area_b * (c.stroke - z)
            kh = p.bulk_modulus * (c.area_a**2 / va + c.area_b**2 / vb)
            out[i] = math.sqrt(kh * max(self.A[i, i], 1e-12))
        return out
