"""Explicit Runge-Kutta integrators of the hydraulic network, and the helpers every integrator shares.

* :func:`advance_rk4` - classical RK4 with a fixed sub-step, all sub-steps of one body step inside one compiled
  call, no Python and no allocation per sub-step.
* :func:`advance_merson` - Runge-Kutta-Merson with step-size control, the paper's method, used as the reference.

Both integrate the outputs of :func:`exo_mj.hydraulics.model.rhs` with their own quadrature weights (the energy
ledger and the impulse-averaged forces). Return codes: 0 ok, 1 non-finite state, 2 step-size underflow (Merson).
The production method is ROS34PW2 (:mod:`exo_mj.hydraulics.rosw`), which shares the helpers below.
"""

import math

import numpy as np
from numba import njit

from exo_mj.hydraulics.layout import DRIVE_PRESSURES, G_PCAV, NDRV, NO, NOG, NPUMP, PS, PUY
from exo_mj.hydraulics.model import FASTMATH, FLAG, ON, lane_block_size, pack_lanes, rhs_lanes


@njit(cache=True)
def clamp_pressures(y, n, pcav, clamps):
    """Project pressures below the cavitation floor back onto it and count each clamp.

    clamps: int64 (2 + 4 n,) counters: [supply, control chamber, then per drive p_y1, p_y2, p_a, p_b].
    """
    if y[PS] < pcav:
        y[PS] = pcav
        clamps[0] += 1
    if y[PUY] < pcav:
        y[PUY] = pcav
        clamps[1] += 1
    for i in range(n):
        b = NPUMP + NDRV * i
        for k in range(4):
            idx = b + DRIVE_PRESSURES[k]
            if y[idx] < pcav:
                y[idx] = pcav
                clamps[2 + 4 * i + k] += 1


@njit(cache=True, fastmath=FASTMATH)
def accumulate(w, O, OG, avg, avg_g):
    """Add w * outputs to the running integrals."""
    n = O.shape[0]
    for i in range(n):
        for c in range(NO):
            avg[i, c] += w * O[i, c]
    for c in range(NOG):
        avg_g[c] += w * OG[c]


@njit(cache=True)
def finish(span, avg, avg_g, ledger_d, ledger_g):
    """Integrals -> ledger (energy, J, every column) and time averages over the interval."""
    n = avg.shape[0]
    for i in range(n):
        for c in range(NO):
            ledger_d[i, c] += avg[i, c]
            avg[i, c] /= span
    for c in range(NOG):
        ledger_g[c] += avg_g[c]
        avg_g[c] /= span


@njit(cache=True)
def all_finite(y):
    """True if every entry of y is finite (one sum: a NaN or an infinity anywhere makes it non-finite)."""
    s = 0.0
    for k in range(y.shape[0]):
        s += y[k]
    return math.isfinite(s)


@njit(cache=True)
def advance_rk4(t, y, h, nsub, G, S, D, U, A, work, O, OG, avg, avg_g, ledger_d, ledger_g, clamps):
    """Advance y in place by nsub RK4 sub-steps of h (s).

    work: (6, nstate) scratch; O: (n, NO), OG: (NOG,) scratch for stage outputs.
    avg (n, NO) and avg_g (NOG,): set to the time averages of the outputs over the interval.
    ledger_d (n, NO), ledger_g (NOG,): time integrals of all outputs accumulated (J in the power columns).
    clamps: int64 counters (see clamp_pressures). Returns (t_end, code).
    """
    n = D.shape[0]
    ns = y.shape[0]
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    yt = work[4]
    avg[:, :] = 0.0
    avg_g[:] = 0.0
    total = h * nsub
    pcav = G[G_PCAV]
    X = np.empty(lane_block_size(n))  # D and U in the lane block of model.rhs_lanes, once per call
    pack_lanes(D, U, X)
    for s in range(nsub):
        rhs_lanes(t, y, G, S, D, U, A, k1, O, OG, FLAG[ON], X)
        accumulate(h / 6.0, O, OG, avg, avg_g)
        for k in range(ns):
            yt[k] = y[k] + 0.5 * h * k1[k]
        rhs_lanes(t + 0.5 * h, yt, G, S, D, U, A, k2, O, OG, FLAG[ON], X)
        accumulate(h / 3.0, O, OG, avg, avg_g)
        for k in range(ns):
            yt[k] = y[k] + 0.5 * h * k2[k]
        rhs_lanes(t + 0.5 * h, yt, G, S, D, U, A, k3, O, OG, FLAG[ON], X)
        accumulate(h / 3.0, O, OG, avg, avg_g)
        for k in range(ns):
            yt[k] = y[k] + h * k3[k]
        rhs_lanes(t + h, yt, G, S, D, U, A, k4, O, OG, FLAG[ON], X)
        accumulate(h / 6.0, O, OG, avg, avg_g)
        for k in range(ns):
            y[k] += h / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
        t += h
        clamp_pressures(y, n, pcav, clamps)
        if not all_finite(y):
            return t, 1
    finish(total, avg, avg_g, ledger_d, ledger_g)
    return t, 0


