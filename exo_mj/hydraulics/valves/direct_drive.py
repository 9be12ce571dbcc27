"""Direct-drive servo valve (Moog D633/D634 class): one spool, moved by a permanent-magnet linear force motor,
positioned by the valve's own electronics from a spool-position transducer. No pilot stage, hence no pilot flow.

Model (parameters: :class:`exo_mj.hydraulics.params.DirectDriveValve`, sources: docs/sources.md#direct-drive-valve):

* command x_cmd = x_r i_d / i_N (m): the servo amplifier's demand i_d, 100 % of rated current = rated stroke;
* spool-position controller i_c = sat((c / K_f) x_cmd + K_x (x_cmd - x_s) - K_d v_s, +-i_max) (A), with the
  spring pre-compensated so that the unloaded spool reaches the command exactly;
* current loop of the force-motor coil dI/dt = (i_c - I) / tau_i (A/s), I in the drive's current state;
* spool and armature m x_s'' = K_f I - c x_s - b v_s - R_gd - F_stop (N), with the steady flow force R_gd and the
  spool stops of the main stage, the same metering edges as the nozzle-flapper valve (its D columns).

The armature angle and rate and the two pilot pressures of the drive's state are not used: their rates are 0
(:data:`FROZEN`), as in the reduced fidelity level.

Units: SI (A, m, m/s, N, kg, s).
"""

from numba import njit

from exo_mj.hydraulics.layout import (D_IN, D_KFF, D_KSSTOP, D_TAFF, D_VT, D_XRATED, D_XSTOP, OMG, PHI, PY1,
                                      PY2)

# the direct-drive parameters in the valve-type block of the drive matrix D (offsets from D_VT)
DD_MASS, DD_SPRING, DD_DAMPING, DD_FORCE, DD_IMAX, DD_TAUI, DD_KX, DD_KD, NDD = range(9)
#: drive states (layout constants) the direct-drive valve does not use: held constant
FROZEN = (PHI, OMG, PY1, PY2)


def pack(params, row):
    """Write the direct-drive parameters of ``params`` (:class:`~exo_mj.hydraulics.params.HydraulicParams`) into
    the valve-type block of one drive row of D, and the amplifier's acceleration feed-forward that comes with this
    valve (D_TAFF: the valve lags the demand by ~6 ms, twice the two-stage valve's; the lead cancels that lag on the
    planned motion)."""
    v = params.direct_drive
    row[D_TAFF] = v.acceleration_feedforward
    b = D_VT
    row[b + DD_MASS] = v.moving_mass
    row[b + DD_SPRING] = v.centering_spring
    row[b + DD_DAMPING] = v.damping
    row[b + DD_FORCE] = v.force_constant
    row[b + DD_IMAX] = v.max_current
    row[b + DD_TAUI] = v.current_time_constant
    row[b + DD_KX] = v.position_gain
    row[b + DD_KD] = v.velocity_gain


def steady_gain(params):
    """Spool position per unit demand current at rest without flow (m/A): x_r / i_N (the controller's scaling)."""
    return params.valve.rated_stroke / params.valve.rated_current


@njit(cache=True)
def direct_drive_valve(i_d, cur, xs, vs, o_pa, o_pb, r_pa, r_at, r_pb, r_bt, d):
    """Rates of the direct-drive valve: (dI/dt (A/s), dv_s/dt (m/s^2)); see the module docstring.

    Compiled on its own and called per drive from ``model._drive_direct`` (the direct-drive branch of
    ``model.rhs_lanes``), not ``inline="always"`` like the components: kept out of the shared drive loop, it leaves
    the nozzle-flapper branch's code as it is compiled without this valve type. The call costs a few ns per drive
    and evaluation.

    i_d: the amplifier's demand (A); cur: force-motor coil current (A); xs, vs: spool position (m) and velocity;
    o_*, r_*: openings (m) and regularised pressure drops (Pa) of the metering edges (from metering_edges); d: the
    drive's row of D.
    """
    x_cmd = d[D_XRATED] * i_d / d[D_IN]
    b = D_VT
    m = d[b + DD_MASS]
    c = d[b + DD_SPRING]
    damp = d[b + DD_DAMPING]
    kf = d[b + DD_FORCE]
    i_max = d[b + DD_IMAX]
    i_c = c / kf * x_cmd + d[b + DD_KX] * (x_cmd - xs) - d[b + DD_KD] * vs
    if i_c > i_max:
        i_c = i_max
    elif i_c < -i_max:
        i_c = -i_max
    dcur = (i_c - cur) / d[b + DD_TAUI]
    # steady flow force of the four edges (o_bt = o_pa, o_at = o_pb), equal to components.spool's
    f_flow = d[D_KFF] * (o_pa * (r_pa + r_bt) - o_pb * (r_pb + r_at))
    x_stop = d[D_XSTOP]
    f_stop = d[D_KSSTOP] * (xs - min(max(xs, -x_stop), x_stop))  # spool stops
    dvs = (kf * cur - c * xs - damp * vs - f_flow - f_stop) / m
    return dcur, dvs
