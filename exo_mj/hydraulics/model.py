"""The hydraulic network's right-hand side, compiled with numba: pump + regulator + N servo valves + N cylinders.

Equations in the paper's numbering (Borovin, Kostyuk, Seet 2004):
    (2.1)-(2.2) coil circuit with back-EMF  U = R i + L di/dt + C_l dphi/dt,  C_l = L (l_g/delta)^2 i
    (2.3) armature/flapper  J phi'' + k phi' + c phi + l P_gd + l_oc P_oc = K_t i
    (2.4) pilot flows through fixed throttles and nozzle curtains f1(h) = h0 - h, f2(h) = h0 + h, with the
          compressibility of the spool-end chambers
    (2.5) spool  m x'' + k x' + c x + R_gd3 + R_tr3 = F_3 (p_y1 - p_y2) - P_oc
    main stage: four metering edges (P->A, A->T, P->B, B->T), each open by the underlap at null
    (2.6) cylinder chamber pressures with dead volumes and the rod-side area F_um
    (3.1) rod  z'' = a_bias + sum_j A_ij (F_j - P_eo,j + F_stop,j)   (A = diag(1/m) in prescribed-load mode,
          A = J M^-1 J^T from MuJoCo in the coupled mode: the rods are local states inside the sub-steps)
    (4.1)-(4.6) pump flow from the swashplate angle, supply-line continuity, regulator spool, control piston with
          the two-edge control-chamber pressure, plus a relief valve and pump leakage.

State layout (one flat float64 vector, see :mod:`exo_mj.hydraulics.layout`): 6 pump states, then 11 per drive.
All quantities SI; pressures are gauge (tank = 0 unless set otherwise).

The RHS also fills per-drive and global output arrays (forces, flows and the power terms of the energy ledger).
Power identities hold exactly at every evaluation: sum of the port powers p*Q at each node equals its compression
power p (V/beta) dp/dt plus the work on its moving walls, so the ledger closes to round-off when the integrator
accumulates these terms with its own quadrature weights.
"""

import math

import numpy as np
from numba import njit

# --- state layout -------------------------------------------------------------------------------------------
PS, XR, VR, Y, VY, PUY = 0, 1, 2, 3, 4, 5
NPUMP = 6
I_, PHI, OMG, PY1, PY2, XS, VS, PA, PB, Z, V = range(11)
NDRV = 11

# --- global parameters G[...] ---------------------------------------------------------------------------------
(G_RHO, G_BETA, G_PT, G_PCAV, G_DPLAM,
 G_QGEO, G_PLEAK, G_RSW, G_YMAX, G_GMAX,
 G_MR, G_BR, G_FR, G_CR, G_KR, G_LAPR, G_EPSR, G_XRSTOP, G_KBLEED,
 G_AUY, G_MUY, G_BUY, G_CUY, G_P0UY, G_PPO, G_VUY, G_KSTOPY,
 G_PRELIEF, G_KRELIEF, G_VLINE, G_BETALINE, G_KSTOPR,
 G_FIDELITY, G_COILMODE, NG) = range(35)

# --- per-drive parameters D[i, ...] ---------------------------------------------------------------------------
(D_R, D_L, D_CL, D_TAUC, D_KT, D_CARM, D_JA, D_BA, D_LF, D_LOC, D_KW, D_ANHD, D_KFSTOP,
 D_KAP, D_KC, D_H0, D_EPSH, D_VC, D_AS, D_MS, D_BS, D_CS, D_FCS, D_XSTOP, D_KSSTOP,
 D_KV, D_U0, D_EPSX, D_KFF, D_TAUV, D_PREF, D_XRATED, D_IN,
 D_AA, D_AB, D_V0A, D_V0B, D_STROKE, D_BV, D_FC, D_VF, D_CLEAK, D_KSTOP, D_BSTOP,
 D_KP, D_KVFF, D_ISAT, ND) = range(48)

# --- global inputs S[...] (may change between body steps) -----------------------------------------------------
# S_QLOAD: an ideal extra flow drawn from the supply line (m^3/s), for pump test benches
S_PSET, S_T0, S_QLOAD, NS = 0, 1, 2, 3

