"""Studies (exo-mj sweep / optimize, docs/design-study.md): the same results with 1 worker, 2 workers and a Dask
cluster; a killed sweep resumed runs each point once; the reference-solve cache is bit-identical to a fresh solve;
bad study files are one line; the optimisation writes its files. results.csv and trials.csv end with their timing
columns, which alone may differ between two runs: the comparisons drop them and compare every other cell as
text (floats are written with repr, so equal text is equal bits)."""

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from exo_mj import cli
from exo_mj import scenario as scn
from exo_mj.study import results, sampling, spec

REPO = Path(__file__).resolve().parent.parent
SMOKE = REPO / "studies" / "smoke.toml"
SMOKE_OPT = REPO / "studies" / "smoke_optimize.toml"
ENV = dict(os.environ, MUJOCO_GL="egl")
N_TIMING = len(results.TIMING_COLUMNS)


def exo(*args, timeout=300):
    """The CLI in a process of its own (for what needs one: a kill, a traceback check)."""
    return subprocess.run([sys.executable, "-m", "exo_mj", *map(str, args)], cwd=REPO, env=ENV, capture_output=True,
                          text=True, timeout=timeout)


def exo_here(capsys, *args):
    """The CLI in this process (its imports are done; the runs still go to worker processes): (code, stdout,
    stderr)."""
    capsys.readouterr()
    code = cli.main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


