"""``exo-mj optimize STUDY.toml --out DIR --trials N``: Optuna over a study's variables, every trial's scenarios
run by the study engine (:mod:`exo_mj.study.engine`: local processes or a Dask cluster).

The sampler lives in this process and asks trials in batches of ``[optimize] batch``; the batch's runs (trial x
scenario) go to the workers together, and the trials are told in trial order once the whole batch is back. So the
trials depend on the study file (seed, batch) alone, not on the number of workers, the executor or which run
finished first (docs/design-study.md, "Reproducibility"). Storage: Optuna's JournalStorage in ``DIR/journal.log``
(a plain file a cluster's shared file system can hold): a second invocation resumes the study, and several
invocations on one DIR add trials to it. Runs are study points (``DIR/points``, ``DIR/runs``, keyed by their
resolved scenario): a repeated trial, or a trial interrupted after its runs ended, costs nothing.

Outputs: ``DIR/trials.csv``, ``DIR/pareto.png`` (pump energy against worst RMS tracking; the feasible front marked,
infeasible trials grey) and ``DIR/best.toml`` (plus ``best-<label>.toml`` per scenario when there are several):
the best trial's resolved scenario, ready for ``exo-mj run``.
"""

from __future__ import annotations

import os
import socket
import warnings
from dataclasses import dataclass
from pathlib import Path

from exo_mj import atomic
from exo_mj import scenario as scn
from exo_mj.errors import InputError
from exo_mj.study import engine, results, spec, sweep

SAMPLERS = ("tpe", "nsga2")
DIRECTIONS = ("minimize", "maximize")
RELIEF = "relief"  # constraint bound: each scenario's pump.relief_pressure
# constraint bound: each scenario's cylinder-port relief valves' full-flow pressure, port_relief.setting + override
# (the pump relief where they are not fitted): a chamber above it has outrun the valves' rated flow
PORT_RELIEF = "port_relief"
PRESSURE_BOUNDS = (RELIEF, PORT_RELIEF)
UTOPIA = "utopia"  # [optimize] best: the feasible front's trial nearest the utopia point


@dataclass(frozen=True)
class Settings:
    """The validated ``[optimize]`` table: objectives (metrics of :data:`exo_mj.study.results.METRICS`, combined
    over the scenarios as listed there), their directions, the sampler ("tpe", the default for one objective, also
    multi-objective; "nsga2", the default for several), seed, batch (trials asked and told together), constraints
    ((metric, upper bound in SI, "relief" or "port_relief"), ...), population (NSGA-II's generation size; default
    the batch), best (which trial best.toml holds: "utopia", or an objective: the feasible trial best in it)."""

    objectives: tuple
    directions: tuple
    sampler: str
    seed: int
    batch: int
    constraints: tuple
    population: int = 0
    best: str = "utopia"


