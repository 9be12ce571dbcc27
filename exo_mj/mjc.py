"""MuJoCo's C functions for compiled code: the library of the installed wheel, the functions the fast stepping loop
calls (as numba external functions, resolved by symbol name, so the loop stays in numba's on-disk cache), and the
byte layout of the few ``mjData`` fields the loop reads directly (the sizes and addresses of the variable-size
constraint arrays of the mobility refresh), and :func:`constraint_rows`, which reads them from compiled code.

Everything here assumes MuJoCo internals that the Python bindings do not promise: the library file next to the
bindings, the exported symbols of :data:`FUNCTIONS`, and an ``mjData`` layout as described by
``mujoco.introspect``. :func:`unavailable` checks all of them against the bindings and says what is missing
(``tests/test_fast_path.py`` fails loudly with that text); :class:`DataLayout` verifies every offset it computes
against the values the bindings report. The compatible versions are :data:`SUPPORTED` (also in pyproject.toml).
"""

from __future__ import annotations

import ctypes
import glob
import os

import mujoco
import numpy as np
from numba import njit, types

#: MuJoCo versions the C-call path is written and tested for, [low, high) (pyproject.toml pins the same range)
SUPPORTED = ((3, 2, 0), (5, 0, 0))

_VOIDP = types.intp  # a pointer passes as a 64-bit integer (same ABI register on x86-64 and aarch64)
#: name -> numba signature of every MuJoCo C function the fast loop calls (mjModel*, mjData*, ...)
FUNCTIONS = {
    "mj_forward": types.void(_VOIDP, _VOIDP),
    "mj_forwardSkip": types.void(_VOIDP, _VOIDP, types.int32, types.int32),
    "mj_implicit": types.void(_VOIDP, _VOIDP),
    "mj_fwdActuation": types.void(_VOIDP, _VOIDP),
    "mj_checkPos": types.void(_VOIDP, _VOIDP),
    "mj_checkVel": types.void(_VOIDP, _VOIDP),
    "mj_checkAcc": types.void(_VOIDP, _VOIDP),
    "mj_step": types.void(_VOIDP, _VOIDP),  # benchmarks/bench_coupled.py: MuJoCo alone, compiled
    "mj_contactForce": types.void(_VOIDP, _VOIDP, types.int32, _VOIDP),  # exo_mj/contact_kernels.py
}
#: the mjData fields the loop reads through :class:`DataLayout` (ints, then pointers into the arena)
INT_FIELDS = ("nefc", "nisland", "ne", "nf")
POINTER_FIELDS = ("efc_J", "efc_D", "efc_state", "iefc_D", "iefc_state", "map_iefc2efc", "efc_type", "efc_id",
                  "efc_aref")
#: the index in DataLayout.offs of each field
OFFS = {f: i for i, f in enumerate((*INT_FIELDS, "arena", *POINTER_FIELDS))}


@njit(cache=True, inline="always")
def _inside(off, width, count, size):
    """An array of count entries of width bytes at byte offset off lies aligned inside an arena of size entries."""
    return off >= 0 and off % width == 0 and off // width + count <= size


_O = OFFS  # indices into DataLayout.offs (compile-time constants below)
_O_NEFC, _O_NISLAND, _O_NE, _O_NF, _O_ARENA = _O["nefc"], _O["nisland"], _O["ne"], _O["nf"], _O["arena"]
_O_EFC_J, _O_EFC_D, _O_EFC_STATE, _O_IEFC_D, _O_IEFC_STATE, _O_MAP = (_O["efc_J"], _O["efc_D"], _O["efc_state"],
                                                                     _O["iefc_D"], _O["iefc_state"],
                                                                     _O["map_iefc2efc"])
_O_EFC_TYPE, _O_EFC_ID, _O_EFC_AREF = _O["efc_type"], _O["efc_id"], _O["efc_aref"]


