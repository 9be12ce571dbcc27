"""Command line: bad input -> one line, exit code 2, no traceback; outputs are atomic; runs are deterministic."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parent.parent
ENV = dict(os.environ, MUJOCO_GL="egl")


RUN = ("run", "--no-plots")  # no test here reads the PNG plots: skip them (seconds per run)


def exo(*args, cwd=REPO):
    """The command line in a fresh process, as a user runs it."""
    return subprocess.run([sys.executable, "-m", "exo_mj", *args], cwd=cwd, env=ENV, capture_output=True, text=True,
                          timeout=600)


def exo_here(*args):
    """The same entry point (``exo_mj.cli.main``, what ``python -m exo_mj`` calls) in this process: the checks of the
    error lines need no new interpreter each (3 s of imports apiece). An exception main() lets through propagates
    and fails the test, as a traceback would in a process; test_a_real_process_gives_the_same_line checks that the
    process gives the same line and exit code."""
    import contextlib
    import io

    from exo_mj import cli

    out, err = io.StringIO(), io.StringIO()
    cwd = os.getcwd()
    try:
        os.chdir(REPO)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = cli.main(list(args))
            except SystemExit as exc:  # argparse's usage errors
                code = exc.code
    finally:
        os.chdir(cwd)
    return subprocess.CompletedProcess(list(args), code, out.getvalue(), err.getvalue())


def _one_line_error(res, *fragments):
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    for f in fragments:
        assert f in lines[0], (f, lines[0])


def _write(tmp_path, text, name="bad.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, fragments", [
    ('name = "x"\nmode = "standup"\ncolour = 3\n', ["colour", "unknown key"]),  # unknown key
    ('mode = "standup"\nduration = "long"\n', ["duration", "must be a number"]),  # wrong type
    ('mode = "standup"\nduration = -1.0\n', ["duration", "out of range", "allowed (0, 600] s"]),  # out of range
    ('mode = "standup"\nduration = nan\n', ["duration", "finite"]),  # non-finite
    ('mode = "standup"\n[sim]\nbody_timestep = 0.0\n', ["sim.body_timestep", "allowed (0, 0.01] s"]),
    ('mode = "standup"\n[hydraulics]\npressure_setpoint = 300e5\n', ["hydraulics.pressure_setpoint", "2.1e+07"]),
    ('mode = "dance"\n', ["mode", "not allowed"]),
    ('mode = "standup"\n[sim]\nintegrator = "rk4"\nhydraulic_substep = 1e-4\n',
     ["sim.hydraulic_substep", "stability region"]),
    ('mode = "standup"\n[motion]\narm_raise = 2.4\n', ["motion", "outside"]),  # reference outside stroke/range
    ('mode = "standup"\n[sim]\nintegrator = "merson"\n', ["sim.integrator", "fixed-step", "allowed rosw, rk4"]),
    ('mode = "standup" [\n', ["not valid TOML"]),
])
def test_scenario_errors_are_one_line(tmp_path, text, fragments):
    p = _write(tmp_path, text)
    res = exo_here(*RUN, str(p), "--out", str(tmp_path / "out"), "--no-video")
    _one_line_error(res, str(p), *fragments)
    assert not (tmp_path / "out").exists()


def test_missing_file_and_bad_override(tmp_path):
    _one_line_error(exo_here(*RUN, str(tmp_path / "nope.toml")), "nope.toml", "not found")
    _one_line_error(exo_here(*RUN, "scenarios/paper_standup.toml", "--set", "sim.fidelity=medium", "--out",
                        str(tmp_path / "o")), "sim.fidelity", "not allowed")
    _one_line_error(exo_here("params", str(tmp_path / "nope.toml")), "not found")
    _one_line_error(exo_here("valve-step", "--supply-pressure", "900"), "--supply-pressure", "[20, 315] bar")
    _one_line_error(exo_here("run"), "command line")


def test_parameter_file_errors(tmp_path):
    p = _write(tmp_path, "[cylinder.knee]\nbore = 0.02\nrod_diameter = 0.021\n", "h.toml")
    _one_line_error(exo_here("params", str(p)), "cylinder.knee.rod_diameter", "smaller than the bore")
    p = _write(tmp_path, "[valve]\ncontrol_chamber_volume = -1e-7\n", "h2.toml")
    _one_line_error(exo_here("params", str(p)), "valve.control_chamber_volume", "out of range")


def test_a_real_process_gives_the_same_line(tmp_path):
    """The process around main(): exit code 2 and the one line, no traceback, for a bad key and a missing file."""
    p = _write(tmp_path, 'mode = "standup"\nduration = -1.0\n')
    for args in ((*RUN, str(p), "--out", str(tmp_path / "out")), (*RUN, str(tmp_path / "nope.toml"))):
        res, here = exo(*args), exo_here(*args)
        _one_line_error(res, "error: ")
        assert (res.returncode, res.stderr) == (here.returncode, here.stderr)
    assert not (tmp_path / "out").exists()


def test_existing_output_is_not_overwritten_without_force(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "keep.txt").write_text("precious")
    res = exo_here(*RUN, "scenarios/paper_standup.toml", "--out", str(out), "--set", "duration=0.05")
    _one_line_error(res, "--out", "--force")
    assert (out / "keep.txt").read_text() == "precious"
    res = exo_here(*RUN, "scenarios/paper_standup.toml", "--out", str(out), "--set", "duration=0.05", "--force")
    assert res.returncode == 0, res.stderr
    assert not (out / "keep.txt").exists()
    assert json.loads((out / "summary.json").read_text())["status"] == "ok"
    assert not list(tmp_path.glob(".run.*"))  # no temporary directories left


def test_divergence_keeps_partial_results(tmp_path):
    """A position loop gain far beyond 2 zeta omega_h of the hip drive makes the loop unstable: the run stops with
    the state and time that went wrong and keeps what it computed. Without the cylinder-port relief valves: with
    them fitted (the default) they hold every chamber below 280 bar and the unstable loop settles into a bounded
    limit cycle instead of running away."""
    out = tmp_path / "div"
    # RK4: the Rosenbrock-W start-up check already refuses this gain (exit 2), RK4's check sees only its own limit
    res = exo_here(*RUN, "scenarios/paper_standup.toml", "--out", str(out), "--set", "hydraulics.loop_gain=400.0",
                   "--set", 'sim.integrator="rk4"', "--set", "sim.hydraulic_substep=2e-5",
                   "--set", "params.port_relief.fitted=false")
    assert res.returncode == 1, res.stderr
    assert "diverged" in res.stderr and "Traceback" not in res.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "diverged" and (out / "INCOMPLETE").exists()
    assert s["divergence"]["time_s"] > 0 and s["divergence"]["state"]
    data = np.load(out / "timeseries.npz")
    assert data["time"][-1] <= s["divergence"]["time_s"] + 1e-9


def _run_paper(out):
    return exo(*RUN, "scenarios/paper_walk.toml", "--out", str(out), "--set", "duration=0.3")


def test_same_input_same_output_bit_for_bit_also_in_parallel(tmp_path):
    first = _run_paper(tmp_path / "a")
    assert first.returncode == 0, first.stderr
    procs = [subprocess.Popen([sys.executable, "-m", "exo_mj", *RUN, "scenarios/paper_walk.toml", "--out",
                               str(tmp_path / n), "--set", "duration=0.3"], cwd=REPO, env=ENV,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE) for n in ("b", "c")]
    for p in procs:
        assert p.wait(timeout=600) == 0
    ref = np.load(tmp_path / "a" / "timeseries.npz")
    for n in ("b", "c"):
        other = np.load(tmp_path / n / "timeseries.npz")
        assert set(ref.files) == set(other.files)
        for key in ref.files:
            assert np.array_equal(ref[key], other[key]), key


def test_remote_setpoint_changes_during_a_run(tmp_path):
    """Paper Fig. 4b: the regulator setting follows a schedule; the supply follows within the droop."""
    out = tmp_path / "sched"
    res = exo_here(*RUN, "scenarios/paper_standup.toml", "--out", str(out), "--set", "duration=1.0",
              "--set", 'hydraulics.pressure_control="schedule"',
              "--set", "hydraulics.setpoint_times=[0.0, 0.3, 0.4]", "--set",
              "hydraulics.setpoint_values=[210e5, 210e5, 150e5]")
    assert res.returncode == 0, res.stderr
    data = np.load(out / "timeseries.npz")
    t, p, s = data["time"], data["supply_pressure"], data["pressure_setpoint"]
    assert s[t <= 0.3].min() == 210e5 and s[t > 0.401].max() == 150e5  # recorded: the setting of the last step
    assert np.abs(p[t >= 0.7] - 150e5).max() < 4e5  # within the 4 bar regulator droop


def test_ctrl_c_leaves_an_incomplete_directory(tmp_path):
    import signal
    import time

    out = tmp_path / "int"
    # a test runner started in the background (a shell without job control) ignores SIGINT, and the child would
    # inherit that: give it the default disposition, as a terminal's Ctrl-C finds it
    proc = subprocess.Popen([sys.executable, "-m", "exo_mj", "run", "--no-plots", "scenarios/paper_walk.toml",
                             "--out", str(out), "--set", "duration=600.0", "--set", "sim.record_rate=200.0"],
                            cwd=REPO, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # the first progress line comes 3 s into the time loop (~25 s long): interrupt then
    t0 = time.monotonic()
    while "real time" not in proc.stderr.readline():
        assert proc.poll() is None and time.monotonic() - t0 < 300, "no progress line"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted" and (out / "INCOMPLETE").exists()
    data = np.load(out / "timeseries.npz")
    assert 0 < data["time"][-1] < 600.0


def test_model_mujoco_cannot_compile_is_one_line(tmp_path):
    bad = _write(tmp_path, '<mujoco><worldbody><body><geom type="sphere" size="-1"/></body></worldbody></mujoco>\n',
                 "bad.xml")
    res = exo_here(*RUN, "scenarios/standup.toml", "--out", str(tmp_path / "o"), "--set", f'body.model="{bad}"')
    _one_line_error(res, str(bad), "<mjcf>", "MuJoCo cannot load the model")
    assert not (tmp_path / "o").exists()


def test_model_that_is_not_an_exoskeleton_is_one_line(tmp_path):
    plain = _write(tmp_path, '<mujoco><worldbody><body><joint/><geom size="0.1"/></body></worldbody></mujoco>\n',
                   "plain.xml")
    res = exo_here(*RUN, "scenarios/walk.toml", "--out", str(tmp_path / "o"), "--set", f'body.model="{plain}"')
    _one_line_error(res, str(plain), "not an exo_mj model")


@pytest.mark.parametrize("what", ["scenario", "params"])
def test_file_that_is_not_utf8_text_is_one_line(tmp_path, what):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes('name = "Kr\xe4fte"\n'.encode("latin-1"))
    if what == "scenario":
        res = exo_here(*RUN, str(bad), "--out", str(tmp_path / "o"))
    else:
        res = exo_here("params", str(bad))
    _one_line_error(res, str(bad), "not UTF-8 text")


@pytest.mark.parametrize("where", ["under_a_file", "in_proc"])
def test_out_location_that_cannot_be_created_is_one_line(tmp_path, where):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory\n")
    out = blocker / "run" if where == "under_a_file" else Path("/proc/exo_mj_cannot_be_here/run")
    res = exo_here(*RUN, "scenarios/paper_standup.toml", "--out", str(out), "--set", "duration=0.05")
    _one_line_error(res, "--out", "cannot create the directory")
    assert blocker.read_text() == "not a directory\n"  # nothing already written is touched


def test_bench_out_that_cannot_be_created_is_one_line(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    res = exo_here("pump-step", "--out", str(blocker / "bench"))
    _one_line_error(res, "cannot create the directory")