def settings(study):
    """:class:`Settings` of ``study``'s [optimize] table; InputError names the key."""
    p, o = study.path, study.optimize
    if o is None:
        raise InputError(p, "optimize", "missing: the [optimize] table (objectives, constraints)")
    objs = o.get("objectives", ["pump.energy_J"])
    if not isinstance(objs, list) or not objs or any(m not in results.METRICS for m in objs):
        raise InputError(p, "optimize.objectives", f"must be a list of metrics; allowed: "
                         f"{', '.join(results.METRICS)}")
    dirs = o.get("directions", [results.METRICS[m][2] for m in objs])
    if not isinstance(dirs, list) or len(dirs) != len(objs) or any(d not in DIRECTIONS for d in dirs):
        raise InputError(p, "optimize.directions", f"one of {', '.join(DIRECTIONS)} per objective ({len(objs)})")
    sampler = o.get("sampler", "tpe" if len(objs) == 1 else "nsga2")
    if sampler not in SAMPLERS:
        raise InputError(p, "optimize.sampler", f"{sampler!r} is not allowed; one of {', '.join(SAMPLERS)}")
    seed, batch = o.get("seed", 0), o.get("batch", 4)
    population = o.get("population", batch)
    for k, v, lo, hi in (("seed", seed, 0, 2**32 - 1), ("batch", batch, 1, 1000), ("population", population, 2, 10000)):
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise InputError(p, f"optimize.{k}", f"must be an integer in [{lo}, {hi}]")
    best = o.get("best", UTOPIA)
    if best != UTOPIA and best not in objs:
        raise InputError(p, "optimize.best", f"{best!r} is not allowed; {UTOPIA!r} or one of the objectives "
                         f"({', '.join(objs)})")
    if "population" in o and sampler != "nsga2":
        raise InputError(p, "optimize.population", "is NSGA-II's generation size; this study's sampler is "
                         f"{sampler}")
    cons = o.get("constraints", {})
    if not isinstance(cons, dict):
        raise InputError(p, "optimize.constraints", "must be a table metric = upper bound")
    out = []
    for m, b in cons.items():
        key = f"optimize.constraints.{m}"
        if m not in results.METRICS:
            raise InputError(p, key, f"unknown metric; allowed: {', '.join(results.METRICS)}")
        if b in PRESSURE_BOUNDS and m == "peak_pressure_Pa":
            out.append((m, b))
        elif isinstance(b, bool) or not isinstance(b, (int, float)):
            raise InputError(p, key, 'must be an upper bound in SI units (or "relief" or "port_relief" for '
                             'peak_pressure_Pa)')
        else:
            out.append((m, float(b)))
    for a in study.axes:
        if not a.is_range and not all(isinstance(v, (bool, int, float, str)) for v in a.values):
            raise InputError(p, f"vary.{a.key}", "optimize takes lists of numbers, strings or booleans")
    return Settings(tuple(objs), tuple(dirs), sampler, seed, batch, tuple(out), population, best)


def distributions(study):
    """Optuna distributions of the axes (ranges: float or int, log if ``scale = "log"``; lists: categorical)."""
    from optuna.distributions import CategoricalDistribution, FloatDistribution, IntDistribution

    out = {}
    for a in study.axes:
        if not a.is_range:
            out[a.key] = CategoricalDistribution(list(a.values))
        elif a.integer:
            out[a.key] = IntDistribution(int(round(a.lo)), int(round(a.hi)), log=a.scale == "log")
        else:
            out[a.key] = FloatDistribution(a.lo, a.hi, log=a.scale == "log")
    return out


def check_space(study):
    """Resolve every base at every list value and range end (the other axes at their first value): bad values
    are input errors before anything runs."""
    first = [a.lo if a.is_range else a.values[0] for a in study.axes]
    for i, a in enumerate(study.axes):
        for v in ((a.lo, a.hi) if a.is_range else a.values):
            vals = list(first)
            vals[i] = int(round(v)) if a.integer else v
            for b in study.bases:
                spec.resolve(study, b, vals)


def _constraints_of(trial):
    return trial.user_attrs.get("constraints", ())


def _open_study(study, st, out):
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        from optuna.storages.journal import JournalFileBackend
    except ImportError:  # optuna < 4
        from optuna.storages import JournalFileStorage as JournalFileBackend
    storage = optuna.storages.JournalStorage(JournalFileBackend(str(out / "journal.log")))
    return optuna.create_study(study_name=study.name, storage=storage, sampler=_sampler(st, 0),
                               directions=list(st.directions), load_if_exists=True)


def _sampler(st, first_trial):
    """The sampler of the batch that starts at trial number ``first_trial``, seeded with seed + first_trial: its
    draws depend on the study's history and that number alone, so a resumed study samples as an uninterrupted
    one would."""
    import optuna

    cf = _constraints_of if st.constraints else None
    seed = (st.seed + first_trial) % 2**32
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # ExperimentalWarning of constraints_func in some Optuna versions
        if st.sampler == "tpe":
            # multivariate: the bores and the pressure settings act together; constant liar: the trials of one
            # batch are asked before any is told, and would otherwise crowd the same spot
            return optuna.samplers.TPESampler(seed=seed, constraints_func=cf, multivariate=True, constant_liar=True)
        return optuna.samplers.NSGAIISampler(seed=seed, constraints_func=cf, population_size=st.population or st.batch)


def _owner():
    return f"{socket.gethostname()}:{os.getpid()}"


