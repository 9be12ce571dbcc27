"""Rosenbrock-W integrator of the hydraulic network: ROS34PW2 (Rang & Angermann 2005) with a block Jacobian, the
production method.

The network's stiff modes are local to each drive (the 10 kHz spool-on-pilot-oil mode, the 1.6 kHz coil, the pilot
chambers) or to the pump; the drives meet only through the supply pressure and, in the coupled mode, the rod
mobility A. W = I - gamma h J_b with J_b = the pump block, the 11 x 11 block of every drive (its rod row with the
diagonal mobility A_ii only) and the supply-pressure column of the drives. ROS34PW2 keeps order 3 for *any* W (a
W-method), so the dropped couplings and a Jacobian kept for several body steps cost no order, only the stability
of the weak couplings left explicit (checked at start-up, see :mod:`exo_mj.hydraulics.stability`). Outputs
(forces, ledger powers) are integrated with the trapezoidal rule on the sub-step end points, so the ledger
identities still close to round-off.

Pieces: the tableau (ROSW_*), :func:`block_jacobian` (finite differences, 13 RHS evaluations), :func:`invert_w`
(the explicit inverse blocks of W, stored in the W-solve lane block, see WX_*), :func:`_solve_w` (W^-1 x, the ten
drive blocks' products in one loop the compiler vectorises across the drives) and :func:`advance_rosw` (the
sub-steps of one body step in one compiled call). Return codes as in :mod:`exo_mj.hydraulics.rk`.
"""

import numpy as np
from numba import njit

from exo_mj.hydraulics.layout import I_, NDRV, NPUMP, O_FROD, OMG, PHI, PS, PUY, G_PCAV, V, VR, VS, VY, XR, Y
from exo_mj.hydraulics.model import FASTMATH, FLAG, OFF, ON, W, borrowed, lane_block_size, pack_lanes, rhs_lanes
from exo_mj.hydraulics.rk import accumulate, all_finite, clamp_pressures, finish

FD_REL = 1.0e-6  # finite-difference probe of the Jacobian, relative to each state's natural scale

# The W-solve lane block Wd (flat float64), as the right-hand side's lane block (exo_mj.hydraulics.components): per
# block of W drives, rows of W lanes, one lane per drive, at constant distances (so that the compiler vectorises
# the products across drives): the drive's right-hand side x_i + gamma h dp_s Jc_i (rows WX_IN + c), its solution
# (WX_OUT + r) and the inverse block (W_i^-1)[r, c] (row WX_INV + NDRV r + c). The unused lanes of a block hold zeros.
WX_IN, WX_OUT, WX_INV = 0, NDRV, 2 * NDRV
WX_ROWS = WX_INV + NDRV * NDRV


def winv_drive_size(n):
    """Length (float64 entries) of the W-solve lane block of n drives."""
    return (n + W - 1) // W * WX_ROWS * W


# Pump states probed together with a drive state that no pump row sees (the pump rows read the drives only
# through the supply flow, which depends on spool, pilot and chamber pressures): (drive state, pump state) pairs.
_JAC_PAIRS = np.array([(I_, XR), (PHI, VR), (OMG, Y), (VS, VY), (V, PUY)], dtype=np.int64)