# --- per-drive inputs U[i, ...] -------------------------------------------------------------------------------
# reference z_ref(t) = c0 + c1 (t - t0) + a sin(w t + ph); load P_eo(t) = l0 + l1 (t - t0) + la sin(lw t + lph)
(U_C0, U_C1, U_A, U_W, U_PH, U_L0, U_L1, U_LA, U_LW, U_LPH, U_ABIAS, U_IBIAS, U_KPON, NU) = range(14)

# --- per-drive outputs O[i, ...] ------------------------------------------------------------------------------
(O_FNET, O_FP, O_FFRIC, O_FROD, O_QA, O_QB, O_QSUP, O_QPILOT, O_ID, O_ZREF, O_VREF,
 O_PUSE, O_PUSEPOS, O_PPA, O_PAT, O_PPB, O_PBT, O_PPILOT, O_PLEAK, O_PCOMP, O_PFRIC, NO) = range(22)
# --- global outputs OG[...] -----------------------------------------------------------------------------------
(OG_QPUMP, OG_QGEO, OG_GAMMA, OG_QREG, OG_QRELIEF,
 OG_PPUMP, OG_PCOMPSUP, OG_PRELIEF, OG_PREG, OG_PCOMPREG, OG_PLOAD, NOG) = range(12)
# Outputs that are powers (W); the integrators accumulate them with their own quadrature weights.
DRIVE_POWER_FIRST, DRIVE_POWER_END = O_PUSE, NO  # columns [first, end)
GLOBAL_POWER_FIRST, GLOBAL_POWER_END = OG_PPUMP, NOG


@njit(cache=True, inline="always")
def ssqrt(dp, dp_lam):
    """Signed square root, regularised: dp / (dp^2 + dp_lam^2)^(1/4). ~sign(dp) sqrt|dp| for |dp| >> dp_lam,
    linear (laminar) near zero. Units: sqrt(Pa)."""
    return dp / math.sqrt(math.sqrt(dp * dp + dp_lam * dp_lam))


@njit(cache=True, inline="always")
def spos(x, eps):
    """Smooth positive part 0.5 (x + sqrt(x^2 + eps^2))."""
    return 0.5 * (x + math.sqrt(x * x + eps * eps))


@njit(cache=True, inline="always")
def smooth_sign(v, v0):
    """Smoothed sign for Coulomb friction: v / sqrt(v^2 + v0^2) (~ tanh(v / v0), cheaper)."""
    return v / math.sqrt(v * v + v0 * v0)


@njit(cache=True, inline="always")
def floor_rate(p, dpdt, p_floor):
    """Cavitation floor: a pressure at or below the floor may not fall further."""
    if p <= p_floor and dpdt < 0.0:
        return 0.0
    return dpdt


@njit(cache=True, inline="always")
def rhs(t, y, G, S, D, U, A, dydt, O, OG):
    """dy/dt of the whole network, with every output.

    Args:
        t: time (s). y: state (6 + 11 n,). G: global parameters (NG,). S: global inputs (NS,).
        D: drive parameters (n, ND). U: drive inputs (n, NU). A: rod mobility matrix (n, n) in 1/kg.
        dydt: output derivative (6 + 11 n,). O: drive outputs (n, NO). OG: global outputs (NOG,).
    """
    return rhs_core(t, y, G, S, D, U, A, dydt, O, OG, True)


