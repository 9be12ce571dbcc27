"""Compiled per-step kernels of the body-hydraulics coupling (numba, no allocation).

This module imports neither MuJoCo nor the hydraulics: ``exo_mj.coupling`` passes the MjModel/MjData arrays (numpy
views, used in place) and the hydraulic arrays in, with the constant index arrays packed into one int64 layout
array (:func:`make_layout`; one argument instead of a dozen, since numba's call overhead grows by ~65 ns per array
argument). Each kernel does in one call what a handful of numpy operations did before.

Units: SI (m, m/s, m/s^2, N, kg, s). n = 10 cylinders, nv = MuJoCo dofs, nefc = constraint rows.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# mjtConstraintState.mjCNSTRSTATE_QUADRATIC; exo_mj.coupling checks it against MuJoCo's enum at import
CNSTRSTATE_QUADRATIC = 1

# rows of the layout array
(LAY_TEN, LAY_IDX_Z, LAY_IDX_V, LAY_TJ_ROWNNZ, LAY_TJ_ROWADR, LAY_TJ_COLIND, LAY_M_ROWNNZ, LAY_M_ROWADR, LAY_M_COLIND,
 LAY_ROOT_QADR, LAY_ROOT_DOFS, LAY_COLS, LAY_LEAD, NLAY) = range(14)
# entries of row LAY_COLS: columns of the hydraulic drive inputs U and outputs O, entry of the globals S
COL_U_ABIAS, COL_U_C0, COL_U_C1, COL_S_T0, COL_O_FNET, COL_U_C2 = range(6)


def make_layout(ten, idx_z, idx_v, ten_J_csr, M_csr, root_qadr, root_dofs, cols, lead_steps):
    """Pack the constant index arrays into one int64 array (NLAY, width), each row left-aligned (rest -1).

    Args:
        ten: (n,) cylinder tendon ids in drive order. idx_z, idx_v: (n,) rod position / velocity indices in the
            hydraulic state. ten_J_csr, M_csr: (rownnz, rowadr, colind) of MjData.ten_J and MjData.M (MjModel).
        root_qadr, root_dofs: (3,) qpos / dof addresses of the pelvis x, z, pitch.
        cols: (U_ABIAS, U_C0, U_C1, S_T0, O_FNET, U_C2) indices into the hydraulic U, S and output arrays.
        lead_steps: (n,) body steps over which each drive's planned acceleration is taken (its amplifier's
            acceleration feed-forward time over the body step, rounded; 0: none, U_C2 stays 0).
    """
    rows = [ten, idx_z, idx_v, *ten_J_csr, *M_csr, root_qadr, root_dofs, cols, lead_steps]
    lay = np.full((NLAY, max(len(r) for r in rows)), -1, dtype=np.int64)
    for i, r in enumerate(rows):
        lay[i, :len(r)] = r
    return lay


@njit(cache=True)
def balance_force(ref_qpos, k, dt, lay, kbc, qpos, qvel, qfrc_applied, balance):
    """The wearer's balance spring-damper on the pelvis dofs toward the reference pelvis path.

    Args:
        ref_qpos: (nt, nq) reference qpos on the body time grid. k: reference sample index (the rate uses k + 1).
        dt: body step (s). lay: layout (:func:`make_layout`). kbc: (2, 3) stiffness (N/m, N/m, N m/rad) and
            damping (N s/m, N s/m, N m s/rad) of pelvis x, z, pitch. qpos, qvel: MjData.qpos (nq,), qvel (nv,).
    Writes balance (3,) (N, N, N m) and the same into MjData.qfrc_applied (nv,) at the pelvis dofs.
    """
    for i in range(balance.size):
        qa = lay[LAY_ROOT_QADR, i]
        dof = lay[LAY_ROOT_DOFS, i]
        q_ref = ref_qpos[k, qa]
        qd_ref = (ref_qpos[k + 1, qa] - q_ref) / dt
        b = kbc[0, i] * (q_ref - qpos[qa]) + kbc[1, i] * (qd_ref - qvel[dof])
        balance[i] = b
        qfrc_applied[dof] = b


@njit(cache=True, inline="always")
def _tendon_rows(ten_J, lay, jac):
    """Dense rows jac (n, nv) of the cylinder tendons from MuJoCo's sparse (CSR) ten_J."""
    n, nv = jac.shape
    for i in range(n):
        r = lay[LAY_TEN, i]
        for j in range(nv):
            jac[i, j] = 0.0
        adr = lay[LAY_TJ_ROWADR, r]
        for p in range(adr, adr + lay[LAY_TJ_ROWNNZ, r]):
            jac[i, lay[LAY_TJ_COLIND, p]] = ten_J[p]


