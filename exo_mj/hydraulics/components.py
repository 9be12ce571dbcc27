"""The components of the hydraulic network as small compiled functions, composed by :func:`exo_mj.hydraulics.model.rhs`.

One function per component of the paper (Borovin, Kostyuk, Seet 2004; equation numbers as there). A drive's
component takes its states and port quantities and its parameters as one tuple, read from the drive's *lane* of
the lane block X (below) by the reader next to it (``*_par(X, j)``), and returns its rates and port quantities;
the composing function writes them into dy/dt and the outputs. The pump's components, which read the global
vectors G and S (see :mod:`exo_mj.hydraulics.layout`), are in :mod:`exo_mj.hydraulics.pump_components`. All are ``inline="always"``: numba splices them into the caller before
type inference, so they compile with the caller's flags (``rhs_lanes``'s fastmath and numpy error model; a
component's own flags would be ignored) and cost no call.

The lane block (why: SIMD across the drives). The right-hand side runs the drive equations as one loop over the
drives that the compiler vectorises, 4 drives per AVX2 instruction. The divider bounds that loop (square roots and
divisions share it, ~8-12 cycles per vector each; there were 22 and 19 per drive): the reciprocals of the
parameters are packed once per call (R_RL ...), the two chamber stiffnesses of a component share one division
(recip2), and the eight (dp^2 + dp_lam^2)^(-1/4) of the orifice law come from a single-precision estimate refined
in double (rqroot), which leaves 6 double square roots and 4 divisions per drive. That needs every quantity of a
drive at a fixed distance from the same quantity of the next drive, and distances the compiler can see: X is one
flat float64 array of rows of W lanes, row k of block b starting at X[(b NROW + k) W], drive i in lane i mod W
of block i // W. Its rows are the drive parameters (row D_* = the column of D), the drive inputs (row R_U + U_*),
the drive states (R_Y + I_, PHI, ...), the rates (R_F + ...), the intermediate quantities the outputs and the
make-up valves need (R_ZREF ...) and the reciprocals of parameters (R_RL ...); the lane with flat index j (in row
0) has row k at X[j + W k]. :func:`pack_lanes` writes D, U and the reciprocals into their rows (once per
integrator call: they do not change within one); the unused lanes of the last group of 4 are copies of the
block's first drive (computed, never read).

Why the readers: numba counts the references to an array passed into an inlined function and prunes the count only
where it stays within one basic block; a reader has no branch or call, so it does, and the components (which
branch: end stops, cavitation floors) see no array. A lane loop that keeps a reference count (a call into the
runtime) is not vectorised. Likewise every square root's argument must be visibly non-negative (else numba's
``sqrt`` stays a library call) and a branch must not make a memory read conditional.

Results agree with the scalar right-hand side before the lane block to round-off (the compiler orders the
operations of the vector loop differently under ``reassoc``): the golden traces pass unchanged.

Units: SI (A, V, rad, m, m/s, Pa, m^3/s, N, kg, s); pressures gauge.
"""

import math

import numpy as np
from numba import njit

from exo_mj.hydraulics.layout import (
    D_AA, D_AB, D_ANHD, D_AS, D_BA, D_BS, D_BSTOP, D_BV, D_CARM, D_CL, D_CLEAK, D_CS, D_EPSH, D_EPSX, D_FC, D_FCS,
    D_H0, D_IN, D_ISAT, D_JA, D_KAP, D_KC, D_KFF, D_KFSTOP, D_KP, D_KSSTOP, D_KSTOP, D_KT, D_KV, D_KVFF, D_KW, D_L,
    D_LF, D_LOC, D_MS, D_PREF, D_R, D_STROKE, D_TAFF, D_TAUC, D_TAUV, D_U0, D_V0A, D_V0B, D_VC, D_VF, D_XRATED,
    D_XSTOP, G_MKCRACK, G_MKFULL, G_MKK, G_PRFULL, G_PRK, G_PRSET, ND, NDRV, NPUMP, NU, U_A, U_ABIAS, U_C0, U_C1,
    U_C2, U_IBIAS, U_KPON, U_L0, U_L1, U_LA, U_LPH, U_LW, U_PH, U_W, V)

INLINE = {"cache": True, "inline": "always"}

