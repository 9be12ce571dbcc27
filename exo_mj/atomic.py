"""Atomic file writes: the one place where exo_mj writes a result file.

Every writer goes through :func:`replacing`: the content goes to a temporary file in the same directory, which is
renamed over the destination only when it is complete (``os.replace`` is atomic on POSIX), so a reader never sees
a half-written file and an interrupted write leaves the old file as it was. An unwritable location becomes one
:class:`~exo_mj.errors.InputError` line naming the file.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from exo_mj.errors import InputError


@contextlib.contextmanager
def replacing(path):
    """Yield a temporary path next to ``path``; on success it replaces ``path``, on failure it is removed.

    The temporary name keeps the suffix (``.name.tmp.png``), so tools that pick a format by suffix (matplotlib,
    ffmpeg) still do."""
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise InputError(path, "<file>", f"cannot write ({exc.strerror or exc})") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path, text):
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with replacing(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_bytes_to(path, writer):
    """Call ``writer(file)`` on a binary file object and move the result to ``path`` atomically (fsync'd)."""
    with replacing(path) as tmp:
        with open(tmp, "wb") as f:
            writer(f)
            f.flush()
            os.fsync(f.fileno())


def savefig(fig, path, dpi, **kwargs):
    """``fig.savefig`` to ``path`` atomically (``kwargs`` go to savefig)."""
    with replacing(path) as tmp:
        fig.savefig(tmp, dpi=dpi, **kwargs)


def make_dir(path, what="--out"):
    """Create a directory (and its parents), or raise one InputError line saying why it cannot be."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(path, what, f"cannot create the directory ({exc.strerror or exc})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise InputError(path, what, "directory is not writable")
    return path
