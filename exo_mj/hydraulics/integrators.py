"""The hydraulic integrators behind one interface, chosen once when a run is built.

:data:`INTEGRATORS` maps a name to a class (in the manner of scipy's ``solve_ivp`` METHODS). Each is constructed
as ``cls(system, substep=..., **settings)`` for a :class:`exo_mj.hydraulics.network.HydraulicSystem` (or through
:meth:`~exo_mj.hydraulics.network.HydraulicSystem.make_integrator`) and offers:

* ``advance(dt)``: advance the system by dt (s) in place (its ``t``, ``y``, ledger and clamp counters); returns the
  drive outputs averaged over dt (``system.avg``, (n, NO); the global ones are in ``system.avg_g``). Raises
  :class:`exo_mj.errors.SimulationDiverged` on a non-finite state (or a step-size underflow of Merson).
* ``fixed_step``: True where dt is split into equal sub-steps of about ``substep`` (s).
* ``name``: the registry key.

To add an integrator: write a class with that interface (its compiled kernel next to the others: explicit
Runge-Kutta methods in :mod:`exo_mj.hydraulics.rk`, Rosenbrock methods in :mod:`exo_mj.hydraulics.rosw`) and add it
to :data:`INTEGRATORS`; the scenario's ``sim.integrator`` then accepts its name.
"""

from __future__ import annotations

from exo_mj.hydraulics.rk import advance_merson, advance_rk4
from exo_mj.hydraulics.rosw import advance_rosw, advance_rosw_paired, update_inverses


class _FixedStep:
    """dt split into nsub = max(1, round(dt / substep)) equal sub-steps; the split is kept for repeated dt."""

    fixed_step = True
    name = ""

    def __init__(self, system, substep):
        if substep is None or not substep > 0.0:
            raise ValueError(f"integrator {self.name!r} needs a positive substep (s), got {substep!r}")
        self.system = system
        self.substep = float(substep)
        self._dt = None
        self._nsub = 0
        self._h = 0.0

    def _split(self, dt):
        if dt != self._dt:
            nsub = max(1, int(round(dt / self.substep)))
            self._dt, self._nsub, self._h = dt, nsub, dt / nsub
        return self._nsub, self._h


class RK4(_FixedStep):
    """Classical RK4, fixed sub-step (all sub-steps of one call in one compiled kernel). No settings."""

    name = "rk4"

    def __init__(self, system, substep):
        super().__init__(system, substep)
        s = system
        # the arrays advance_rk4 works on after (t, y, h, nsub), in its argument order (allocated once, changed
        # in place)
        self._arrays = (s.G, s.S, s.D, s.U, s.A, s.work, s.O, s.OG, s.avg, s.avg_g, s.ledger_d, s.ledger_g,
                        s.clamps)

    def advance(self, dt):
        s = self.system
        nsub, h = self._split(dt)
        t_new, code = advance_rk4(s.t, s.y, h, nsub, *self._arrays)
        if code != 0:
            s._raise_diverged(t_new)
        s.t = t_new
        return s.avg


class RosenbrockW(_FixedStep):
    """ROS34PW2 (Rosenbrock-W, order 3, L-stable) with the block Jacobian, the production method.

    Settings: jacobian_refresh: largest age (s) of the block Jacobian (None: the system's ``jacobian_refresh``).
    The Jacobian (kept by the system, see ``HydraulicSystem.refresh_jacobian``) is also refreshed whenever the
    sub-step differs from the one its W was built for. Where the system's ``step_tolerance`` is positive, each pair
    of sub-steps is one step of twice the sub-step where the embedded error estimate allows
    (:func:`~exo_mj.hydraulics.rosw.advance_rosw_paired`; the counts in ``system.step_stats``).
    """

    name = "rosw"

    def __init__(self, system, substep, jacobian_refresh=None):
        super().__init__(system, substep)
        s = system
        self.jacobian_refresh = s.jacobian_refresh if jacobian_refresh is None else float(jacobian_refresh)
        # the arrays advance_rosw works on after (t, y, h, nsub), in its argument order
        self._arrays = (s.G, s.S, s.D, s.U, s.A, s.work, s.O, s.OG, s.avg, s.avg_g, s.ledger_d, s.ledger_g,
                        s.clamps, s._winv_pump, s._winv_drive, s.jac_supply, s._tmp)
        self._paired = (s._winv_pump2, s._winv_drive2, s._O0, s._OG0, s._inv_scale)
        self._inverses = (s.jac_pump, s.jac_drive, s._winv_pump, s._winv_drive, s._winv_pump2, s._winv_drive2,
                          s._winv_stale)

    def advance(self, dt):
        s = self.system
        nsub, h = self._split(dt)
        if s._rosw_h != h or abs(s.t - s._jac_time) >= self.jacobian_refresh * (1.0 - 1e-9):
            s.refresh_jacobian(h, invert=False)
        paired = s.step_tolerance > 0.0 and nsub >= 2
        update_inverses(h, paired, *self._inverses)
        if paired:
            t_new, code = advance_rosw_paired(s.t, s.y, h, nsub, *self._arrays, *self._paired, s.step_tolerance,
                                              s.step_stats, s.jac_pump, s.jac_drive, s._winv_stale)
        else:
            t_new, code = advance_rosw(s.t, s.y, h, nsub, *self._arrays)
        if code != 0:
            s._raise_diverged(t_new)
        s.t = t_new
        return s.avg


class Merson:
    """Runge-Kutta-Merson with step-size control (the paper's method), the reference.

    substep: not used (the step is adaptive; ``hmax`` bounds it). Settings: rtol (relative tolerance, default
    1e-7), atol ((nstate,) absolute tolerances; None: ``system.default_atol() * rtol / 1e-7``), h0 (first trial
    step, s), hmax (largest step, s). The accepted, rejected and RHS-call counts accumulate in
    ``system.merson_stats``; the step size carries over from one call to the next (attribute ``h``).
    """

    name = "merson"
    fixed_step = False

    def __init__(self, system, substep=None, rtol=1e-7, atol=None, h0=1e-6, hmax=1e-4):
        self.system = system
        self.substep = substep
        self.rtol = rtol
        self.atol = system.default_atol() * (rtol / 1e-7) if atol is None else atol
        self.h = h0
        self.hmax = hmax

    def advance(self, dt):
        s = self.system
        t_end = s.t + dt
        t_new, h, code = advance_merson(s.t, s.y, t_end, self.h, self.hmax, self.rtol, self.atol, s.G, s.S, s.D, s.U,
                                        s.A, s.work, s.O, s.OG, s.O4, s.OG4, s.avg, s.avg_g, s.ledger_d, s.ledger_g,
                                        s.clamps, s.merson_stats)
        if code != 0:
            s._raise_diverged(t_new)
        self.h = h
        s.t = t_end
        return s.avg


INTEGRATORS = {"rosw": RosenbrockW, "rk4": RK4, "merson": Merson}


def make_integrator(system, name, substep=None, **settings):
    """INTEGRATORS[name](system, substep=substep, **settings), with a clear error for an unknown name."""
    try:
        cls = INTEGRATORS[name]
    except KeyError:
        raise ValueError(f"integrator must be one of {tuple(INTEGRATORS)}, not {name!r}") from None
    return cls(system, substep=substep, **settings)


__all__ = ["INTEGRATORS", "RK4", "RosenbrockW", "Merson", "make_integrator"]
