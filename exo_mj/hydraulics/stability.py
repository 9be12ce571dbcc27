"""Start-up check of the fixed-step integrators against the linearised network.

* RK4 (explicit): |R(h lambda)| <= 1 for every decaying eigenvalue lambda of the Jacobian.
* ROS34PW2 (Rosenbrock-W with the block Jacobian J_b): the stiff modes inside the blocks are damped by the
  L-stable method, the couplings left out of J_b (rod mobility between drives, the drives' flows into the supply
  line) are integrated explicitly. The check builds the method's amplification matrix R(h) for y' = J y with the
  full Jacobian J and W = I - gamma h J_b, and requires its spectral radius <= 1.
"""

from __future__ import annotations

import numpy as np

from exo_mj.errors import InputError
from exo_mj.hydraulics import model as M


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


def rosw_amplification(J, Jb, h, mask=None):
    """Amplification matrix (nstate, nstate) of ROS34PW2 with W = I - gamma h Jb on y' = J y (restricted to the
    active states in ``mask``, the network's layout; without a mask any square J and Jb). Stage maps:
    W u_i = gamma h J (y + sum a_ij u_j) + gamma sum c_ij u_j."""
    network = mask is not None  # the network's layout (pump, then the drives): W inverted by its blocks
    if network and not mask.all():
        J = J[np.ix_(mask, mask)]
        Jb = Jb[np.ix_(mask, mask)]
    n = J.shape[0]
    g = M.ROSW_GAMMA
    w = -(g * h) * Jb
    w[np.diag_indices(n)] += 1.0
    winv = _inverse_pump_first(w, mask) if network else np.linalg.inv(w)
    stages = []
    for i in range(M.ROSW_M.size):
        arg = np.eye(n) + sum(M.ROSW_A[i, j] * stages[j] for j in range(i))
        rhs = g * h * (J @ arg) + sum(g * M.ROSW_C[i, j] * stages[j] for j in range(i))
        stages.append(winv @ rhs)
    return np.eye(n) + sum(M.ROSW_M[j] * stages[j] for j in range(len(stages)))