@njit(cache=True, fastmath={"contract", "arcp", "nsz", "reassoc"})
def rhs_core(t, y, G, S, D, U, A, dydt, O, OG, outputs):
    """:func:`rhs`; with ``outputs`` False only dydt and the rod force O[:, O_FROD] are written (the stage
    evaluations of the integrators need nothing else)."""
    n = D.shape[0]
    beta = G[G_BETA]
    pt = G[G_PT]
    pcav = G[G_PCAV]
    dpl = G[G_DPLAM]
    reduced = G[G_FIDELITY] > 0.5
    voltage = G[G_COILMODE] > 0.5
    ps = y[PS]
    t0 = S[S_T0]

    q_drives = 0.0
    # ---------------------------------------------------------------- drives: valve + cylinder force
    for i in range(n):
        b = NPUMP + NDRV * i
        d = D[i]
        u = U[i]
        cur = y[b + I_]
        phi = y[b + PHI]
        om = y[b + OMG]
        py1 = y[b + PY1]
        py2 = y[b + PY2]
        xs = y[b + XS]
        vs = y[b + VS]
        pa = y[b + PA]
        pb = y[b + PB]
        z = y[b + Z]
        v = y[b + V]

        # servo amplifier (Fig. 10): reference minus measured rod position -> demanded current
        zref = u[U_C0] + u[U_C1] * (t - t0)
        vref = u[U_C1]
        if u[U_A] != 0.0:  # the sine part only where there is one (trigonometry is a large share of the RHS)
            zref += u[U_A] * math.sin(u[U_W] * t + u[U_PH])
            vref += u[U_A] * u[U_W] * math.cos(u[U_W] * t + u[U_PH])
        i_d = u[U_IBIAS] + u[U_KPON] * (d[D_KP] * (zref - z) + d[D_KVFF] * vref)
        isat = d[D_ISAT]
        if i_d > isat:
            i_d = isat
        elif i_d < -isat:
            i_d = -isat

        # (2.1)-(2.2) coil
        if voltage:
            u_coil = d[D_R] * i_d
            back_emf = d[D_CL] * cur * om  # C_l dphi/dt with C_l = L (l_g/delta)^2 I_y
            dydt[b + I_] = (u_coil - d[D_R] * cur - back_emf) / d[D_L]
        else:
            dydt[b + I_] = (i_d - cur) / d[D_TAUC]

        # main stage metering edges (openings smoothed, underlap u0 at null)
        u0 = d[D_U0]
        ex = d[D_EPSX]
        o_pa = spos(u0 + xs, ex)
        o_bt = o_pa
        o_pb = spos(u0 - xs, ex)
        o_at = o_pb
        kv = d[D_KV]
        dp_pa = ps - pa
        dp_at = pa - pt
        dp_pb = ps - pb
        dp_bt = pb - pt
        # r = sqrt(dp^2 + dp_lam^2) serves both the regularised orifice law and the flow-force magnitude
        r_pa = math.sqrt(dp_pa * dp_pa + dpl * dpl)
        r_at = math.sqrt(dp_at * dp_at + dpl * dpl)
        r_pb = math.sqrt(dp_pb * dp_pb + dpl * dpl)
        r_bt = math.sqrt(dp_bt * dp_bt + dpl * dpl)
        q_pa = kv * o_pa * dp_pa / math.sqrt(r_pa)
        q_at = kv * o_at * dp_at / math.sqrt(r_at)
        q_pb = kv * o_pb * dp_pb / math.sqrt(r_pb)
        q_bt = kv * o_bt * dp_bt / math.sqrt(r_bt)

        if reduced:
            # reduced fidelity: first-order spool fitted to the full valve's step, quasi-static pilot
            tau = d[D_TAUV] * math.sqrt(d[D_PREF] / max(ps, 1.0e5))
            x_t = d[D_XRATED] * cur / d[D_IN]
            if x_t > d[D_XSTOP]:
                x_t = d[D_XSTOP]
            elif x_t < -d[D_XSTOP]:
                x_t = -d[D_XSTOP]
            dydt[b + XS] = (x_t - xs) / tau
            dydt[b + VS] = 0.0
            dydt[b + PHI] = 0.0
            dydt[b + OMG] = 0.0
            dydt[b + PY1] = 0.0
            dydt[b + PY2] = 0.0
            q_pilot = 1.4142135623730951 * d[D_KAP] * ssqrt(ps - pt, dpl)
            p_pilot = (ps - pt) * q_pilot
            p_comp_pilot = 0.0
        else:
            # (2.3) armature and flapper
            h = d[D_LF] * phi
            z_ct = d[D_LOC] * phi + xs
            p_oc = d[D_KW] * z_ct  # feedback-rod force (N)
            p_gd = d[D_ANHD] * (py1 - py2)  # nozzle jet force (N)
            m_stop = 0.0
            h0 = d[D_H0]
            if h > h0:
                m_stop = d[D_KFSTOP] * (h - h0) / d[D_LF]
            elif h < -h0:
                m_stop = d[D_KFSTOP] * (h + h0) / d[D_LF]
            torque = (d[D_KT] * cur - d[D_CARM] * phi - d[D_BA] * om - d[D_LF] * p_gd - d[D_LOC] * p_oc - m_stop)
            dydt[b + PHI] = om
            dydt[b + OMG] = torque / d[D_JA]
            # (2.4) pilot stage
            q01 = d[D_KAP] * ssqrt(ps - py1, dpl)
            q02 = d[D_KAP] * ssqrt(ps - py2, dpl)
            f1 = spos(h0 - h, d[D_EPSH])
            f2 = spos(h0 + h, d[D_EPSH])
            qn1 = d[D_KC] * f1 * ssqrt(py1 - pt, dpl)
            qn2 = d[D_KC] * f2 * ssqrt(py2 - pt, dpl)
            a_s = d[D_AS]
            v1 = d[D_VC] + a_s * xs
            v2 = d[D_VC] - a_s * xs
            dp1 = floor_rate(py1, beta / v1 * (q01 - qn1 - a_s * vs), pcav)
            dp2 = floor_rate(py2, beta / v2 * (q02 - qn2 + a_s * vs), pcav)
            dydt[b + PY1] = dp1
            dydt[b + PY2] = dp2
            # (2.5) spool: pilot pressure, feedback rod, damping, spring, flow force, friction, stops
            f_flow = d[D_KFF] * (o_pa * r_pa + o_bt * r_bt - o_pb * r_pb - o_at * r_at)
            f_stop = 0.0
            if xs > d[D_XSTOP]:
                f_stop = d[D_KSSTOP] * (xs - d[D_XSTOP])
            elif xs < -d[D_XSTOP]:
                f_stop = d[D_KSSTOP] * (xs + d[D_XSTOP])
            f_fric = d[D_FCS] * smooth_sign(vs, 1.0e-3)
            f_sp = (a_s * (py1 - py2) - p_oc - d[D_BS] * vs - d[D_CS] * xs - f_flow - f_fric - f_stop)
            dydt[b + XS] = vs
            dydt[b + VS] = f_sp / d[D_MS]
            q_pilot = q01 + q02
            # pilot losses: throttles, nozzles (to tank, full pressure) and the work on the spool ends
            p_pilot = ((ps - py1) * q01 + (ps - py2) * q02 + py1 * qn1 + py2 * qn2
                       + (py1 - py2) * a_s * vs)
            p_comp_pilot = py1 * v1 / beta * dp1 + py2 * v2 / beta * dp2

        # (2.6) cylinder chambers
        stroke = d[D_STROKE]
        zc = min(max(z, 0.0), stroke)
        va = d[D_V0A] + d[D_AA] * zc
        vb = d[D_V0B] + d[D_AB] * (stroke - zc)
        q_leak = d[D_CLEAK] * (pa - pb)
        dpa = floor_rate(pa, beta / va * (q_pa - q_at - q_leak - d[D_AA] * v), pcav)
        dpb = floor_rate(pb, beta / vb * (q_pb - q_bt + q_leak + d[D_AB] * v), pcav)
        dydt[b + PA] = dpa
        dydt[b + PB] = dpb

        # (3.1) forces on the rod: pressure force, viscous + smoothed Coulomb friction, end stops, external load
        f_p = pa * d[D_AA] - pb * d[D_AB]
        f_fr = d[D_BV] * v + d[D_FC] * smooth_sign(v, d[D_VF])
        f_es = 0.0
        if z > stroke:
            f_es = -d[D_KSTOP] * (z - stroke) - d[D_BSTOP] * v
        elif z < 0.0:
            f_es = -d[D_KSTOP] * z - d[D_BSTOP] * v
        load = u[U_L0] + u[U_L1] * (t - t0)
        if u[U_LA] != 0.0:
            load += u[U_LA] * math.sin(u[U_LW] * t + u[U_LPH])
        q_sup = q_pa + q_pb + q_pilot
        q_drives += q_sup
        o = O[i]
        o[O_FROD] = f_p - f_fr - load + f_es  # net force entering the rod equation
        dydt[b + Z] = v
        if not outputs:
            continue
        p_use = f_p * v
        o[O_FNET] = f_p - f_fr  # what the cylinder applies to the body (N, + extends)
        o[O_FP] = f_p
        o[O_FFRIC] = f_fr
        o[O_QA] = q_pa - q_at
        o[O_QB] = q_pb - q_bt
        o[O_QSUP] = q_sup
        o[O_QPILOT] = q_pilot
        o[O_ID] = i_d
        o[O_ZREF] = zref
        o[O_VREF] = vref
        # ledger (W)
        o[O_PUSE] = p_use
        o[O_PUSEPOS] = p_use if p_use > 0.0 else 0.0
        o[O_PPA] = dp_pa * q_pa
        o[O_PAT] = pa * q_at
        o[O_PPB] = dp_pb * q_pb
        o[O_PBT] = pb * q_bt
        o[O_PPILOT] = p_pilot
        o[O_PLEAK] = (pa - pb) * q_leak
        o[O_PCOMP] = p_comp_pilot + pa * va / beta * dpa + pb * vb / beta * dpb
        o[O_PFRIC] = f_fr * v

    # (3.1) rod accelerations: z_i'' = a_bias,i + sum_j A_ij F_rod,j
    for i in range(n):
        acc = U[i, U_ABIAS]
        for j in range(n):
            acc += A[i, j] * O[j, O_FROD]
        dydt[NPUMP + NDRV * i + V] = acc

    # ---------------------------------------------------------------- pump and regulator, (4.1)-(4.6)
    xr = y[XR]
    vr = y[VR]
    yy = y[Y]
    vy = y[VY]
    puy = y[PUY]
    # (4.2) swashplate angle from the control-piston position, (4.1) pump flow
    yc = min(max(yy, 0.0), G[G_YMAX])
    gamma = math.atan((G[G_YMAX] - yc) / G[G_RSW])
    q_geo = G[G_QGEO] * gamma / G[G_GMAX]
    q_pump = q_geo - G[G_PLEAK] * ps
    # (4.5) regulator spool: measuring piston against the set spring (preload P_n = p_set F_3.ogd)
    f_stop_r = 0.0
    if xr > G[G_XRSTOP]:
        f_stop_r = G[G_KSTOPR] * (xr - G[G_XRSTOP])
    elif xr < -G[G_XRSTOP]:
        f_stop_r = G[G_KSTOPR] * (xr + G[G_XRSTOP])
    f_r = (ps - pt) * G[G_FR] - S[S_PSET] * G[G_FR] - G[G_CR] * xr - G[G_BR] * vr - f_stop_r
    # control chamber: the two branches of the paper are the two metering edges of the regulator spool
    # (x_r > 0: supply -> chamber, de-stroke; x_r < 0: chamber -> tank, on-stroke), plus a bleed to tank
    q_in = G[G_KR] * spos(xr - G[G_LAPR], G[G_EPSR]) * ssqrt(ps - puy, dpl)
    q_out = G[G_KR] * spos(-xr - G[G_LAPR], G[G_EPSR]) * ssqrt(puy - pt, dpl)
    q_bleed = G[G_KBLEED] * ssqrt(puy - pt, dpl)
    vuy = G[G_VUY] + G[G_AUY] * yc
    dpuy = floor_rate(puy, beta / vuy * (q_in - q_out - q_bleed - G[G_AUY] * vy), pcav)
    # (4.6) control piston and swashplate
    f_stop_y = 0.0
    if yy > G[G_YMAX]:
        f_stop_y = G[G_KSTOPY] * (yy - G[G_YMAX])
    elif yy < 0.0:
        f_stop_y = G[G_KSTOPY] * yy
    f_y = (puy - pt) * G[G_AUY] - G[G_BUY] * vy - G[G_CUY] * yy - G[G_P0UY] - G[G_PPO] - f_stop_y
    # relief valve
    q_rv = G[G_KRELIEF] * spos(ps - G[G_PRELIEF], 1.0e4)
    # (4.3)-(4.4) supply-line continuity
    dps = floor_rate(ps, G[G_BETALINE] / G[G_VLINE] * (q_pump - q_drives - q_in - q_rv - S[S_QLOAD]), pcav)
    dydt[PS] = dps
    dydt[XR] = vr
    dydt[VR] = f_r / G[G_MR]
    dydt[Y] = vy
    dydt[VY] = f_y / G[G_MUY]
    dydt[PUY] = dpuy
    if not outputs:
        return 0
    OG[OG_QPUMP] = q_pump
    OG[OG_QGEO] = q_geo
    OG[OG_GAMMA] = gamma
    OG[OG_QREG] = q_in
    OG[OG_QRELIEF] = q_rv
    OG[OG_PPUMP] = ps * q_pump
    OG[OG_PCOMPSUP] = ps * G[G_VLINE] / G[G_BETALINE] * dps
    OG[OG_PRELIEF] = ps * q_rv
    # regulator losses: inlet edge, outlet edge and bleed to tank, work on the control piston
    OG[OG_PREG] = (ps - puy) * q_in + puy * q_out + puy * q_bleed + puy * G[G_AUY] * vy
    OG[OG_PCOMPREG] = puy * vuy / beta * dpuy
    OG[OG_PLOAD] = ps * S[S_QLOAD]
    return 0


