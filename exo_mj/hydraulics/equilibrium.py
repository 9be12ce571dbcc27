"""Static equilibrium start: the chamber pressures, spool null and pump state that hold given rods under given loads.

Given rod positions z (m) at rest and external loads P_eo (N), find every other state with dy/dt = 0, and the
amplifier demand i_d that holds each drive there. Each drive depends on the others only through the supply
pressure, so at a held supply pressure all drives are solved together by Newton's method (one network evaluation
gives every drive's residual, and one per unknown every drive's Jacobian column; ~10 ms for ten drives), with
Powell's hybrid method drive by drive (and a continuation in the load) for a drive where Newton's method stalls;
then the pump against the total flow demand, repeated until the supply pressure agrees. Unknowns are scaled to
their natural size so that the 1e12 Pa/m pressure gain of a critically lapped spool does not ruin the Newton steps.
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
    max_force = np.array([max(c.max_force(ps_scale), 1.0) for c in hs.cylinders])
    rate_scale = _rate_scale(scale)
    x = np.empty((n, len(unknowns) + 1))
    drive_unknowns = np.array([hs.drive_index(i, 0) for i in range(n)])[:, None] + unknowns  # (n, m) state indices
    for rnd in range(max_rounds):
        ps_before = y[M.PS]
        if rnd == 0:
            for i in range(n):
                x[i] = _guess(hs, i, loads[i], v, ps_scale, pos, scale)
        ok = _newton_drives(hs, t, drive_unknowns, scale, rate_scale, max_force, x, v.rated_current)
        for i in np.flatnonzero(~ok):  # Powell's hybrid method, with a continuation in the load if need be
            x[i] = _solve_drive_hybr(hs, t, i, unknowns, scale, rate_scale, max_force[i], loads[i], x[i], tol,
                                     lambda load, i=i: _guess(hs, i, load, v, ps_scale, pos, scale))
        _set_drives(hs, drive_unknowns, scale, x, v.rated_current)
        i_d[:] = x[:, -1] * v.rated_current
        _solve_pump(hs, t)
        if abs(y[M.PS] - ps_before) < 1e-6 * ps_scale:
            break
    hs.U[:, M.U_KPON] = saved_kp
    hs.U[:, M.U_IBIAS] = saved_ib
    return i_d


def _guess(hs, i, load, v, ps_scale, pos, scale):
    """Scaled start of drive i: the blocked underlapped bridge that carries ``load`` (N), pilots at half supply,
    no current."""
    xs0, pa0, pb0 = _bridge_guess(v.underlap, ps_scale, hs.cylinders[i], load)
    g = np.zeros(len(scale) + 1)
    for k in (M.PY1, M.PY2):
        if k in pos:
            g[pos[k]] = 0.5 * hs.y[M.PS] / ps_scale
    g[pos[M.XS]], g[pos[M.PA]], g[pos[M.PB]] = xs0 / scale[pos[M.XS]], pa0 / ps_scale, pb0 / ps_scale
    return g


def _set_drives(hs, unknowns, scale, x, rated_current):
    """Write the scaled unknowns x (n, m + 1) of every drive into hs.y and the demand into U_IBIAS; ``unknowns``
    holds the state indices (n, m) of every drive's unknowns."""
    hs.y[unknowns] = x[:, :-1] * scale
    hs.U[:, M.U_IBIAS] = x[:, -1] * rated_current


def _residuals(hs, t, unknowns, scale, rate_scale, max_force, x, rated_current):
    """Scaled residuals (n, m + 1) of every drive at the scaled unknowns x: the drive's rates as relative change
    per millisecond, and its rod force over the cylinder's largest force (the rods are held)."""
    _set_drives(hs, unknowns, scale, x, rated_current)
    dydt, O, _ = hs.evaluate(t, hs.y)
    r = np.empty_like(x)
    r[:, :-1] = dydt[unknowns] * rate_scale
    r[:, -1] = O[:, M.O_FROD] / max_force
    return r