@njit(cache=True)
def advance_merson(t, y, t_end, h, hmax, rtol, atol, G, S, D, U, A, work, O, OG, O4, OG4, avg, avg_g,
                   ledger_d, ledger_g, clamps, stats):
    """Runge-Kutta-Merson with step-size control from t to t_end (s), y in place.

    h: first trial step (s); hmax: largest step; rtol (scalar), atol (nstate,) tolerances of the local error
    estimate E = h/30 (2 k1 - 9 k3 + 8 k4 - k5). stats: int64 (3,) [accepted, rejected, rhs calls] (accumulated).
    Returns (t_end, h_next, code). Ledger and averages as in :func:`advance_rk4`.
    """
    n = D.shape[0]
    ns = y.shape[0]
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    k5 = work[4]
    yt = work[5]
    avg[:, :] = 0.0
    avg_g[:] = 0.0
    span = t_end - t
    pcav = G[G_PCAV]
    O1 = np.empty_like(O)  # allocated once per call, not per step
    OG1 = np.empty_like(OG)
    X = np.empty(lane_block_size(n))  # D and U in the lane block of model.rhs_lanes, once per call
    pack_lanes(D, U, X)
    while t < t_end - 1e-15 * max(1.0, abs(t_end)):
        if h > hmax:
            h = hmax
        last = False
        if t + h >= t_end:
            h = t_end - t
            last = True
        rhs_lanes(t, y, G, S, D, U, A, k1, O1, OG1, FLAG[ON], X)
        for k in range(ns):
            yt[k] = y[k] + h / 3.0 * k1[k]
        rhs_lanes(t + h / 3.0, yt, G, S, D, U, A, k2, O, OG, FLAG[ON], X)
        for k in range(ns):
            yt[k] = y[k] + h / 6.0 * (k1[k] + k2[k])
        rhs_lanes(t + h / 3.0, yt, G, S, D, U, A, k3, O, OG, FLAG[ON], X)
        for k in range(ns):
            yt[k] = y[k] + h / 8.0 * (k1[k] + 3.0 * k3[k])
        rhs_lanes(t + 0.5 * h, yt, G, S, D, U, A, k4, O4, OG4, FLAG[ON], X)
        for k in range(ns):
            yt[k] = y[k] + h / 2.0 * (k1[k] - 3.0 * k3[k] + 4.0 * k4[k])
        rhs_lanes(t + h, yt, G, S, D, U, A, k5, O, OG, FLAG[ON], X)
        stats[2] += 5
        err = 0.0
        for k in range(ns):
            e = h / 30.0 * (2.0 * k1[k] - 9.0 * k3[k] + 8.0 * k4[k] - k5[k])
            sc = atol[k] + rtol * abs(y[k])
            r = abs(e) / sc
            if r > err:
                err = r
        if not math.isfinite(err):
            err = 1e10
        if err <= 1.0:
            accumulate(h / 6.0, O1, OG1, avg, avg_g)
            accumulate(4.0 * h / 6.0, O4, OG4, avg, avg_g)
            accumulate(h / 6.0, O, OG, avg, avg_g)
            for k in range(ns):
                y[k] += h / 6.0 * (k1[k] + 4.0 * k4[k] + k5[k])
            t = t_end if last else t + h
            clamp_pressures(y, n, pcav, clamps)
            if not all_finite(y):
                return t, h, 1
            stats[0] += 1
            fac = 0.9 * err ** (-0.2) if err > 1e-10 else 5.0
            h = h * min(5.0, max(0.2, fac))
        else:
            stats[1] += 1
            h = h * max(0.1, 0.9 * err ** (-0.2))
            if h < 1e-12:
                return t, h, 2
    finish(span, avg, avg_g, ledger_d, ledger_g)
    return t, h, 0
