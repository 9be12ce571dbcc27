"""Reading and writing a run's results bundle.

A run directory holds:

* ``summary.json``: ``scenario``, ``model`` (scene XML path or null), ``status``,
  ``cylinders`` (dict keyed by actuator name, order preserved), ...
* ``timeseries.npz``: one 1-D array of length n_samples per channel (SI units),
  plus ``qpos`` (n_samples, nq) for runs with a body and ``units``, a 0-d array
  holding a JSON string that maps channel name -> unit string.

Rendering and plotting read only this bundle; they never re-simulate.
"""

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from exo_mj import atomic
from exo_mj.errors import InputError

SUMMARY_FILE = "summary.json"
TIMESERIES_FILE = "timeseries.npz"
# Keys in timeseries.npz that are not 1-D channels.
QPOS_KEY = "qpos"
UNITS_KEY = "units"


@dataclass
class RunData:
    """One saved run, fully loaded into memory.

    Attributes:
        path: the run directory.
        summary: the parsed summary.json.
        channels: channel name -> 1-D float array of shape (n_samples,), SI units;
            excludes ``qpos`` and ``units``.
        units: channel name -> unit string (empty if the bundle has none).
        qpos: MuJoCo qpos of shape (n_samples, nq), or None for a prescribed-load run.
        cylinders: actuator names of the cylinders, in summary order.
    """

    path: Path
    summary: dict
    channels: dict
    units: dict = field(default_factory=dict)
    qpos: np.ndarray | None = None
    cylinders: list = field(default_factory=list)

    @property
    def time(self):
        """Sample times, s, shape (n_samples,)."""
        return self.channels["time"]

    def channel(self, name):
        """The channel `name`, or raise InputError naming the npz file and the key."""
        try:
            return self.channels[name]
        except KeyError:
            raise InputError(self.path / TIMESERIES_FILE, name, "channel missing from run") from None

    def joints(self):
        """Joint names that have a ``joint.<name>.angle`` or ``.torque`` channel, in file order."""
        names = []
        for key in self.channels:
            parts = key.split(".")
            if len(parts) >= 3 and parts[0] == "joint" and parts[-1] in ("angle", "torque"):
                name = ".".join(parts[1:-1])
                if name not in names:
                    names.append(name)
        return names


def load_run(run_dir):
    """Load a run directory written by the simulator.

    Args:
        run_dir: path to the run directory.

    Returns:
        RunData.

    Raises:
        InputError: the directory, summary.json or timeseries.npz is missing or
            malformed, or the channels have inconsistent lengths.
    """
    path = Path(run_dir)
    if not path.is_dir():
        raise InputError(path, "run_dir", "no such run directory")
    summary = _load_summary(path / SUMMARY_FILE)
    channels, units, qpos = _load_timeseries(path / TIMESERIES_FILE)
    cylinders = _cylinder_names(summary, channels)
    return RunData(path=path, summary=summary, channels=channels, units=units, qpos=qpos, cylinders=cylinders)


def save_timeseries(path, channels, units):
    """Write a timeseries.npz atomically (:mod:`exo_mj.atomic`).

    Args:
        path: destination file, normally ``RUN_DIR/timeseries.npz``.
        channels: name -> array. 1-D arrays of one common length n_samples,
            except ``qpos`` of shape (n_samples, nq). Must include ``time`` (s).
        units: channel name -> unit string; stored as a JSON string under ``units``.

    Raises:
        ValueError: a reserved or missing key, or arrays of inconsistent shape
            (a programming error in the caller, not user input).
    """
    path = Path(path)
    if UNITS_KEY in channels:
        raise ValueError(f"'{UNITS_KEY}' is reserved for the unit table; pass units separately")
    if "time" not in channels:
        raise ValueError("channels must include 'time'")
    arrays = {name: np.asarray(value) for name, value in channels.items()}
    n = arrays["time"].shape[0] if arrays["time"].ndim == 1 else -1
    for name, arr in arrays.items():
        want_ndim = 2 if name == QPOS_KEY else 1
        if arr.ndim != want_ndim or arr.shape[0] != n:
            raise ValueError(
                f"channel {name!r} has shape {arr.shape}; expected {want_ndim}-D with {n} samples (like 'time')"
            )
    arrays[UNITS_KEY] = np.array(json.dumps(dict(units)))
    # a file object stops np.savez from appending ".npz" to the temporary name
    atomic.write_bytes_to(path, lambda f: np.savez(f, **arrays))


def _load_summary(file):
    if not file.is_file():
        raise InputError(file, SUMMARY_FILE, "missing; is this a run directory?")
    try:
        summary = json.loads(file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(file, SUMMARY_FILE, f"not readable JSON ({exc})") from None
    if not isinstance(summary, dict):
        raise InputError(file, SUMMARY_FILE, "must hold a JSON object")
    return summary


def _load_timeseries(file):
    """Return (channels, units, qpos) from timeseries.npz; see RunData."""
    if not file.is_file():
        raise InputError(file, TIMESERIES_FILE, "missing; the run wrote no time series")
    try:
        # allow_pickle=False: units is a plain unicode array, so nothing needs unpickling.
        with np.load(file, allow_pickle=False) as npz:
            raw = {key: npz[key] for key in npz.files}
    except (OSError, ValueError) as exc:
        raise InputError(file, TIMESERIES_FILE, f"not a readable npz ({exc})") from None

    units = {}
    if UNITS_KEY in raw:
        try:
            units = json.loads(str(raw.pop(UNITS_KEY)))
        except json.JSONDecodeError as exc:
            raise InputError(file, UNITS_KEY, f"not a JSON string ({exc})") from None
    qpos = raw.pop(QPOS_KEY, None)

    if "time" not in raw:
        raise InputError(file, "time", "channel missing from run")
    n = raw["time"].shape[0] if raw["time"].ndim == 1 else -1
    if n < 2:
        raise InputError(file, "time", "need a 1-D channel with at least 2 samples")
    for name, arr in raw.items():
        if arr.ndim != 1 or arr.shape[0] != n:
            raise InputError(file, name, f"shape {arr.shape}; expected ({n},) like 'time'")
    if qpos is not None and (qpos.ndim != 2 or qpos.shape[0] != n):
        raise InputError(file, QPOS_KEY, f"shape {qpos.shape}; expected ({n}, nq)")
    channels = {name: arr.astype(float, copy=False) for name, arr in raw.items()}
    return channels, units, qpos


def _cylinder_names(summary, channels):
    """Cylinder actuator names: summary["cylinders"] keys, else ``<cyl>.force`` channel prefixes."""
    cylinders = summary.get("cylinders")
    if isinstance(cylinders, dict) and cylinders:
        return list(cylinders)
    return [key[: -len(".force")] for key in channels if key.endswith(".force") and not key.startswith("joint.")]


def json_default(o):
    """JSON for numpy scalars and arrays and paths (the bundle's summary.json and the report's JSON)."""
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(type(o))


def write_json(path, obj):
    """Write ``obj`` as JSON atomically (temporary file, then rename)."""
    atomic.write_text(path, json.dumps(obj, indent=2, default=json_default, allow_nan=True))
