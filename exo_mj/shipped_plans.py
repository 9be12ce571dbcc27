"""The walk plans shipped in ``models/solves/`` (:mod:`exo_mj.balance`) and their upkeep.

A walk with ``walk_plan = "zmp"`` needs its plan (a least-squares solve of 3-11 min on a 2-core machine). The plans
of :data:`VARIANTS` ship with the repository, each under its key (:func:`exo_mj.balance.shipped_path`: the model's
arrays, the plan's arguments and the planner's code, :data:`exo_mj.solve_cache.SOLVER_FILES`), so that a fresh
clone's walk and ``make test`` never solve. Any edit of those files gives new keys and leaves the shipped files
under stale names (tests/test_shipped_plans.py fails then, naming this module). Then::

    .venv/bin/python -m exo_mj.shipped_plans          # re-key: no solve, seconds
    .venv/bin/python -m exo_mj.shipped_plans --solve  # where the edit changed a plan: solve it (minutes each)

Re-keying exports each stale plan again at its solved unknowns (``info["u"]``, :func:`exo_mj.balance.plan_walk`
with ``max_nfev = 0``) with the edited code and moves the shipped file to the new name, its bits unchanged, only
when the export is the shipped plan to round-off (:data:`ROUND_OFF`: both splines' knots and coefficients, ``u``,
the plan's record and its cost). Keys the edited code adds to the record come from the export. Where the edit
changed the plan it says which variant and solves only with ``--solve``.

Why round-off and not bit for bit: the export runs numpy, scipy and MuJoCo, whose results differ in the last bits
between CPUs (vector units, library kernels chosen at run time). Measured between the machine that solved the
shipped default plan and an AMD Zen 3 (AVX2) one: 1.1e-12 of the largest ankle coefficient, 4.6e-13 of the cost;
moving one unknown by 1e-9 rad changes the coefficients by 9e-8 to 1.6e-6 of their largest value.
"""

from __future__ import annotations

import argparse
import io
import json
import sys

import numpy as np

from exo_mj import atomic, balance, body, solve_cache

#: the shipped plans: the default walk's (scenarios/walk.toml) and those of its [motion] options heel_off and
#: walk_export; all on the walk's model (no payload, static bodies fused) at its stride time (s)
MODEL = dict(payload_kg=0.0, fuse_static=True)
STRIDE_TIME = 1.8
VARIANTS = (dict(), dict(export="piecewise"), dict(heel_off=0.15), dict(heel_off=0.2))
#: the solve's record, kept from the shipped file when a plan is exported again at its unknowns
SOLVE_RECORD = ("cost", "nfev", "message")
#: the relative difference (of an array's largest magnitude, or of a number's, at least 1) up to which an export is
#: the shipped plan (module docstring: the CPU's round-off is ~1e-12, a change of the plan 1e-7 and more)
ROUND_OFF = 1e-10


def model():
    return body.load_model(**MODEL)


def _label(variant):
    return ", ".join(f"{k} {v}" for k, v in variant.items()) or "default"


def _exported_as(variant):
    """(heel_off asked, export) as a plan's ``info`` records them (a heel-off is always exported piecewise)."""
    heel_off = float(variant.get("heel_off", 0.0))
    return heel_off, "piecewise" if heel_off or variant.get("export") == "piecewise" else "periodic"


