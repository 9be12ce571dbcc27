"""Study files: TOML, validated into a frozen :class:`Study` (the schema of docs/design-study.md).

A study names one base scenario (``[study] base`` + ``set``) or several (``[[scenario]]`` tables, each ``file``,
``set``, ``label``), the scenario keys to vary (``[vary]``: a list of values, or a range table ``{lo, hi}`` with
``levels`` for a grid and ``scale = "log"`` optionally), how a sweep samples them (``[sweep]``) and what an
optimisation minimises under which constraints (``[optimize]``). Any scenario key is a study variable, written as
for ``--set``: ``duration``, ``hydraulics.pressure_setpoint``, ``params.cylinder.knee.bore``. Values are SI, as in
the scenario files. Every error is one :class:`~exo_mj.errors.InputError` naming the study file and the key.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path

from exo_mj import scenario as scn
from exo_mj.errors import InputError, read_toml

SAMPLINGS = ("grid", "sobol", "lhs")
SOLVE_CACHES = ("study", "user", "off")
#: study-file tables and their keys
TABLES = {"study": ("name", "description", "base", "set", "solve_cache"),
          "sweep": ("sampling", "n", "seed"),
          "optimize": ("objectives", "directions", "sampler", "seed", "batch", "population", "best",
                       "constraints")}
_RANGE_KEYS = ("lo", "hi", "levels", "scale")
#: cylinder parameters fixed by the body model for body-driven modes (MJCF tendon ranges)
BODY_FIXED_PARAMS = ("stroke", "dead_length")


@dataclass(frozen=True)
class Axis:
    """One varied scenario key: ``values`` (a list axis) or a range ``lo``..``hi`` (SI, the key's unit) with
    ``levels`` grid levels and ``scale`` "linear" or "log"; ``integer`` for int keys (values rounded)."""

    key: str
    values: tuple | None = None
    lo: float | None = None
    hi: float | None = None
    levels: int | None = None
    scale: str = "linear"
    integer: bool = False

    @property
    def is_range(self):
        return self.values is None


@dataclass(frozen=True)
class Base:
    """A base scenario: ``label`` (column prefix and best-<label>.toml), ``file``, fixed ``sets`` and the loaded
    :class:`~exo_mj.scenario.Scenario` with them applied."""

    label: str
    file: Path
    sets: tuple
    scenario: scn.Scenario


@dataclass(frozen=True)
class Study:
    """A validated study file (see the module doc)."""

    path: Path
    name: str
    description: str
    bases: tuple
    axes: tuple
    sampling: str = "grid"
    n: int = 0
    seed: int = 0
    solve_cache: str = "study"
    optimize: dict | None = None
    text: str = dataclasses.field(default="", repr=False)

    @property
    def keys(self):
        return tuple(a.key for a in self.axes)


def toml_literal(v):
    """A TOML value literal of ``v`` (floats by repr, so they load back exactly)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"not finite: {v!r}")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_literal(x) for x in v) + "]"
    raise TypeError(f"no TOML literal for {type(v).__name__}")


def _resolve_file(study_path, name, key):
    """A path of the study: relative to the study file if it exists there, else to the repository root."""
    p = Path(name)
    for cand in ((p,) if p.is_absolute() else (study_path.parent / p, scn.REPO_ROOT / p)):
        if cand.is_file():
            return cand
    raise InputError(study_path, key, f"scenario file {name!r} not found (relative to the study file or the "
                     "repository root)")


def _strings(path, key, value):
    if not isinstance(value, list) or not all(isinstance(s, str) for s in value):
        raise InputError(path, key, 'must be a list of "key=value" strings (as for --set)')
    return tuple(value)


def _load_base(path, file, sets, label, key):
    f = _resolve_file(path, file, key)
    try:
        sc = scn.load(f, sets)
    except InputError as exc:
        if exc.source == str(f):  # an error in the scenario file itself: it names that file
            raise
        raise InputError(path, f"{key.rsplit('.', 1)[0]}.set", f"{exc.key}: {exc.message}") from None
    return Base(label or sc.name, f, sets, sc)