def table(path, drop_last=N_TIMING):
    """(header, rows) of a CSV without its timing columns."""
    header, rows = results.read_csv(path)
    return header[:-drop_last], [r[:-drop_last] for r in rows]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The smoke sweep on 2 local workers: (output directory, results.csv without timings)."""
    out = tmp_path_factory.mktemp("smoke") / "ref"
    assert cli.main(["sweep", str(SMOKE), "--out", str(out), "--workers", "2"]) == 0
    return out, table(out / "results.csv")


# ---------------------------------------------------------------------------------------------------------------
# study files and designs (no simulation)
# ---------------------------------------------------------------------------------------------------------------
def _study(tmp_path, body, name="s.toml"):
    p = tmp_path / name
    p.write_text('[study]\nbase = "scenarios/paper_standup.toml"\nset = ["duration=0.3"]\n' + body)
    return p


@pytest.mark.parametrize("body, fragments", [
    ('[vary]\n"hydraulics.pressure_setpoint" = [300e5]\n', ["vary.hydraulics.pressure_setpoint", "out of range",
                                                            "2.1e+07"]),
    ('[vary]\n"hydraulics.colour" = [1]\n', ["vary.hydraulics.colour", "not a scenario key"]),
    ('[vary]\n"params.cylinder.knee.bore" = {lo = 0.03, hi = 0.02, levels = 2}\n', ["needs lo < hi"]),
    ('[vary]\n"params.cylinder.knee.bore" = {lo = 0.02, hi = 0.03}\n', ["vary.params.cylinder.knee.bore",
                                                                       "needs levels"]),
    ('[vary]\n"params.cylinder.knee.bore" = [0.011]\n', ["params.cylinder.knee.rod_diameter", "smaller"]),
    ('[vary]\nduration = [0.1]\n[sweep]\nsampling = "sobol"\n', ["sweep.sampling", "range axes"]),
    ('[vary]\nduration = [0.1]\n[sweep]\nsampling = "random"\n', ["sweep.sampling", "one of grid, sobol, lhs"]),
    ('[vary]\nduration = [0.1]\n[colours]\n', ["colours", "unknown table"]),
    ('[vary]\nduration = [0.1]\n[optimize]\nobjectives = ["beauty"]\n', ["optimize.objectives", "pump.energy_J"]),
    ('[vary]\nduration = [0.1]\n[optimize]\nsampler = "tpe"\npopulation = 16\n', ["optimize.population",
                                                                                "NSGA-II"]),
    ('[vary]\nduration = [0.1]\n[optimize]\nsampler = "nsga2"\npopulation = 1\n', ["optimize.population",
                                                                                  "[2, 10000]"]),
    ('[vary]\nduration = [0.1]\n[optimize]\nbest = "beauty"\n', ["optimize.best", "'utopia' or one of"]),
])
def test_bad_study_files_are_one_line(tmp_path, capsys, body, fragments):
    p = _study(tmp_path, body)
    cmd = "optimize" if "[optimize]" in body else "sweep"
    extra = ["--trials", "2"] if cmd == "optimize" else []
    assert cli.main([cmd, str(p), "--out", str(tmp_path / "out"), *extra]) == 2
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith(f"error: {p}: "), lines
    for f in fragments:
        assert f in lines[0], (f, lines[0])
    assert not (tmp_path / "out").exists()


def test_cli_errors_without_traceback_and_existing_out_refused(tmp_path, capsys):
    res = exo("sweep", tmp_path / "nope.toml", "--out", tmp_path / "o")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines() == [f"error: {tmp_path / 'nope.toml'}: <file>: study file not found"]
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "keep.txt").write_text("precious")
    for flags in ([], ["--resume"], ["--force"]):  # not a study directory: never touched
        assert cli.main(["sweep", str(SMOKE), "--out", str(tmp_path / "o"), *flags]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"error: {tmp_path / 'o'}: --out: "), err
    assert (tmp_path / "o" / "keep.txt").read_text() == "precious"
    p = tmp_path / "walk.toml"  # a body run's stroke is the MJCF tendon range
    p.write_text('[study]\nbase = "scenarios/walk.toml"\n[vary]\n"params.cylinder.knee.stroke" = [0.2]\n')
    assert cli.main(["sweep", str(p), "--out", str(tmp_path / "w")]) == 2
    err = capsys.readouterr().err
    assert "vary.params.cylinder.knee.stroke" in err and "MJCF" in err


def test_design_order_and_seeded_samples(tmp_path):
    st = spec.load(_study(tmp_path, '[vary]\n"hydraulics.pressure_setpoint" = [160e5, 210e5]\n'
                                    '"params.cylinder.knee.bore" = {lo = 0.02, hi = 0.03, levels = 3}\n'))
    assert sampling.design(st) == [(160e5, 0.02), (160e5, 0.025), (160e5, 0.03),
                                   (210e5, 0.02), (210e5, 0.025), (210e5, 0.03)]  # last axis fastest
    body = ('[vary]\nduration = [0.2, 0.3]\n"params.cylinder.knee.bore" = {lo = 0.02, hi = 0.03}\n'
            '"sim.mobility_interval" = {lo = 1, hi = 8}\n[sweep]\nsampling = "%s"\nn = 8\nseed = 3\n')
    for method in ("sobol", "lhs"):
        pts = sampling.design(spec.load(_study(tmp_path, body % method)))
        again = sampling.design(spec.load(_study(tmp_path, body % method, "t.toml")))
        assert pts == again and len(pts) == 16  # 2 list values x 8 samples, seeded
        assert [p[0] for p in pts] == [0.2] * 8 + [0.3] * 8 and pts[:8] == [(0.2, *p[1:]) for p in pts[8:]]
        assert all(0.02 <= p[1] <= 0.03 and isinstance(p[2], int) and 1 <= p[2] <= 8 for p in pts)
        if method == "lhs":  # Latin hypercube: one sample in each of the 8 strata of every axis
            assert sorted(int((p[1] - 0.02) / 0.01 * 8) for p in pts[:8]) == list(range(8))


# ---------------------------------------------------------------------------------------------------------------
# the reference-solve cache
# ---------------------------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_walk_solve_cache_is_bit_identical(tmp_path):
    from exo_mj import body, motion, solve_cache

    model = body.load_model(None, payload_kg=0.0, fuse_static=True)
    args = dict(arm_swing=0.3, elbow=0.35)
    with solve_cache.directory(tmp_path):
        fresh = solve_cache.walk_solution(model, 1.8, **args)  # a miss: motion.solve_walk's result, stored
        assert len(list(tmp_path.glob("walk-*.npz"))) == 1
        cached = solve_cache.walk_solution(model, 1.8, **args)  # a hit: read back
        ref_cached = motion.walk(model, 5e-4, 0.5, 1.8)  # walk() goes through the cache (a hit)
    assert type(fresh) is motion.WalkSolution and cached is not fresh
    ref_fresh = motion.walk(model, 5e-4, 0.5, 1.8, solution=fresh)
    for name in ("pitch", "ankle_offset"):
        a, b = getattr(fresh, name), getattr(cached, name)
        assert type(a) is type(b) and a.extrapolate == b.extrapolate and a.axis == b.axis
        assert np.array_equal(a.x, b.x) and np.array_equal(a.c, b.c)
        ph = np.linspace(-0.3, 1.3, 1001)
        assert np.array_equal(a(ph), b(ph))
    assert cached.info == fresh.info
    assert np.array_equal(ref_cached.qpos, ref_fresh.qpos) and np.array_equal(ref_cached.lengths, ref_fresh.lengths)
    # the key follows the inputs: another payload or stride is another entry
    heavy = body.load_model(None, payload_kg=30.0, fuse_static=True)
    key = solve_cache.solve_key("walk", {"model": solve_cache.model_digest(model), "stride_time": 1.8, **args})
    assert key != solve_cache.solve_key("walk", {"model": solve_cache.model_digest(heavy), "stride_time": 1.8,
                                                 **args})
    assert key != solve_cache.solve_key("walk", {"model": solve_cache.model_digest(model), "stride_time": 1.6,
                                                 **args})


def test_reference_key_follows_the_planner_and_the_shipped_plans(tmp_path, monkeypatch):
    """A sampled reference is keyed by what its gait reads: replacing a shipped plan (or the planner) without a code
    edit of the gait's own file must not reuse the reference of the former plan."""
    from exo_mj import balance, solve_cache

    monkeypatch.setattr(balance, "SHIPPED", tmp_path)
    plan = tmp_path / "walk_zmp-0123.npz"
    plan.write_bytes(b"plan one")
    one = solve_cache._plans_digest()
    assert solve_cache._plans_digest() == one
    plan.write_bytes(b"plan two")
    assert solve_cache._plans_digest() != one


