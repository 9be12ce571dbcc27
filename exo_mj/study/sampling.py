"""The points of a sweep: a full grid, or a seeded Sobol / Latin-hypercube sample of the range axes
(:mod:`scipy.stats.qmc`) crossed with the list axes.

Order (the row order of results.csv): a grid is :func:`itertools.product` of the axes in file order (the last axis
varies fastest); a sample is, for each combination of the list axes (product order), the n sampled points in the
sampler's order. The same study file gives the same points on every machine with the same scipy.
"""

from __future__ import annotations

import itertools
import math
import warnings

import numpy as np

from exo_mj.errors import InputError


def range_values(axis, u):
    """Values of a range axis at unit coordinates ``u`` (array in [0, 1]): linear or log between lo and hi,
    rounded for int keys. Returns Python numbers."""
    u = np.asarray(u, dtype=float)
    if axis.scale == "log":
        v = np.exp(math.log(axis.lo) + u * (math.log(axis.hi) - math.log(axis.lo)))
    else:
        v = axis.lo + u * (axis.hi - axis.lo)
    v = np.clip(v, axis.lo, axis.hi)  # round-off of exp/log must not leave the range
    return [int(round(x)) for x in v] if axis.integer else [float(x) for x in v]


def grid_values(axis):
    """The values of one axis in a grid: its list, or ``levels`` points from lo to hi (both included)."""
    if not axis.is_range:
        return list(axis.values)
    vals = range_values(axis, np.linspace(0.0, 1.0, axis.levels))
    return list(dict.fromkeys(vals))  # int keys: rounding can merge levels


def unit_sample(method, d, n, seed):
    """(n, d) points in [0, 1)^d: scrambled Sobol' or Latin hypercube, seeded."""
    from scipy.stats import qmc

    cls = {"sobol": qmc.Sobol, "lhs": qmc.LatinHypercube}[method]
    try:
        eng = cls(d, rng=np.random.default_rng(seed))
    except TypeError:  # scipy < 1.15 names it seed
        eng = cls(d, seed=np.random.default_rng(seed))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Sobol' balance warning for n not a power of 2 (documented)
        return eng.random(n)


def design(study):
    """The points of ``study`` as a list of value tuples (one value per axis, axis order)."""
    axes, path = study.axes, study.path
    if study.sampling == "grid":
        missing = [a.key for a in axes if a.is_range and a.levels is None]
        if missing:
            raise InputError(path, f"vary.{missing[0]}", "a range in a grid sweep needs levels = N (>= 2)")
        points = list(itertools.product(*(grid_values(a) for a in axes)))
    else:
        ranges = [i for i, a in enumerate(axes) if a.is_range]
        if not ranges:
            raise InputError(path, "sweep.sampling", f"{study.sampling} samples range axes ({{lo, hi}}); this study "
                             "has lists only: use sampling = \"grid\"")
        if study.n < 1:
            raise InputError(path, "sweep.n", f"{study.sampling} needs n = number of points (>= 1)")
        u = unit_sample(study.sampling, len(ranges), study.n, study.seed)
        cols = {i: range_values(axes[i], u[:, j]) for j, i in enumerate(ranges)}
        lists = [i for i, a in enumerate(axes) if not a.is_range]
        points = []
        for combo in itertools.product(*(axes[i].values for i in lists)):
            fixed = dict(zip(lists, combo))
            for k in range(study.n):
                points.append(tuple(fixed[i] if i in fixed else cols[i][k] for i in range(len(axes))))
    if not points:
        raise InputError(path, "vary", "the study has no points")
    return points