def _newton_drives(hs, t, unknowns, scale, rate_scale, max_force, x, rated_current, max_iter=40):
    """Newton's method on every drive at once, in place on x (n, m + 1); returns which drives converged.

    Every drive depends on the others only through the supply pressure, which is held here, so one evaluation of
    the network gives every drive's residual, and perturbing unknown k of all drives together gives column k of
    every drive's (m + 1)-square Jacobian (forward differences). A step that does not lower a drive's residual is
    halved (up to 30 times). A drive is done when its largest scaled residual is below 1e-9 (the round-off floor
    of the rates is ~1e-10), or below 1e-6 (the acceptance of the hybrid method below) and a full step no longer
    lowers it. A drive that fails is left to :func:`_solve_drive_hybr`.
    """
    n, m = x.shape
    res = lambda z: _residuals(hs, t, unknowns, scale, rate_scale, max_force, z, rated_current)  # noqa: E731
    r = res(x)
    norm = np.abs(r).max(axis=1)
    done = norm < 1e-9
    failed = ~np.isfinite(norm)
    jac = np.empty((n, m, m))
    for _ in range(max_iter):
        active = ~(done | failed)
        if not active.any():
            break
        h = 1.5e-8 * np.maximum(np.abs(x), 1.0)
        for k in range(m):
            xk = x.copy()
            xk[:, k] += h[:, k]
            jac[:, :, k] = (res(xk) - r) / h[:, k, None]
        step = np.zeros_like(x)
        try:
            step[active] = np.linalg.solve(jac[active], r[active][:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:  # one singular drive: solve them one by one to find it
            for i in np.flatnonzero(active):
                try:
                    step[i] = np.linalg.solve(jac[i], r[i])
                except np.linalg.LinAlgError:
                    failed[i] = True
        active &= ~failed
        lam = np.where(active, 1.0, 0.0)
        better = np.zeros(n, bool)
        for _ in range(30):
            trial = x - lam[:, None] * step
            rt = res(trial)
            norm_t = np.abs(rt).max(axis=1)
            better = active & (norm_t < norm)
            # converged drives take a full step or none: below 1e-6 a step that does not help is round-off
            search = active & ~better & (norm >= 1e-6)
            if not search.any():
                break
            lam[search] *= 0.5
        x[better] = trial[better]
        r[better] = rt[better]
        norm[better] = norm_t[better]
        done |= active & ((norm < 1e-9) | (~better & (norm < 1e-6)))
        failed |= active & ~better & (norm >= 1e-6)
    return done


def _solve_drive_hybr(hs, t, i, unknowns, scale, rate_scale, max_force, load, x0, tol, guess):
    """Drive i alone with Powell's hybrid method (Levenberg-Marquardt where it stalls on the steep pressure gain
    near a closed edge), from x0 and else by a continuation in the load from the unloaded drive. Returns the
    scaled unknowns (m + 1,)."""
    idx = hs.drive_index(i, 0) + unknowns
    rated = hs.params.valve.rated_current
    y = hs.y

    def resid(u):
        y[idx] = u[:-1] * scale
        hs.U[i, M.U_IBIAS] = u[-1] * rated
        dydt, O, _ = hs.evaluate(t, y)
        return np.append(dydt[idx] * rate_scale, O[i, M.O_FROD] / max_force)

    def solve(f, x):
        hs.U[i, M.U_L0] = f
        sol = optimize.root(resid, x, method="hybr", tol=tol)
        if not np.all(np.abs(resid(sol.x)) < 1e-6):
            sol = optimize.root(resid, sol.x if np.isfinite(sol.x).all() else x, method="lm", tol=tol)
        return sol, bool(np.all(np.abs(resid(sol.x)) < 1e-6))

    sol, ok = solve(load, x0)
    if not ok:
        x = guess(0.0)
        for frac in np.linspace(0.0, 1.0, 9):
            sol, ok = solve(frac * load, x)
            if not ok:
                break
            x = sol.x
    if not ok:
        raise EquilibriumError(f"drive {hs.drive_names[i]}: no static equilibrium found "
                               f"(load {load:.0f} N at z = {hs.y[hs.drive_index(i, M.Z)]:.4f} m): {sol.message}")
    return sol.x


def _bridge_guess(u0, ps, cyl, load):
    """Spool offset and chamber pressures of the blocked underlapped bridge that carry ``load`` (N).

    With equal edges, no flow through a blocked port means (u0 + x)^2 (p_s - p_A) = (u0 - x)^2 p_A, and the mirror
    for B; the force p_A A_A - p_B A_B rises monotonically with x in (-u0, u0): bisection.
    """
    def pressures(x):
        ra = ((u0 + x) / (u0 - x)) ** 2
        return ps * ra / (1 + ra), ps / (1 + ra)  # p_A, p_B (p_B mirrors p_A)

    area_a, area_b = cyl.area_a, cyl.area_b
    lo, hi = -0.999 * u0, 0.999 * u0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        pa, pb = pressures(mid)
        if pa * area_a - pb * area_b < load:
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