@pytest.mark.slow
def test_sampled_reference_cache_and_warm_state_are_bit_identical(tmp_path):
    """A body gait's sampled reference read back from the disk cache, or from a warm worker's memory, is the
    fresh computation's arrays; a run by a warm process (compiled model, parameter file and reference kept from
    its first run) is the first run bit for bit."""
    from exo_mj import body, motion, solve_cache
    from exo_mj.study import engine

    sc = scn.load(REPO / "scenarios" / "standup.toml")  # the stand-up: no walk plan to solve first
    model = body.load_model(scn.resolve_path(sc.body.model), payload_kg=sc.body.payload, fuse_static=True)
    gait, dt = motion.GAITS["standup"], sc.sim.body_timestep
    fresh = gait(model, sc.motion, dt, 0.4)
    with solve_cache.directory(tmp_path / "c"):
        miss = solve_cache.reference(model, "standup", sc.motion, dt, 0.4, gait)
        assert len(list((tmp_path / "c").glob("reference-*.npz"))) == 1
        hit = solve_cache.reference(model, "standup", sc.motion, dt, 0.4, gait)
        solve_cache.reference(model, "standup", sc.motion, dt, 0.5, gait)  # another duration: another entry
        assert len(list((tmp_path / "c").glob("reference-*.npz"))) == 2
        with solve_cache.warm():
            kept = [solve_cache.reference(model, "standup", sc.motion, dt, 0.4, gait) for _ in range(2)]
    assert kept[0] is not kept[1] and kept[0].qpos is not kept[1].qpos  # each caller gets its own copy
    for r in (miss, hit, *kept):
        assert type(r) is motion.Reference and r.description == fresh.description
        for name in ("t", "qpos", "lengths"):
            assert getattr(r, name).dtype == np.float64 and np.array_equal(getattr(r, name), getattr(fresh, name))
    # whole runs: the second run of one process takes everything kept from the first
    for base, sets in (("paper_standup", ["duration=0.1"]), ("standup", ["duration=0.1", "sim.settle_time=0.05"])):
        sc = scn.load(REPO / "scenarios" / f"{base}.toml", sets)
        summaries, series = [], []
        for i in range(2):  # the first run fills the disk cache and the memory, the second reads the memory
            job = engine.Job(key=base, label=base, scenario_toml=scn.dumps(sc), source=base,
                             bundle=str(tmp_path / f"{base}-{i}"), solve_cache=str(tmp_path / "runs-cache"))
            assert engine.run_job(job)["status"] == "ok"
            s = json.loads((tmp_path / f"{base}-{i}" / "summary.json").read_text())
            summaries.append({k: v for k, v in s.items() if "wall_time" not in k and k != "realtime_factor"})
            with np.load(tmp_path / f"{base}-{i}" / "timeseries.npz") as z:
                series.append({k: z[k] for k in z.files})
        assert summaries[0] == summaries[1]
        assert series[0].keys() == series[1].keys()
        assert all(np.array_equal(series[0][k], series[1][k]) for k in series[0])


