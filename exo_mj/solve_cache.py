"""On-disk cache of reference solves (the walk's :func:`exo_mj.motion.solve_walk`, ~4-5 s per run otherwise).

A solve is keyed by a sha256 over everything its result depends on:

* the compiled model's arrays that the solve reads (bodies, joints, geoms, keyframes, ``qpos0``, names), so a
  different payload, heel support or MJCF gives a different key;
* the solve's arguments (``repr`` of each, so floats are exact);
* the solver's code (the bytes of ``motion.py``, ``body.py`` and ``constants.py``) and the numpy and scipy
  versions.

The result is stored as ``<kind>-<key>.npz`` (arrays as they are, float64, so a cached result is bit-identical to
the fresh solve; tests/test_study.py checks it), written atomically (:mod:`exo_mj.atomic`) so a reader never sees
half a file; two processes that miss at once both solve and write the same bytes.

Where: :func:`set_directory` (a study points its workers at ``OUT/cache``), else ``$EXO_MJ_SOLVE_CACHE``, else
``~/.cache/exo_mj/solves``; the value ``off`` (either way) disables the cache. An unwritable directory or an
unreadable entry only costs the solve (the run goes on).

Kinds of entries on disk: ``walk-*`` (:func:`walk_solution`, keyed by :data:`MODEL_ARRAYS`, the arguments and
the solver code), ``reference-*`` (:func:`reference`: a body gait's whole sampled reference, keyed by the model's
kinematic and tendon arrays, the gait's name and ``[motion]`` section, dt, duration and the code) and arrays
derived from a model and a reference alone (:func:`reference_arrays`, e.g. ``balance-geometry-*``).

**Warm state** (:func:`warm`): a study worker runs many points in one process; inside ``warm()`` the compiled
MJCF models (:func:`compiled_model`), parsed parameter files (:func:`parameter_file`) and references are also
kept in this process (:func:`memo`, the last :data:`MEMO_ENTRIES`), each caller getting its own deep copy, so a
point run by a warm worker is bit for bit the point run by a fresh one (tests/test_study.py). Outside ``warm()``
(``exo-mj run``) nothing is kept in memory.
"""

from __future__ import annotations

import collections
import contextlib
import copy
import hashlib
import inspect
import io
import json
import os
from pathlib import Path

import numpy as np

from exo_mj import atomic
from exo_mj.errors import InputError

ENV = "EXO_MJ_SOLVE_CACHE"
DEFAULT_DIR = Path.home() / ".cache" / "exo_mj" / "solves"
_PACKAGE = Path(__file__).resolve().parent
#: files whose code decides a solve's result (any edit gives new keys)
SOLVER_FILES = ("motion.py", "body.py", "constants.py", "balance.py")
#: compiled-model arrays a reference solve may read
MODEL_ARRAYS = ("qpos0", "body_parentid", "body_pos", "body_quat", "body_ipos", "body_iquat", "body_mass",
                "body_inertia", "jnt_type", "jnt_bodyid", "jnt_qposadr", "jnt_axis", "jnt_pos", "jnt_range",
                "jnt_limited", "geom_type", "geom_bodyid", "geom_pos", "geom_quat", "geom_size", "key_qpos", "names")

_override = None  # set_directory()'s value: None = not set


def set_directory(path):
    """Use ``path`` (a directory, or "off") for this process; None goes back to the environment / default."""
    global _override
    _override = None if path is None else str(path)


@contextlib.contextmanager
def directory(path):
    """Context manager: :func:`set_directory` ``path`` inside, the previous setting after."""
    global _override
    old = _override
    set_directory(path)
    try:
        yield
    finally:
        _override = old


def cache_dir():
    """The cache directory in use (Path), or None when the cache is off."""
    where = _override if _override is not None else os.environ.get(ENV, "")
    if where.strip().lower() == "off":
        return None
    return Path(where).expanduser() if where.strip() else DEFAULT_DIR