def _alive(owner):
    """False only for an owner process of this host that is gone."""
    host, _, pid = str(owner).rpartition(":")
    if host != socket.gethostname() or not pid.isdigit():
        return True
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _requeue(ostudy, trial_number, params):
    """A trial that did not finish: FAIL without a ``status`` attribute (so it is not counted) and its
    parameters enqueued again (the next batch runs them first)."""
    from optuna.trial import TrialState

    ostudy.tell(trial_number, state=TrialState.FAIL, skip_if_finished=True)
    ostudy.enqueue_trial(params, skip_if_exists=False)


def _recover_stale(ostudy):
    """RUNNING trials of an optimize process of this host that is gone (killed): requeued."""
    from optuna.trial import TrialState

    for t in ostudy.get_trials(deepcopy=False, states=(TrialState.RUNNING,)):
        if not _alive(t.user_attrs.get("owner", "")):
            _requeue(ostudy, t.number, t.params)


def _counted(ostudy):
    from optuna.trial import TrialState

    return sum(1 for t in ostudy.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.FAIL))
               if "status" in t.user_attrs)


def _relief(sc, bound=RELIEF):
    """The pressure bound (Pa) named ``bound`` of scenario sc: its pump relief setting, or (``"port_relief"``) the
    full-flow pressure of its cylinder-port relief valves, the pump relief where they are not fitted."""
    from exo_mj import solve_cache
    from exo_mj.modes import hydraulic_params

    with solve_cache.warm():
        p = hydraulic_params(sc)
    if bound == PORT_RELIEF and p.port_relief.fitted:
        return p.port_relief.full_flow_pressure
    return p.pump.relief_pressure


def _trial_jobs(study, out, trial):
    """[(base, scenario, job)] of one trial: its parameters applied to every base scenario."""
    values = [trial.params[a.key] for a in study.axes]
    out_jobs = []
    for b in study.bases:
        sc = spec.resolve(study, b, values).with_overrides(["video.enabled=false"])
        out_jobs.append((b, sc, sweep.make_job(study, out, sc, f"trial {trial.number} {b.label}")))
    return out_jobs


def _evaluate(st, runs, recs):
    """(metrics, constraint values (<= 0 feasible, relative to the bound), status, reason) of one trial."""
    rs = [recs[job.key] for _, _, job in runs]
    bad = next((r for r in rs if r["status"] != "ok"), None)
    if bad is not None:
        return None, None, bad["status"], bad.get("reason")
    m = results.aggregate(rs)
    cons = []
    for metric, bound in st.constraints:
        if bound in PRESSURE_BOUNDS:
            cons.append(max((r["peak_pressure_Pa"] - _relief(sc, bound)) / _relief(sc, bound)
                            for (_, sc, _), r in zip(runs, rs)))
        else:
            cons.append((m[metric] - bound) / abs(bound) if bound else m[metric] - bound)
    return m, cons, "ok", None


def _tell(ostudy, st, trial, runs, recs, out):
    from optuna.trial import TrialState

    m, cons, status, reason = _evaluate(st, runs, recs)
    trial.set_user_attr("status", status)
    trial.set_user_attr("reason", reason)
    trial.set_user_attr("bundles", [f"runs/{job.key}" if recs[job.key].get("has_bundle") else ""
                                    for _, _, job in runs])
    trial.set_user_attr("wall_time_s", sum(recs[job.key].get("wall_time_s") or 0.0 for _, _, job in runs))
    if m is None:
        ostudy.tell(trial, state=TrialState.FAIL)
        return
    trial.set_user_attr("metrics", m)
    trial.set_user_attr("constraints", cons)
    ostudy.tell(trial, [m[o] for o in st.objectives])