# ---------------------------------------------------------------------------------------------------------------
# sweeps
# ---------------------------------------------------------------------------------------------------------------
def _children(pid):
    with contextlib.suppress(OSError):
        return [int(c) for c in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    return []


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with contextlib.suppress(OSError):  # a zombie is dead
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] != "Z"
    return True


@pytest.mark.slow
def test_sweep_same_results_on_a_dask_cluster(tmp_path, reference, capsys):
    ref_dir, ref = reference
    header, rows = ref
    assert header == ["hydraulics.pressure_setpoint", "params.cylinder.knee.bore", "status", *results.CSV_METRICS,
                      "reason", "bundle"]
    assert [r[:3] for r in rows] == [["16000000.0", "0.022", "ok"], ["16000000.0", "0.025", "ok"],
                                     ["21000000.0", "0.022", "ok"], ["21000000.0", "0.025", "ok"]]
    for r in rows:  # each row is its bundle's summary
        s = json.loads((ref_dir / r[-1] / "summary.json").read_text())
        assert float(r[3]) == s["pump"]["energy_J"]
        assert float(r[7]) == max(c["peak_pressure_Pa"] for c in s["cylinders"].values())
        assert not (ref_dir / r[-1] / "plots").exists() and not (ref_dir / r[-1] / "video.mp4").exists()
    # (one worker: test_killed_sweep_resumes_and_runs_each_point_once, which runs the smoke sweep on one)
    sched_file = tmp_path / "scheduler.json"
    dask = str(Path(sys.executable).with_name("dask"))
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)], env=ENV, cwd=tmp_path,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(600):
            if sched_file.is_file() and json.loads(sched_file.read_text() or "{}").get("address"):
                break
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        procs.append(subprocess.Popen([dask, "worker", "--scheduler-file", str(sched_file), "--nworkers", "2",
                                       "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1"], env=ENV,
                                      cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, timeout=60) as c:
            c.wait_for_workers(2, timeout=120)
            code, out, err = exo_here(capsys, "sweep", SMOKE, "--out", tmp_path / "dask", "--scheduler", address)
            assert code == 0, err
            assert f"on Dask scheduler {address}" in out
            assert table(tmp_path / "dask" / "results.csv") == ref
            # the engine's worker plugin is gone with the sweep: the workers' profilers and health checks run again,
            # their memory monitors at the configured interval
            def restored(dask_worker):
                pcs = dask_worker.periodic_callbacks
                mm = pcs.get("memory_monitor")
                return (pcs["profile"].is_running() and pcs["tick"].is_running()
                        and (mm is None or mm.callback_time == 100.0))  # distributed's default, 100 ms

            assert all(c.run(restored).values())
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.mark.slow
def test_killed_sweep_resumes_and_runs_each_point_once(tmp_path, reference, capsys):
    """Killed (SIGKILL) after its first point, resumed: the finished points are not rerun, and results.csv equals
    the uninterrupted sweep on 2 workers (the reference) cell for cell, timings aside: one worker = two."""
    out = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "exo_mj", "sweep", str(SMOKE), "--out", str(out), "--workers",
                             "1"], cwd=REPO, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers = set()
    try:
        deadline = time.time() + 240
        while not list((out / "points").glob("*.json")) and time.time() < deadline and proc.poll() is None:
            workers.update(c for c in _children(proc.pid) if c not in workers)
            time.sleep(0.002)
        workers.update(_children(proc.pid))
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    before = {p.name: p.stat().st_mtime_ns for p in (out / "points").glob("*.json")}
    assert 1 <= len(before) < 4, before  # killed part-way
    assert not (out / "results.csv").exists()
    for _ in range(200):  # the workers die with the CLI (PR_SET_PDEATHSIG)
        if not any(_alive(w) for w in workers):
            break
        time.sleep(0.05)
    assert workers and not any(_alive(w) for w in workers)
    code, _, err = exo_here(capsys, "sweep", SMOKE, "--out", out)  # no --resume: refused
    assert code == 2 and "--resume" in err
    code, stdout, err = exo_here(capsys, "sweep", SMOKE, "--out", out, "--resume", "--workers", 1)  # one worker
    assert code == 0, err
    assert f"{len(before)} done before, {4 - len(before)} to run" in stdout
    after = {p.name: p.stat().st_mtime_ns for p in (out / "points").glob("*.json")}
    assert len(after) == 4 and all(after[k] == v for k, v in before.items())  # finished points not rerun
    assert table(out / "results.csv") == reference[1]
    assert not list((out / "runs").glob(".*"))  # no temporary bundle left of the killed run
    code, stdout, _ = exo_here(capsys, "sweep", SMOKE, "--out", out, "--resume")  # all done: nothing runs
    assert code == 0 and "0 to run" not in stdout and table(out / "results.csv") == reference[1]
    assert {p.name: p.stat().st_mtime_ns for p in (out / "points").glob("*.json")} == after