def _bases(path, raw):
    st = raw.get("study", {})
    tables = raw.get("scenario")
    if tables is not None and "base" in st:
        raise InputError(path, "scenario", "give either [study] base or [[scenario]] tables, not both")
    if tables is None:
        if "base" not in st:
            raise InputError(path, "study.base", "missing: the base scenario file (or [[scenario]] tables)")
        if not isinstance(st["base"], str):
            raise InputError(path, "study.base", "must be a scenario file name")
        return (_load_base(path, st["base"], _strings(path, "study.set", st.get("set", [])), "", "study.base"),)
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise InputError(path, "scenario", "must be one or more [[scenario]] tables")
    bases = []
    for i, t in enumerate(tables):
        k = f"scenario[{i}]"
        unknown = set(t) - {"file", "set", "label"}
        if unknown:
            raise InputError(path, f"{k}.{sorted(unknown)[0]}", "unknown key; allowed: file, set, label")
        if not isinstance(t.get("file"), str):
            raise InputError(path, f"{k}.file", "missing: the scenario file")
        if not isinstance(t.get("label", ""), str):
            raise InputError(path, f"{k}.label", "must be a string")
        bases.append(_load_base(path, t["file"], _strings(path, f"{k}.set", t.get("set", [])), t.get("label", ""),
                                f"{k}.file"))
    labels = [b.label for b in bases]
    if len(set(labels)) != len(labels):
        raise InputError(path, "scenario", f"labels must differ (got {labels}); set label = ... in each table")
    return tuple(bases)


def key_kind(key):
    """The schema kind ("float", "int", "str", "bool", "tuple") of a study variable; "float" for a hydraulic
    parameter; None for an unknown key."""
    parts = key.split(".")
    if parts[0] == "params":
        return "float" if len(parts) >= 3 else None
    section, name = ("", parts[0]) if len(parts) == 1 else (parts[0], parts[1]) if len(parts) == 2 else (None, None)
    spec = scn.SCHEMA.get(section, {}).get(name) if section is not None else None
    return spec["kind"] if spec else None


def _axis(path, key, value):
    k = f"vary.{key}"
    kind = key_kind(key)
    if kind is None:
        raise InputError(path, k, "not a scenario key; keys are 'key', 'section.key' or 'params.<section>.<key>' "
                         f"(sections: {', '.join(scn.SECTIONS)})")
    if isinstance(value, list):
        if not value:
            raise InputError(path, k, "an empty list; give at least one value")
        if len({toml_literal(v) for v in value}) != len(value):
            raise InputError(path, k, "the list repeats a value")
        return Axis(key, values=tuple(value))
    if not isinstance(value, dict) or "lo" not in value or "hi" not in value:
        raise InputError(path, k, "must be a list of values or a range table {lo = ..., hi = ...}")
    unknown = set(value) - set(_RANGE_KEYS)
    if unknown:
        raise InputError(path, f"{k}.{sorted(unknown)[0]}", f"unknown key; allowed: {', '.join(_RANGE_KEYS)}")
    if kind not in ("float", "int"):
        raise InputError(path, k, f"a range needs a numeric key; {key} is a {kind}: give a list of values")
    lo, hi = value["lo"], value["hi"]
    for name, v in (("lo", lo), ("hi", hi)):
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(path, f"{k}.{name}", "must be a finite number (SI unit of the key)")
    if not lo < hi:
        raise InputError(path, k, f"needs lo < hi, got lo = {lo:g}, hi = {hi:g}")
    scale = value.get("scale", "linear")
    if scale not in ("linear", "log"):
        raise InputError(path, f"{k}.scale", f"{scale!r} is not allowed; one of linear, log")
    if scale == "log" and lo <= 0:
        raise InputError(path, f"{k}.lo", "a log range needs lo > 0")
    levels = value.get("levels")
    if levels is not None and (isinstance(levels, bool) or not isinstance(levels, int) or not 2 <= levels <= 1000):
        raise InputError(path, f"{k}.levels", "must be an integer in [2, 1000]")
    return Axis(key, lo=float(lo), hi=float(hi), levels=levels, scale=scale, integer=kind == "int")


def _int(path, key, value, lo, hi):
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise InputError(path, key, f"must be an integer in [{lo}, {hi}]")
    return value