# ------------------------------------------------------------------------------------------------ lane block
W = 16  # lanes per block (drives per block); a multiple of the vector width 4
R_U = ND  # first row of the drive inputs U
R_Y = R_U + NU  # first row of the drive states (R_Y + I_, ..., R_Y + V)
R_F = R_Y + NDRV  # first row of their rates
# intermediate quantities of one evaluation: reference position (m) and velocity (m/s), external load (N), demand
# current (A), net rod force (N), supply and pilot flow (m^3/s), pilot loss and compression power (W), pressure and
# friction force (N), the four edge flows, the leakage (m^3/s), the chamber volumes (m^3), reference acceleration
# (m/s^2)
(R_ZREF, R_VREF, R_LOAD, R_ID, R_FROD, R_QSUP, R_QPILOT, R_PPILOT, R_PCOMPP, R_FP, R_FFR,
 R_QPA, R_QAT, R_QPB, R_QBT, R_QLEAK, R_VA, R_VB, R_AREF) = range(R_F + NDRV, R_F + NDRV + 19)
# reciprocals of the drive parameters the equations divide by (1/L (1/H), 1/tau_c (1/s), 1/l (1/m), 1/J
# (1/(kg m^2)), 1/m_s (1/kg)), written by pack_lanes once per integrator call. Why: the drive loop is bound by the
# divider (square roots and divisions share it, ~8-12 cycles per vector each); a product by a packed reciprocal
# costs a multiply per evaluation instead of a division
(R_RL, R_RTAUC, R_RLF, R_RJA, R_RMS) = range(R_AREF + 1, R_AREF + 6)
NROW = R_RMS + 1