@njit(cache=True)
def tendon_jacobian(ten_J, lay, jac):
    """jac (n, nv; m per m or m per rad) = the cylinder-tendon rows of MjData.ten_J."""
    _tendon_rows(ten_J, lay, jac)


@njit(cache=True)
def hessian_mobility(ten_J, lay, jac, scale, M, efc_J, row_D, row_state, row_efc, H, Y, A):
    """Constrained tendon-space mobility A = J_ten H^-1 J_ten^T diag(scale) (n x n, 1/kg) from the Hessian
    H = M + sum_quadratic D_r J_r^T J_r (nv x nv) of the constraint cost of MuJoCo's Newton solver.

    With pyramidal cones a constraint row's cost near the solution is zero (satisfied), linear (friction loss) or
    0.5 D_r (J_r qacc - aref_r)^2 (quadratic), so while no row changes state dqacc/dqfrc = H^-1 exactly: the
    finite-difference mobility converges to this A as its probe goes to zero.

    Args:
        ten_J: MjData.ten_J (sparse). lay: layout (:func:`make_layout`). jac: (n, nv) out: tendon Jacobian.
        scale: (n,) actuator gain x gear (both 1 here: the actuator force is the cylinder force).
        M: MjData.M, the inertia in the CSR layout of MjModel.M_* (lower triangle, diagonal included; kg, kg m,
            kg m^2). efc_J: (nefc * nv,) dense constraint Jacobian (rows in efc order).
        row_D, row_state: (nrow,) constraint mass and solver state per row as the solver saw them (MjData.iefc_D,
            iefc_state of the island solver, or efc_D, efc_state without islands). row_efc: (nrow,) the efc row of
            each (MjData.map_iefc2efc), or empty for the identity.
        H: (nv, nv) scratch, left holding the Cholesky factor. Y: (nv, n) scratch, left holding L^-1 J_ten^T.
    Writes A (n, n). Returns False (A untouched) where H is not positive definite.
    """
    _tendon_rows(ten_J, lay, jac)
    nv = H.shape[0]
    n = jac.shape[0]
    for i in range(nv):
        for j in range(nv):
            H[i, j] = 0.0
    for i in range(nv):
        adr = lay[LAY_M_ROWADR, i]
        for p in range(adr, adr + lay[LAY_M_ROWNNZ, i]):
            H[i, lay[LAY_M_COLIND, p]] = M[p]
    # lower triangle += D_r J_r^T J_r over the quadratic rows, on each row's nonzero entries only (a contact row
    # touches the pelvis and one leg: ~5 of 13): the same sums in the same order as over every entry
    identity = row_efc.size == 0
    cols = np.empty(nv, dtype=np.int64)
    vals = np.empty(nv)
    for q in range(row_D.size):
        if row_state[q] != CNSTRSTATE_QUADRATIC:
            continue
        Dr = row_D[q]
        base = (q if identity else row_efc[q]) * nv
        m = 0
        for i in range(nv):
            ji = efc_J[base + i]
            if ji != 0.0:
                cols[m] = i
                vals[m] = ji
                m += 1
        for a in range(m):
            ia = cols[a]
            s = Dr * vals[a]
            for b in range(a + 1):
                H[ia, cols[b]] += s * vals[b]
    # Cholesky H = L L^T in place (lower triangle), right-looking: the trailing updates run along rows
    for j in range(nv):
        if not H[j, j] > 0.0:
            return False
        djj = math.sqrt(H[j, j])
        H[j, j] = djj
        for i in range(j + 1, nv):
            H[i, j] /= djj
        for i in range(j + 1, nv):
            lij = H[i, j]
            for c in range(j + 1, i + 1):
                H[i, c] -= lij * H[c, j]
    # Y = L^-1 J_ten^T, all n right-hand sides at once; A = Y^T Y (symmetric by construction) x scale per column
    for i in range(nv):
        for c in range(n):
            Y[i, c] = jac[c, i]
        for p in range(i):
            hip = H[i, p]
            for c in range(n):
                Y[i, c] -= hip * Y[p, c]
        for c in range(n):
            Y[i, c] /= H[i, i]
    for a in range(n):
        for c in range(a + 1):
            s = 0.0
            for i in range(nv):
                s += Y[i, a] * Y[i, c]
            A[a, c] = s * scale[c]
            A[c, a] = s * scale[a]
    return True