@njit(cache=True)
def constraint_rows(efc, nv):
    """(ok, nefc, efc_J (nefc * nv,), row_D, row_state, row_efc, efc_type, efc_id, efc_aref, ne, nf) of the last
    constraint solve from the MjData arena (see mjc.DataLayout); ok False where an address is outside the arena
    or misaligned."""
    ints, words, arena_f, arena_i, offs = efc
    nefc = ints[offs[_O_NEFC]]
    nisland = ints[offs[_O_NISLAND]]
    ne = ints[offs[_O_NE]]
    nf = ints[offs[_O_NF]]
    base = np.int64(words[offs[_O_ARENA]])
    ok = nefc >= 0
    # offsets (bytes) in the arena of efc_J and of the rows' D, state and efc index (islands: the iefc arrays)
    jj = np.int64(words[offs[_O_EFC_J]]) - base
    tt = np.int64(words[offs[_O_EFC_TYPE]]) - base
    ii = np.int64(words[offs[_O_EFC_ID]]) - base
    rr = np.int64(words[offs[_O_EFC_AREF]]) - base
    if nisland:
        dd = np.int64(words[offs[_O_IEFC_D]]) - base
        ss = np.int64(words[offs[_O_IEFC_STATE]]) - base
        mm = np.int64(words[offs[_O_MAP]]) - base
    else:
        dd = np.int64(words[offs[_O_EFC_D]]) - base
        ss = np.int64(words[offs[_O_EFC_STATE]]) - base
        mm = np.int64(0)
    if nefc:
        ok = ok and _inside(jj, 8, nefc * nv, arena_f.size) and _inside(dd, 8, nefc, arena_f.size)
        ok = ok and _inside(ss, 4, nefc, arena_i.size) and (nisland == 0 or _inside(mm, 4, nefc, arena_i.size))
        ok = ok and _inside(tt, 4, nefc, arena_i.size) and _inside(ii, 4, nefc, arena_i.size)
        ok = ok and _inside(rr, 8, nefc, arena_f.size)
    if not ok or nefc == 0:
        return (ok, 0, arena_f[:0], arena_f[:0], arena_i[:0], arena_i[:0], arena_i[:0], arena_i[:0], arena_f[:0],
                ne, nf)
    efc_J = arena_f[jj // 8: jj // 8 + nefc * nv]
    row_D = arena_f[dd // 8: dd // 8 + nefc]
    row_state = arena_i[ss // 4: ss // 4 + nefc]
    row_efc = arena_i[mm // 4: mm // 4 + nefc] if nisland else arena_i[:0]
    return (True, nefc, efc_J, row_D, row_state, row_efc, arena_i[tt // 4: tt // 4 + nefc],
            arena_i[ii // 4: ii // 4 + nefc], arena_f[rr // 8: rr // 8 + nefc], ne, nf)

def version():
    return tuple(int(x) for x in mujoco.__version__.split(".")[:3])


def library_path():
    """The libmujoco shared library of the installed wheel (the one the bindings are linked against)."""
    here = os.path.dirname(mujoco.__file__)
    exact = os.path.join(here, f"libmujoco.so.{mujoco.__version__}")
    if os.path.isfile(exact):
        return exact
    found = sorted(glob.glob(os.path.join(here, "libmujoco.so*")) + glob.glob(os.path.join(here, "libmujoco*.dylib")))
    return found[0] if found else None


_LOADED = None  # (path, error) after the first call of load()


def load():
    """Make the library's symbols visible to numba's linker (once). Returns '' or why it cannot be done."""
    global _LOADED
    if _LOADED is None:
        path = library_path()
        err = ""
        if version() < SUPPORTED[0] or version() >= SUPPORTED[1]:
            err = f"MuJoCo {mujoco.__version__} is outside the supported range {SUPPORTED}"
        elif path is None:
            err = f"no libmujoco shared library next to the bindings in {os.path.dirname(mujoco.__file__)}"
        else:
            try:
                lib = ctypes.CDLL(path)  # the same, already loaded, instance as the bindings'
                missing = [f for f in FUNCTIONS if not hasattr(lib, f)]
                if missing:
                    err = f"{path} lacks the symbols {missing}"
                else:
                    import llvmlite.binding as llvm

                    llvm.load_library_permanently(path)
            except OSError as exc:
                err = f"cannot load {path}: {exc}"
        _LOADED = (path, err)
    return _LOADED[1]


def external(name):
    """The numba external function of MuJoCo's C function ``name`` (call :func:`load` before compiling)."""
    return types.ExternalFunction(name, FUNCTIONS[name])


# ---------------------------------------------------------------------------------------------- mjData layout
_SCALARS = {"mjtNum": ctypes.c_double, "double": ctypes.c_double, "float": ctypes.c_float, "int": ctypes.c_int,
            "mjtSize": ctypes.c_uint64, "size_t": ctypes.c_size_t, "uintptr_t": ctypes.c_size_t,
            "mjtBool": ctypes.c_ubyte, "mjtByte": ctypes.c_ubyte, "char": ctypes.c_char,
            "unsigned char": ctypes.c_ubyte,
            "uint64_t": ctypes.c_uint64, "int64_t": ctypes.c_int64, "uint32_t": ctypes.c_uint32,
            "int32_t": ctypes.c_int32, "uint8_t": ctypes.c_uint8, "unsigned int": ctypes.c_uint}


def _ctype(t, structs):
    from mujoco.introspect import ast_nodes as a

    if isinstance(t, a.PointerType):
        return ctypes.c_void_p
    if isinstance(t, a.ArrayType):
        c = _ctype(t.inner_type, structs)
        for n in reversed(t.extents):
            c = c * n
        return c
    if isinstance(t, a.ValueType):
        if t.name in _SCALARS:
            return _SCALARS[t.name]
        if t.name in structs:
            return _struct(t.name, structs)
        if t.name.startswith("mjt"):  # an enum
            return ctypes.c_int
    raise TypeError(f"no C layout for the type {t!r}")


_CACHE = {}


def _struct(name, structs):
    if name not in _CACHE:
        fields = [(f.name, _ctype(f.type, structs)) for f in structs[name].fields]
        _CACHE[name] = type(name, (ctypes.Structure,), {"_fields_": fields})
    return _CACHE[name]


class DataLayout:
    """Byte offsets of :data:`INT_FIELDS` and :data:`POINTER_FIELDS` in ``mjData`` and numpy views of the MjData
    struct and its arena, for the compiled loop. The offsets come from ``mujoco.introspect`` and are checked here
    against the bindings (every int field and the pointer of every fixed-size array the check can see); a mismatch
    raises RuntimeError, naming the field.

    Attributes: words (uint64 view of the struct), ints (int32 view of the same bytes), arena_f (float64 view of
    the arena), arena_i (int32 view), offs (int64: int32 indices of INT_FIELDS, then uint64 indices of the arena
    pointer and of POINTER_FIELDS), arena_base (address).
    """

    def __init__(self, data):
        from mujoco.introspect import structs

        st = _struct("mjData", structs.STRUCTS)
        self.size = ctypes.sizeof(st)
        addr = data._address
        raw = (ctypes.c_uint8 * self.size).from_address(addr)
        self._raw = raw
        self.words = np.frombuffer(raw, dtype=np.uint64, count=self.size // 8)
        self.ints = np.frombuffer(raw, dtype=np.int32, count=self.size // 4)
        off = {f: getattr(st, f).offset for f, _ in st._fields_}
        self._check(data, off)
        self.arena_base = int(self.words[off["arena"] // 8])
        narena = int(data.narena) if hasattr(data, "narena") else int(self.words[off["narena"] // 8])
        buf = (ctypes.c_uint8 * narena).from_address(self.arena_base)
        self._buf = buf
        self.arena_f = np.frombuffer(buf, dtype=np.float64, count=narena // 8)
        self.arena_i = np.frombuffer(buf, dtype=np.int32, count=narena // 4)
        self.offs = np.array([off[f] // 4 for f in INT_FIELDS] + [off["arena"] // 8]
                             + [off[f] // 8 for f in POINTER_FIELDS], dtype=np.int64)

    def _check(self, data, off):
        for f in ("ncon", "ne", "nf", "nl", *INT_FIELDS):
            o = off[f]
            if o % 4 or int(self.ints[o // 4]) != int(getattr(data, f)):
                raise RuntimeError(f"mjData.{f}: the introspected offset {o} does not hold the bindings' value")
        for f in ("qpos", "qvel", "qacc", "ctrl", "qfrc_applied", "ten_J", "M", *POINTER_FIELDS, "arena"):
            o = off[f]
            if o % 8:
                raise RuntimeError(f"mjData.{f}: offset {o} is not pointer-aligned")
            a = getattr(data, f, None)
            if a is None or not isinstance(a, np.ndarray) or a.size == 0:
                continue  # empty now (no constraint rows) or not an array in the bindings
            if int(self.words[o // 8]) != a.ctypes.data:
                raise RuntimeError(f"mjData.{f}: the introspected offset {o} does not hold the array's address")

    def check_arrays(self, data):
        """True if every pointer field that is non-empty now is the bindings' array (a check at a state with
        constraint rows)."""
        from mujoco.introspect import structs

        off = {f: getattr(_struct("mjData", structs.STRUCTS), f).offset for f in POINTER_FIELDS}
        for f in POINTER_FIELDS:
            a = getattr(data, f)
            if a.size and int(self.words[off[f] // 8]) != a.ctypes.data:
                return False
        return True


def unavailable(data=None):
    """'' if the C-call path can run here (library, symbols, version and, given an MjData, its layout), else why
    not."""
    err = load()
    if err or data is None:
        return err
    try:
        DataLayout(data)
    except (RuntimeError, TypeError, KeyError, AttributeError) as exc:
        return f"mjData layout: {exc}"
    return ""