@njit(cache=True, error_model="numpy")
def pack_lanes(D, U, X):
    """Write the drive parameters D (n, ND) and inputs U (n, NU) into their rows of the lane block X, and the
    reciprocals of the parameters the drive equations divide by (R_RL ... R_RMS; a zero parameter gives an
    infinity there, as its division did); the unused lanes of a block's last group of 4 get the block's first
    drive."""
    n = D.shape[0]
    for blk in range((n + W - 1) // W):
        i0 = blk * W
        o = blk * (NROW * W)
        m = min(W, n - i0)
        nl = (m + 3) // 4 * 4
        for jj in range(nl):
            i = i0 + jj if jj < m else i0
            j = o + jj
            for k in range(ND):
                X[j + W * k] = D[i, k]
            for k in range(NU):
                X[j + W * (R_U + k)] = U[i, k]
            X[j + W * R_RL] = 1.0 / D[i, D_L]
            X[j + W * R_RTAUC] = 1.0 / D[i, D_TAUC]
            X[j + W * R_RLF] = 1.0 / D[i, D_LF]
            X[j + W * R_RJA] = 1.0 / D[i, D_JA]
            X[j + W * R_RMS] = 1.0 / D[i, D_MS]


# ------------------------------------------------------------------------------------------------ primitives
@njit(**INLINE)
def ssqrt(dp, dp_lam):
    """Signed square root, regularised: dp / (dp^2 + dp_lam^2)^(1/4). ~sign(dp) sqrt|dp| for |dp| >> dp_lam,
    linear (laminar) near zero. Units: sqrt(Pa)."""
    return dp / math.sqrt(math.sqrt(dp * dp + dp_lam * dp_lam))


@njit(**INLINE)
def ssqrt_est(dp, dp_lam):
    """:func:`ssqrt` with the root from :func:`rqroot`: dp (dp^2 + dp_lam^2)^(-1/4), no double root or division
    (for the drive loop, which the divider bounds)."""
    return dp * rqroot(dp * dp + dp_lam * dp_lam)


@njit(**INLINE)
def recip2(a, b):
    """(1/a, 1/b) with one division: 1/(a b) times the other factor. a, b > 0 (volumes, roots of pressures), their
    product within the float64 range. Why: the drive loop is bound by the divider (module docstring)."""
    inv = 1.0 / (a * b)
    return inv * b, inv * a


@njit(**INLINE)
def rqroot(x):
    """x^(-1/4) for x in [1, 3e38] (float64; x = dp^2 + dp_lam^2 in Pa^2 here, dp_lam >= 1 Pa by the parameter's
    range, 4e8-1e16 in the runs; beyond 3e38, |dp| > 1.8e19 Pa, NaN: a diverged state, which the integrators'
    finiteness check reports), to a few ulp:
    a single-precision estimate 1 / sqrt(sqrt(x)) (relative error ~1e-7), then two Newton steps
    y <- y (5 - x y^4) / 4 on y^-4 = x in double (each squares the error: 1e-7 -> 2.5e-14 -> 2e-27, below the
    double rounding of the steps themselves; against x ** -0.25 over [1, 3e38] at most 4.4e-16 relative, as
    1 / sqrt(sqrt(x)) in double).
    Why: the drive loop is bound by the divider; two double square roots and a division of 4 lanes take ~30 of
    its cycles, the single-precision roots on half-width vectors a few (LLVM's rsqrtps estimate where the fastmath
    flags allow it), the Newton steps none (multiplies): the right-hand side ~8 % cheaper again
    (benchmarks/README.md, session 6). The estimate's last bits are CPU-model specific (rsqrtps) and differ between
    its scalar and vector forms."""
    xf = np.float32(x)
    y = np.float64(np.float32(1.0) / np.sqrt(np.sqrt(xf)))
    y2 = y * y
    y = y * (1.25 - 0.25 * x * (y2 * y2))
    y2 = y * y
    return y * (1.25 - 0.25 * x * (y2 * y2))


@njit(**INLINE)
def spos(x, eps):
    """Smooth positive part 0.5 (x + sqrt(x^2 + eps^2))."""
    return 0.5 * (x + math.sqrt(x * x + eps * eps))


@njit(**INLINE)
def smooth_sign(v, v0):
    """Smoothed sign for Coulomb friction: v / sqrt(v^2 + v0^2) (~ tanh(v / v0), cheaper)."""
    return v / math.sqrt(v * v + v0 * v0)


@njit(**INLINE)
def floor_rate(p, dpdt, p_floor):
    """Cavitation floor: a pressure at or below the floor may not fall further."""
    if p <= p_floor and dpdt < 0.0:
        return 0.0
    return dpdt


# ------------------------------------------------------------------------------------------------ drive
# Each drive component takes its parameters as one tuple, read from the lane block by the reader next to it
# (``*_par(X, j)``). Why the readers: numba counts references to an array passed into an inlined function, and
# prunes the count only where it stays within one block; a reader without branches or calls keeps it there, so
# the lane loop of rhs_lanes holds no runtime calls, which would stop its vectorisation.
@njit(**INLINE)
def reference_par(X, j):
    return (X[j + W * (R_U + U_C0)], X[j + W * (R_U + U_C1)], X[j + W * (R_U + U_A)], X[j + W * (R_U + U_W)],
            X[j + W * (R_U + U_PH)])


@njit(**INLINE)
def reference(t, t0, par):
    """Position reference of the servo amplifier (paper Fig. 10): z_ref = c0 + c1 (t - t0) + a sin(w t + ph) (m),
    v_ref = c1 + a w cos(w t + ph) (m/s). Returns (c0 + c1 (t - t0), c1, a, w, w t + ph): the caller adds the sine
    part where a != 0 (trigonometry is a large share of the RHS: computed once for drives with the same argument).
    par: reference_par."""
    c0, c1, amp, w, ph = par
    return c0 + c1 * (t - t0), c1, amp, w, w * t + ph


@njit(**INLINE)
def amplifier_par(X, j):
    return (X[j + W * (R_U + U_IBIAS)], X[j + W * (R_U + U_KPON)], X[j + W * D_KP], X[j + W * D_KVFF],
            X[j + W * D_ISAT], X[j + W * D_TAFF], X[j + W * R_AREF])


@njit(**INLINE)
def servo_amplifier(z, zref, vref, par):
    """Servo amplifier of the position loop (paper Fig. 10): reference minus measured rod position -> current,
    i_d = sat(i_bias + k_on (K_p (z_ref - z) + K_vff (v_ref + T_a a_ref)), +-i_sat) (A). T_a (s): the acceleration
    feed-forward as a lead time (0 in the paper's amplifier; with T_a = 0 the term is exactly zero), a_ref (m/s^2)
    the reference's acceleration (row R_AREF). par: amplifier_par."""
    i_bias, k_on, kp, kvff, isat, t_acc, aref = par
    i_d = i_bias + k_on * (kp * (zref - z) + kvff * (vref + t_acc * aref))
    return min(max(i_d, -isat), isat)


@njit(**INLINE)
def coil_par(X, j):
    return X[j + W * D_R], X[j + W * D_CL], X[j + W * R_RL], X[j + W * R_RTAUC]


@njit(**INLINE)
def coil(voltage, i_d, cur, om, par):
    """Torque-motor coil (2.1)-(2.2): dI/dt (A/s). par: coil_par (with the reciprocals 1/L, 1/tau_c).

    Voltage drive: L dI/dt = U - R I - C_l I dphi/dt with U = R i_d and C_l = L (l_g/delta)^2 (V s/rad per A);
    current drive: a first-order current loop dI/dt = (i_d - I) / tau_c.
    """
    r, c_l, r_ind, r_tau_c = par  # 1/L, 1/tau_c: the packed reciprocals
    if voltage:
        back_emf = c_l * cur * om  # C_l dphi/dt with C_l = L (l_g/delta)^2 I_y
        return (r * i_d - r * cur - back_emf) * r_ind
    return (i_d - cur) * r_tau_c


@njit(**INLINE)
def edges_par(X, j):
    return X[j + W * D_U0], X[j + W * D_EPSX], X[j + W * D_KV]


@njit(**INLINE)
def metering_edges(ps, pt, pa, pb, xs, dpl, par):
    """Main stage: four metering edges P->A, A->T, P->B, B->T, each open by the underlap u0 at null. par: edges_par.

    Openings o = spos(u0 +- x_s) (m, smoothed over eps_x); flows Q = K_v o dp / r^(1/2) with
    r = sqrt(dp^2 + dp_lam^2) (Pa), which also gives the flow-force magnitude. Returns
    (o_pa, o_pb, r_pa, r_at, r_pb, r_bt, q_pa, q_at, q_pb, q_bt) (m, Pa, m^3/s); o_bt = o_pa, o_at = o_pb.
    """
    u0, ex, kv = par
    o_pa = spos(u0 + xs, ex)
    o_pb = spos(u0 - xs, ex)
    dp_pa = ps - pa
    dp_at = pa - pt
    dp_pb = ps - pb
    dp_bt = pb - pt
    # r^(-1/2) = x^(-1/4) with x = dp^2 + dp_lam^2 (rqroot: no double root or division), r = sqrt(x) = x r^-1
    x_pa = dp_pa * dp_pa + dpl * dpl
    x_at = dp_at * dp_at + dpl * dpl
    x_pb = dp_pb * dp_pb + dpl * dpl
    x_bt = dp_bt * dp_bt + dpl * dpl
    i_pa = rqroot(x_pa)
    i_at = rqroot(x_at)
    i_pb = rqroot(x_pb)
    i_bt = rqroot(x_bt)
    r_pa = x_pa * (i_pa * i_pa)
    r_at = x_at * (i_at * i_at)
    r_pb = x_pb * (i_pb * i_pb)
    r_bt = x_bt * (i_bt * i_bt)
    q_pa = kv * o_pa * dp_pa * i_pa
    q_at = kv * o_pb * dp_at * i_at
    q_pb = kv * o_pb * dp_pb * i_pb
    q_bt = kv * o_pa * dp_bt * i_bt
    return o_pa, o_pb, r_pa, r_at, r_pb, r_bt, q_pa, q_at, q_pb, q_bt


@njit(**INLINE)
def reduced_par(X, j):
    return (X[j + W * D_TAUV], X[j + W * D_PREF], X[j + W * D_XRATED], X[j + W * D_IN], X[j + W * D_XSTOP],
            X[j + W * D_KAP])


@njit(**INLINE)
def reduced_valve(ps, pt, cur, xs, dpl, par):
    """Reduced fidelity: first-order spool fitted to the full valve's step, quasi-static pilot. par: reduced_par.

    dx_s/dt = (x_t - x_s) / tau with x_t = sat(x_rated I / i_N, +-x_stop) (m) and tau = tau_v sqrt(p_ref / p_s)
    (s); armature, pilot pressures and spool velocity are frozen (rates 0). The pilot draws its null flow
    sqrt(2) K_ap ssqrt(p_s - p_t) (m^3/s), all of it lost. Returns (dx_s/dt (m/s), q_pilot, p_pilot (W)).
    """
    tau_v, p_ref, x_rated, i_n, x_stop, kap = par
    # abs(p_ref) = p_ref (> 0): shows the compiler a root of a non-negative number, which it then vectorises
    tau = tau_v * math.sqrt(abs(p_ref) / max(ps, 1.0e5))
    x_t = min(max(x_rated * cur / i_n, -x_stop), x_stop)
    dxs = (x_t - xs) / tau
    q_pilot = 1.4142135623730951 * kap * ssqrt(ps - pt, dpl)
    p_pilot = (ps - pt) * q_pilot
    return dxs, q_pilot, p_pilot


@njit(**INLINE)
def armature_par(X, j):
    return (X[j + W * D_LF], X[j + W * D_LOC], X[j + W * D_KW], X[j + W * D_ANHD], X[j + W * D_H0],
            X[j + W * D_KFSTOP], X[j + W * D_KT], X[j + W * D_CARM], X[j + W * D_BA], X[j + W * R_RJA],
            X[j + W * R_RLF])


@njit(**INLINE)
def armature(cur, phi, om, xs, py1, py2, par):
    """Armature and flapper (2.3): J phi'' + k phi' + c phi + l P_gd + l_oc P_oc + M_stop = K_t I. par: armature_par.

    Flapper displacement at the nozzles h = l phi (m); feedback-rod force P_oc = k_w (l_oc phi + x_s) (N); nozzle
    jet force P_gd = A_n (p_y1 - p_y2) (N); flapper stops at |h| = h0 (stop torque k_f (|h| - h0) / l). Returns
    (phi'' (rad/s^2), h, h0, P_oc): the nozzle gaps of the pilot stage are h0 -+ h.
    """
    l_f, l_oc, k_w, a_nhd, h0, k_fstop, k_t, c_arm, b_a, r_ja, r_lf = par  # 1/J, 1/l: the packed reciprocals
    h = l_f * phi
    p_oc = k_w * (l_oc * phi + xs)  # feedback-rod force (N)
    p_gd = a_nhd * (py1 - py2)  # nozzle jet force (N)
    m_stop = k_fstop * (h - min(max(h, -h0), h0)) * r_lf
    torque = (k_t * cur - c_arm * phi - b_a * om - l_f * p_gd - l_oc * p_oc - m_stop)
    return torque * r_ja, h, h0, p_oc


@njit(**INLINE)
def pilot_par(X, j):
    return X[j + W * D_KAP], X[j + W * D_EPSH], X[j + W * D_KC], X[j + W * D_AS], X[j + W * D_VC]


@njit(**INLINE)
def pilot_stage(ps, pt, py1, py2, h, h0, xs, vs, beta, pcav, dpl, par):
    """Pilot stage (2.4): flows through the fixed throttles and the nozzle curtains f1 = h0 - h, f2 = h0 + h into
    the spool-end chambers V_1,2 = V_c +- A_s x_s, with their compressibility (cavitation floor at p_cav).
    par: pilot_par.

    dp_y1,2/dt = beta / V_1,2 (Q_01,02 - Q_n1,n2 -+ A_s v_s) (Pa/s). Returns
    (dp_y1/dt, dp_y2/dt, A_s (m^2), q01, q02, qn1, qn2 (m^3/s), V_1, V_2 (m^3)).
    """
    kap, eps_h, kc, a_s, vc = par
    # the orifice roots by ssqrt_est, the two chamber stiffnesses beta / V with one division (recip2)
    q01 = kap * ssqrt_est(ps - py1, dpl)
    q02 = kap * ssqrt_est(ps - py2, dpl)
    qn1 = kc * spos(h0 - h, eps_h) * ssqrt_est(py1 - pt, dpl)
    qn2 = kc * spos(h0 + h, eps_h) * ssqrt_est(py2 - pt, dpl)
    v1 = vc + a_s * xs
    v2 = vc - a_s * xs
    r1, r2 = recip2(v1, v2)
    dp1 = floor_rate(py1, beta * r1 * (q01 - qn1 - a_s * vs), pcav)
    dp2 = floor_rate(py2, beta * r2 * (q02 - qn2 + a_s * vs), pcav)
    return dp1, dp2, a_s, q01, q02, qn1, qn2, v1, v2


@njit(**INLINE)
def pilot_power(ps, py1, py2, vs, a_s, q01, q02, qn1, qn2, v1, v2, dp1, dp2, beta):
    """Power terms of the pilot stage (W): losses (throttles, nozzles to tank at full pressure, and the work on the
    spool ends) and the compression power of the two spool-end chambers. Returns (p_pilot, p_comp)."""
    p_pilot = ((ps - py1) * q01 + (ps - py2) * q02 + py1 * qn1 + py2 * qn2
               + (py1 - py2) * a_s * vs)
    p_comp = py1 * v1 / beta * dp1 + py2 * v2 / beta * dp2
    return p_pilot, p_comp


@njit(**INLINE)
def spool_par(X, j):
    return (X[j + W * D_KFF], X[j + W * D_XSTOP], X[j + W * D_KSSTOP], X[j + W * D_FCS], X[j + W * D_BS],
            X[j + W * D_CS], X[j + W * R_RMS])


@njit(**INLINE)
def spool(xs, vs, py1, py2, a_s, p_oc, o_pa, o_pb, r_pa, r_at, r_pb, r_bt, par):
    """Spool (2.5): m x'' + k x' + c x + R_gd3 + R_tr3 + F_stop = F_3 (p_y1 - p_y2) - P_oc. par: spool_par.

    End area A_s (m^2, from the pilot stage); steady flow force K_ff (o_pa r_pa + o_bt r_bt - o_pb r_pb - o_at r_at)
    (N) with o_bt = o_pa, o_at = o_pb; smoothed Coulomb friction; stops at |x_s| = x_stop (stiffness k_s).
    Returns x_s'' (m/s^2).
    """
    kff, x_stop, k_sstop, f_cs, b_s, c_s, r_ms = par  # 1/m_s: the packed reciprocal
    f_flow = kff * (o_pa * r_pa + o_pa * r_bt - o_pb * r_pb - o_pb * r_at)
    f_stop = k_sstop * (xs - min(max(xs, -x_stop), x_stop))
    f_fric = f_cs * smooth_sign(vs, 1.0e-3)
    f_sp = (a_s * (py1 - py2) - p_oc - b_s * vs - c_s * xs - f_flow - f_fric - f_stop)
    return f_sp * r_ms


@njit(**INLINE)
def makeup_curve(dp, p_c, p_f, k_f):
    """Catalogue curve of a make-up (anti-cavitation) check valve: flow (m^3/s) at the drop dp = p_in - p_out (Pa).

    A spring-loaded poppet: closed up to the cracking drop p_c, its opening area rising linearly to full lift at
    the drop p_f, an orifice after that, Q = k_f a sqrt(dp) with a = min((dp - p_c) / (p_f - p_c), 1) and k_f the
    flow gain at full lift (the datasheet-based check valve of Simscape and Modelica libraries;
    docs/sources.md#make-up-check-valves). Exactly 0 at or below the cracking drop, so a chamber that never falls
    below p_t - p_c runs as without the valves.
    """
    if dp <= p_c:
        return 0.0
    a = (dp - p_c) / (p_f - p_c)
    if a > 1.0:
        a = 1.0
    return k_f * a * math.sqrt(dp)


@njit(**INLINE)
def makeup_par(G):
    """(cracking drop p_c, drop at full lift p_f (Pa), flow gain k_f (m^3/s per sqrt(Pa))) of the make-up valves."""
    return G[G_MKCRACK], G[G_MKFULL], G[G_MKK]


@njit(**INLINE)
def makeup_flow(dp, G):
    """:func:`makeup_curve` with the parameters in G."""
    p_c, p_f, k_f = makeup_par(G)
    return makeup_curve(dp, p_c, p_f, k_f)


@njit(**INLINE)
def chambers_par(X, j):
    return (X[j + W * D_STROKE], X[j + W * D_AA], X[j + W * D_AB], X[j + W * D_V0A], X[j + W * D_V0B],
            X[j + W * D_CLEAK])


@njit(**INLINE)
def cylinder_chambers(pa, pb, z, v, q_pa, q_at, q_pb, q_bt, beta, pcav, par):
    """Cylinder chambers (2.6): dp_a/dt = beta / V_a (Q_PA - Q_AT - Q_leak - A_a v), dp_b/dt likewise with the
    rod-side area A_b, V_a = V_0a + A_a z, V_b = V_0b + A_b (stroke - z) (m^3, z clamped to the stroke),
    internal leakage Q_leak = C_leak (p_a - p_b) (m^3/s). par: chambers_par. Returns (dp_a/dt, dp_b/dt (Pa/s),
    V_a, V_b, Q_leak)."""
    stroke, aa, ab, v0a, v0b, c_leak = par
    zc = min(max(z, 0.0), stroke)
    va = v0a + aa * zc
    vb = v0b + ab * (stroke - zc)
    q_leak = c_leak * (pa - pb)
    ra, rb = recip2(va, vb)  # the two stiffnesses beta / V with one division
    dpa = floor_rate(pa, beta * ra * (q_pa - q_at - q_leak - aa * v), pcav)
    dpb = floor_rate(pb, beta * rb * (q_pb - q_bt + q_leak + ab * v), pcav)
    return dpa, dpb, va, vb, q_leak


@njit(**INLINE)
def makeup_valves(pa, pb, pt, va, vb, dpa, dpb, q_pa, q_at, q_pb, q_bt, q_leak, v, beta, pcav, aa, ab, mk):
    """Make-up check valves from the return line (pressure pt) into the two chambers of a cylinder, at the level of
    a quasi-static poppet: where a chamber is below pt minus the cracking drop, its valve passes
    Q_mu = min(makeup_curve(pt - p), deficit), the deficit being the outflow the chamber's other flows leave
    uncovered, max(0, -(Q_PA - Q_AT - Q_leak - A_a v)) (likewise for B; areas aa, ab in m^2). So the rate (2.6)
    with the valve lies between the rate without it and 0: the valve holds the chamber where its catalogue curve
    passes the deficit, and never fills it beyond (a poppet and a 5 cm^3 chamber settle in about a microsecond,
    far below the sub-step; its stiffness, 1e6 1/s, left to the integrator, overshoots by tens of bar in one
    sub-step of a W-method whose W was built with the valve closed).

    dpa, dpb: the chamber rates without the valves (:func:`cylinder_chambers`). Returns (dp_a/dt, dp_b/dt (Pa/s),
    Q_mu,a, Q_mu,b (m^3/s)). A closed valve leaves its chamber's rate as it was, to the bit. mk: makeup_par.
    """
    p_c, p_f, k_f = mk
    q_mua = makeup_curve(pt - pa, p_c, p_f, k_f)
    if q_mua > 0.0:
        net = q_pa - q_at - q_leak - aa * v
        q_mua = min(q_mua, max(-net, 0.0))
        dpa = floor_rate(pa, beta / va * (net + q_mua), pcav)
    q_mub = makeup_curve(pt - pb, p_c, p_f, k_f)
    if q_mub > 0.0:
        net = q_pb - q_bt + q_leak + ab * v
        q_mub = min(q_mub, max(-net, 0.0))
        dpb = floor_rate(pb, beta / vb * (net + q_mub), pcav)
    return dpa, dpb, q_mua, q_mub


@njit(**INLINE)
def port_relief_par(G):
    """(setting p_s, pressure at full flow p_f (Pa, both above the return line), flow gain at full lift k_f (m^3/s
    per sqrt(Pa))) of the cylinder-port relief valves."""
    return G[G_PRSET], G[G_PRFULL], G[G_PRK]


@njit(**INLINE)
def port_relief_flow(dp, G):
    """Catalogue curve of a cylinder-port relief valve: flow (m^3/s) at dp = p - p_t (Pa). The direct-acting
    poppet relief of the catalogues (docs/sources.md#cylinder-port-relief-valves) is, at the datasheet level, the
    curve of :func:`makeup_curve` with its own parameters: closed up to the setting, the opening area linear from
    the setting to full flow at setting + override (Simscape's Pressure Relief Valve (IL), linear area-pressure
    parameterisation), an orifice beyond."""
    p_s, p_f, k_f = port_relief_par(G)
    return makeup_curve(dp, p_s, p_f, k_f)


@njit(**INLINE)
def port_relief_valves(pa, pb, pt, va, vb, dpa, dpb, q_pa, q_at, q_pb, q_bt, q_leak, v, beta, pcav, aa, ab, pr):
    """Cylinder-port (shock) relief valves from the two chambers of a cylinder to the return line (pressure pt), the
    mirror of :func:`makeup_valves` at the same level, a quasi-static poppet: where a chamber is above pt plus the
    setting, its valve passes Q_pr = min(makeup_curve(p - pt), surplus), the surplus being the inflow the
    chamber's other flows leave after its compression by the rod, max(0, Q_PA - Q_AT - Q_leak - A_a v) (likewise
    for B). So the rate (2.6) with the valve lies between 0 and the rate without it: the valve holds the chamber
    where its catalogue curve passes the surplus (between the setting and setting + override while the surplus is
    within the rated flow) and never empties it below. A poppet of a direct-acting relief opens in a few
    milliseconds (the catalogues' "very fast"), and the valve's flow gain over a chamber's capacitance (1e3-5e4 1/s)
    is faster than the 250 us sub-step: left to the integrator it would overshoot in one sub-step of a W-method
    whose W was built with the valve closed. Where the surplus falls, the chamber is held where it got to (a real
    poppet reseats below its crack, at 70-90 % of it: the catalogues' hysteresis) until the other flows draw it down.

    dpa, dpb: the chamber rates without the valves (:func:`cylinder_chambers`, after :func:`makeup_valves`).
    Returns (dp_a/dt, dp_b/dt (Pa/s), Q_pr,a, Q_pr,b (m^3/s)). A valve that passes nothing (closed, or above its
    setting with no surplus) leaves its chamber's rate as it was, to the bit. pr: port_relief_par.
    """
    p_s, p_f, k_f = pr
    q_pra = makeup_curve(pa - pt, p_s, p_f, k_f)
    if q_pra > 0.0:
        net = q_pa - q_at - q_leak - aa * v
        q_pra = min(q_pra, max(net, 0.0))
        if q_pra > 0.0:  # above the setting with nothing to vent: the rate without the valve, to the bit
            dpa = floor_rate(pa, beta / va * (net - q_pra), pcav)
    q_prb = makeup_curve(pb - pt, p_s, p_f, k_f)
    if q_prb > 0.0:
        net = q_pb - q_bt + q_leak + ab * v
        q_prb = min(q_prb, max(net, 0.0))
        if q_prb > 0.0:
            dpb = floor_rate(pb, beta / vb * (net - q_prb), pcav)
    return dpa, dpb, q_pra, q_prb


@njit(**INLINE)
def load_par(X, j):
    return (X[j + W * (R_U + U_L0)], X[j + W * (R_U + U_L1)], X[j + W * (R_U + U_LA)], X[j + W * (R_U + U_LW)],
            X[j + W * (R_U + U_LPH)])


@njit(**INLINE)
def external_load(t, t0, par):
    """External load on the rod P_eo = l0 + l1 (t - t0) + la sin(lw t + lph) (N, opposing extension when
    positive); the sine only where la != 0. par: load_par."""
    l0, l1, la, lw, lph = par
    load = l0 + l1 * (t - t0)
    if la != 0.0:
        load += la * math.sin(lw * t + lph)
    return load


@njit(**INLINE)
def rod_par(X, j):
    return (X[j + W * D_AA], X[j + W * D_AB], X[j + W * D_STROKE], X[j + W * D_BV], X[j + W * D_FC],
            X[j + W * D_VF], X[j + W * D_KSTOP], X[j + W * D_BSTOP])


@njit(**INLINE)
def rod_forces(z, v, pa, pb, par):
    """Forces on the rod (3.1): pressure force F = p_a A_a - p_b A_b, viscous + smoothed Coulomb friction and the
    end stops (spring-damper outside [0, stroke]). par: rod_par. Returns (F, F_friction, F_stop) (N); the
    external load is :func:`external_load`."""
    aa, ab, stroke, bv, fc, vf, k_stop, b_stop = par
    f_p = pa * aa - pb * ab
    f_fr = bv * v + fc * smooth_sign(v, vf)
    out = z - min(max(z, 0.0), stroke)  # how far beyond an end (m)
    f_es = 0.0
    if out != 0.0:
        f_es = -k_stop * out - b_stop * v
    return f_p, f_fr, f_es


@njit(**INLINE)
def rod_accelerations(n, U, A, F, dydt):
    """Rod accelerations (3.1): z_i'' = a_bias,i + sum_j A_ij F_rod,j (m/s^2), with the mobility A (n, n; 1/kg)
    and the net rod forces F_rod in F (n,; N; contiguous: read from the strided column O[:, O_FROD] the same sums
    took ~4x longer); written into dydt at each drive's rod velocity."""
    for i in range(n):
        acc = U[i, U_ABIAS]
        for j in range(n):
            acc += A[i, j] * F[j]
        dydt[NPUMP + NDRV * i + V] = acc