@njit(cache=True)
def sync_rods(dt, k, settle, couple, t_hyd, have_prev, lay, ten_J, ten_length, ten_velocity, qvel, qacc0, l_min,
              ref_lengths, jac, jac_prev, A, force, y, U, hA, S):
    """Everything between MuJoCo's forward pass and the hydraulic sub-steps of one body step.

    Args:
        dt: body step (s). k: reference sample index. settle: hold the reference (rate 0). couple: mobility coupling
            (write hA and the acceleration bias). t_hyd: hydraulic time (s), the reference's t0. have_prev:
            jac_prev holds the previous step's Jacobian (else Jdot qvel = 0). lay: layout (:func:`make_layout`).
        ten_J, ten_length, ten_velocity, qvel: MjData arrays (m, m/s). qacc0: (nv,) accelerations at the applied
            force. l_min: (n,) retracted lengths (m). ref_lengths: (nt, n) reference lengths (m).
        jac, jac_prev: (n, nv) this step's tendon Jacobian (out) and the previous one (updated to this one).
        A: (n, n) mobility (1/kg). force: (n,) force applied now (N).
        y: hydraulic state (rod z, v). U: (n, NU) drive inputs. hA: (n, n) hydraulic mobility. S: hydraulic globals.
    The tendon accelerations are a0 = J qacc0 + Jdot qvel, Jdot by a backward difference over dt; the rods get
    L'' = a0 + A (F - force) through U's acceleration bias a0 - A force. A drive with an acceleration feed-forward
    (LAY_LEAD m > 0) gets the planned acceleration over the next m steps, (rate(k + m) - rate(k)) / (m dt), in U_C2
    (the rates of the table; a reference feedback writes rows k and k + 1 alike, so it leaves them as planned).
    """
    _tendon_rows(ten_J, lay, jac)
    n, nv = jac.shape
    u_abias = lay[LAY_COLS, COL_U_ABIAS]
    u_c0 = lay[LAY_COLS, COL_U_C0]
    u_c1 = lay[LAY_COLS, COL_U_C1]
    u_c2 = lay[LAY_COLS, COL_U_C2]
    k_end = ref_lengths.shape[0] - 2
    for i in range(n):
        s = 0.0
        sd = 0.0
        for j in range(nv):
            s += jac[i, j] * qacc0[j]
            if have_prev:
                sd += (jac[i, j] - jac_prev[i, j]) * qvel[j]
            jac_prev[i, j] = jac[i, j]
        a0 = s + sd / dt
        r = lay[LAY_TEN, i]
        y[lay[LAY_IDX_Z, i]] = ten_length[r] - l_min[i]
        y[lay[LAY_IDX_V, i]] = ten_velocity[r]
        if couple:
            s = 0.0
            for j in range(n):
                hA[i, j] = A[i, j]
                s += A[i, j] * force[j]
            U[i, u_abias] = a0 - s
        l_ref = ref_lengths[k, i]
        U[i, u_c0] = l_ref - l_min[i]
        rate = (ref_lengths[k + 1, i] - l_ref) / dt
        U[i, u_c1] = 0.0 if settle else rate
        m = lay[LAY_LEAD, i]
        acc = 0.0
        if m > 0 and not settle:
            ka = min(k + m, k_end)
            if ka > k:
                acc = ((ref_lengths[ka + 1, i] - ref_lengths[ka, i]) / dt - rate) / ((ka - k) * dt)
        U[i, u_c2] = acc
    S[lay[LAY_COLS, COL_S_T0]] = t_hyd