@pytest.mark.slow
def test_failed_and_diverged_points_are_rows_and_the_sweep_goes_on(tmp_path, capsys):
    """paper_walk, 0.3 s: 100 kN load amplitudes push a chamber beyond 1.5 x the relief setting within ~10 ms
    (diverged, bundle kept and marked INCOMPLETE); one lumped mass instead of ten cannot start (failed, no
    bundle); list-valued keys are study variables too."""
    p = tmp_path / "s.toml"
    p.write_text('[study]\nbase = "scenarios/paper_walk.toml"\nset = ["duration=0.3"]\n[vary]\n'
                 '"motion.lumped_mass" = [[], [1.0]]\n'
                 '"motion.leg_load_amplitude" = [[1500.0, 1000.0, 1200.0], [1e5, 1e5, 1e5]]\n')
    code, _, err = exo_here(capsys, "sweep", p, "--out", tmp_path / "o", "--workers", 2)
    assert code == 0, err
    header, rows = results.read_csv(tmp_path / "o" / "results.csv")
    col = {h: i for i, h in enumerate(header)}
    assert [r[:2] for r in rows] == [["[]", "[1500.0, 1000.0, 1200.0]"], ["[]", "[100000.0, 100000.0, 100000.0]"],
                                     ["[1.0]", "[1500.0, 1000.0, 1200.0]"], ["[1.0]", "[100000.0, 100000.0, 100000.0]"]]
    assert [r[col["status"]] for r in rows] == ["ok", "diverged", "failed", "failed"]
    assert float(rows[0][col["pump.energy_J"]]) > 0
    assert "pressure above 1.5 x relief" in rows[1][col["reason"]] and rows[1][col["pump.energy_J"]] == ""
    assert (tmp_path / "o" / rows[1][col["bundle"]] / "INCOMPLETE").exists()
    for r in rows[2:]:
        assert "needs 10 values" in r[col["reason"]] and r[col["bundle"]] == ""
    assert sorted(p.name for p in (tmp_path / "o" / "runs").iterdir()) == sorted(
        r[col["bundle"]].removeprefix("runs/") for r in rows[:2])


