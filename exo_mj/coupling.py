"""The one place where the MuJoCo body and the hydraulics meet.

Each body step of length dt:

1. read the cylinder lengths and velocities from the tendons (after ``mj_forward``);
2. ``mobility`` coupling (default): measure the constrained tendon-space mobility A = dL''/dF (10 x 10, 1/kg) of the
   body by finite differences of MuJoCo's forward dynamics (contacts, limits and the wearer's balance spring
   included), and the tendon accelerations a_0 at the force applied now; inside the hydraulic sub-steps the rods are
   then local states with L'' = a_0 + A (F - F_0), so the stiff oil springs are integrated by the hydraulic RK4,
   not by the body step (numerics-and-speed.md §3.6). ``explicit`` coupling holds the rod velocity over the step
   instead; it is stable only for omega_h dt << 1.
3. advance all hydraulic states through their sub-steps in one compiled call;
4. apply the impulse-averaged cylinder forces through the tendon actuators and take one ``mj_step``.

The wearer's own balancing is a soft spring-damper on the pelvis dofs toward the reference pelvis path; its force is
recorded as "balance assistance".
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from exo_mj import body
from exo_mj import constants as C
from exo_mj.errors import SimulationDiverged
from exo_mj.hydraulics import model as M
from exo_mj.hydraulics.equilibrium import solve_equilibrium
from exo_mj.hydraulics.network import HydraulicSystem

FD_FORCE = 50.0  # N, finite-difference probe of the mobility (well inside the linear range of the contacts)


class CoupledSimulation:
    """MuJoCo body + hydraulic network.

    Args:
        model: MjModel of the scene (its timestep is replaced by ``dt``).
        params: HydraulicParams. reference: :class:`exo_mj.motion.Reference` on the body time grid.
        dt: body timestep (s). h: hydraulic sub-step (s). fidelity: "full" or "reduced".
        coupling: "mobility" or "explicit". balance_k, balance_c: (3,) pelvis spring / damper (x, z, pitch).
        mobility_interval: body steps between re-measurements of the mobility A (a0 is measured every step).
    """

    def __init__(self, model, params, reference, dt, h, fidelity="full", coupling="mobility",
                 balance_k=(2e4, 2e4, 2e3), balance_c=(2e3, 2e3, 2e2), pressure_setpoint=None,
                 mobility_interval=1):
        self.model = model
        model.opt.timestep = dt
        self.data = mujoco.MjData(model)
        self.dt = dt
        self.h = h
        self.coupling = coupling
        self.ref = reference
        self.ten = body.cylinder_ids(model)
        self.act = np.array([model.actuator(n).id for n in C.CYLINDERS])
        if not np.array_equal(self.act, np.arange(10)):
            raise ValueError("actuators must be in drive order (constants.CYLINDERS)")
        self.hs = HydraulicSystem(params, drive_types=[C.CYLINDER_TYPE[n] for n in C.CYLINDERS],
                                  drive_names=C.CYLINDERS, fidelity=fidelity)
        if pressure_setpoint is not None:
            self.hs.set_pressure_setpoint(pressure_setpoint)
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
        self.force = np.zeros(10)
        self.balance = np.zeros(3)
        self._jac = np.zeros((model.ntendon, model.nv))
        self._jac_prev = None
        self.A = np.zeros((10, 10))
        self._dqacc = np.zeros((model.nv, 10))
        self._idx_z = np.array([M.NPUMP + M.NDRV * i + M.Z for i in range(10)])
        self._idx_v = np.array([M.NPUMP + M.NDRV * i + M.V for i in range(10)])
        self.ctrl_lo = model.actuator_ctrlrange[self.act, 0].copy()
        self.ctrl_hi = model.actuator_ctrlrange[self.act, 1].copy()
        self.ctrl_clips = 0
        self.time = 0.0  # reference time (s); negative during settling
        self.mobility_interval = int(mobility_interval)  # body steps between refreshes of A
        self._steps = 0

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
        self._mobility()  # the rod mobility at the start posture (for the start-up stability check)
        hs.A[:, :] = self.A if self.coupling == "mobility" else 0.0

    def settle(self, settle_time):
        """Hold the start reference for ``settle_time`` (s), unrecorded, then reset the books."""
        hs = self.hs
        hs.reset_ledger()
        self.time = -settle_time
        while self.time < -1e-12:
            self.step(settle=True)
        hs.reset_ledger()
        hs.clamps[:] = 0
        self.time = 0.0

    # ------------------------------------------------------------------ one body step
    def _ref_index(self, t):
        """Index of the reference sample at time t (the reference is sampled on the body's time grid)."""
        return min(max(int(round(t / self.dt)), 0), len(self.ref.t) - 2)

    def _balance_force(self, k):
        d = self.data
        q_ref = self.ref.qpos[k, self.root_qadr]
        qd_ref = (self.ref.qpos[k + 1, self.root_qadr] - q_ref) / self.dt
        return self.kb * (q_ref - d.qpos[self.root_qadr]) + self.cb * (qd_ref - d.qvel[self.root_dofs])

    def _mobility(self, refresh=True):
        """Tendon accelerations a0 (10,) at the applied force and, for the mobility coupling (when ``refresh``), the
        constrained tendon-space mobility A = dL''/dF (10 x 10, 1/kg) by finite differences of the forward
        dynamics."""
        m, d = self.model, self.data
        mujoco.mju_sparse2dense(self._jac, d.ten_J, m.ten_J_rownnz, m.ten_J_rowadr, m.ten_J_colind)
        J = self._jac[self.ten]
        if self._jac_prev is None:
            self._jac_prev = J.copy()
        jdot_qdot = (J - self._jac_prev) @ d.qvel / self.dt
        self._jac_prev[:] = J
        qacc0 = d.qacc.copy()
        a0 = J @ qacc0 + jdot_qdot
        if self.coupling == "mobility" and refresh:
            dq = self._dqacc
            for j in range(10):
                a = self.act[j]
                base = d.ctrl[a]
                d.ctrl[a] = base + FD_FORCE
                mujoco.mj_forwardSkip(m, d, mujoco.mjtStage.mjSTAGE_VEL, 1)
                dq[:, j] = d.qacc
                d.ctrl[a] = base
            dq -= qacc0[:, None]
            np.matmul(J, dq, out=self.A)
            self.A /= FD_FORCE
        return a0

    def step(self, settle=False):
        """Advance body and hydraulics by one body step (during settling the reference is held at t = 0)."""
        m, d, hs = self.model, self.data, self.hs
        t = self.time
        k = 0 if settle else self._ref_index(t)
        self.balance[:] = self._balance_force(k)
        d.qfrc_applied[self.root_dofs] = self.balance
        mujoco.mj_checkPos(m, d)
        mujoco.mj_checkVel(m, d)
        mujoco.mj_forward(m, d)
        vel = d.ten_velocity[self.ten]
        a0 = self._mobility(refresh=self._steps % self.mobility_interval == 0)
        self._steps += 1
        idx_z, idx_v = self._idx_z, self._idx_v
        hs.y[idx_z] = d.ten_length[self.ten] - self.l_min
        hs.y[idx_v] = vel
        if self.coupling == "mobility":
            hs.A[:, :] = self.A
            hs.U[:, M.U_ABIAS] = a0 - self.A @ self.force
        # reference: cylinder lengths -> rod positions, linear over the step
        l_ref = self.ref.lengths[k]
        hs.U[:, M.U_C0] = l_ref - self.l_min
        hs.U[:, M.U_C1] = 0.0 if settle else (self.ref.lengths[k + 1] - l_ref) / self.dt
        hs.S[M.S_T0] = hs.t
        avg = hs.step_rk4(self.dt, self.h)
        f = avg[:, M.O_FNET]
        over = (f < self.ctrl_lo) | (f > self.ctrl_hi)
        if over.any():
            self.ctrl_clips += int(over.sum())
        self.force[:] = f
        d.ctrl[self.act] = f
        # the positions and velocities are those of mj_forward above: recompute only actuation and
        # acceleration with the new force, then integrate (what mj_step would do, without a second full pass)
        mujoco.mj_forwardSkip(m, d, mujoco.mjtStage.mjSTAGE_VEL, 0)
        mujoco.mj_checkAcc(m, d)
        mujoco.mj_implicit(m, d)
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            bad = np.flatnonzero(~np.isfinite(d.qpos))
            k = int(bad[0]) if bad.size else 0
            raise SimulationDiverged(t, f"body.qpos[{k}]", float(d.qpos[k]), reason="non-finite body state")
        self.time = t + self.dt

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