@njit(cache=True)
def apply_force(avg, lay, ctrl_range, force, ctrl):
    """Copy the impulse-averaged cylinder forces (column O_FNET of avg (n, NO), N) into force (n,) and MjData.ctrl
    (actuators in drive order). Returns how many lie outside the ctrlrange (2, n) (MuJoCo clamps those)."""
    o_fnet = lay[LAY_COLS, COL_O_FNET]
    clips = 0
    for i in range(force.size):
        f = avg[i, o_fnet]
        if f < ctrl_range[0, i] or f > ctrl_range[1, i]:
            clips += 1
        force[i] = f
        ctrl[i] = f
    return clips


@njit(cache=True)
def active_set(efc_type, efc_id, row_state, row_efc, sig, save):
    """The constraint rows and their solver states as one signature: save it into sig (save True), or compare
    the present rows with the saved ones (save False; True where they are the same rows in the same states).

    Args:
        efc_type, efc_id: MjData.efc_type, efc_id (nefc,). row_state, row_efc: as :func:`hessian_mobility`.
        sig: (1 + 3 capacity,) int64: the row count, then type, id and state per row (-1 where they did not fit).
    """
    n = row_state.size
    identity = row_efc.size == 0
    if save:
        if 1 + 3 * n > sig.size:
            sig[0] = -1
            return False
        sig[0] = n
    elif sig[0] != n:
        return False
    for q in range(n):
        r = q if identity else row_efc[q]
        a, b, c = efc_type[r], efc_id[r], row_state[q]
        j = 1 + 3 * q
        if save:
            sig[j], sig[j + 1], sig[j + 2] = a, b, c
        elif sig[j] != a or sig[j + 1] != b or sig[j + 2] != c:
            return False
    return True


@njit(cache=True)
def force_response(H, Y, gear, G):
    """G^T = H^-1 J_ten^T diag(gear), stored as G (n, nv; m/s^2 per N, row c: the accelerations per unit force of
    actuator c at fixed constraint states), from :func:`hessian_mobility`'s factor L (in H) and Y = L^-1 J_ten^T
    (back substitution; Y is left holding H^-1 J_ten^T). gear: (n,) the actuators' gear (their moment is gear x
    the tendon's Jacobian)."""
    nv, n = Y.shape
    # in place in Y, all n columns at once: the innermost loop runs along Y's rows (n independent sums, each in the
    # same order as one column alone)
    for i in range(nv - 1, -1, -1):
        for p in range(i + 1, nv):
            hpi = H[p, i]
            for c in range(n):
                Y[i, c] -= hpi * Y[p, c]
        for c in range(n):
            Y[i, c] /= H[i, i]
    for c in range(n):
        for i in range(nv):
            G[c, i] = Y[i, c] * gear[c]