def _choice(path, key, value, allowed):
    if value not in allowed:
        raise InputError(path, key, f"{value!r} is not allowed; one of {', '.join(allowed)}")
    return value


def load(path):
    """Read and validate the study file ``path``. Returns the :class:`Study`; raises InputError (one line)."""
    path = Path(path)
    raw = read_toml(path, "study file")
    for k, v in raw.items():
        if k not in (*TABLES, "scenario", "vary"):
            raise InputError(path, k, "unknown table; allowed: study, scenario, vary, sweep, optimize")
        if k in TABLES:
            if not isinstance(v, dict):
                raise InputError(path, k, "must be a table")
            for kk in v:
                if kk not in TABLES[k]:
                    raise InputError(path, f"{k}.{kk}", f"unknown key; allowed: {', '.join(TABLES[k])}")
    st = raw.get("study", {})
    for k in ("name", "description"):
        if not isinstance(st.get(k, ""), str):
            raise InputError(path, f"study.{k}", "must be a string")
    bases = _bases(path, raw)
    vary = raw.get("vary")
    if not isinstance(vary, dict) or not vary:
        raise InputError(path, "vary", "missing: the [vary] table of scenario keys and their values")
    axes = tuple(_axis(path, k, v) for k, v in _flatten_vary(vary))
    _check_fixed_params(path, bases, axes)
    sw = raw.get("sweep", {})
    sampling = _choice(path, "sweep.sampling", sw.get("sampling", "grid"), SAMPLINGS)
    n = _int(path, "sweep.n", sw.get("n", 0), 0, 100000)
    seed = _int(path, "sweep.seed", sw.get("seed", 0), 0, 2**32 - 1)
    solve_cache = _choice(path, "study.solve_cache", st.get("solve_cache", "study"), SOLVE_CACHES)
    opt = raw.get("optimize")  # validated by exo_mj.study.optimize.settings
    return Study(path, st.get("name") or path.stem, st.get("description", ""), bases, axes, sampling, n, seed,
                 solve_cache, opt, path.read_text(encoding="utf-8"))


def _flatten_vary(table, prefix=""):
    """[vary] as ((dotted key, list or range table), ...) in file order; nested tables ([vary.hydraulics]) are
    sections, a table with ``lo`` is a range."""
    out = []
    for k, v in table.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict) and "lo" not in v and "hi" not in v:
            out += _flatten_vary(v, key + ".")
        else:
            out.append((key, v))
    return out


def _check_fixed_params(path, bases, axes):
    """Strokes and dead lengths of a body-driven run are the MJCF tendon ranges: refuse varying them there."""
    body_modes = [b for b in bases if _has_body(b.scenario.mode)]
    for a in axes:
        parts = a.key.split(".")
        if body_modes and parts[:2] == ["params", "cylinder"] and parts[-1] in BODY_FIXED_PARAMS:
            raise InputError(path, f"vary.{a.key}", f"the {parts[-1]} of a body-driven run ({body_modes[0].label}) "
                             "is the MJCF tendon range (models/exo.xml, from constants.CYLINDER_GEOMETRY); change "
                             "it there and rebuild the model (models/build_exo.py)")


def _has_body(mode):
    from exo_mj.modes import MODES

    return MODES[mode].has_body


def overrides(axes, values):
    """``--set`` strings for one point: ``key=<TOML literal>`` per axis."""
    return [f"{a.key}={toml_literal(v)}" for a, v in zip(axes, values)]


def resolve(study, base, values):
    """The :class:`~exo_mj.scenario.Scenario` of one point: ``base.scenario`` with the axis values applied.
    Errors name the study file and ``vary.<key>``."""
    try:
        return base.scenario.with_overrides(overrides(study.axes, values))
    except InputError as exc:
        axis = next((a.key for a in study.axes if exc.key == a.key or exc.key.startswith(f"{a.key}[")), None)
        where = f"vary.{axis}" if axis else "vary"
        point = ", ".join(f"{a.key} = {toml_literal(v)}" for a, v in zip(study.axes, values))
        raise InputError(study.path, where, f"{exc.key}: {exc.message} (point {point}, scenario "
                         f"{base.label})") from None