def model_digest(model):
    """sha256 hex digest of the compiled model's :data:`MODEL_ARRAYS` (dtype, shape and bytes of each)."""
    h = hashlib.sha256()
    for name in MODEL_ARRAYS:
        a = np.ascontiguousarray(getattr(model, name))
        h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _code_digest(library_versions=True):
    import scipy

    versions = f"numpy {np.__version__} scipy {scipy.__version__}" if library_versions else "data"
    h = hashlib.sha256(versions.encode())
    for f in SOLVER_FILES:
        h.update(f.encode())
        h.update((_PACKAGE / f).read_bytes())
    return h.hexdigest()


def solve_key(kind, inputs, library_versions=True):
    """The cache key (64 hex) of solve ``kind`` with ``inputs`` (name -> numpy array or value with an exact
    ``repr``; a compiled MuJoCo model goes in as :func:`model_digest`), plus the solver code and, unless
    ``library_versions`` is False (a shipped plan: data that stays valid when numpy or scipy round differently),
    the numpy and scipy versions."""
    h = hashlib.sha256(kind.encode())
    h.update(_code_digest(library_versions).encode())
    for name in sorted(inputs):
        v = inputs[name]
        h.update(name.encode() + b"\0")
        if isinstance(v, np.ndarray):
            a = np.ascontiguousarray(v)
            h.update(f"{a.dtype.str}:{a.shape}".encode() + a.tobytes())
        else:
            h.update(repr(v).encode())
        h.update(b"\0")
    return h.hexdigest()


def cached(kind, inputs, solve, encode, decode):
    """``solve()`` through the cache: ``decode(arrays)`` of the stored entry of (``kind``, ``inputs``; see
    :func:`solve_key`), or the fresh result, then stored as ``encode(result)`` (a dict of arrays)."""
    where = cache_dir()
    if where is None:
        return solve()
    path = where / f"{kind}-{solve_key(kind, inputs)[:40]}.npz"
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                return decode({k: z[k] for k in z.files})
        except (OSError, ValueError, KeyError, EOFError):
            pass  # unreadable or from another layout: solve again and overwrite
    result = solve()
    try:
        atomic.make_dir(where, "solve cache")
        buf = io.BytesIO()
        np.savez(buf, **encode(result))
        atomic.write_bytes_to(path, lambda f: f.write(buf.getvalue()))
    except InputError:
        pass  # the cache is an optimisation: an unwritable directory costs only the next solve
    return result


# -------------------------------------------------------------------------------------------------------------
# the walk's solve (exo_mj.motion.solve_walk)
# -------------------------------------------------------------------------------------------------------------
def _spline_arrays(prefix, sp):
    return {f"{prefix}_x": sp.x, f"{prefix}_c": sp.c, f"{prefix}_axis": np.array(sp.axis),
            f"{prefix}_extrapolate": np.array(str(sp.extrapolate))}


def _spline(a, prefix):
    from scipy.interpolate import CubicSpline

    ext = str(a[f"{prefix}_extrapolate"])
    ext = {"True": True, "False": False}.get(ext, ext)
    return CubicSpline.construct_fast(a[f"{prefix}_c"], a[f"{prefix}_x"], ext, int(a[f"{prefix}_axis"]))


def _encode_walk(sol):
    return {**_spline_arrays("pitch", sol.pitch), **_spline_arrays("ankle", sol.ankle_offset),
            "info": np.array(json.dumps(sol.info))}


def _decode_walk(a):
    from exo_mj.motion import WalkSolution

    return WalkSolution(_spline(a, "pitch"), _spline(a, "ankle"), json.loads(str(a["info"])))


def walk_solution(model, stride_time=1.6, **kwargs):
    """:func:`exo_mj.motion.solve_walk` ``(model, stride_time, **kwargs)`` through the cache: a
    :class:`~exo_mj.motion.WalkSolution` whose splines (pelvis pitch, rad; ankle offset, rad) have the very
    breakpoints and coefficients of the fresh solve."""
    from exo_mj import motion

    inputs = {"model": model_digest(model), "stride_time": stride_time, **kwargs}
    return cached("walk", inputs, lambda: motion.solve_walk(model, stride_time, **kwargs), _encode_walk,
                  _decode_walk)


