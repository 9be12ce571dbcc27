"""exo_mj: servo-hydraulics of a 10-cylinder exoskeleton (Borovin, Kostyuk, Seet 2004) coupled to a MuJoCo body."""

import hashlib
import os
from pathlib import Path

import numba


def _numba_cache_dir():
    """<base>/<hash>: base is $NUMBA_CACHE_DIR if set, else ~/.cache/exo_mj/numba; hash is a short sha256 over the
    path and bytes of every .py file of this package, sorted by path."""
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "exo_mj", "numba")
    root = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return os.path.join(base, digest.hexdigest()[:16])


# numba's on-disk cache (cache=True) checks only the source file of each dispatcher, so a kernel that inlines
# functions (or reads constants) from another file would load stale machine code after that file is edited. One cache
# directory per version of the whole package rules that out. numba reads config.CACHE_DIR when a function is
# decorated (Dispatcher.enable_caching -> _CacheImpl -> UserProvidedCacheLocator.from_function, first in
# _CacheImpl._locator_classes), so setting it here, before any exo_mj module decorates a function, is enough; the
# compiler's config.reload_config() resets it only if NUMBA_* environment variables change. Every edit of the
# package therefore recompiles everything once; old directories are left in place.
numba.config.CACHE_DIR = _numba_cache_dir()