# ---------------------------------------------------------------------------------------------------------------
# optimisation
# ---------------------------------------------------------------------------------------------------------------
@pytest.mark.slow
def test_optimize_smoke_writes_trials_pareto_and_a_runnable_best(tmp_path, capsys):
    out = tmp_path / "opt"
    code, stdout, err = exo_here(capsys, "optimize", SMOKE_OPT, "--out", out, "--trials", 4, "--workers", 2)
    assert code == 0, err
    header, rows = results.read_csv(out / "trials.csv")
    col = {h: i for i, h in enumerate(header)}
    assert [int(r[0]) for r in rows] == list(range(4)) and all(r[col["status"]] == "ok" for r in rows)
    relief = 260e5 + 20e5  # "port_relief": params port_relief.setting + override of models/hydraulics.toml
    for r in rows:  # the constraints as the study file states them, recomputed from the metrics
        ok = float(r[col["worst_rms_tracking_m"]]) <= 2e-3 and float(r[col["peak_pressure_Pa"]]) <= relief
        assert r[col["feasible"]] == ("true" if ok else "false")
        assert 120e5 <= float(r[col["hydraulics.pressure_setpoint"]]) <= 210e5
        assert r[col["params.cylinder.knee.bore"]] in ("0.022", "0.025", "0.028")
    feasible = [r for r in rows if r[col["feasible"]] == "true"]
    best = min(feasible, key=lambda r: float(r[col["pump.energy_J"]]))
    assert f"best: trial {best[0]} " in stdout
    assert (out / "pareto.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    sc = scn.load(out / "best.toml")
    assert sc.hydraulics.pressure_setpoint == float(best[col["hydraulics.pressure_setpoint"]])
    assert dict(sc.params)["params.cylinder.knee.bore"] == float(best[col["params.cylinder.knee.bore"]])
    bundle = out / best[col["bundles"]]
    assert scn.load(bundle / "scenario.toml") == sc  # best.toml is the scenario that ran
    # the trials depend on the study file (seed, batch), not on the workers nor on a resume: 2 trials on one
    # worker, then resumed to 4, are the same four
    one = tmp_path / "one"
    for n in (2, 4):
        code, _, err = exo_here(capsys, "optimize", SMOKE_OPT, "--out", one, "--trials", n, "--workers", 1)
        assert code == 0, err
    assert table(one / "trials.csv", 1) == table(out / "trials.csv", 1)
    assert len(list((one / "points").glob("*.json"))) == 4  # each trial's run once


def test_best_trial_nearest_the_utopia_point_or_best_in_one_objective():
    """best.toml's trial: on a front of (energy J, tracking m) the one nearest the utopia point with both scaled over
    the front, or with ``[optimize] best = "pump.energy_J"`` the feasible trial of least energy; an infeasible
    trial is never it, however good its values."""
    import optuna

    from exo_mj.study import optimize

    def trial(n, energy, rms, violation=-1.0):
        t = optuna.trial.create_trial(values=[energy, rms], user_attrs={"constraints": [violation]})
        t.number = n
        return t

    trials = [trial(0, 10.0, 1.9), trial(1, 20.0, 1.0), trial(2, 15.0, 1.5), trial(3, 5.0, 0.5, violation=1.0)]
    st = optimize.Settings(("pump.energy_J", "worst_rms_tracking_m"), ("minimize", "minimize"), "nsga2", 0, 4,
                           (("worst_rms_tracking_m", 2e-3),))
    # scaled over the front: trial 0 (0, 1), trial 1 (1, 0), trial 2 (0.5, 0.56): nearest the utopia point (0, 0)
    assert optimize.best_trial(st, trials)[0].number == 2
    least = optimize.Settings(st.objectives, st.directions, st.sampler, st.seed, st.batch, st.constraints, 4,
                              "pump.energy_J")
    best, note = optimize.best_trial(least, trials)
    assert best.number == 0 and note == "feasible trial of least pump.energy_J"
