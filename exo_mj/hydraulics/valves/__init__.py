"""The servo-valve types of a drive: :data:`VALVE_TYPES`, chosen by the scenario's ``hydraulics.valve_type``.

Each entry is a :class:`ValveType`: the integer code the compiled right-hand side dispatches on (``G[G_VALVE]``),
the drive states the type does not use (held constant, like the reduced fidelity level's
``network.REDUCED_FROZEN``; the start-up stability check, the equilibrium solve and the bench experiments leave
them out), whether it has a pilot stage, how its own parameters are packed into the valve-type block of the drive
matrix (``D[:, D_VT:]``) and its steady spool gain (m/A, for the bench normalisation).

To add a valve type:

1. a file ``exo_mj/hydraulics/valves/<name>.py`` with its compiled component (``@njit(cache=True)``, called
   rather than inlined so that the other branches compile as before) returning the rates of the states it uses,
   as :func:`exo_mj.hydraulics.valves.direct_drive.direct_drive_valve` does; its ``FROZEN`` states; a
   ``pack(params, row)`` for its parameters (a dataclass in :mod:`exo_mj.hydraulics.params` with unit, range and
   source per field, added to ``HydraulicParams`` and ``params.SECTIONS``); and its ``steady_gain(params)``;
2. one line in :data:`VALVE_TYPES` below with the next free code;
3. one dispatch branch in :func:`exo_mj.hydraulics.model.rhs_lanes` (``elif valve == <code>.0:`` inside its
   ``if no_pilot:`` block, a loop over the block's drives as the direct-drive one) calling the component. This line
   cannot be avoided: numba compiles the right-hand side
   as one function, so the component must be named there (a table of compiled functions is not callable from a
   compiled loop without a first-class function type and its overhead per evaluation).

The scenario's ``hydraulics.valve_type`` takes its allowed values from this registry's keys, and the bench
commands ``exo-mj valve-step`` and ``valve-freq`` take ``--valve-type``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from exo_mj.hydraulics.valves import direct_drive


def _nozzle_flapper_gain(params):
    return params.valve.steady_spool_position(1.0)


@dataclass(frozen=True)
class ValveType:
    """A servo-valve type.

    Attributes:
        name: the scenario's ``hydraulics.valve_type`` value.
        code: the value of ``G[G_VALVE]`` that selects its branch in ``model.rhs_lanes``.
        frozen: drive states (layout constants, relative to the drive block) that it does not use.
        has_pilot: True if it has a pilot stage (pilot flow, pilot chambers, the reduced fidelity level).
        pack: (params, row) -> None, writes its parameters into ``row[D_VT:]`` (None: it has none there).
        steady_gain: params -> steady spool position per unit demand current (m/A).
        description: one line for the docs.
    """

    name: str
    code: int
    frozen: tuple
    has_pilot: bool
    pack: Callable | None
    steady_gain: Callable
    description: str


#: name -> :class:`ValveType`.
VALVE_TYPES = {
    "nozzle_flapper": ValveType("nozzle_flapper", 0, (), True, None, _nozzle_flapper_gain,
                                "two-stage: torque motor, double nozzle-flapper pilot, spool with feedback wire "
                                "(paper, Rexroth 4WS2EM 6 class)"),
    "direct_drive": ValveType("direct_drive", 1, direct_drive.FROZEN, False, direct_drive.pack,
                              direct_drive.steady_gain,
                              "single-stage: linear force motor with a spool-position loop, no pilot flow "
                              "(Moog D633/D634 class)"),
}


def valve_type(name):
    """VALVE_TYPES[name], with a clear error for an unknown name."""
    try:
        return VALVE_TYPES[name]
    except KeyError:
        raise ValueError(f"valve type must be one of {tuple(VALVE_TYPES)}, not {name!r}") from None
