"""The hydraulic network's right-hand side, compiled with numba: pump + regulator + N servo valves + N cylinders.

Equations in the paper's numbering (Borovin, Kostyuk, Seet 2004), one compiled function per component in
:mod:`exo_mj.hydraulics.components` (the drives) and :mod:`exo_mj.hydraulics.pump_components` (the pump):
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
    at every cylinder chamber: a make-up check valve from the return line and a port (shock) relief valve to it,
          both quasi-static poppets (components.makeup_valves, port_relief_valves).
    A drive's valve is the paper's nozzle-flapper valve (above) or another type of
    :data:`exo_mj.hydraulics.valves.VALVE_TYPES`, chosen by ``G[G_VALVE]`` (one dispatch branch per type below).

State layout (one flat float64 vector, see :mod:`exo_mj.hydraulics.layout`): 6 pump states, then 11 per drive.
All quantities SI; pressures are gauge (tank = 0 unless set otherwise).

The RHS also fills per-drive and global output arrays (forces, flows and the power terms of the energy ledger).
Power identities hold exactly at every evaluation: sum of the port powers p*Q at each node equals its compression
power p (V/beta) dp/dt plus the work on its moving walls, so the ledger closes to round-off when the integrator
accumulates these terms with its own quadrature weights.

The integrators are in :mod:`exo_mj.hydraulics.rk` (RK4, RK-Merson) and :mod:`exo_mj.hydraulics.rosw`
(ROS34PW2), behind one interface in :mod:`exo_mj.hydraulics.integrators`. For the modules written against the
single-file model, this module still re-exports the layout, the primitives and (lazily) the integrator kernels.
"""

import math

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from exo_mj.hydraulics.components import (  # noqa: F401 (floor_rate, smooth_sign, spos, ssqrt: re-exported)
    NROW, R_AREF, R_F, R_FFR, R_FP, R_FROD, R_ID, R_LOAD, R_PCOMPP, R_PPILOT, R_QAT, R_QBT, R_QLEAK, R_QPA, R_QPB, R_U,
    R_QPILOT, R_QSUP, R_VA, R_VB, R_VREF, R_Y, R_ZREF, W, amplifier_par, armature, armature_par, chambers_par, coil,
    coil_par, cylinder_chambers, edges_par, external_load, floor_rate, load_par, makeup_par, makeup_valves,
    metering_edges, pack_lanes, pilot_par, pilot_power, pilot_stage, port_relief_par, port_relief_valves, reduced_par,
    reduced_valve, reference, reference_par, rod_accelerations, rod_forces, rod_par, servo_amplifier, smooth_sign,
    spool, spool_par, spos, ssqrt)
from exo_mj.hydraulics.pump_components import (
    control_chamber, control_piston, regulator_spool, relief_valve, supply_line, swashplate_pump)
from exo_mj.hydraulics.layout import *  # noqa: F403 (the layout constants, re-exported)
from exo_mj.hydraulics.layout import (
    D_AA, D_AB, G_AUY, G_BETA, G_BETALINE, G_COILMODE, G_DPLAM, G_FIDELITY, G_MKUP, G_MR, G_MUY, G_PCAV, G_PRV, G_PT,
    G_VALVE, G_VLINE,
    I_, NDRV, NPUMP, O_FFRIC, O_FNET, O_FP, O_FROD, O_ID, O_PAT, O_PBT, O_PCOMP, O_PFRIC, O_PLEAK, O_PMU, O_PPA, O_PPB,
    O_PPILOT, O_PPR, O_PUSE, O_PUSEPOS, O_QA, O_QB, O_QMUA, O_QMUB, O_QPRA, O_QPRB,
    O_QPILOT, O_QSUP, O_VREF, O_ZREF, OG_GAMMA, OG_PCOMPREG, OG_PCOMPSUP, OG_PLOAD, OG_PPUMP,
    OG_PREG, OG_PRELIEF, OG_QGEO, OG_QPUMP, OG_QREG, OG_QRELIEF, OMG, PA, PB, PHI, PS, PUY, PY1, PY2, S_QLOAD, S_T0, V,
    VR, VS, VY, XR, XS, Y, Z)