# -------------------------------------------------------------------------------------------------------------
# warm state: what a study worker keeps in memory between its runs
# -------------------------------------------------------------------------------------------------------------
MEMO_ENTRIES = 16  # a study's worker sees few distinct models, parameter files and references
_memo = collections.OrderedDict()
_warm = 0  # > 0 inside warm()


@contextlib.contextmanager
def warm():
    """Inside: :func:`memo` keeps what it builds in this process (the study engine wraps each run in it)."""
    global _warm
    _warm += 1
    try:
        yield
    finally:
        _warm -= 1


def is_warm():
    """Whether this process is inside :func:`warm` (a study worker's run)."""
    return _warm > 0


def memo(kind, key, make):
    """A deep copy of ``make()``'s result, built once per (``kind``, ``key``) in this process inside :func:`warm`
    (else simply ``make()``). ``key`` must hold everything the result depends on; a copy, so that no caller can
    change what the next one gets. An exception of ``make`` is not kept."""
    if not _warm:
        return make()
    k = (kind, key)
    if k in _memo:
        _memo.move_to_end(k)
    else:
        _memo[k] = make()
        while len(_memo) > MEMO_ENTRIES:
            _memo.popitem(last=False)
    return copy.deepcopy(_memo[k])


def _plans_digest():
    """Digest of what a gait's reference can read besides its own file: the walk planner (exo_mj/balance.py, whose
    solve cache is keyed by its code), the floor's compliance (exo_mj/floor_compliance.py) and the shipped plans
    (models/solves/, read for their very key, so replacing a file without a code edit would otherwise leave a stale
    reference in the cache)."""
    from exo_mj import balance, floor_compliance

    return _bytes_digest(balance.__file__, floor_compliance.__file__, *sorted(balance.SHIPPED.glob("*.npz")))


def _bytes_digest(*paths):
    h = hashlib.sha256()
    for p in paths:
        h.update(str(p).encode() + b"\0")
        with contextlib.suppress(OSError):
            h.update(Path(p).read_bytes())
        h.update(b"\0")
    return h.hexdigest()


#: files next to an MJCF that MuJoCo may read with it (includes, meshes, textures, height fields)
MJCF_ASSETS = (".xml", ".stl", ".obj", ".msh", ".png", ".skn")


def compiled_model(path, options, compile_model):
    """``compile_model()`` (a compiled :class:`mujoco.MjModel` of the MJCF ``path`` with the loader's
    ``options``, a dict) through :func:`memo`: keyed by the path, the options and the bytes of every file of
    :data:`MJCF_ASSETS` in the MJCF's directory and below (an edited model, include or mesh is a new entry)."""
    if not _warm:
        return compile_model()
    return memo("mjcf", mjcf_key(path, options), compile_model)


def mjcf_key(path, options=None):
    """A :func:`memo` key of what MuJoCo compiles from the MJCF ``path`` with the loader's ``options`` (a dict):
    the path, the options and the bytes of every file of :data:`MJCF_ASSETS` in the MJCF's directory and below."""
    path = Path(path).resolve()
    assets = sorted(f for f in path.parent.rglob("*") if f.suffix.lower() in MJCF_ASSETS and f.is_file())
    return str(path), repr(sorted((options or {}).items())), _bytes_digest(*assets)


def parameter_file(path, load):
    """``load(path)`` (a parsed and validated parameter file; ``path`` None for the built-in defaults) through
    :func:`memo`, keyed by the file's path and bytes."""
    if not _warm:
        return load(path)
    return memo("params", (str(path), _bytes_digest(path) if path is not None else ""), lambda: load(path))


#: compiled-model array families a sampled reference may read (kinematics, tendon paths, keyframes); the rest
#: (textures, lights, rendering) does not enter a reference
REFERENCE_ARRAY_PREFIXES = ("body_", "jnt_", "dof_", "geom_", "site_", "tendon_", "wrap_", "key_", "eq_",
                            "actuator_", "name_")


