"""exo_mj: servo-hydraulics of a 10-cylinder exoskeleton (Borovin, Kostyuk, Seet 2004) coupled to a MuJoCo body."""

import ast
import hashlib
import os
import re
from pathlib import Path

# One BLAS thread: the package's dense linear algebra is small (the 116 x 116 Jacobian's eigenvalues and the
# integrator's amplification matrix in the start-up stability check, the equilibrium solves), where OpenBLAS's
# threads cost more than they give (eigvals of 116 x 116 3-8x slower with 2 threads than with 1 on the 2-core
# development VM under load: 6.6 s of a 9.8 s start-up; benchmarks/README.md), and a threaded BLAS's summation order
# depends on its thread count, so one thread also gives a plain run the round-off of a sweep's or a Dask cluster's
# workers (which run with OMP_NUM_THREADS=1). The variables reach BLAS libraries loaded later (scipy's own) and child
# processes; threadpoolctl sets the ones already loaded. A user's own setting of the variables is kept.
_USER_THREADS = any(v in os.environ for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"))
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numba  # noqa: E402
import threadpoolctl  # noqa: E402

if not _USER_THREADS:
    threadpoolctl.threadpool_limits(1, user_api="blas")


_COMPILED = re.compile(rb"^\s*@(numba\.)?(njit|jit|vectorize|guvectorize|cfunc)\b", re.M)


def _imported_files(path, root):
    """The package's .py files that ``path`` imports (``import exo_mj.x``, ``from exo_mj.x import y``, at any
    level of the file), with the ``__init__.py`` of each package on the way."""
    out = set()
    for node in ast.walk(ast.parse(path.read_bytes())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            parts = name.split(".")
            if parts[0] != root.name:
                continue
            for k in range(1, len(parts) + 1):
                base = root.joinpath(*parts[1:k])
                for f in (base / "__init__.py", base.with_suffix(".py")):
                    if f.is_file():
                        out.add(f)
    return out


def kernel_sources(root=None):
    """The files whose contents compiled kernels depend on: every file of the package with a numba decorator and
    everything those import from the package, transitively (sorted)."""
    root = Path(root or Path(__file__).resolve().parent)
    todo = [p for p in root.rglob("*.py") if _COMPILED.search(p.read_bytes())]
    seen = set(todo)
    while todo:
        for f in _imported_files(todo.pop(), root):
            if f not in seen:
                seen.add(f)
                todo.append(f)
    return sorted(seen)


def _sources_digest(root):
    """sha256 hex over the path and bytes of every file of :func:`kernel_sources`."""
    digest = hashlib.sha256()
    for path in kernel_sources(root):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()


def _numba_cache_dir(root=None):
    """<base>/<hash>: base is $NUMBA_CACHE_DIR if set, else ~/.cache/exo_mj/numba; hash is a short sha256 over the
    path and bytes of every file of :func:`kernel_sources`. Finding those files parses the package (~0.3-0.8 s per
    process start here), so the hash is also kept in <base>/sources/, looked up by the path, modification time and
    size of every .py file of the package: any edit gives another stamp (numba's own cache goes by a file's time
    and size alike) and the hash is then computed afresh."""
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "exo_mj", "numba")
    root = Path(root or Path(__file__).resolve().parent)
    stamp = hashlib.sha256(str(root).encode())
    for path in sorted(root.rglob("*.py")):
        st = path.stat()
        stamp.update(f"{path.relative_to(root).as_posix()}\0{st.st_mtime_ns}\0{st.st_size}\0".encode())
    memo = Path(base) / "sources" / stamp.hexdigest()[:32]
    try:
        digest = memo.read_text().strip()
    except OSError:
        digest = ""
    if len(digest) != 64:
        digest = _sources_digest(root)
        try:  # written whole or not at all (a rename); a read-only base only costs the parse next time
            memo.parent.mkdir(parents=True, exist_ok=True)
            tmp = memo.with_name(f"{memo.name}.{os.getpid()}.tmp")
            tmp.write_text(digest)
            os.replace(tmp, memo)
        except OSError:
            pass
    return os.path.join(base, digest[:16])

# numba's on-disk cache (cache=True) checks only the source file of each dispatcher, so a kernel that inlines
# functions (or reads constants) from another file would load stale machine code after that file is edited. One cache
# directory per version of the whole package rules that out. numba reads config.CACHE_DIR when a function is
# decorated (Dispatcher.enable_caching -> _CacheImpl -> UserProvidedCacheLocator.from_function, first in
# _CacheImpl._locator_classes), so setting it here, before any exo_mj module decorates a function, is enough; the
# compiler's config.reload_config() resets it only if NUMBA_* environment variables change. Every edit of a file that
# compiled code can see (a numba file or anything it imports from the package) recompiles everything once; edits of
# the rest (plots, studies, reports, the CLI) do not. Old directories are left in place.
numba.config.CACHE_DIR = _numba_cache_dir()


def _compile_under_a_lock(cache_dir):
    """Let one process at a time compile (or load) each kernel: numba.core.dispatcher.Dispatcher.compile runs holding
    an exclusive lock (fcntl, released with its file) on a file of <cache_dir>.locks/ named after the function and the
    signature; re-entered freely by the same thread (recursion). Other kernels compile in parallel, and since compiles
    nest only down the call graph (a kernel's callees) no two processes can wait on each other.

    Why: a kernel's machine code depends at round-off on whether its callees were compiled in the same process (numba
    links their IR, which LLVM may inline and reassociate) or loaded from the cache (machine code). Two processes
    compiling the same kernel on a cold cache at once then run different code, and whichever saves last is what later
    processes load: the same input gave results that differed in the last bits (the fresh-clone CI's parallel runs).
    Under the lock the second process finds the first one's saved kernel and loads it, so every process runs the
    one compiled version of each kernel."""
    try:
        import fcntl
    except ImportError:  # not POSIX: numba's own behaviour
        return
    import threading

    from numba.core import dispatcher

    original = dispatcher.Dispatcher.compile
    if getattr(original, "_exo_mj_locked", False):
        return
    held = threading.local()
    folder = cache_dir.rstrip(os.sep) + ".locks"

    def compile(self, sig):
        py = self.py_func
        key = hashlib.sha256(f"{py.__module__}.{py.__qualname__}:{sig}".encode()).hexdigest()[:24]
        mine = held.__dict__.setdefault("keys", set())
        if key in mine:
            return original(self, sig)
        try:
            os.makedirs(folder, exist_ok=True)
            handle = open(os.path.join(folder, key), "a")
        except OSError:  # a read-only cache location: compile unlocked, as numba does
            return original(self, sig)
        with handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            mine.add(key)
            try:
                return original(self, sig)
            finally:
                mine.discard(key)

    compile._exo_mj_locked = True
    dispatcher.Dispatcher.compile = compile


_compile_under_a_lock(numba.config.CACHE_DIR)
