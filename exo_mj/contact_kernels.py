"""The floor contacts of recorded states in one compiled loop: each sample's state is set, MuJoCo's forward dynamics
(``mj_forward``) run and every contact's floor point and world force read, calling MuJoCo's C functions through
:mod:`exo_mj.mjc` as the stepping loop does (exo_mj/fast_loop.py). :func:`exo_mj.balance_analysis.ground_reactions`
reduces the contacts to feet, centre of pressure and ZMP; its per-sample Python loop, kept as the reference twin
and the fallback where the C path is unavailable, cost ~0.3-1 ms a sample (2.5-7 s of a 7.5 s walk's bundle),
this loop ~MuJoCo's own forward pass.

Layout assumptions (checked by :func:`layout` against the bindings at a state with contacts, and by
tests/test_ground_kernel.py against the Python twin): the contacts of the last ``mj_forward`` are ``ncon``
``mjContact`` structs at the address in ``mjData.contact``, inside the arena; the struct's fields are those of
``mujoco.introspect``.
"""

from __future__ import annotations

import ctypes

import mujoco
import numpy as np
from numba import njit

from exo_mj import mjc

mjc.load()  # the symbols must be visible before the loop compiles or loads from the cache
_mj_forward = mjc.external("mj_forward")
_mj_contactForce = mjc.external("mj_contactForce")

#: contacts kept per sample (a sample with more raises: the model's feet and floor give at most 8 in practice)
MAX_CONTACTS = 32
# rows of the layout vector: int32 index of ncon, uint64 indices of the contact and arena pointers, the struct's
# size and the byte offsets of pos, frame, geom and efc_address in it
L_NCON, L_CONTACT, L_ARENA, L_SIZE, L_POS, L_FRAME, L_GEOM, L_EFC = range(8)