def _inverse_pump_first(w, mask):
    """w^-1 for W = I - gamma h J_b at the active states ``mask``, by its blocks: J_b (rosw.block_jacobian) has the
    pump block, each drive's block and the drives' supply-pressure column, so W is block lower-triangular with the
    pump first: W^-1 = [[P^-1, 0], [-D^-1 C P^-1, D^-1]], D block-diagonal (~0.1 ms against ~1.6 ms for the dense
    inverse of 116 states). Falls back to the dense inverse where w has any other entry."""
    npump = M.NPUMP
    if mask.size <= npump or (mask.size - npump) % M.NDRV:
        return np.linalg.inv(w)
    sizes = [int(mask[npump + M.NDRV * i:npump + M.NDRV * (i + 1)].sum()) for i in range((mask.size - npump) // M.NDRV)]
    starts = npump + np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
    inside = np.zeros(w.shape, bool)
    inside[:npump, :npump] = True
    inside[npump:, :npump] = True
    for a, b in zip(starts, sizes):
        inside[a:a + b, a:a + b] = True
    if np.any(w[~inside]) or len(set(sizes)) > 1:
        return np.linalg.inv(w)
    b = sizes[0]
    p_inv = np.linalg.inv(w[:npump, :npump])
    d = np.stack([w[a:a + b, a:a + b] for a in starts])
    d_inv = np.linalg.inv(d)  # (n, b, b)
    out = np.zeros_like(w)
    out[:npump, :npump] = p_inv
    cp = (w[npump:, :npump] @ p_inv).reshape(len(sizes), b, npump)  # C P^-1 per drive
    for k, a in enumerate(starts):
        out[a:a + b, a:a + b] = d_inv[k]
        out[a:a + b, :npump] = -d_inv[k] @ cp[k]
    return out


def rosw_spectral_radius(hs, h, J=None, bound_below=None):
    """Spectral radius of the ROS34PW2 amplification matrix at sub-step h (s), present operating point.

    bound_below: if given, first the cheaper upper bound :func:`radius_bound`; where that is at most
    ``bound_below``, it is returned instead of the radius (for a pass / fail test against that level).
    Returns (value, whether it is the bound)."""
    J = hs.jacobian() if J is None else J
    hs.refresh_jacobian(h)
    R = rosw_amplification(J, hs.block_jacobian_matrix(), h, hs.active_state_mask())
    if bound_below is not None:
        b = radius_bound(R)
        if b <= bound_below:
            return b, True
    return float(np.abs(np.linalg.eigvals(R)).max()), False


def radius_bound(R, squarings=20):
    """An upper bound of the spectral radius of R: ||R^m||_1^(1/m) >= rho(R) for m = 2^squarings (Gelfand's
    formula, approached from above as m grows), by repeated squaring with the norm divided out at each step.

    20 squarings (m ~ 1e6, ~4 ms at 116 states against ~11 ms for the eigenvalues) bring it within ~2e-5 of the
    radius of the stand-up's amplification matrix (0.99975 at 1.3 x 250 us): enough to pass a radius test at 1
    without the eigenvalues; a bound above the test level says nothing, and the caller computes the radius.
    Why it converges slowly: the radius is the slowest mode's exp(h lambda) ~ 1 - 2e-4, and the eigenvector
    matrix's condition number C enters as C^(1/m)."""
    X = np.array(R, float)
    log_bound = 0.0
    for i in range(squarings):
        norm = np.abs(X).sum(axis=0).max()
        if norm == 0.0:
            return 0.0
        X /= norm
        log_bound += np.log(norm) / 2.0 ** i
        X = X @ X
    norm = np.abs(X).sum(axis=0).max()
    return float(np.exp(log_bound + np.log(norm) / 2.0 ** squarings)) if norm > 0.0 else 0.0


def rosw_max_step(hs, h, margin, J, growth):
    """(stable, h_ok, rho, rho_is_bound): whether sub-steps h and margin * h (s) are both stable at the Jacobian
    J, the largest stable step (margin * h if stable, else on a halving ladder below h, for the error message), and
    the spectral radius at h or, where that already passes, its upper bound :func:`radius_bound` (within ~2e-5
    of it at the stand-up's start; rho_is_bound says which).

    Stable: the amplification matrix's spectral radius does not exceed the exact flow's growth exp(h growth), with
    growth = max(0, max Re lambda) (1 for a decaying network; a physically growing mode, such as a linearised arm
    mode the nonlinear loop holds, is not the integrator's fault, as in RK4's check). ``growth`` is a number or a
    function returning it, called only for a radius above 1 (the full spectrum it needs is the check's largest
    cost, and a radius up to 1 passes whatever the growth). The bound decides where it is at most 1 (the radius
    is then too); above, the eigenvalues do. Leaves hs's W factored for h.
    """
    def ok(step):
        rho, is_bound = rosw_spectral_radius(hs, step, J, bound_below=1.0 + 1e-9)
        if rho <= 1.0 + 1e-9:
            return True, rho, is_bound
        g = growth() if callable(growth) else growth
        return rho <= np.exp(g * step) + 1e-9, rho, is_bound

    stable_margin = ok(margin * h)[0]
    stable, rho, is_bound = ok(h)
    if stable_margin and stable:
        return True, margin * h, rho, is_bound
    h_ok = h if stable else 0.5 * h
    while h_ok > 1e-7 and not ok(h_ok)[0]:
        h_ok *= 0.5
    return False, h_ok, rho, is_bound


def _modes(ev, source):
    """Summary entries of a spectrum ev (1/s): the fastest mode, its frequency and the largest real part."""
    fast = ev[int(np.argmax(np.abs(ev)))]
    return {"fastest_mode_per_s": [float(fast.real), float(abs(fast.imag))],
            "fastest_mode_Hz": float(abs(fast) / (2 * np.pi)), "max_real_part_per_s": float(ev.real.max()),
            "modes_of": source}


def _block_spectrum(J, mask, n):
    """Eigenvalues (1/s) of the diagonal blocks of J (nstate, nstate) at the active states ``mask``: the pump and
    each of the n drives alone, the supply pressure held."""
    blocks = [np.arange(M.NPUMP)] + [M.NPUMP + M.NDRV * i + np.arange(M.NDRV) for i in range(n)]
    ev = []
    for idx in blocks:
        idx = idx[mask[idx]]
        ev.append(np.linalg.eigvals(J[np.ix_(idx, idx)]))
    return np.concatenate(ev)


def _check_double_step(hs, h, margin, J, growth, source, info):
    """The step-size choice's steps of 2h (HydraulicSystem.step_tolerance > 0) must be stable too, with the margin:
    InputError on ``sim.step_tolerance`` where they are not; else their radius into ``info``."""
    stable, h_max, rho, is_bound = rosw_max_step(hs, 2.0 * h, margin, J, growth)
    info["double_step_spectral_radius"] = rho
    info["double_step_spectral_radius_is_bound"] = is_bound
    if not stable:
        raise InputError(source, "sim.step_tolerance",
                         f"steps of twice the sub-step ({2e6 * h:.1f} us) are outside ROS34PW2's stability region "
                         f"with a {margin:.1f}x margin (largest stable step {h_max * 1e6:.1f} us): allowed 0 (sub-steps "
                         f"only), or a sub-step of at most {h_max / (2 * margin) * 1e6:.1f} us")


def check_substep(hs, h, margin=1.3, source="scenario", key="sim.hydraulic_substep", integrator="rk4"):
    """Refuse a sub-step h (s) outside the integrator's stability region (with a safety margin on h).

    integrator: "rk4" or "rosw" (the adaptive "merson" needs no check); rosw with ``hs.step_tolerance`` > 0 also
    checks the steps of 2h it may take. Returns a dict with the fastest mode and the stable step, for the run
    summary.
    """
    J = hs.jacobian()
    mask = hs.active_state_mask()
    info = {"integrator": integrator}
    full = []  # the full spectrum, once computed

    def spectrum_of_j():
        if not full:
            full.append(np.linalg.eigvals(J[np.ix_(mask, mask)]))
            info.update(_modes(full[0], "the full Jacobian"))
        return full[0]

    if integrator == "rosw":
        # the fastest and the largest real part from each drive and the pump alone (a few 11 x 11 problems); the
        # full spectrum only where the amplification test needs the growth allowance (below)
        info.update(_modes(_block_spectrum(J, mask, hs.n), "the drive and pump blocks, each alone"))
        stable, h_max, rho, is_bound = rosw_max_step(hs, h, margin, J,
                                                     lambda: max(0.0, float(spectrum_of_j().real.max())))
        name = "ROS34PW2"
        detail = "couplings outside the block Jacobian, "
        info["rosw_spectral_radius"] = rho
        info["rosw_spectral_radius_is_bound"] = is_bound  # Gelfand's upper bound where it passes (rosw_max_step)
        info["stable_at_margin"] = stable
        if stable and getattr(hs, "step_tolerance", 0.0) > 0.0:
            _check_double_step(hs, h, margin, J, lambda: max(0.0, float(spectrum_of_j().real.max())), source, info)
    else:
        ev = spectrum_of_j()
        if integrator == "merson":
            return info
        h_max = rk4_max_step(ev)
        name = "RK4"
        re, im = info["fastest_mode_per_s"]
        detail = f"fastest mode {re:.3g} {im:+.3g}i 1/s ({info['fastest_mode_Hz']:.0f} Hz), "
    info["max_stable_step_s"] = float(h_max)  # rosw: margin * h when stable (a lower bound)
    if h * margin > h_max * (1 + 1e-12):
        raise InputError(source, key,
                         f"sub-step {h * 1e6:.1f} us is outside {name}'s stability region with a {margin:.1f}x "
                         f"margin: {detail}largest stable step {h_max * 1e6:.1f} us; "
                         f"allowed (0, {h_max / margin * 1e6:.1f}] us")
    return info