# =============================================================================================================
# Integrators. They live in this module because numba's on-disk cache only tracks the source file of each
# function: kept apart, an edited rhs() could silently run inside a stale cached integrator.
#
# * advance_rk4 - the production method: classical RK4 with a fixed sub-step, all sub-steps of one body step
#   inside one compiled call, no Python and no allocation per sub-step.
# * advance_merson - Runge-Kutta-Merson with step-size control, the paper's method, used as the reference.
# Both integrate the outputs of rhs() with their own quadrature weights (the energy ledger and the impulse-averaged
# forces). Return codes: 0 ok, 1 non-finite state, 2 step-size underflow (Merson).
# =============================================================================================================

# Indices of pressure states floored at the cavitation limit, per drive (relative to the drive block).
_DRIVE_PRESSURES = (PY1, PY2, PA, PB)


@njit(cache=True)
def _clamp_pressures(y, n, pcav, clamps):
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
            idx = b + _DRIVE_PRESSURES[k]
            if y[idx] < pcav:
                y[idx] = pcav
                clamps[2 + 4 * i + k] += 1


@njit(cache=True, fastmath={"contract", "arcp", "nsz", "reassoc"})
def _accumulate(w, O, OG, avg, avg_g):
    """Add w * outputs to the running integrals."""
    n = O.shape[0]
    for i in range(n):
        for c in range(NO):
            avg[i, c] += w * O[i, c]
    for c in range(NOG):
        avg_g[c] += w * OG[c]


