"""Start-up check of the fixed-step integrator against the stiffest modes of the linearised network."""

from __future__ import annotations

import numpy as np

from exo_mj.errors import InputError


def rk4_amplification(z):
    """|R(z)| of classical RK4 for z = h * lambda."""
    return np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)


def rk4_max_step(eigenvalues):
    """Largest h (s) with |R(h lambda)| <= 1 for every decaying mode (bisection on a log grid)."""
    ev = np.asarray(eigenvalues)
    ev = ev[ev.real < 0]
    if ev.size == 0:
        return np.inf
    lo, hi = 0.0, 10.0 / np.abs(ev).max()
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if rk4_amplification(mid * ev).max() <= 1.0 + 1e-12:
            lo = mid
        else:
            hi = mid
    return lo


def spectrum(hs):
    """Eigenvalues of the finite-difference Jacobian of the active states at the present operating point."""
    J = hs.jacobian()
    mask = hs.active_state_mask()
    return np.linalg.eigvals(J[np.ix_(mask, mask)])


def check_substep(hs, h, margin=1.3, source="scenario", key="sim.hydraulic_substep"):
    """Refuse a sub-step h (s) outside RK4's stability region (with a safety margin on h).

    Returns a dict with the fastest mode and the stable step, for the run summary.
    """
    ev = spectrum(hs)
    h_max = rk4_max_step(ev)
    k = int(np.argmax(np.abs(ev)))
    fast = ev[k]
    info = {"fastest_mode_per_s": [float(fast.real), float(abs(fast.imag))],
            "fastest_mode_Hz": float(abs(fast) / (2 * np.pi)),
            "rk4_max_stable_step_s": float(h_max),
            "max_real_part_per_s": float(ev.real.max())}
    if h * margin > h_max:
        raise InputError(source, key,
                         f"sub-step {h * 1e6:.1f} us is outside RK4's stability region with a {margin:.1f}x margin: "
                         f"fastest mode {fast.real:.3g} {abs(fast.imag):+.3g}i 1/s ({info['fastest_mode_Hz']:.0f} Hz), "
                         f"largest stable step {h_max * 1e6:.1f} us; allowed (0, {h_max / margin * 1e6:.1f}] us")
    return info