@njit(cache=True)
def linear_response(G, force_prev, actuator_force, qacc, efc_J, efc_aref, row_state, row_efc, ne, nf, qn, dq):
    """The response of MuJoCo's constraint solution to the change of the cylinder actuators' forces since the
    first pass, at fixed constraint states: while no row changes state the solver's cost is quadratic in qacc, so
    its minimum moves by exactly dqacc = H^-1 dtau = G dF, H = M + J^T D J over the quadratic rows
    (:func:`hessian_mobility`, :func:`force_response`).

    Args:
        G: (n, nv) :func:`force_response`. force_prev: (n,) MjData.actuator_force of the cylinders at the first
            pass; actuator_force: MjData.actuator_force now (N). qacc: (nv,) the first pass's accelerations.
            efc_J: (nefc * nv,) dense constraint Jacobian; efc_aref: (nefc,) reference accelerations. row_state,
            row_efc: the solver's row states (as :func:`hessian_mobility`). ne, nf: MjData.ne, nf (equality and
            friction-loss rows lead the efc order).
        qn, dq: (nv,) out: qacc + dqacc and dqacc.
    Returns True where every row keeps its state at qacc + dqacc (then :func:`apply_linear_response` is exact,
    up to the age of G); False where one would change or friction-loss rows are present (then the solver must run).
    """
    n, nv = G.shape
    if nf > 0:
        return False
    for i in range(nv):
        dq[i] = 0.0
    for c in range(n):  # along G's rows: nv independent sums
        df = actuator_force[c] - force_prev[c]
        for i in range(nv):
            dq[i] += G[c, i] * df
    for i in range(nv):
        qn[i] = qacc[i] + dq[i]
    # an inequality row (pyramidal contact, limit) is quadratic below jar = J qacc - aref = 0, satisfied at and
    # above it; equality rows (the first ne) are always quadratic. Four rows at a time: four independent sums
    identity = row_efc.size == 0
    nr = row_state.size
    q = 0
    while q + 4 <= nr:
        r0, r1, r2, r3 = (q, q + 1, q + 2, q + 3) if identity else (row_efc[q], row_efc[q + 1], row_efc[q + 2],
                                                                     row_efc[q + 3])
        b0, b1, b2, b3 = r0 * nv, r1 * nv, r2 * nv, r3 * nv
        j0 = j1 = j2 = j3 = 0.0
        for i in range(nv):
            x = qn[i]
            j0 += efc_J[b0 + i] * x
            j1 += efc_J[b1 + i] * x
            j2 += efc_J[b2 + i] * x
            j3 += efc_J[b3 + i] * x
        if not (_keeps(j0, r0, q, efc_aref, row_state, ne) and _keeps(j1, r1, q + 1, efc_aref, row_state, ne)
                and _keeps(j2, r2, q + 2, efc_aref, row_state, ne) and _keeps(j3, r3, q + 3, efc_aref, row_state, ne)):
            return False
        q += 4
    while q < nr:
        r = q if identity else row_efc[q]
        j0 = 0.0
        for i in range(nv):
            j0 += efc_J[r * nv + i] * qn[i]
        if not _keeps(j0, r, q, efc_aref, row_state, ne):
            return False
        q += 1
    return True


@njit(cache=True, inline="always")
def _keeps(j, r, q, efc_aref, row_state, ne):
    """Row r (the solver's row q) keeps its state at J_r qacc = j."""
    return r < ne or ((j < efc_aref[r]) == (row_state[q] == CNSTRSTATE_QUADRATIC))


@njit(cache=True)
def apply_linear_response(lay, M, qfrc_prev, qfrc_actuator, dq, qfrc_smooth, qfrc_constraint, qacc):
    """Write :func:`linear_response`'s dqacc (dq, nv) into the MjData arrays (nv,) in place: with dtau =
    qfrc_actuator - qfrc_prev (the actuator force now and at the first pass), qacc += dq, qfrc_smooth += dtau and
    qfrc_constraint += M dq - dtau, so that mj_implicit integrates qfrc_smooth + qfrc_constraint = M qacc as after
    a solve. M: MjData.M (CSR lower triangle, :func:`make_layout`'s rows)."""
    nv = qacc.size
    for i in range(nv):
        dtau = qfrc_actuator[i] - qfrc_prev[i]
        qfrc_smooth[i] += dtau
        qacc[i] += dq[i]
        qfrc_constraint[i] -= dtau
    for i in range(nv):  # M symmetric, stored as its lower triangle
        adr = lay[LAY_M_ROWADR, i]
        for p in range(adr, adr + lay[LAY_M_ROWNNZ, i]):
            j = lay[LAY_M_COLIND, p]
            qfrc_constraint[i] += M[p] * dq[j]
            if j != i:
                qfrc_constraint[j] += M[p] * dq[i]


@njit(cache=True)
def first_nonfinite(qpos, qvel):
    """-1 if qpos and qvel are all finite; else the first non-finite qpos index (0 if only qvel is bad)."""
    for i in range(qpos.size):
        if not np.isfinite(qpos[i]):
            return i
    for i in range(qvel.size):
        if not np.isfinite(qvel[i]):
            return 0
    return -1