def layout(data):
    """(layout vector (int64, rows L_*), mjc.DataLayout) for ``data``; raises RuntimeError where the introspected
    layout does not match the bindings (checked on the contacts present: call at a state with contacts)."""
    from mujoco.introspect import structs

    dl = mjc.DataLayout(data)
    st_data = mjc._struct("mjData", structs.STRUCTS)
    st_con = mjc._struct("mjContact", structs.STRUCTS)
    off = [st_data.ncon.offset // 4, st_data.contact.offset // 8, st_data.arena.offset // 8, ctypes.sizeof(st_con),
           st_con.pos.offset, st_con.frame.offset, st_con.geom.offset, st_con.efc_address.offset]
    if off[L_SIZE] % 8 or off[L_POS] % 8 or off[L_FRAME] % 8 or off[L_GEOM] % 4 or off[L_EFC] % 4:
        raise RuntimeError("mjContact: a field is not aligned for the arena views")
    vec = np.array(off, dtype=np.int64)
    n = int(data.ncon)
    if n:
        base = int(dl.words[vec[L_ARENA]])
        c0 = int(dl.words[vec[L_CONTACT]]) - base
        if c0 < 0 or c0 + n * off[L_SIZE] > dl.arena_f.size * 8:
            raise RuntimeError("mjData.contact: the contacts are not inside the arena")
        for i in range(n):
            o = c0 + i * off[L_SIZE]
            pos = dl.arena_f[(o + off[L_POS]) // 8:(o + off[L_POS]) // 8 + 3]
            geom = dl.arena_i[(o + off[L_GEOM]) // 4:(o + off[L_GEOM]) // 4 + 2]
            efc = dl.arena_i[(o + off[L_EFC]) // 4]
            if not (np.array_equal(pos, data.contact.pos[i]) and np.array_equal(geom, data.contact.geom[i])
                    and efc == data.contact.efc_address[i]):
                raise RuntimeError(f"mjContact: contact {i} read at the introspected offsets differs from the "
                                   "bindings'")
    return vec, dl


@njit(cache=True)
def replay_contacts(adr, lay, words, ints, arena_f, arena_i, f6, f6_adr, qpos, qvel, ctrl, applied, applied_dofs,
                    d_qpos, d_qvel, d_ctrl, d_qfrc_applied, d_xanchor, anchor_joint,
                    n_con, con_geom, con_efc, con_x, con_force, anchor_xz):
    """For each sample k: set qpos[k], qvel[k], ctrl[k] (the first ctrl.shape[1] actuators) and the applied
    generalised forces applied[k] on the dofs ``applied_dofs``, run mj_forward, and write the contacts:
    n_con[k] (count), con_geom[k, i] (geom1, geom2), con_efc[k, i] (efc_address, < 0: excluded), con_x[k, i]
    (contact point x, m) and con_force[k, i] (world x and z force of geom1 on geom2, N, from mj_contactForce in the
    contact frame), and the world (x, z) of joint ``anchor_joint``'s anchor. Returns -1, else the first sample
    with more than MAX_CONTACTS contacts or whose contacts lie outside the arena."""
    for k in range(qpos.shape[0]):
        # element loops, not slice assignments: numba compiles a slice assignment's shape check with its error
        # message, ~6 s of CPU for these four lines
        for j in range(qpos.shape[1]):
            d_qpos[j] = qpos[k, j]
        for j in range(qvel.shape[1]):
            d_qvel[j] = qvel[k, j]
        for j in range(ctrl.shape[1]):
            d_ctrl[j] = ctrl[k, j]
        for j in range(d_qfrc_applied.size):
            d_qfrc_applied[j] = 0.0
        for j in range(applied_dofs.size):
            d_qfrc_applied[applied_dofs[j]] = applied[k, j]
        _mj_forward(adr[0], adr[1])
        ncon = ints[lay[L_NCON]]
        if ncon > MAX_CONTACTS:
            return k
        c0 = np.int64(words[lay[L_CONTACT]]) - np.int64(words[lay[L_ARENA]])
        if ncon and (c0 < 0 or c0 + ncon * lay[L_SIZE] > arena_f.size * 8):
            return k
        n_con[k] = ncon
        for i in range(ncon):
            o = c0 + i * lay[L_SIZE]
            g = (o + lay[L_GEOM]) // 4
            con_geom[k, i, 0] = arena_i[g]
            con_geom[k, i, 1] = arena_i[g + 1]
            con_efc[k, i] = arena_i[(o + lay[L_EFC]) // 4]
            con_x[k, i] = arena_f[(o + lay[L_POS]) // 8]
            if con_efc[k, i] < 0:
                continue
            _mj_contactForce(adr[0], adr[1], np.int32(i), f6_adr)
            fr = (o + lay[L_FRAME]) // 8  # rows: normal, tangent 1, tangent 2 (world)
            con_force[k, i, 0] = arena_f[fr] * f6[0] + arena_f[fr + 3] * f6[1] + arena_f[fr + 6] * f6[2]
            con_force[k, i, 1] = arena_f[fr + 2] * f6[0] + arena_f[fr + 5] * f6[1] + arena_f[fr + 8] * f6[2]
        anchor_xz[k, 0] = d_xanchor[anchor_joint, 0]
        anchor_xz[k, 1] = d_xanchor[anchor_joint, 2]
    return -1


def replay(model, qpos, qvel, ctrl, applied, applied_dofs, anchor_joint):
    """Run :func:`replay_contacts` on a fresh MjData of ``model``; returns (n_con (n,), con_geom (n, MAX, 2),
    con_efc (n, MAX), con_x (n, MAX), con_force (n, MAX, 2), anchor_xz (n, 2)), or raises RuntimeError (the C path
    or the layout is unavailable, or a sample has more contacts than MAX_CONTACTS)."""
    d = mujoco.MjData(model)
    err = mjc.unavailable(d)
    if err:
        raise RuntimeError(err)
    n = qpos.shape[0]
    # the layout check needs contacts: the first sample's state (the check is repeated on it by the loop)
    d.qpos[:] = qpos[0]
    mujoco.mj_forward(model, d)
    lay, dl = layout(d)
    f6 = np.zeros(6)
    out = (np.zeros(n, np.int64), np.full((n, MAX_CONTACTS, 2), -1, np.int32), np.full((n, MAX_CONTACTS), -1, np.int32),
           np.zeros((n, MAX_CONTACTS)), np.zeros((n, MAX_CONTACTS, 2)), np.zeros((n, 2)))
    bad = replay_contacts(np.array([model._address, d._address], dtype=np.int64), lay, dl.words, dl.ints, dl.arena_f,
                          dl.arena_i, f6, f6.ctypes.data, np.ascontiguousarray(qpos, float),
                          np.ascontiguousarray(qvel, float), np.ascontiguousarray(ctrl, float),
                          np.ascontiguousarray(applied, float), np.asarray(applied_dofs, np.int64), d.qpos, d.qvel,
                          d.ctrl, d.qfrc_applied, d.xanchor, int(anchor_joint), *out)
    if bad >= 0:
        raise RuntimeError(f"sample {bad}: more than {MAX_CONTACTS} contacts, or contacts outside the arena")
    return out
