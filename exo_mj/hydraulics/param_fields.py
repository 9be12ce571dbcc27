"""The dataclass field of a hydraulic parameter: default, unit, source, doc and the range that
:mod:`exo_mj.hydraulics.params` validates (its module doc explains the sources' tags)."""

from __future__ import annotations

import dataclasses


def field(default, unit, source, doc, lo=None, hi=None, lo_open=False, choices=None):
    """A dataclass field carrying unit, source, doc and its validity range [lo, hi] (lo exclusive if lo_open)."""
    meta = dict(unit=unit, source=source, doc=doc, lo=lo, hi=hi, lo_open=lo_open, choices=choices)
    return dataclasses.field(default=default, metadata=meta)


def positive(default, unit, source, doc, hi=None):
    """A field with values in (0, hi]."""
    return field(default, unit, source, doc, lo=0.0, hi=hi, lo_open=True)


def nonneg(default, unit, source, doc, hi=None):
    """A field with values in [0, hi]."""
    return field(default, unit, source, doc, lo=0.0, hi=hi)