def optimize(study_path, out, trials, workers=None, scheduler=None, progress=True):
    """Run the optimisation of ``study_path`` into ``out`` until it holds ``trials`` finished trials. Returns
    (exit code 0 / 130 interrupted, one line naming the best trial)."""
    study = spec.load(study_path)
    st = settings(study)
    if not 1 <= trials <= 100000:
        raise InputError("command line", "--trials", f"{trials} out of range; allowed [1, 100000]")
    check_space(study)
    out = sweep.prepare_dir(out, "optimize", study, resume=True, force=False)
    ostudy = _open_study(study, st, out)
    _recover_stale(ostudy)
    dists = distributions(study)
    interrupted = False
    with _interruptible() as stopped, engine.Pool(workers, scheduler) as pool:
        while not interrupted and (done := _counted(ostudy)) < trials:
            ostudy.sampler = _sampler(st, len(ostudy.get_trials(deepcopy=False)))
            batch = [ostudy.ask(dists) for _ in range(min(st.batch, trials - done))]
            runs = {}
            for t in batch:
                t.set_user_attr("owner", _owner())
                runs[t.number] = _trial_jobs(study, out, t)
            jobs = [job for r in runs.values() for _, _, job in r]
            recs = sweep.finished_records(out, jobs)
            todo = [j for j in jobs if j.key not in recs]
            if progress:
                print(f"{study.name}: trials {batch[0].number}-{batch[-1].number} ({len(todo)} runs) on "
                      f"{pool.description}", flush=True)
            new, interrupted = pool.run(todo, f"{study.name} trials", progress) if todo else ({}, False)
            recs.update(new)
            for t in batch:  # trial order, whatever finished first
                if all(recs[job.key]["status"] in results.FINAL for _, _, job in runs[t.number]):
                    _tell(ostudy, st, t, runs[t.number], recs, out)
                else:
                    _requeue(ostudy, t.number, t.params)
    line = write_outputs(study, st, ostudy, out)
    return (130 if interrupted or stopped else 0), line


class _interruptible:
    """Context manager: Ctrl-C between batches (asking, planning) ends the loop like Ctrl-C inside one (the asked
    trials stay RUNNING and are enqueued again by the next invocation); true once it happened."""

    def __enter__(self):
        self.hit = False
        return self

    def __exit__(self, exc_type, *exc):
        self.hit = exc_type is KeyboardInterrupt
        return self.hit

    def __bool__(self):
        return self.hit


# =============================================================================================================
# outputs
# =============================================================================================================
def _finished(ostudy):
    from optuna.trial import TrialState

    return [t for t in ostudy.get_trials(deepcopy=False) if t.state in (TrialState.COMPLETE, TrialState.FAIL)
            and "status" in t.user_attrs]


def _feasible(t):
    return t.state.name == "COMPLETE" and all(c <= 0 for c in t.user_attrs.get("constraints", ()))


def dominated(a, b):
    """True if point ``b`` dominates ``a`` (all coordinates <= and one <; both minimised)."""
    return all(y <= x for x, y in zip(a, b)) and any(y < x for x, y in zip(a, b))


def front(points):
    """Indices of the non-dominated points (minimised coordinates)."""
    return [i for i, p in enumerate(points) if not any(dominated(p, q) for j, q in enumerate(points) if j != i)]


def best_trial(st, trials):
    """(trial, note): the feasible trial with the best objective (one objective) or the feasible front's trial
    nearest the utopia point with each objective scaled to [0, 1] over the front (several; with ``[optimize] best``
    an objective: the feasible trial best in it); without a feasible
    trial, the completed trial of least constraint violation. (None, note) when no trial completed."""
    done = [t for t in trials if t.state.name == "COMPLETE"]
    if not done:
        return None, "no trial completed"
    feas = [t for t in done if _feasible(t)]
    if not feas:
        return min(done, key=lambda t: (max(t.user_attrs.get("constraints", (0.0,))), t.number)), \
            "no feasible trial: the one of least constraint violation"
    sign = [1.0 if d == "minimize" else -1.0 for d in st.directions]
    pts = [[s * v for s, v in zip(sign, t.values)] for t in feas]
    if len(sign) == 1:
        return min(zip(pts, feas), key=lambda pt: (pt[0][0], pt[1].number))[1], "best feasible trial"
    if st.best != UTOPIA:  # the feasible trial best in one objective (ties: the earlier trial)
        k = st.objectives.index(st.best)
        word = "least" if sign[k] > 0 else "greatest"
        return min(zip(pts, feas), key=lambda pt: (pt[0][k], pt[1].number))[1], f"feasible trial of {word} {st.best}"
    idx = front(pts)
    lo = [min(pts[i][k] for i in idx) for k in range(len(sign))]
    hi = [max(pts[i][k] for i in idx) for k in range(len(sign))]
    score = {i: sum(((pts[i][k] - lo[k]) / (hi[k] - lo[k]) if hi[k] > lo[k] else 0.0) ** 2 for k in
                    range(len(sign))) for i in idx}
    i = min(idx, key=lambda i: (score[i], feas[i].number))
    return feas[i], "feasible front trial nearest the utopia point"