def _read(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _write(path, arrays):
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic.write_bytes_to(path, lambda f: f.write(buf.getvalue()))


def missing(m=None):
    """The variants whose shipped plan is not under its current key (list of dicts)."""
    m = model() if m is None else m
    return [v for v in VARIANTS if not balance.shipped_path(m, STRIDE_TIME, **v).is_file()]


def _stale_file_of(variant, current):
    """The shipped file (not one of the ``current`` paths) whose plan is this variant's, or None."""
    for path in sorted(balance.SHIPPED.glob("walk_zmp-*.npz")):
        if path in current:
            continue
        info = json.loads(str(_read(path)["info"]))
        if (float(info.get("heel_off_asked", 0.0)), info.get("export", "periodic")) == _exported_as(variant):
            return path
    return None


def _same_to_round_off(a, b):
    """a and b (arrays, numbers, strings, lists or dicts as a plan's arrays and JSON record hold them) agree to
    :data:`ROUND_OFF`; the same types and shapes, the same text."""
    if isinstance(a, dict) or isinstance(b, dict):
        return (isinstance(a, dict) and isinstance(b, dict) and a.keys() == b.keys()
                and all(_same_to_round_off(a[k], b[k]) for k in a))
    a, b = np.asarray(a), np.asarray(b)
    if a.shape != b.shape or a.dtype.kind != b.dtype.kind:
        return False
    if a.dtype.kind not in "fiu" or a.size == 0:
        return bool(np.array_equal(a, b))
    scale = max(float(np.abs(a).max()), float(np.abs(b).max()), 1e-300 if a.ndim else 1.0)
    return bool(np.abs(a.astype(float) - b.astype(float)).max() <= ROUND_OFF * scale)


def _export_again(m, variant, arrays):
    """The shipped plan (arrays as stored; its record completed by the export's new keys) where today's code
    exports it again at its unknowns to round-off (:data:`ROUND_OFF`), else None."""
    info = json.loads(str(arrays["info"]))
    sol = balance.plan_walk(m, STRIDE_TIME, u0=np.array(info["u"]), max_nfev=0, **variant)
    fresh = solve_cache._encode_walk(sol)
    same = fresh.keys() == arrays.keys()
    same = same and all(_same_to_round_off(fresh[k], arrays[k]) for k in arrays if k != "info")
    # the plan's own record (step, closure, planned ZMP margins, ...) too: an edit of the residual (the ZMP) leaves
    # the export at u unchanged but moves these, and the solve's optimum with them
    same = same and all(_same_to_round_off(sol.info.get(k), v) for k, v in info.items() if k not in SOLVE_RECORD)
    # the cost at u: another residual with the same record still shows here
    same = same and _same_to_round_off(sol.info["cost"], info["cost"])
    if not same:
        return None
    return {**arrays, "info": np.array(json.dumps({**sol.info, **info}))}


def upkeep(solve=False, say=print):
    """Bring every variant's shipped plan under its current key (module docstring); stale files are removed once
    their plan is written under the new key. Returns the variants still missing (empty: all current)."""
    m = model()
    current = {balance.shipped_path(m, STRIDE_TIME, **v) for v in VARIANTS}
    left = []
    for variant in missing(m):
        new = balance.shipped_path(m, STRIDE_TIME, **variant)
        old = _stale_file_of(variant, current)
        arrays = _export_again(m, variant, _read(old)) if old is not None else None
        if arrays is not None:
            _write(new, arrays)
            old.unlink()
            say(f"{_label(variant)}: re-keyed {old.name} -> {new.name} (the same plan to round-off)")
        elif solve:
            say(f"{_label(variant)}: solving (minutes) ...")
            _write(new, solve_cache._encode_walk(balance.planned_walk(m, STRIDE_TIME, **variant)))
            if old is not None:
                old.unlink()
            say(f"{_label(variant)}: solved -> {new.name}")
        else:
            why = "no shipped plan of it" if old is None else f"today's code changes the plan of {old.name}"
            say(f"{_label(variant)}: {why}; --solve solves it")
            left.append(variant)
    for path in sorted(set(balance.SHIPPED.glob("walk_zmp-*.npz")) - current):
        say(f"not a shipped variant's plan (left in place): {path.name}")
    return left


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m exo_mj.shipped_plans", description=__doc__.split("\n\n")[0])
    ap.add_argument("--solve", action="store_true", help="solve the plans the code changed (minutes each)")
    args = ap.parse_args(argv)
    left = upkeep(solve=args.solve)
    if not left:
        print(f"all {len(VARIANTS)} shipped plans are current ({balance.SHIPPED})")
    return 1 if left else 0


if __name__ == "__main__":
    sys.exit(main())
