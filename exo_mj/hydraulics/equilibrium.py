"""Static equilibrium start: the chamber pressures, spool null and pump state that hold given rods under given loads.

Given rod positions z (m) at rest and external loads P_eo (N), find every other state with dy/dt = 0, and the
amplifier demand i_d that holds each drive there. Solved drive by drive (each drive depends on the others only
through the supply pressure), then the pump against the total flow demand, and repeated until the supply pressure
agrees. Unknowns are scaled to their natural size so that the 1e12 Pa/m pressure gain of a critically lapped spool
does not ruin the Newton steps.
"""

from __future__ import annotations

import numpy as np
from scipy import optimize

from exo_mj.hydraulics import model as M

_DRIVE_UNKNOWNS = (M.I_, M.PHI, M.OMG, M.PY1, M.PY2, M.XS, M.VS, M.PA, M.PB)


class EquilibriumError(RuntimeError):
    pass


def solve_equilibrium(hs, rod_positions, loads, tol=1e-10, max_rounds=6):
    """Set ``hs.y`` to the static equilibrium and return the amplifier demand per drive (A).

    Args:
        hs: HydraulicSystem (its A matrix and inputs are used as they are; rods are held at rest).
        rod_positions: (n,) rod positions z (m). loads: (n,) external load P_eo (N, + opposes extension).
    Afterwards the position loop holds the posture when its reference is z + (i_d / K_p); use
    :func:`hold_reference` to set that reference.
    """
    z = np.asarray(rod_positions, float)
    loads = np.asarray(loads, float)
    n = hs.n
    y = hs.y
    for i in range(n):
        b = hs.drive_index(i, 0)
        y[b + M.Z] = z[i]
        y[b + M.V] = 0.0
    # loads enter through U (constant part); keep any sinusoid the caller set
    hs.U[:, M.U_L0] = loads
    saved_kp = hs.U[:, M.U_KPON].copy()
    saved_ib = hs.U[:, M.U_IBIAS].copy()
    hs.U[:, M.U_KPON] = 0.0  # solve with the demand as an unknown; restored below
    ps_scale = hs.S[M.S_PSET]
    v = hs.params.valve
    scale = np.array((v.rated_current, 1e-4, 1e-2, ps_scale, ps_scale, 1e-7, 1e-4, ps_scale, ps_scale))
    i_d = np.zeros(n)
    t = hs.t
    for _ in range(max_rounds):
        ps_before = y[M.PS]
        for i in range(n):
            b = hs.drive_index(i, 0)
            idx = b + np.array(_DRIVE_UNKNOWNS)
            c = hs.cylinders[i]
            # initial guess: force balance with p_a + p_b split around half supply
            if not np.isfinite(y[idx]).all() or abs(y[b + M.XS]) > v.rated_stroke:
                y[idx] = 0.0
            x0 = np.append(y[idx] / scale, i_d[i] / v.rated_current)

            def resid(u, i=i, idx=idx, b=b):
                y[idx] = u[:-1] * scale
                hs.U[i, M.U_IBIAS] = u[-1] * v.rated_current
                dydt, O, _ = hs.evaluate(t, y)
                r = dydt[idx] * _rate_scale(scale)
                return np.append(r, O[i, M.O_FROD] / max(c.max_force(ps_scale), 1.0))

            if np.allclose(x0[:-1], 0.0):
                pa0 = (loads[i] + 0.5 * ps_scale * c.area_b) / (c.area_a + c.area_b)
                pa0 = min(max(pa0, 0.05 * ps_scale), 0.95 * ps_scale)
                x0[3] = x0[4] = 0.5
                x0[7] = pa0 / ps_scale
                x0[8] = (pa0 * c.area_a - loads[i]) / c.area_b / ps_scale
            sol = optimize.root(resid, x0, method="hybr", tol=tol)
            resid(sol.x)
            if not np.all(np.abs(resid(sol.x)) < 1e-6):
                raise EquilibriumError(f"drive {hs.drive_names[i]}: no static equilibrium found "
                                       f"(load {loads[i]:.0f} N at z = {z[i]:.4f} m): {sol.message}")
            i_d[i] = sol.x[-1] * v.rated_current
        _solve_pump(hs, t)
        if abs(y[M.PS] - ps_before) < 1e-6 * ps_scale:
            break
    hs.U[:, M.U_KPON] = saved_kp
    hs.U[:, M.U_IBIAS] = saved_ib
    return i_d


def _rate_scale(scale):
    # Compare derivatives as relative change per millisecond.
    return 1e-3 / scale


def _solve_pump(hs, t):
    y = hs.y
    ps = hs.S[M.S_PSET]
    pu = hs.params.pump
    idx = np.arange(M.NPUMP)
    scale = np.array((ps, 1e-4, 1e-3, pu.control_stroke, 1e-2, ps))

    def resid(u):
        y[idx] = u * scale
        dydt, _, _ = hs.evaluate(t, y)
        return dydt[idx] * 1e-3 / scale

    x0 = y[idx] / scale
    if not (0.0 < y[M.Y] <= pu.control_stroke):
        x0[3] = 0.5
    x0[0] = max(x0[0], 0.9)
    sol = optimize.root(resid, x0, method="hybr", tol=1e-12)
    r = resid(sol.x)
    if not np.all(np.abs(r) < 1e-6):
        raise EquilibriumError(f"pump: no static equilibrium at setpoint {ps / 1e5:.1f} bar "
                               f"(flow demand beyond the pump?): {sol.message}")


def hold_reference(hs, i_d):
    """Set the position reference so that the closed loop demands i_d (A) at the present rod positions."""
    z = hs.y[[hs.drive_index(i, M.Z) for i in range(hs.n)]]
    hs.set_reference(z + (i_d - hs.U[:, M.U_IBIAS]) / hs.D[:, M.D_KP])
    hs.U[:, M.U_KPON] = 1.0