def write_outputs(study, st, ostudy, out):
    """trials.csv, pareto.png, best.toml (and best-<label>.toml per scenario); returns a line for the CLI."""
    trials = _finished(ostudy)
    cons_cols = [f"constraint.{m}" for m, _ in st.constraints]
    header = ["trial", "status", *study.keys, *results.METRICS, *cons_cols, "feasible", "reason", "bundles",
              "wall_time_s"]
    rows = []
    for t in trials:
        m = t.user_attrs.get("metrics", {})
        cons = t.user_attrs.get("constraints", [None] * len(cons_cols))
        rows.append([t.number, t.user_attrs.get("status", t.state.name.lower()), *(t.params.get(k) for k in study.keys),
                     *(m.get(k) for k in results.METRICS), *cons, _feasible(t), t.user_attrs.get("reason"),
                     ";".join(t.user_attrs.get("bundles", [])), t.user_attrs.get("wall_time_s")])
    results.write_csv(out / "trials.csv", header, rows)
    best, note = best_trial(st, trials)
    plot_pareto(out / "pareto.png", study.name, trials, best)
    if best is None:
        return f"{len(trials)} trials, {note}; wrote {out / 'trials.csv'}"
    values = [best.params[a.key] for a in study.axes]
    for i, b in enumerate(study.bases):
        sc = spec.resolve(study, b, values).with_overrides(["video.enabled=false"])
        head = (f"# exo-mj optimize {study.path.name}: trial {best.number} ({note}), scenario {b.label}\n"
                f"# objectives {dict(zip(st.objectives, best.values))}\n")
        names = (["best.toml"] if i == 0 else []) + ([f"best-{b.label}.toml"] if len(study.bases) > 1 else [])
        for name in names:
            atomic.write_text(out / name, head + scn.dumps(sc))
    obj = ", ".join(f"{o} {v:.6g}" for o, v in zip(st.objectives, best.values))
    return (f"{len(trials)} trials; best: trial {best.number} ({note}): {obj}; wrote {out / 'trials.csv'}, "
            f"{out / 'pareto.png'}, {out / 'best.toml'}")


def plot_pareto(path, title, trials, best=None):
    """Pump energy (kJ) against worst RMS tracking error (mm) of every completed trial: feasible ones blue with
    their non-dominated front as a red step line, infeasible ones grey, the ``best`` trial a star."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = [(t.user_attrs["metrics"]["worst_rms_tracking_m"] * 1e3, t.user_attrs["metrics"]["pump.energy_J"] / 1e3,
            _feasible(t)) for t in trials if t.state.name == "COMPLETE"]
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    grey = [(x, y) for x, y, f in pts if not f]
    feas = [(x, y) for x, y, f in pts if f]
    if grey:
        ax.scatter(*zip(*grey), c="0.7", s=18, label=f"infeasible ({len(grey)})")
    if feas:
        ax.scatter(*zip(*feas), c="tab:blue", s=22, label=f"feasible ({len(feas)})")
        fr = sorted(feas[i] for i in front(feas))
        ax.step(*zip(*fr), where="post", c="tab:red", lw=1.2)
        ax.scatter(*zip(*fr), facecolors="none", edgecolors="tab:red", s=70, label="feasible front")
    if best is not None:
        bm = best.user_attrs["metrics"]
        ax.scatter([bm["worst_rms_tracking_m"] * 1e3], [bm["pump.energy_J"] / 1e3], marker="*", s=160, c="gold",
                   edgecolors="k", zorder=5, label=f"best (trial {best.number})")
    n_fail = sum(1 for t in trials if t.state.name != "COMPLETE")
    ax.set_xlabel("worst RMS tracking error (mm)")
    ax.set_ylabel("pump energy (kJ)")
    ax.set_title(f"{title}: {len(trials)} trials" + (f", {n_fail} failed (not shown)" if n_fail else ""))
    ax.grid(alpha=0.3)
    if pts:
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    atomic.savefig(fig, Path(path), dpi=110)
    plt.close(fig)