@njit(cache=True)
def _finish(span, avg, avg_g, ledger_d, ledger_g):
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
def _all_finite(y):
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
    clamps: int64 counters (see _clamp_pressures). Returns (t_end, code).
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
    for s in range(nsub):
        rhs(t, y, G, S, D, U, A, k1, O, OG)
        _accumulate(h / 6.0, O, OG, avg, avg_g)
        for k in range(ns):
            yt[k] = y[k] + 0.5 * h * k1[k]
        rhs(t + 0.5 * h, yt, G, S, D, U, A, k2, O, OG)
        _accumulate(h / 3.0, O, OG, avg, avg_g)
        for k in range(ns):
            yt[k] = y[k] + 0.5 * h * k2[k]
        rhs(t + 0.5 * h, yt, G, S, D, U, A, k3, O, OG)
        _accumulate(h / 3.0, O, OG, avg, avg_g)
        for k in range(ns):
            yt[k] = y[k] + h * k3[k]
        rhs(t + h, yt, G, S, D, U, A, k4, O, OG)
        _accumulate(h / 6.0, O, OG, avg, avg_g)
        for k in range(ns):
            y[k] += h / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
        t += h
        _clamp_pressures(y, n, pcav, clamps)
        if not _all_finite(y):
            return t, 1
    _finish(total, avg, avg_g, ledger_d, ledger_g)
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
    while t < t_end - 1e-15 * max(1.0, abs(t_end)):
        if h > hmax:
            h = hmax
        last = False
        if t + h >= t_end:
            h = t_end - t
            last = True
        rhs(t, y, G, S, D, U, A, k1, O1, OG1)
        for k in range(ns):
            yt[k] = y[k] + h / 3.0 * k1[k]
        rhs(t + h / 3.0, yt, G, S, D, U, A, k2, O, OG)
        for k in range(ns):
            yt[k] = y[k] + h / 6.0 * (k1[k] + k2[k])
        rhs(t + h / 3.0, yt, G, S, D, U, A, k3, O, OG)
        for k in range(ns):
            yt[k] = y[k] + h / 8.0 * (k1[k] + 3.0 * k3[k])
        rhs(t + 0.5 * h, yt, G, S, D, U, A, k4, O4, OG4)
        for k in range(ns):
            yt[k] = y[k] + h / 2.0 * (k1[k] - 3.0 * k3[k] + 4.0 * k4[k])
        rhs(t + h, yt, G, S, D, U, A, k5, O, OG)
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
            _accumulate(h / 6.0, O1, OG1, avg, avg_g)
            _accumulate(4.0 * h / 6.0, O4, OG4, avg, avg_g)
            _accumulate(h / 6.0, O, OG, avg, avg_g)
            for k in range(ns):
                y[k] += h / 6.0 * (k1[k] + 4.0 * k4[k] + k5[k])
            t = t_end if last else t + h
            _clamp_pressures(y, n, pcav, clamps)
            if not _all_finite(y):
                return t, h, 1
            stats[0] += 1
            fac = 0.9 * err ** (-0.2) if err > 1e-10 else 5.0
            h = h * min(5.0, max(0.2, fac))
        else:
            stats[1] += 1
            h = h * max(0.1, 0.9 * err ** (-0.2))
            if h < 1e-12:
                return t, h, 2
    _finish(span, avg, avg_g, ledger_d, ledger_g)
    return t, h, 0