from exo_mj.hydraulics.valves.direct_drive import direct_drive_valve  # compiled on its own, called (see there)

# rhs_lanes' ``outputs`` flag as its callers pass it: FLAG[1] / FLAG[0], a value read at run time, not the literal
# True / False. numba compiles a function once per literal argument value, and rhs_lanes takes ~20 s of CPU to
# compile; the flag only selects the scalar output passes, so the branch costs nothing measurable.
FLAG = np.array([False, True])
ON, OFF = 1, 0

# The fastmath flags of the right-hand side and of the integrators' inner loops (the components inline into
# rhs_lanes and compile with its flags).
FASTMATH = {"contract", "arcp", "nsz", "reassoc"}


@intrinsic
def borrowed(typingctx, arr):
    """A view of the array arr (same data, shape and strides) that carries no reference count: its meminfo and
    parent are NULL. numba increments and decrements the count of every array argument at a function's entry and
    exits, an atomic instruction each (~28 per right-hand side, ~0.2 us of ~1.7); on a NULL meminfo these are a
    null test. For the arrays a kernel hands to its callees many times per call (the stages' right-hand sides and
    W-solves, the lane block in rhs_lanes): the view must not outlive arr, nor be returned to Python or stored."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, sig, args):
        src = context.make_array(arr)(context, builder, value=args[0])
        view = context.make_array(arr)(context, builder)
        view.meminfo = cgutils.get_null_value(view.meminfo.type)
        view.parent = cgutils.get_null_value(view.parent.type)
        view.nitems = src.nitems
        view.itemsize = src.itemsize
        view.data = src.data
        view.shape = src.shape
        view.strides = src.strides
        return view._getvalue()

    return arr(arr), codegen


@njit(cache=True, inline="always")
def lane_block_size(n):
    """Length (float64 entries) of the lane block X of n drives: the rows of lanes of every block of W drives
    (components' module docstring), then the n net rod forces in drive order (contiguous, for the rod equation)."""
    return ((n + W - 1) // W) * NROW * W + n


@njit(cache=True, inline="always")
def rhs(t, y, G, S, D, U, A, dydt, O, OG):
    """dy/dt of the whole network, with every output.

    Args:
        t: time (s). y: state (6 + 11 n,). G: global parameters (NG,). S: global inputs (NS,).
        D: drive parameters (n, ND). U: drive inputs (n, NU). A: rod mobility matrix (n, n) in 1/kg.
        dydt: output derivative (6 + 11 n,). O: drive outputs (n, NO). OG: global outputs (NOG,).
    """
    return rhs_core(t, y, G, S, D, U, A, dydt, O, OG, FLAG[ON])


@njit(cache=True)
def rhs_core(t, y, G, S, D, U, A, dydt, O, OG, outputs):
    """:func:`rhs`; with ``outputs`` False only dydt and the rod force O[:, O_FROD] are written. Packs D and U into
    a lane block on every call: the integrators pack once per call and evaluate :func:`rhs_lanes`."""
    X = np.empty(lane_block_size(D.shape[0]))
    pack_lanes(D, U, X)
    return rhs_lanes(t, y, G, S, D, U, A, dydt, O, OG, outputs, X)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def rhs_lanes(t, y, G, S, D, U, A, dydt, O, OG, outputs, X):
    """:func:`rhs_core` on the lane block X, into which :func:`exo_mj.hydraulics.components.pack_lanes` has
    written D and U (X is also the scratch of the evaluation).

    Per block of W drives: (1) a scalar pass copies the drive states into their rows and computes the amplifier
    reference and the external load (the trigonometry); (2) one loop over the lanes evaluates every drive
    equation, vectorised by the compiler (no runtime calls, branches as selects, the parameters through the
    components' readers; the numpy error model drops the division-by-zero checks that would cut it into blocks);
    (3) a scalar pass adds the make-up and port relief valves, writes dydt and the outputs and sums the supply
    flow in drive order. Then the rod accelerations and the pump. The direct-drive valve's loop stays scalar (its
    component is a call).
    """
    n = D.shape[0]
    X = borrowed(X)  # its per-group views below without reference counts (the caller holds X)
    beta = G[G_BETA]
    pt = G[G_PT]
    pcav = G[G_PCAV]
    dpl = G[G_DPLAM]
    valve = G[G_VALVE]  # the code of exo_mj.hydraulics.valves.VALVE_TYPES (a float: 0.0, 1.0, ...)
    no_pilot = G[G_FIDELITY] > 0.5 or valve > 0.5  # the branch without the full pilot stage
    voltage = G[G_COILMODE] > 0.5
    mk = makeup_par(G)
    p_open = pt - mk[0] if G[G_MKUP] > 0.5 else -math.inf  # a chamber below it opens its make-up valve (Pa)
    pr = port_relief_par(G)
    p_relief = pt + pr[0] if G[G_PRV] > 0.5 else math.inf  # a chamber above it opens its port relief valve (Pa)
    ps = y[PS]
    t0 = S[S_T0]

    q_drives = 0.0
    fo = (n + W - 1) // W * (NROW * W)  # the rod forces in drive order after the lane rows (lane_block_size)
    # ---------------------------------------------------------------- drives: valve + cylinder force
    for blk in range((n + W - 1) // W):
        i0 = blk * W
        o = blk * (NROW * W)  # the compiler sees o, and so every index below, >= 0: no negative-index checks
        m = min(W, n - i0)
        nl = (m + 3) // 4 * 4  # whole groups of 4 lanes: no scalar remainder
        _gather(t, t0, y, X, o, i0, m, nl)
        if not no_pilot:  # the paper's nozzle-flapper valve, full level
            for jj in range(nl):
                j = o + jj
                rates, extra = _drive_full(ps, pt, dpl, beta, pcav, voltage, _lane_state(X, j), amplifier_par(X, j),
                                           coil_par(X, j), edges_par(X, j), armature_par(X, j), pilot_par(X, j),
                                           spool_par(X, j), chambers_par(X, j), rod_par(X, j))
                _lane_store(X, j, rates, extra)
        elif valve == 1.0:  # direct drive: force-motor current and spool (a third type: elif valve == 2.0)
            for jj in range(m):
                j = o + jj
                rates, extra = _drive_direct(ps, pt, dpl, beta, pcav, voltage, _lane_state(X, j),
                                             amplifier_par(X, j), coil_par(X, j), edges_par(X, j), D[i0 + jj],
                                             chambers_par(X, j), rod_par(X, j))
                _lane_store(X, j, rates, extra)
        else:  # the nozzle-flapper valve at the reduced level
            for jj in range(nl):
                j = o + jj
                rates, extra = _drive_reduced(ps, pt, dpl, beta, pcav, voltage, _lane_state(X, j),
                                              amplifier_par(X, j), coil_par(X, j), edges_par(X, j),
                                              reduced_par(X, j), chambers_par(X, j), rod_par(X, j))
                _lane_store(X, j, rates, extra)
        q_drives += _scatter(ps, pt, beta, pcav, p_open, mk, p_relief, pr, outputs, X, o, i0, m, fo, y, dydt, O)

    rod_accelerations(n, U, A, X[fo:fo + n], dydt)

    # ---------------------------------------------------------------- pump and regulator, (4.1)-(4.6)
    xr = y[XR]
    vr = y[VR]
    yy = y[Y]
    vy = y[VY]
    puy = y[PUY]
    yc, gamma, q_geo, q_pump = swashplate_pump(ps, yy, G)
    f_r = regulator_spool(xr, vr, ps, pt, S, G)
    dpuy, q_in, q_out, q_bleed, vuy = control_chamber(ps, pt, puy, xr, yc, vy, beta, pcav, dpl, G)
    f_y = control_piston(yy, vy, puy, pt, G)
    q_rv = relief_valve(ps, G)
    dps = supply_line(ps, q_pump, q_drives, q_in, q_rv, S[S_QLOAD], G)
    dydt[PS] = dps
    dydt[XR] = vr
    dydt[VR] = f_r / G[G_MR]  # (4.5) regulator spool
    dydt[Y] = vy
    dydt[VY] = f_y / G[G_MUY]  # (4.6) control piston
    dydt[PUY] = dpuy
    if outputs:
        _global_outputs(OG, S, G, ps, puy, vy, beta, q_pump, q_geo, gamma, q_in, q_out, q_bleed, q_rv, vuy, dps,
                        dpuy)
    return 0


@njit(cache=True, inline="always")
def _gather(t, t0, y, X, o, i0, m, nl):
    """Pass (1) of rhs_lanes for the block at o (drives i0 .. i0 + m - 1, nl lanes): states into their rows, the
    reference (its sine once per distinct argument) and the external load. Unused lanes copy the first drive.
    Per group of 4 lanes on a view from the group's first lane: every index is then a small constant plus the lane,
    which the compiler sees as non-negative (no negative-index select per store)."""
    last = math.nan
    s = 0.0
    c = 0.0
    for g in range(nl // 4):
        L = X[o + 4 * g:]
        for jl in range(4):
            jj = 4 * g + jl
            i = i0 + jj if jj < m else i0
            b = NPUMP + NDRV * i
            for k in range(NDRV):
                L[jl + W * (R_Y + k)] = y[b + k]
            zref, vref, amp, w, arg = reference(t, t0, reference_par(L, jl))
            aref = L[jl + W * (R_U + U_C2)]
            if amp != 0.0:
                if arg != last:  # drives with the same frequency and phase share the sine
                    s = math.sin(arg)
                    c = math.cos(arg)
                    last = arg
                zref += amp * s
                vref += amp * w * c
                aref -= amp * w * w * s
            L[jl + W * R_ZREF] = zref
            L[jl + W * R_VREF] = vref
            L[jl + W * R_AREF] = aref
            L[jl + W * R_LOAD] = external_load(t, t0, load_par(L, jl))


@njit(cache=True, inline="always")
def _lane_state(X, j):
    """The lane's 11 drive states and its reference position, velocity and external load (from pass 1)."""
    return (X[j + W * (R_Y + I_)], X[j + W * (R_Y + PHI)], X[j + W * (R_Y + OMG)], X[j + W * (R_Y + PY1)],
            X[j + W * (R_Y + PY2)], X[j + W * (R_Y + XS)], X[j + W * (R_Y + VS)], X[j + W * (R_Y + PA)],
            X[j + W * (R_Y + PB)], X[j + W * (R_Y + Z)], X[j + W * (R_Y + V)], X[j + W * R_ZREF],
            X[j + W * R_VREF], X[j + W * R_LOAD])


@njit(cache=True, inline="always")
def _lane_store(X, j, rates, extra):
    """Write the lane's valve rates (dI, dphi, domega, dp_y1, dp_y2, dx_s, dv_s) and what _drive_back returns."""
    X[j + W * (R_F + I_)] = rates[0]
    X[j + W * (R_F + PHI)] = rates[1]
    X[j + W * (R_F + OMG)] = rates[2]
    X[j + W * (R_F + PY1)] = rates[3]
    X[j + W * (R_F + PY2)] = rates[4]
    X[j + W * (R_F + XS)] = rates[5]
    X[j + W * (R_F + VS)] = rates[6]
    X[j + W * (R_F + PA)] = extra[0]
    X[j + W * (R_F + PB)] = extra[1]
    X[j + W * (R_F + Z)] = extra[2]
    X[j + W * (R_F + V)] = 0.0  # rod_accelerations writes dydt there
    X[j + W * R_FROD] = extra[3]
    X[j + W * R_QSUP] = extra[4]
    X[j + W * R_QPILOT] = extra[5]
    X[j + W * R_PPILOT] = extra[6]
    X[j + W * R_PCOMPP] = extra[7]
    X[j + W * R_FP] = extra[8]
    X[j + W * R_FFR] = extra[9]
    X[j + W * R_QPA] = extra[10]
    X[j + W * R_QAT] = extra[11]
    X[j + W * R_QPB] = extra[12]
    X[j + W * R_QBT] = extra[13]
    X[j + W * R_QLEAK] = extra[14]
    X[j + W * R_VA] = extra[15]
    X[j + W * R_VB] = extra[16]
    X[j + W * R_ID] = extra[17]


@njit(cache=True, inline="always")
def _drive_back(beta, pcav, st, edges, q_pilot, p_pilot, p_comp_pilot, i_d, chambers, rod):
    """The lane's cylinder chambers (without make-up valves) and rod forces: the tuple _lane_store writes."""
    pa, pb, z, v, load = st[7], st[8], st[9], st[10], st[13]
    q_pa, q_at, q_pb, q_bt = edges[6], edges[7], edges[8], edges[9]
    dpa, dpb, va, vb, q_leak = cylinder_chambers(pa, pb, z, v, q_pa, q_at, q_pb, q_bt, beta, pcav, chambers)
    f_p, f_fr, f_es = rod_forces(z, v, pa, pb, rod)
    frod = f_p - f_fr - load + f_es  # net force entering the rod equation
    return (dpa, dpb, v, frod, q_pa + q_pb + q_pilot, q_pilot, p_pilot, p_comp_pilot, f_p, f_fr, q_pa, q_at, q_pb,
            q_bt, q_leak, va, vb, i_d)


@njit(cache=True, inline="always")
def _drive_full(ps, pt, dpl, beta, pcav, voltage, st, amp, coil_p, edge_p, arm_p, pil_p, spool_p, chambers, rod):
    """One lane, the paper's nozzle-flapper valve at the full level: (2.1)-(2.6), (3.1). st: _lane_state; the
    rest the components' parameter tuples. Returns (rates, extra) for _lane_store."""
    cur, phi, om, py1, py2, xs, vs, pa, pb, z, v, zref, vref, load = st
    i_d = servo_amplifier(z, zref, vref, amp)
    dcur = coil(voltage, i_d, cur, om, coil_p)
    edges = metering_edges(ps, pt, pa, pb, xs, dpl, edge_p)
    o_pa, o_pb, r_pa, r_at, r_pb, r_bt, q_pa, q_at, q_pb, q_bt = edges
    domg, h, h0, p_oc = armature(cur, phi, om, xs, py1, py2, arm_p)
    dp1, dp2, a_s, q01, q02, qn1, qn2, v1, v2 = pilot_stage(ps, pt, py1, py2, h, h0, xs, vs, beta, pcav, dpl, pil_p)
    dvs = spool(xs, vs, py1, py2, a_s, p_oc, o_pa, o_pb, r_pa, r_at, r_pb, r_bt, spool_p)
    p_pilot, p_comp_pilot = pilot_power(ps, py1, py2, vs, a_s, q01, q02, qn1, qn2, v1, v2, dp1, dp2, beta)
    extra = _drive_back(beta, pcav, st, edges, q01 + q02, p_pilot, p_comp_pilot, i_d, chambers, rod)
    return (dcur, om, domg, dp1, dp2, vs, dvs), extra


@njit(cache=True, inline="always")
def _drive_reduced(ps, pt, dpl, beta, pcav, voltage, st, amp, coil_p, edge_p, red_p, chambers, rod):
    """One lane, the nozzle-flapper valve at the reduced level (first-order spool, quasi-static pilot)."""
    cur, phi, om, py1, py2, xs, vs, pa, pb, z, v, zref, vref, load = st
    i_d = servo_amplifier(z, zref, vref, amp)
    dcur = coil(voltage, i_d, cur, om, coil_p)
    edges = metering_edges(ps, pt, pa, pb, xs, dpl, edge_p)
    dxs, q_pilot, p_pilot = reduced_valve(ps, pt, cur, xs, dpl, red_p)
    extra = _drive_back(beta, pcav, st, edges, q_pilot, p_pilot, 0.0, i_d, chambers, rod)
    return (dcur, 0.0, 0.0, 0.0, 0.0, dxs, 0.0), extra


@njit(cache=True, inline="always")
def _drive_direct(ps, pt, dpl, beta, pcav, voltage, st, amp, coil_p, edge_p, d, chambers, rod):
    """One lane, the direct-drive valve (its component takes the drive's row d of D; a call, not vectorised)."""
    cur, phi, om, py1, py2, xs, vs, pa, pb, z, v, zref, vref, load = st
    i_d = servo_amplifier(z, zref, vref, amp)
    edges = metering_edges(ps, pt, pa, pb, xs, dpl, edge_p)
    o_pa, o_pb, r_pa, r_at, r_pb, r_bt, q_pa, q_at, q_pb, q_bt = edges
    dcur, dvs = direct_drive_valve(i_d, cur, xs, vs, o_pa, o_pb, r_pa, r_at, r_pb, r_bt, d)
    extra = _drive_back(beta, pcav, st, edges, 0.0, 0.0, 0.0, i_d, chambers, rod)
    return (dcur, 0.0, 0.0, 0.0, 0.0, vs, dvs), extra


@njit(cache=True, inline="always")
def _scatter(ps, pt, beta, pcav, p_open, mk, p_relief, pr, outputs, X, o, i0, m, fo, y, dydt, O):
    """Pass (3) of rhs_lanes for the block at o (drives i0 .. i0 + m - 1): the make-up valves where a chamber is
    below p_open (Pa), the port relief valves where one is above p_relief (Pa), dydt, the rod forces O[:, O_FROD]
    and X[fo + i] and (outputs) the rows of O. Returns the block's supply flow (m^3/s). Calls nothing with a
    branch that takes an array inside its loop (see components: the readers)."""
    q_drives = 0.0
    for jj in range(m):
        j = o + jj
        i = i0 + jj
        b = NPUMP + NDRV * i
        pa = y[b + PA]
        pb = y[b + PB]
        v = y[b + V]
        dpa = X[j + W * (R_F + PA)]
        dpb = X[j + W * (R_F + PB)]
        q_mua = 0.0
        q_mub = 0.0
        if pa < p_open or pb < p_open:
            dpa, dpb, q_mua, q_mub = makeup_valves(pa, pb, pt, X[j + W * R_VA], X[j + W * R_VB], dpa, dpb,
                                                   X[j + W * R_QPA], X[j + W * R_QAT], X[j + W * R_QPB],
                                                   X[j + W * R_QBT], X[j + W * R_QLEAK], v, beta, pcav,
                                                   X[j + W * D_AA], X[j + W * D_AB], mk)
        q_pra = 0.0
        q_prb = 0.0
        if pa > p_relief or pb > p_relief:
            dpa, dpb, q_pra, q_prb = port_relief_valves(pa, pb, pt, X[j + W * R_VA], X[j + W * R_VB], dpa, dpb,
                                                        X[j + W * R_QPA], X[j + W * R_QAT], X[j + W * R_QPB],
                                                        X[j + W * R_QBT], X[j + W * R_QLEAK], v, beta, pcav,
                                                        X[j + W * D_AA], X[j + W * D_AB], pr)
        for k in range(NDRV):
            dydt[b + k] = X[j + W * (R_F + k)]
        dydt[b + PA] = dpa
        dydt[b + PB] = dpb
        O[i, O_FROD] = X[j + W * R_FROD]
        X[fo + i] = X[j + W * R_FROD]
        q_sup = X[j + W * R_QSUP]
        q_drives += q_sup
        if outputs:
            _drive_outputs(O, i, ps, pa, pb, v, beta, X[j + W * R_FP], X[j + W * R_FFR], X[j + W * R_QPA],
                           X[j + W * R_QAT], X[j + W * R_QPB], X[j + W * R_QBT], q_sup, X[j + W * R_QPILOT],
                           X[j + W * R_ID], X[j + W * R_ZREF], X[j + W * R_VREF], X[j + W * R_PPILOT],
                           X[j + W * R_QLEAK], X[j + W * R_PCOMPP], X[j + W * R_VA], X[j + W * R_VB], dpa, dpb,
                           q_mua, q_mub, q_pra, q_prb)
    return q_drives


@njit(cache=True, inline="always")
def _drive_outputs(O, i, ps, pa, pb, v, beta, f_p, f_fr, q_pa, q_at, q_pb, q_bt, q_sup, q_pilot, i_d, zref, vref,
                   p_pilot, q_leak, p_comp_pilot, va, vb, dpa, dpb, q_mua, q_mub, q_pra, q_prb):
    """Drive i's row of O: forces (N), flows (m^3/s), demanded current and reference, and the ledger powers (W).
    Without branches (a select for the positive part): it takes O (see components: the readers).

    Make-up valves: the oil they take from the return line enters the chamber with the power p q_mu; the ledger
    books -(p_a q_mu,a + p_b q_mu,b): their throttling (p_t - p) q_mu less the p_t q_mu they take back from the
    return line, which the meter-out edges' p q_out booked as lost (equal to the throttling for p_t = 0).
    Port relief valves: the oil they vent leaves the chamber with the power p q_pr, booked as lost like the
    meter-out edges' p q_out: their throttling (p - p_t) q_pr and the p_t q_pr it carries into the return line."""
    p_use = f_p * v
    O[i, O_FNET] = f_p - f_fr  # what the cylinder applies to the body (N, + extends)
    O[i, O_FP] = f_p
    O[i, O_FFRIC] = f_fr
    O[i, O_QA] = q_pa - q_at
    O[i, O_QB] = q_pb - q_bt
    O[i, O_QSUP] = q_sup
    O[i, O_QPILOT] = q_pilot
    O[i, O_ID] = i_d
    O[i, O_ZREF] = zref
    O[i, O_VREF] = vref
    # ledger (W)
    O[i, O_PUSE] = p_use
    O[i, O_PUSEPOS] = max(p_use, 0.0)
    O[i, O_PPA] = (ps - pa) * q_pa
    O[i, O_PAT] = pa * q_at
    O[i, O_PPB] = (ps - pb) * q_pb
    O[i, O_PBT] = pb * q_bt
    O[i, O_PPILOT] = p_pilot
    O[i, O_PLEAK] = (pa - pb) * q_leak
    O[i, O_PCOMP] = p_comp_pilot + pa * va / beta * dpa + pb * vb / beta * dpb
    O[i, O_PFRIC] = f_fr * v
    O[i, O_QMUA] = q_mua
    O[i, O_QMUB] = q_mub
    O[i, O_PMU] = -(pa * q_mua + pb * q_mub)
    O[i, O_QPRA] = q_pra
    O[i, O_QPRB] = q_prb
    O[i, O_PPR] = pa * q_pra + pb * q_prb


@njit(cache=True, inline="always")
def _global_outputs(OG, S, G, ps, puy, vy, beta, q_pump, q_geo, gamma, q_in, q_out, q_bleed, q_rv, vuy, dps, dpuy):
    """The global outputs OG: pump, regulator and relief flows (m^3/s), swashplate angle (rad), ledger powers (W)."""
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


# The integrator kernels used to live here; their old names resolve lazily (importing rk/rosw here at the top would
# be circular: both import rhs from this module).
_MOVED = {"rk": ("advance_rk4", "advance_merson"),
          "rosw": ("advance_rosw", "block_jacobian", "invert_w", "FD_REL", "ROSW_GAMMA", "ROSW_ALPHA", "ROSW_GAMMAS",
                   "ROSW_B", "ROSW_A", "ROSW_C", "ROSW_M", "ROSW_NODES")}


def __getattr__(name):
    for module, names in _MOVED.items():
        if name in names:
            import importlib

            return getattr(importlib.import_module(f"exo_mj.hydraulics.{module}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