@njit(cache=True)
def block_jacobian(t, y, G, S, D, U, A, scale, f0, yp, fp, O, OG, Jp, Jd, Jc):
    """Finite-difference block Jacobian of rhs() at (t, y): 13 evaluations for any number of drives.

    scale: (nstate,) natural magnitude of each state (the probe is FD_REL * max(|y|, scale)).
    f0, yp, fp: (nstate,) scratch. Jp: (6, 6) pump block. Jd: (n, 11, 11) drive blocks (rod-velocity row with the
    diagonal mobility only). Jc: (n, 11) d f_drive / d p_s, the drives' supply-pressure column.
    Probes: p_s alone (an exact column in every row); then each drive state of all drives at once (drives do not
    see each other's states except through the rod mobility, whose diagonal part is rebuilt from each drive's own
    rod force), five of them together with one pump state each (see _JAC_PAIRS).
    """
    n = D.shape[0]
    ns = y.shape[0]
    # views without reference counts for the 13 calls (model.borrowed; the caller holds the arrays)
    y, G, S, D, U, A, f0, yp, fp, O, OG = (borrowed(y), borrowed(G), borrowed(S), borrowed(D), borrowed(U),
                                           borrowed(A), borrowed(f0), borrowed(yp), borrowed(fp), borrowed(O),
                                           borrowed(OG))
    X = np.empty(lane_block_size(n))  # D and U in the lane block, once for the 13 evaluations
    pack_lanes(D, U, X)
    rhs_lanes(t, y, G, S, D, U, A, f0, O, OG, FLAG[OFF], X)
    frod0 = np.empty(n)  # 10 doubles once per Jacobian, not per sub-step
    for i in range(n):
        frod0[i] = O[i, O_FROD]
    for k in range(ns):
        yp[k] = y[k]
    dlt = FD_REL * max(abs(y[PS]), scale[PS])
    yp[PS] = y[PS] + dlt
    rhs_lanes(t, yp, G, S, D, U, A, fp, O, OG, FLAG[OFF], X)
    yp[PS] = y[PS]
    for r in range(NPUMP):
        Jp[r, PS] = (fp[r] - f0[r]) / dlt
    for i in range(n):
        b = NPUMP + NDRV * i
        for r in range(NDRV):
            Jc[i, r] = (fp[b + r] - f0[b + r]) / dlt
    dl = np.empty(n)
    for c in range(NDRV):
        pc = -1
        for k in range(_JAC_PAIRS.shape[0]):
            if _JAC_PAIRS[k, 0] == c:
                pc = _JAC_PAIRS[k, 1]
        if pc >= 0:
            dlt = FD_REL * max(abs(y[pc]), scale[pc])
            yp[pc] = y[pc] + dlt
        for i in range(n):
            b = NPUMP + NDRV * i
            dl[i] = FD_REL * max(abs(y[b + c]), scale[b + c])
            yp[b + c] = y[b + c] + dl[i]
        rhs_lanes(t, yp, G, S, D, U, A, fp, O, OG, FLAG[OFF], X)
        if pc >= 0:
            yp[pc] = y[pc]
            for r in range(NPUMP):
                Jp[r, pc] = (fp[r] - f0[r]) / dlt
        for i in range(n):
            b = NPUMP + NDRV * i
            yp[b + c] = y[b + c]
            for r in range(NDRV):
                Jd[i, r, c] = (fp[b + r] - f0[b + r]) / dl[i]
            Jd[i, V, c] = A[i, i] * (O[i, O_FROD] - frod0[i]) / dl[i]


@njit(cache=True)
def makeup_switched(y, mk_idx, mk_open, below, above):
    """True if a make-up check valve or a port relief valve opened or closed since the last call: a chamber
    pressure y[mk_idx[j]] (Pa) is below ``below`` (make-up open) or above ``above`` (port relief open) where
    mk_open[j] (bool, (2 n,), updated in place) says it was not, or the reverse. The caller then refreshes W (an
    open valve is a stiff path W must contain). Compiled: the numpy form cost ~10 us a call."""
    changed = False
    for j in range(mk_idx.size):
        now = y[mk_idx[j]] < below or y[mk_idx[j]] > above
        if now != mk_open[j]:
            changed = True
        mk_open[j] = now
    return changed


@njit(cache=True)
def _invert(w, inv):
    """inv <- w^-1 for a small square matrix by Gauss-Jordan elimination with partial pivoting (w is destroyed)."""
    m = w.shape[0]
    for r in range(m):
        for c in range(m):
            inv[r, c] = 0.0
        inv[r, r] = 1.0
    for c in range(m):
        p = c
        big = abs(w[c, c])
        for r in range(c + 1, m):
            if abs(w[r, c]) > big:
                big = abs(w[r, c])
                p = r
        if p != c:
            for k in range(m):
                tmp = w[c, k]
                w[c, k] = w[p, k]
                w[p, k] = tmp
                tmp = inv[c, k]
                inv[c, k] = inv[p, k]
                inv[p, k] = tmp
        d = 1.0 / w[c, c]
        for k in range(m):
            w[c, k] *= d
            inv[c, k] *= d
        for r in range(m):
            if r != c:
                f = w[r, c]
                if f != 0.0:
                    for k in range(m):
                        w[r, k] -= f * w[c, k]
                        inv[r, k] -= f * inv[c, k]