# =============================================================================================================
# Rosenbrock-W integrator (ROS34PW2, Rang & Angermann 2005) with a block Jacobian - the production method.
#
# The network's stiff modes are local to each drive (the 10 kHz spool-on-pilot-oil mode, the 1.6 kHz coil, the
# pilot chambers) or to the pump; the drives meet only through the supply pressure and, in the coupled mode, the
# rod mobility A. W = I - gamma h J_b with J_b = the pump block, the 11 x 11 block of every drive (its rod row with
# the diagonal mobility A_ii only) and the supply-pressure column of the drives. ROS34PW2 keeps order 3 for *any*
# W (a W-method), so the dropped couplings and a Jacobian kept for several body steps cost no order, only the
# stability of the weak couplings left explicit (checked at start-up, see stability.py). Outputs (forces, ledger
# powers) are integrated with the trapezoidal rule on the sub-step end points, so the ledger identities still
# close to round-off.
# =============================================================================================================
FD_REL = 1.0e-6  # finite-difference probe of the Jacobian, relative to each state's natural scale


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
    rhs_core(t, y, G, S, D, U, A, f0, O, OG, False)
    frod0 = np.empty(n)  # 10 doubles once per Jacobian, not per sub-step
    for i in range(n):
        frod0[i] = O[i, O_FROD]
    for k in range(ns):
        yp[k] = y[k]
    dlt = FD_REL * max(abs(y[PS]), scale[PS])
    yp[PS] = y[PS] + dlt
    rhs_core(t, yp, G, S, D, U, A, fp, O, OG, False)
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
        rhs_core(t, yp, G, S, D, U, A, fp, O, OG, False)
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
    into Wd (n, 11, 11), transposed (Wd[i, c, r] = (W_i^-1)[r, c]). Explicit inverses make each stage's solve a few
    small matrix-vector products."""
    n = Jd.shape[0]
    w = np.empty((NDRV, NDRV))
    wp = np.empty((NPUMP, NPUMP))
    for r in range(NPUMP):
        for c in range(NPUMP):
            wp[r, c] = -gh * Jp[r, c]
        wp[r, r] += 1.0
    _invert(wp, Wp)
    for i in range(n):
        for r in range(NDRV):
            for c in range(NDRV):
                w[r, c] = -gh * Jd[i, r, c]
            w[r, r] += 1.0
        _invert(w, Wd[i])
        for r in range(NDRV):  # stored transposed for _solve_w's column form
            for c in range(r):
                tmp = Wd[i, r, c]
                Wd[i, r, c] = Wd[i, c, r]
                Wd[i, c, r] = tmp


@njit(cache=True, fastmath={"contract", "arcp", "nsz", "reassoc"})
def _solve_w(gh, Wp, Wd, Jc, x, tmp):
    """x <- W^-1 x for the block lower-triangular W (pump block first, then the drives with the p_s column).
    Wp, Wd: the inverted blocks from invert_w; tmp: (11,) scratch."""
    n = Wd.shape[0]
    for r in range(NPUMP):
        s = 0.0
        for c in range(NPUMP):
            s += Wp[r, c] * x[c]
        tmp[r] = s
    for r in range(NPUMP):
        x[r] = tmp[r]
    dps = gh * x[PS]
    for i in range(n):
        b = NPUMP + NDRV * i
        for r in range(NDRV):
            x[b + r] += dps * Jc[i, r]
        # column form on the transposed inverse (rows of Wd[i] are columns of W^-1): contiguous axpys
        for r in range(NDRV):
            tmp[r] = 0.0
        for c in range(NDRV):
            xc = x[b + c]
            for r in range(NDRV):
                tmp[r] += Wd[i, c, r] * xc
        for r in range(NDRV):
            x[b + r] = tmp[r]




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


@njit(cache=True, fastmath={"contract", "arcp", "nsz", "reassoc"})
def advance_rosw(t, y, h, nsub, G, S, D, U, A, work, O, OG, avg, avg_g, ledger_d, ledger_g, clamps, Wp, Wd, Jc, tmp):
    """Advance y in place by nsub sub-steps of ROS34PW2 in transformed form (Hairer-Wanner IV.7; the tableau
    ROSW_* is compiled in as constants):
    W u_i = gamma h f(t + c_i h, y + sum_j a_ij u_j) + gamma sum_j c_ij u_j,  y+ = y + sum_j m_j u_j,
    W^-1 = (I - gamma h J_b)^-1 from invert_w (Wp, Wd), Jc the drives' supply-pressure column, tmp (11,) scratch.
    Outputs with the trapezoidal rule on the sub-step end points.

    work: (6, nstate) scratch (the four stages in rows 0..3). Returns (t_end, code).
    """
    n = D.shape[0]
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
    m0, m1, m2, m3 = ROSW_M[0], ROSW_M[1], ROSW_M[2], ROSW_M[3]
    t1, t2, t3 = ROSW_NODES[1] * h, ROSW_NODES[2] * h, ROSW_NODES[3] * h
    avg[:, :] = 0.0
    avg_g[:] = 0.0
    pcav = G[G_PCAV]
    rhs(t, y, G, S, D, U, A, f, O, OG)
    _accumulate(0.5 * h, O, OG, avg, avg_g)
    for s in range(nsub):
        for k in range(ns):
            u0[k] = gh * f[k]
        _solve_w(gh, Wp, Wd, Jc, u0, tmp)
        for k in range(ns):
            yt[k] = y[k] + a10 * u0[k]
        rhs_core(t + t1, yt, G, S, D, U, A, f, O, OG, False)
        for k in range(ns):
            u1[k] = gh * f[k] + c10 * u0[k]
        _solve_w(gh, Wp, Wd, Jc, u1, tmp)
        for k in range(ns):
            yt[k] = y[k] + a20 * u0[k] + a21 * u1[k]
        rhs_core(t + t2, yt, G, S, D, U, A, f, O, OG, False)
        for k in range(ns):
            u2[k] = gh * f[k] + c20 * u0[k] + c21 * u1[k]
        _solve_w(gh, Wp, Wd, Jc, u2, tmp)
        for k in range(ns):
            yt[k] = y[k] + a30 * u0[k] + a31 * u1[k] + a32 * u2[k]
        rhs_core(t + t3, yt, G, S, D, U, A, f, O, OG, False)
        for k in range(ns):
            u3[k] = gh * f[k] + c30 * u0[k] + c31 * u1[k] + c32 * u2[k]
        _solve_w(gh, Wp, Wd, Jc, u3, tmp)
        for k in range(ns):
            y[k] += m0 * u0[k] + m1 * u1[k] + m2 * u2[k] + m3 * u3[k]
        t += h
        _clamp_pressures(y, n, pcav, clamps)
        if not _all_finite(y):
            return t, 1
        rhs(t, y, G, S, D, U, A, f, O, OG)
        _accumulate(0.5 * h if s == nsub - 1 else h, O, OG, avg, avg_g)
    _finish(h * nsub, avg, avg_g, ledger_d, ledger_g)
    return t, 0
