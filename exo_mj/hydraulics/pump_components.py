"""The pump's components of the hydraulic network (paper (4.1)-(4.6): swashplate pump, regulator spool, control
chamber and piston, relief valve, supply line) as small compiled functions, composed by
:func:`exo_mj.hydraulics.model.rhs_lanes` after the drives. Each reads the global parameter and input vectors G and
S (see :mod:`exo_mj.hydraulics.layout`) and is ``inline="always"`` like the drive components of
:mod:`exo_mj.hydraulics.components` (whose primitives it uses): it compiles with the caller's flags and costs no
call. Units: SI (m, m/s, Pa, m^3/s, N, rad); pressures gauge.
"""

import math

from numba import njit

from exo_mj.hydraulics.components import INLINE, floor_rate, spos, ssqrt
from exo_mj.hydraulics.layout import (
    G_AUY, G_BETALINE, G_BR, G_BUY, G_CR, G_CUY, G_EPSR, G_FR, G_GMAX, G_KBLEED, G_KR, G_KRELIEF, G_KSTOPR, G_KSTOPY,
    G_LAPR, G_P0UY, G_PCAV, G_PLEAK, G_PPO, G_PRELIEF, G_QGEO, G_RSW, G_VLINE, G_VUY, G_XRSTOP, G_YMAX, S_PSET)


@njit(**INLINE)
def swashplate_pump(ps, yy, G):
    """Pump (4.1)-(4.2): swashplate angle gamma = atan((y_max - y) / R_sw) (rad) from the control-piston position
    (clamped to its stroke), flow Q = Q_geo gamma / gamma_max - K_leak p_s (m^3/s).
    Returns (y_clamped (m), gamma, Q_geo, Q_pump)."""
    ymax = G[G_YMAX]
    yc = min(max(yy, 0.0), ymax)
    rsw = G[G_RSW]
    gamma = math.atan((ymax - yc) / rsw)
    qgeo = G[G_QGEO]
    gmax = G[G_GMAX]
    q_geo = qgeo * gamma / gmax
    k_leak = G[G_PLEAK]
    q_pump = q_geo - k_leak * ps
    return yc, gamma, q_geo, q_pump


@njit(**INLINE)
def regulator_spool(xr, vr, ps, pt, S, G):
    """Regulator spool (4.5): the measuring piston against the set spring (preload P_n = p_set F_r), damping and
    stops. Returns the net force (N) F = (p_s - p_t) F_r - p_set F_r - c_r x_r - b_r v_r - F_stop = m_r x_r''."""
    xrstop = G[G_XRSTOP]
    f_stop_r = 0.0
    if xr > xrstop:
        f_stop_r = G[G_KSTOPR] * (xr - xrstop)
    elif xr < -xrstop:
        f_stop_r = G[G_KSTOPR] * (xr + xrstop)
    fr = G[G_FR]
    p_set = S[S_PSET]
    cr = G[G_CR]
    br = G[G_BR]
    return (ps - pt) * fr - p_set * fr - cr * xr - br * vr - f_stop_r


@njit(**INLINE)
def control_chamber(ps, pt, puy, xr, yc, vy, beta, pcav, dpl, G):
    """Control chamber (4.6): the two branches of the paper are the two metering edges of the regulator spool
    (x_r > 0: supply -> chamber, de-stroke; x_r < 0: chamber -> tank, on-stroke), plus a bleed to tank;
    V = V_uy + A_uy y (m^3), dp_uy/dt = beta / V (Q_in - Q_out - Q_bleed - A_uy v_y) (Pa/s).
    Returns (dp_uy/dt, Q_in, Q_out, Q_bleed, V)."""
    kr = G[G_KR]
    lapr = G[G_LAPR]
    epsr = G[G_EPSR]
    q_in = kr * spos(xr - lapr, epsr) * ssqrt(ps - puy, dpl)
    q_out = kr * spos(-xr - lapr, epsr) * ssqrt(puy - pt, dpl)
    kbleed = G[G_KBLEED]
    q_bleed = kbleed * ssqrt(puy - pt, dpl)
    vuy0 = G[G_VUY]
    auy = G[G_AUY]
    vuy = vuy0 + auy * yc
    # A_uy read again after the division: numba releases G after its last read in here, and the release (a call)
    # must not come before the division, or the compiler orders the sum below differently (see the components module docstring)
    dpuy = floor_rate(puy, beta / vuy * (q_in - q_out - q_bleed - G[G_AUY] * vy), pcav)
    return dpuy, q_in, q_out, q_bleed, vuy


@njit(**INLINE)
def control_piston(yy, vy, puy, pt, G):
    """Control piston and swashplate (4.6), stops at 0 and y_max. Returns the net force (N)
    F = (p_uy - p_t) A_uy - b_y v_y - c_y y - P_nn1 - P_po - F_stop = m_y y''."""
    ymax = G[G_YMAX]
    f_stop_y = 0.0
    if yy > ymax:
        f_stop_y = G[G_KSTOPY] * (yy - ymax)
    elif yy < 0.0:
        f_stop_y = G[G_KSTOPY] * yy
    auy = G[G_AUY]
    buy = G[G_BUY]
    cuy = G[G_CUY]
    p0uy = G[G_P0UY]
    ppo = G[G_PPO]
    return (puy - pt) * auy - buy * vy - cuy * yy - p0uy - ppo - f_stop_y


@njit(**INLINE)
def relief_valve(ps, G):
    """Relief valve: Q = K_rv spos(p_s - p_relief) (m^3/s), smoothed over 0.1 bar."""
    k_relief = G[G_KRELIEF]
    p_relief = G[G_PRELIEF]
    return k_relief * spos(ps - p_relief, 1.0e4)


@njit(**INLINE)
def supply_line(ps, q_pump, q_drives, q_in, q_rv, q_load, G):
    """Supply-line continuity (4.3)-(4.4): dp_s/dt = B_line / V_line (Q_pump - Q_drives - Q_reg - Q_relief - Q_load)
    (Pa/s), floored at p_cav; Q_load: an ideal extra draw (m^3/s, pump test benches)."""
    beta_line = G[G_BETALINE]
    v_line = G[G_VLINE]
    stiffness = beta_line / v_line  # Pa per m^3
    return floor_rate(ps, stiffness * (q_pump - q_drives - q_in - q_rv - q_load), G[G_PCAV])