@njit(cache=True)
def invert_w(gh, Jp, Jd, Wp, Wd):
    """W = I - gh J_b, inverted block by block (gh = gamma h, s): the pump block into Wp (6, 6), every drive block
    into its lane of the W-solve lane block Wd (flat, winv_drive_size(n); see WX_*). Explicit inverses make each
    stage's solve a few small matrix-vector products."""
    n = Jd.shape[0]
    w = np.empty((NDRV, NDRV))
    inv = np.empty((NDRV, NDRV))
    wp = np.empty((NPUMP, NPUMP))
    for r in range(NPUMP):
        for c in range(NPUMP):
            wp[r, c] = -gh * Jp[r, c]
        wp[r, r] += 1.0
    _invert(wp, Wp)
    Wd[:] = 0.0
    for i in range(n):
        for r in range(NDRV):
            for c in range(NDRV):
                w[r, c] = -gh * Jd[i, r, c]
            w[r, r] += 1.0
        _invert(w, inv)
        blk = i // W
        j = blk * (WX_ROWS * W) + i - blk * W
        for r in range(NDRV):
            for c in range(NDRV):
                Wd[j + W * (WX_INV + NDRV * r + c)] = inv[r, c]



@njit(cache=True)
def invert_ws(h, Jp, Jd, Wp, Wd, Wp2, Wd2):
    """The inverse blocks of W for sub-steps of h (s) into Wp, Wd and of 2h into Wp2, Wd2 (invert_w)."""
    invert_w(ROSW_GAMMA * h, Jp, Jd, Wp, Wd)
    invert_w(ROSW_GAMMA * 2.0 * h, Jp, Jd, Wp2, Wd2)


@njit(cache=True)
def update_inverses(h, paired, Jp, Jd, Wp, Wd, Wp2, Wd2, stale):
    """After a refresh of the block Jacobian (which sets stale[:] = 1), invert W for the next step only: for 2h
    (Wp2, Wd2) where ``paired`` (the step-size choice: advance_rosw_paired), else for h (Wp, Wd). With the choice,
    the blocks for h follow on the first single sub-step that needs them (advance_rosw_paired), so that a run whose
    double steps all pass never inverts them. stale: (2,) int64, the blocks for h and for 2h out of date."""
    if paired:
        if stale[1] != 0:
            invert_w(ROSW_GAMMA * 2.0 * h, Jp, Jd, Wp2, Wd2)
            stale[1] = 0
    elif stale[0] != 0:
        invert_w(ROSW_GAMMA * h, Jp, Jd, Wp, Wd)
        stale[0] = 0

@njit(cache=True, inline="always")
def _lane_dot(L, j, r):
    """Row r of the lane's inverse block times its right-hand side (L: the lane block from the lane's group on)."""
    s = 0.0
    for c in range(NDRV):
        s += L[j + W * (WX_INV + NDRV * r + c)] * L[j + W * (WX_IN + c)]
    return s