def kinematic_digest(model):
    """sha256 hex digest of every array of ``model`` in :data:`REFERENCE_ARRAY_PREFIXES`, ``qpos0`` and ``names``
    (dtype, shape and bytes; ~0.6 ms, where the whole model with its 5 MB floor texture would take ~50 ms)."""
    h = hashlib.sha256()
    for name in sorted(dir(model)):
        if not (name.startswith(REFERENCE_ARRAY_PREFIXES) or name in ("qpos0", "names")):
            continue
        a = getattr(model, name)
        if isinstance(a, np.ndarray):
            a = np.ascontiguousarray(a)
            h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
            h.update(a.tobytes())
    return h.hexdigest()


def _encode_reference(ref):
    out = {}
    for name, v in vars(ref).items():
        out[f"{'s' if isinstance(v, str) else 'a'}_{name}"] = np.array(v) if isinstance(v, str) else v
    return out


def _decode_reference(a):
    from exo_mj.motion import Reference

    return Reference(**{k[2:]: (str(v) if k.startswith("s_") else v) for k, v in a.items()})


def reference(model, gait_name, motion, dt, duration, gait):
    """``gait(model, motion, dt, duration)`` (a body gait of :data:`exo_mj.motion.GAITS`: the reference sampled at
    every body step, s and m) through the disk cache and :func:`memo`: the very arrays of the fresh computation.
    Keyed by :func:`kinematic_digest`, the gait's name, ``repr(motion)`` (the scenario's [motion] section, exact
    floats), dt, duration, the solver code, the gait's own source file and :func:`_plans_digest` (the planner and
    the shipped plans). A result that is not a plain
    :class:`exo_mj.motion.Reference` of arrays and text is returned uncached."""
    from exo_mj.motion import Reference

    def fresh():
        return gait(model, motion, dt, duration)

    if cache_dir() is None and not _warm:
        return fresh()
    src = inspect.getsourcefile(gait) or ""
    inputs = {"model": kinematic_digest(model), "gait": gait_name, "motion": repr(motion), "dt": dt,
              "duration": duration, "gait_code": _bytes_digest(src), "plans": _plans_digest()}

    def solve():
        ref = fresh()
        if type(ref) is not Reference or not all(isinstance(v, (np.ndarray, str)) for v in vars(ref).values()):
            raise _Uncacheable(ref)
        return ref

    try:
        return memo("reference", solve_key("reference", inputs),
                    lambda: cached("reference", inputs, solve, _encode_reference, _decode_reference))
    except _Uncacheable as exc:
        return exc.args[0]


def reference_arrays(kind, model, ref, compute, source_file):
    """``compute()`` (a tuple of float arrays derived from the model and a sampled reference alone, such as the
    balance feedback's stance shares and moment arms along the reference) through the disk cache and :func:`memo`.
    Keyed by ``kind``, :func:`kinematic_digest`, the bytes of ``ref.t``, ``ref.qpos`` and ``ref.lengths``, the
    solver code and ``source_file`` (the module that computes them). The very arrays of the fresh computation."""
    if cache_dir() is None and not _warm:
        return compute()
    h = hashlib.sha256()
    for name in ("t", "qpos", "lengths"):
        a = np.ascontiguousarray(getattr(ref, name))
        h.update(f"{name}:{a.dtype.str}:{a.shape}".encode() + a.tobytes())
    inputs = {"model": kinematic_digest(model), "reference": h.hexdigest(), "code": _bytes_digest(source_file)}
    return memo(kind, solve_key(kind, inputs), lambda: cached(
        kind, inputs, compute, lambda arrays: {f"a{i}": a for i, a in enumerate(arrays)},
        lambda z: tuple(z[f"a{i}"] for i in range(len(z)))))


class _Uncacheable(Exception):
    """A gait result :func:`reference` does not store (carried out to the caller)."""
