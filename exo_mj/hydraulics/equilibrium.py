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
from exo_mj.units import BAR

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
    # the drive states solved for: those the valve type and fidelity level integrate (rates of frozen states are 0)
    frozen = set(hs.frozen_drive_states())
    used = np.array([k not in frozen for k in _DRIVE_UNKNOWNS])
    unknowns = np.array(_DRIVE_UNKNOWNS)[used]
    scale = np.array((v.rated_current, 1e-4, 1e-2, ps_scale, ps_scale, 1e-7, 1e-4, ps_scale, ps_scale))[used]
    pos = {k: j for j, k in enumerate(unknowns)}  # state -> its place among the unknowns
    i_d = np.zeros(n)
    t = hs.t
    for rnd in range(max_rounds):
        ps_before = y[M.PS]
        for i in range(n):
            b = hs.drive_index(i, 0)
            idx = b + unknowns
            c = hs.cylinders[i]

            def resid(u, i=i, idx=idx, c=c):
                y[idx] = u[:-1] * scale
                hs.U[i, M.U_IBIAS] = u[-1] * v.rated_current
                dydt, O, _ = hs.evaluate(t, y)
                r = dydt[idx] * _rate_scale(scale)
                return np.append(r, O[i, M.O_FROD] / max(c.max_force(ps_scale), 1.0))

            def solve(load, x0):
                hs.U[i, M.U_L0] = load
                sol = optimize.root(resid, x0, method="hybr", tol=tol)
                if not np.all(np.abs(resid(sol.x)) < 1e-6):
                    # Powell's hybrid method can stall on the steep pressure gain near a closed edge
                    sol = optimize.root(resid, sol.x if np.isfinite(sol.x).all() else x0, method="lm", tol=tol)
                return sol, bool(np.all(np.abs(resid(sol.x)) < 1e-6))

            def guess(load):
                # the blocked underlapped bridge that carries the load, pilots at half supply, no current
                xs0, pa0, pb0 = _bridge_guess(v.underlap, ps_scale, c, load)
                g = np.zeros(len(idx) + 1)
                for k in (M.PY1, M.PY2):
                    if k in pos:
                        g[pos[k]] = 0.5 * y[M.PS] / ps_scale
                g[pos[M.XS]], g[pos[M.PA]], g[pos[M.PB]] = xs0 / scale[pos[M.XS]], pa0 / ps_scale, pb0 / ps_scale
                return g

            x0 = guess(loads[i]) if rnd == 0 else np.append(y[idx] / scale, i_d[i] / v.rated_current)
            sol, ok = solve(loads[i], x0)
            if not ok:  # continuation in the load from the unloaded drive
                x = guess(0.0)
                for frac in np.linspace(0.0, 1.0, 9):
                    sol, ok = solve(frac * loads[i], x)
                    if not ok:
                        break
                    x = sol.x
            if not ok:
                raise EquilibriumError(f"drive {hs.drive_names[i]}: no static equilibrium found "
                                       f"(load {loads[i]:.0f} N at z = {z[i]:.4f} m): {sol.message}")
            i_d[i] = sol.x[-1] * v.rated_current
        _solve_pump(hs, t)
        if abs(y[M.PS] - ps_before) < 1e-6 * ps_scale:
            break
    hs.U[:, M.U_KPON] = saved_kp
    hs.U[:, M.U_IBIAS] = saved_ib
    return i_d


def _bridge_guess(u0, ps, cyl, load):
    """Spool offset and chamber pressures of the blocked underlapped bridge that carry ``load`` (N).

    With equal edges, no flow through a blocked port means (u0 + x)^2 (p_s - p_A) = (u0 - x)^2 p_A, and the mirror
    for B; the force p_A A_A - p_B A_B rises monotonically with x in (-u0, u0): bisection.
    """
    def pressures(x):
        ra = ((u0 + x) / (u0 - x)) ** 2
        return ps * ra / (1 + ra), ps / (1 + ra)  # p_A, p_B (p_B mirrors p_A)

    lo, hi = -0.999 * u0, 0.999 * u0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        pa, pb = pressures(mid)
        if pa * cyl.area_a - pb * cyl.area_b < load:
            lo = mid
        else:
            hi = mid
    x = 0.5 * (lo + hi)
    return (x,) + pressures(x)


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
        raise EquilibriumError(f"pump: no static equilibrium at setpoint {ps / BAR:.1f} bar "
                               f"(flow demand beyond the pump?): {sol.message}")


def hold_reference(hs, i_d):
    """Set the position reference so that the closed loop demands i_d (A) at the present rod positions."""
    z = hs.y[[hs.drive_index(i, M.Z) for i in range(hs.n)]]
    hs.set_reference(z + (i_d - hs.U[:, M.U_IBIAS]) / hs.D[:, M.D_KP])
    hs.U[:, M.U_KPON] = 1.0