@njit(cache=True, inline="always")
def _lane_product(L, j):
    """The lane's W_i^-1 (x_i + gh dp_s Jc_i) into its WX_OUT rows. The eleven rows are written out, so that every
    row offset is a constant: with a loop over r the compiler does not vectorise the loop over the lanes."""
    s0 = _lane_dot(L, j, 0)
    s1 = _lane_dot(L, j, 1)
    s2 = _lane_dot(L, j, 2)
    s3 = _lane_dot(L, j, 3)
    s4 = _lane_dot(L, j, 4)
    s5 = _lane_dot(L, j, 5)
    s6 = _lane_dot(L, j, 6)
    s7 = _lane_dot(L, j, 7)
    s8 = _lane_dot(L, j, 8)
    s9 = _lane_dot(L, j, 9)
    s10 = _lane_dot(L, j, 10)
    L[j + W * WX_OUT] = s0
    L[j + W * (WX_OUT + 1)] = s1
    L[j + W * (WX_OUT + 2)] = s2
    L[j + W * (WX_OUT + 3)] = s3
    L[j + W * (WX_OUT + 4)] = s4
    L[j + W * (WX_OUT + 5)] = s5
    L[j + W * (WX_OUT + 6)] = s6
    L[j + W * (WX_OUT + 7)] = s7
    L[j + W * (WX_OUT + 8)] = s8
    L[j + W * (WX_OUT + 9)] = s9
    L[j + W * (WX_OUT + 10)] = s10


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _solve_w(gh, Wp, Wd, Jc, x, tmp):
    """x <- W^-1 x for the block lower-triangular W (pump block first, then the drives with the p_s column).
    Wp, Wd: the inverted blocks from invert_w (Wd also holds the drives' right-hand sides and solutions);
    Jc: (n, 11); tmp: (11,) scratch.

    Per block of W drives: a scalar pass writes each drive's right-hand side into its lane, one loop over groups
    of 4 lanes forms the products (vectorised: 4 drives per instruction; the per-group view makes every index a
    small constant plus the lane, which the compiler sees as non-negative and in bounds), a scalar pass writes the
    solutions back. Each lane's sums run in the order of the former per-drive loop: the same result."""
    n = Jc.shape[0]
    for r in range(NPUMP):
        s = 0.0
        for c in range(NPUMP):
            s += Wp[r, c] * x[c]
        tmp[r] = s
    for r in range(NPUMP):
        x[r] = tmp[r]
    dps = gh * x[PS]
    for blk in range((n + W - 1) // W):
        i0 = blk * W
        o = blk * (WX_ROWS * W)
        m = min(W, n - i0)
        nl = (m + 3) // 4 * 4  # whole groups of 4 lanes; the unused ones copy the block's first drive
        for jj in range(nl):
            i = i0 + jj if jj < m else i0
            b = NPUMP + NDRV * i
            for c in range(NDRV):
                Wd[o + jj + W * (WX_IN + c)] = x[b + c] + dps * Jc[i, c]
        for g in range(nl // 4):
            L = Wd[o + 4 * g:o + WX_ROWS * W]
            for jj in range(4):
                _lane_product(L, jj)
        for jj in range(m):
            b = NPUMP + NDRV * (i0 + jj)
            for r in range(NDRV):
                x[b + r] = Wd[o + jj + W * (WX_OUT + r)]


# ROS34PW2 (Rang & Angermann 2005): 4 stages, order 3 as a W-method, L-stable, stiffly accurate.
ROSW_GAMMA = 0.43586652150845900
ROSW_ALPHA = np.array([[0.0, 0.0, 0.0, 0.0],
                      [0.87173304301691801, 0.0, 0.0, 0.0],
                      [0.84457060015369423, -0.11299064236484185, 0.0, 0.0],
                      [0.0, 0.0, 1.0, 0.0]])
ROSW_GAMMAS = np.array([[ROSW_GAMMA, 0.0, 0.0, 0.0],
                       [-0.87173304301691801, ROSW_GAMMA, 0.0, 0.0],
                       [-0.90338057013044082, 0.054180672388095326, ROSW_GAMMA, 0.0],
                       [0.24212380706095346, -1.2232505839045147, 0.54526025533510214, ROSW_GAMMA]])
ROSW_B = np.array([0.24212380706095346, -1.2232505839045147, 1.5452602553351020, ROSW_GAMMA])


def _transformed(alpha, gammas, b):
    """Hairer-Wanner transformed coefficients: a = alpha Gamma^-1, c = diag(1/gamma) - Gamma^-1, m = b Gamma^-1."""
    gi = np.linalg.inv(gammas)
    a = alpha @ gi
    c = np.diag(1.0 / np.diag(gammas)) - gi
    m = b @ gi
    return a, c, m, alpha.sum(axis=1)


ROSW_A, ROSW_C, ROSW_M, ROSW_NODES = _transformed(ROSW_ALPHA, ROSW_GAMMAS, ROSW_B)
# the embedded order-2 solution of ROS34PW2 (Rang & Angermann 2005, as in PETSc's TSROSWRA34PW2 and MATLODE's
# Coefficients_ROS34PW2): y+ - y^ = sum_j ROSW_E[j] u_j in the transformed stages estimates the local error
ROSW_BHAT = np.array([0.37810903145819369, -0.096042292212423178, 0.5, 0.21793326075422950])
ROSW_E = (ROSW_B - ROSW_BHAT) @ np.linalg.inv(ROSW_GAMMAS)
# step_stats counters (HydraulicSystem.step_stats, (3,) int64): steps of h, steps of 2h, rejected 2h trials
ST_SINGLE, ST_DOUBLE, ST_REJECTED = 0, 1, 2


# _stages, _complete and error_estimate are inlined by numba into each integrator (inline="always"): compiled as
# calls of their own, LLVM inlines them only where it compiled them in the same process, not where it loaded them
# from the cache, and with reassociation allowed the two give other round-off (a cold and a warm run of the same
# scenario then differ; tests/test_cli.py's parallel runs caught it)
@njit(cache=True, fastmath=FASTMATH, inline="always")
def _stages(t, y, h, G, S, D, U, A, work, O, OG, Wp, Wd, Jc, tmp, X):
    """The four stages u_0 .. u_3 (work rows 0..3) of one ROS34PW2 step of h (s) from y, with f(t, y) in work[5]
    (overwritten) and W^-1 = (I - gamma h J_b)^-1 in Wp, Wd (see advance_rosw)."""
    ns = y.shape[0]
    gamma = ROSW_GAMMA
    u0 = work[0]
    u1 = work[1]
    u2 = work[2]
    u3 = work[3]
    yt = work[4]
    f = work[5]
    gh = gamma * h
    # the tableau as scalars, each stage as straight loops over the state (vectorised by the compiler)
    a10, a20, a21 = ROSW_A[1, 0], ROSW_A[2, 0], ROSW_A[2, 1]
    a30, a31, a32 = ROSW_A[3, 0], ROSW_A[3, 1], ROSW_A[3, 2]
    c10, c20, c21 = gamma * ROSW_C[1, 0], gamma * ROSW_C[2, 0], gamma * ROSW_C[2, 1]
    c30, c31, c32 = gamma * ROSW_C[3, 0], gamma * ROSW_C[3, 1], gamma * ROSW_C[3, 2]
    t1, t2, t3 = ROSW_NODES[1] * h, ROSW_NODES[2] * h, ROSW_NODES[3] * h
    for k in range(ns):
        u0[k] = gh * f[k]
    _solve_w(gh, Wp, Wd, Jc, u0, tmp)
    for k in range(ns):
        yt[k] = y[k] + a10 * u0[k]
    rhs_lanes(t + t1, yt, G, S, D, U, A, f, O, OG, FLAG[OFF], X)
    for k in range(ns):
        u1[k] = gh * f[k] + c10 * u0[k]
    _solve_w(gh, Wp, Wd, Jc, u1, tmp)
    for k in range(ns):
        yt[k] = y[k] + a20 * u0[k] + a21 * u1[k]
    rhs_lanes(t + t2, yt, G, S, D, U, A, f, O, OG, FLAG[OFF], X)
    for k in range(ns):
        u2[k] = gh * f[k] + c20 * u0[k] + c21 * u1[k]
    _solve_w(gh, Wp, Wd, Jc, u2, tmp)
    for k in range(ns):
        yt[k] = y[k] + a30 * u0[k] + a31 * u1[k] + a32 * u2[k]
    rhs_lanes(t + t3, yt, G, S, D, U, A, f, O, OG, FLAG[OFF], X)
    for k in range(ns):
        u3[k] = gh * f[k] + c30 * u0[k] + c31 * u1[k] + c32 * u2[k]
    _solve_w(gh, Wp, Wd, Jc, u3, tmp)


@njit(cache=True, fastmath=FASTMATH, inline="always")
def _complete(t, y, h, G, S, D, U, A, work, O, OG, clamps, X):
    """End a step of h (s) from its stages (work rows 0..3): y <- y + sum_j m_j u_j (the order-3 solution), the
    pressure floor, the finiteness check, and f(t + h, y) with every output into work[5], O, OG. Returns
    (t + h, ok)."""
    u0, u1, u2, u3 = work[0], work[1], work[2], work[3]
    m0, m1, m2, m3 = ROSW_M[0], ROSW_M[1], ROSW_M[2], ROSW_M[3]
    for k in range(y.shape[0]):
        y[k] += m0 * u0[k] + m1 * u1[k] + m2 * u2[k] + m3 * u3[k]
    t += h
    clamp_pressures(y, D.shape[0], G[G_PCAV], clamps)
    if not all_finite(y):
        return t, False
    rhs_lanes(t, y, G, S, D, U, A, work[5], O, OG, FLAG[ON], X)
    return t, True


@njit(cache=True, fastmath=FASTMATH, inline="always")
def error_estimate(work, inv_scale):
    """max_k |sum_j ROSW_E[j] u_j[k]| inv_scale[k]: the embedded local-error estimate of the stages in work rows
    0..3, each state weighted by inv_scale (HydraulicSystem.error_weights: 1 / its natural scale on the states that
    carry the load, 0 on the pilot stage)."""
    u0, u1, u2, u3 = work[0], work[1], work[2], work[3]
    e0, e1, e2, e3 = ROSW_E[0], ROSW_E[1], ROSW_E[2], ROSW_E[3]
    err = 0.0
    for k in range(u0.shape[0]):
        e = abs(e0 * u0[k] + e1 * u1[k] + e2 * u2[k] + e3 * u3[k]) * inv_scale[k]
        err = max(err, e)
    return err


@njit(cache=True, fastmath=FASTMATH)
def advance_rosw(t, y, h, nsub, G, S, D, U, A, work, O, OG, avg, avg_g, ledger_d, ledger_g, clamps, Wp, Wd, Jc, tmp):
    """Advance y in place by nsub sub-steps of ROS34PW2 in transformed form (Hairer-Wanner IV.7; the tableau
    ROSW_* is compiled in as constants):
    W u_i = gamma h f(t + c_i h, y + sum_j a_ij u_j) + gamma sum_j c_ij u_j,  y+ = y + sum_j m_j u_j,
    W^-1 = (I - gamma h J_b)^-1 from invert_w (Wp, Wd), Jc the drives' supply-pressure column, tmp (11,) scratch.
    Outputs with the trapezoidal rule on the sub-step end points.

    work: (8, nstate) scratch (the four stages in rows 0..3). Returns (t_end, code).
    """
    n = D.shape[0]
    # views without reference counts for the 5 right-hand sides and 4 solves per sub-step (model.borrowed; the caller
    # holds the arrays)
    y, G, S, D, U, A, work, O, OG = (borrowed(y), borrowed(G), borrowed(S), borrowed(D), borrowed(U), borrowed(A),
                                     borrowed(work), borrowed(O), borrowed(OG))
    Wp, Wd, Jc, tmp = borrowed(Wp), borrowed(Wd), borrowed(Jc), borrowed(tmp)
    f = work[5]
    avg[:, :] = 0.0
    avg_g[:] = 0.0
    X = np.empty(lane_block_size(n))  # D and U in the lane block, once per call (they do not change within it)
    pack_lanes(D, U, X)
    rhs_lanes(t, y, G, S, D, U, A, f, O, OG, FLAG[ON], X)
    accumulate(0.5 * h, O, OG, avg, avg_g)
    for s in range(nsub):
        _stages(t, y, h, G, S, D, U, A, work, O, OG, Wp, Wd, Jc, tmp, X)
        t, ok = _complete(t, y, h, G, S, D, U, A, work, O, OG, clamps, X)
        if not ok:
            return t, 1
        accumulate(0.5 * h if s == nsub - 1 else h, O, OG, avg, avg_g)
    finish(h * nsub, avg, avg_g, ledger_d, ledger_g)
    return t, 0


@njit(cache=True, fastmath=FASTMATH)
def advance_rosw_paired(t, y, h, nsub, G, S, D, U, A, work, O, OG, avg, avg_g, ledger_d, ledger_g, clamps, Wp, Wd,
                        Jc, tmp, Wp2, Wd2, O0, OG0, inv_scale, tol, stats, Jp, Jd, stale):
    """As :func:`advance_rosw`, with the step-size choice of ``sim.step_tolerance``: each pair of sub-steps is one
    step of 2h (W^-1 for 2h in Wp2, Wd2) where its embedded error estimate (:func:`error_estimate`) is at most tol,
    else two steps of h (a rejected trial costs its three inner right-hand sides and four W-solves). Outputs with the
    trapezoidal rule on the end points of the steps taken. O0 (n, NO), OG0 (NOG,): the outputs at a step's start;
    stats (3,) int64, counts added (ST_*). work: (8, nstate) scratch (the start's rate in row 6). Jp, Jd, stale: the
    block Jacobian and the staleness of W^-1 (:func:`update_inverses`): the blocks for h are inverted here on the
    first single sub-step after a refresh."""
    n = D.shape[0]
    ns = y.shape[0]
    y, G, S, D, U, A, work, O, OG = (borrowed(y), borrowed(G), borrowed(S), borrowed(D), borrowed(U), borrowed(A),
                                     borrowed(work), borrowed(O), borrowed(OG))
    Wp, Wd, Jc, tmp, Wp2, Wd2 = borrowed(Wp), borrowed(Wd), borrowed(Jc), borrowed(tmp), borrowed(Wp2), borrowed(Wd2)
    f = work[5]
    f0 = work[6]
    avg[:, :] = 0.0
    avg_g[:] = 0.0
    X = np.empty(lane_block_size(n))
    pack_lanes(D, U, X)
    rhs_lanes(t, y, G, S, D, U, A, f, O, OG, FLAG[ON], X)
    s = 0
    singles = 0  # sub-steps of h still to take (the second of a rejected pair)
    while s < nsub:
        taken = 1
        if singles > 0:
            singles -= 1
        elif s + 2 <= nsub:
            for k in range(ns):
                f0[k] = f[k]
            O0[:, :] = O  # the inner stages write the rod forces of O
            OG0[:] = OG
            _stages(t, y, 2.0 * h, G, S, D, U, A, work, O, OG, Wp2, Wd2, Jc, tmp, X)
            if error_estimate(work, inv_scale) <= tol:
                taken = 2
            else:
                stats[ST_REJECTED] += 1
                singles = 1
                for k in range(ns):
                    f[k] = f0[k]
                O[:, :] = O0
                OG[:] = OG0
        hs = taken * h
        if taken == 1:
            if stale[0] != 0:
                invert_w(ROSW_GAMMA * h, Jp, Jd, Wp, Wd)
                stale[0] = 0
            stats[ST_SINGLE] += 1
            accumulate(0.5 * hs, O, OG, avg, avg_g)
            _stages(t, y, h, G, S, D, U, A, work, O, OG, Wp, Wd, Jc, tmp, X)
        else:
            stats[ST_DOUBLE] += 1
            accumulate(0.5 * hs, O0, OG0, avg, avg_g)
        t, ok = _complete(t, y, hs, G, S, D, U, A, work, O, OG, clamps, X)
        if not ok:
            return t, 1
        accumulate(0.5 * hs, O, OG, avg, avg_g)
        s += taken
    finish(h * nsub, avg, avg_g, ledger_d, ledger_g)
    return t, 0
