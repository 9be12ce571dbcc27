"""exo-mj command line: thin wrappers, no logic. Bad input -> one line on stderr, exit code 2."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

# Offscreen rendering needs the GL backend chosen before mujoco is imported anywhere.
os.environ.setdefault("MUJOCO_GL", "egl")

from exo_mj.errors import InputError  # noqa: E402
from exo_mj.units import BAR  # noqa: E402


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # argparse's own errors: one line, exit 2
        sys.stderr.write(f"error: command line: {message}\n")
        raise SystemExit(2)


def _cmd_params(args):
    from exo_mj.hydraulics.params import describe, load_params

    params = load_params(args.file)
    if args.toml:
        from exo_mj.hydraulics.params import to_toml

        print(to_toml(params), end="")
        return 0
    rows = describe(params)
    if args.json:
        print(json.dumps([dict(section=s, name=n, value=v, unit=u, source=src, doc=d) for s, n, v, u, src, d in rows],
                         indent=1))
        return 0
    w = max(len(f"{s}.{n}") for s, n, *_ in rows)
    print(f"{'parameter':<{w}}  {'value':>12}  {'unit':<11}  source")
    for s, n, v, u, src, d in rows:
        val = f"{v:12.5g}" if isinstance(v, float) else f"{v!s:>12}"
        print(f"{s + '.' + n:<{w}}  {val}  {u:<11}  {src}" + (f"  [{d}]" if d else ""))
    return 0


def _load_params_arg(args):
    from exo_mj.hydraulics.params import load_params

    return load_params(getattr(args, "params", None))


def _cmd_valve_step(args):
    from exo_mj import benches

    pressures = args.supply_pressure or [70.0, 140.0, 210.0]
    for p in pressures:
        if not 20.0 <= p <= 315.0:
            raise InputError("command line", "--supply-pressure", f"{p:g} bar out of range; allowed [20, 315] bar")
    data = benches.valve_step_report(args.out, pressures, params=_load_params_arg(args), valve_type=args.valve_type)
    print(benches.format_valve_step(data))
    print(f"wrote {Path(args.out) / 'valve_step.json'} and valve_step.png")
    return 0


def _cmd_valve_freq(args):
    from exo_mj import benches

    if not 20.0 <= args.supply_pressure <= 315.0:
        raise InputError("command line", "--supply-pressure", "allowed [20, 315] bar")
    if not 0.0 < args.amplitude <= 100.0:
        raise InputError("command line", "--amplitude", f"{args.amplitude:g} % out of range; allowed (0, 100] %")
    d = benches.valve_freq_report(args.out, args.supply_pressure, params=_load_params_arg(args),
                                  valve_type=args.valve_type, amplitude_fraction=args.amplitude / 100.0)
    print(f"{args.valve_type}, +-{args.amplitude:g} %: -3 dB at {d['f_minus3dB_Hz']:.0f} Hz, -90 deg at "
          f"{d['f_minus90deg_Hz']:.0f} Hz ({args.supply_pressure:.0f} bar); wrote {Path(args.out) / 'valve_freq.png'}")
    return 0


def _cmd_pump_step(args):
    from exo_mj import benches

    if not 20.0 <= args.setpoint <= 210.0:
        raise InputError("command line", "--setpoint", f"{args.setpoint:g} bar out of range; allowed [20, 210] bar")
    if not 0.0 < args.load_flow <= 25.0:
        raise InputError("command line", "--load-flow", "allowed (0, 25] l/min (pump maximum 27 l/min)")
    d = benches.pump_step_report(args.out, args.setpoint, args.load_flow, params=_load_params_arg(args))
    print(f"dip {d['dip_Pa'] / BAR:.2f} bar, recovery {d['recovery_time_s'] * 1e3:.1f} ms, steady-state error "
          f"{d['steady_state_error_Pa'] / BAR:+.2f} bar; wrote {Path(args.out) / 'pump_step.png'}")
    return 0


def _cmd_check_model(args):
    from exo_mj import body

    path = args.model
    if path is not None and not Path(path).is_file():
        raise InputError(path, "<file>", "model file not found")
    d = body.check_model(path)
    print(json.dumps(d, indent=1) if args.json else body.format_check_model(d))
    return 0


def _cmd_run(args):
    from exo_mj import runner

    return runner.run_command(args)


def _cmd_render(args):
    from exo_mj import render

    out = render.render_run(args.run_dir, args.out, camera=args.camera, width=args.width, height=args.height,
                            fps=args.fps, shadows=args.shadows, progress=_progress_printer("render"),
                            workers=args.workers, antialias=args.antialias, samples=args.samples)
    print(f"wrote {out}")
    return 0


def _cmd_plot(args):
    from exo_mj import plots

    for p in plots.make_plots(args.run_dir):
        print(p)
    return 0


def _cmd_paper(args):
    from exo_mj import paper

    comp = paper.paper_report(args.out, reuse=args.runs, progress=True)
    print(paper.headline(comp))
    print(f"report: {Path(args.out) / 'report.md'} and {Path(args.out) / 'report.html'}; numbers in "
          f"{Path(args.out) / 'comparison.json'} ({comp['wall_time_s']:.0f} s)")
    return 0


def _cmd_sweep(args):
    from exo_mj.study import sweep

    code, counts = sweep.sweep(args.study, args.out, workers=args.workers, scheduler=args.scheduler,
                               resume=args.resume, force=args.force, video=args.video)
    print(f"{sum(counts.values())} points: " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
          + f"; results: {Path(args.out) / 'results.csv'}")
    if code:
        sys.stderr.write(f"interrupted; the finished points are kept: --resume finishes {args.out}\n")
    return code


def _cmd_optimize(args):
    from exo_mj.study import optimize

    code, best = optimize.optimize(args.study, args.out, args.trials, workers=args.workers,
                                   scheduler=args.scheduler)
    print(best)
    if code:
        sys.stderr.write(f"interrupted; the finished trials are kept: the same command resumes {args.out}\n")
    return code


def _progress_printer(label):
    if not sys.stderr.isatty():
        return None

    def report(done, total):
        sys.stderr.write(f"\r{label}: {done}/{total} ({100 * done / max(total, 1):.0f} %)")
        if done >= total:
            sys.stderr.write("\n")

    return report


def _valve_type_names():
    from exo_mj.hydraulics.valves import VALVE_TYPES

    return tuple(VALVE_TYPES)


def build_parser():
    p = _Parser(prog="exo-mj", description="Servo-hydraulic exoskeleton simulation (MuJoCo body + paper hydraulics)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    s = sub.add_parser("params", help="print the hydraulic parameters with units and sources")
    s.add_argument("file", nargs="?", default=None, help="parameter TOML (default: built-in defaults)")
    s.add_argument("--json", action="store_true")
    s.add_argument("--toml", action="store_true", help="print as a parameter TOML file")
    s.set_defaults(func=_cmd_params)

    valve_types = _valve_type_names()
    s = sub.add_parser("valve-step", help="spool step response (paper Fig. 12)")
    s.add_argument("--supply-pressure", type=float, action="append", metavar="BAR")
    s.add_argument("--valve-type", default="nozzle_flapper", choices=valve_types,
                   help="servo-valve type (exo_mj.hydraulics.valves.VALVE_TYPES)")
    s.add_argument("--params", default=None, help="parameter TOML")
    s.add_argument("--out", default="runs/valve-step")
    s.set_defaults(func=_cmd_valve_step)

    s = sub.add_parser("valve-freq", help="valve Bode plot with -3 dB and -90 deg frequencies")
    s.add_argument("--supply-pressure", type=float, default=210.0, metavar="BAR")
    s.add_argument("--valve-type", default="nozzle_flapper", choices=valve_types,
                   help="servo-valve type (exo_mj.hydraulics.valves.VALVE_TYPES)")
    s.add_argument("--amplitude", type=float, default=10.0, metavar="PERCENT",
                   help="input amplitude, %% of rated (catalogues: +-5, +-25, +-100)")
    s.add_argument("--params", default=None)
    s.add_argument("--out", default="runs/valve-freq")
    s.set_defaults(func=_cmd_valve_freq)

    s = sub.add_parser("pump-step", help="supply pressure after a step in load flow")
    s.add_argument("--setpoint", type=float, default=210.0, metavar="BAR")
    s.add_argument("--load-flow", type=float, default=15.0, metavar="LPM")
    s.add_argument("--params", default=None)
    s.add_argument("--out", default="runs/pump-step")
    s.set_defaults(func=_cmd_pump_step)

    s = sub.add_parser("check-model", help="masses, strokes, moment arms and static torques of the body model")
    s.add_argument("model", nargs="?", default=None)
    s.add_argument("--json", action="store_true")
    s.set_defaults(func=_cmd_check_model)

    s = sub.add_parser("run", help="run a scenario TOML and write a results bundle")
    s.add_argument("scenario")
    s.add_argument("--out", default=None, help="results directory (default runs/<scenario>-<timestamp>)")
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a scenario key")
    s.add_argument("--force", action="store_true", help="overwrite an existing --out directory")
    s.add_argument("--no-video", action="store_true")
    s.add_argument("--no-plots", action="store_true", help="skip the PNG plots (exo-mj plot RUN_DIR writes them later)")
    s.set_defaults(func=_cmd_run)

    s = sub.add_parser("render", help="re-render the video of a saved run")
    s.add_argument("run_dir")
    s.add_argument("--camera", default="side")
    s.add_argument("--out", default=None)
    s.add_argument("--width", type=int, default=1280)
    s.add_argument("--height", type=int, default=720)
    s.add_argument("--fps", type=int, default=30)
    s.add_argument("--shadows", action="store_true", help="shadows and floor reflection (about 4x slower)")
    s.add_argument("--workers", type=int, default=1,
                   help="processes that render frames (default 1: software OpenGL already uses every core)")
    s.add_argument("--antialias", default="fxaa",
                   help="fxaa (default: edges smoothed after drawing), msaa (multisampling, ~2.5x slower a frame with "
                        "software OpenGL) or none")
    s.add_argument("--samples", type=int, default=4, help="samples per pixel of --antialias msaa (default 4)")
    s.set_defaults(func=_cmd_render)

    s = sub.add_parser("plot", help="write the plots of a saved run")
    s.add_argument("run_dir")
    s.set_defaults(func=_cmd_plot)

    s = sub.add_parser("paper", help="run the paper's modes and the body runs; write a comparison report")
    s.add_argument("--out", required=True, help="report directory (runs go to OUT/runs)")
    s.add_argument("--runs", action="store_true", help="reuse the runs already in OUT/runs")
    s.set_defaults(func=_cmd_paper)

    s = sub.add_parser("sweep", help="run every point of a study (docs/design-study.md) in parallel")
    s.add_argument("study", help="study TOML")
    s.add_argument("--out", required=True, help="study directory (results.csv, points/, runs/)")
    s.add_argument("--workers", type=int, default=None, help="local worker processes (default: the cores; 0: this process)")
    s.add_argument("--scheduler", default=None, metavar="ADDRESS", help="run on a Dask cluster (tcp://host:8786)")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true", help="finish the study in --out (finished points are kept)")
    g.add_argument("--force", action="store_true", help="start the study in --out over")
    s.add_argument("--video", action="store_true", help="render a video of each point")
    s.set_defaults(func=_cmd_sweep)

    s = sub.add_parser("optimize", help="optimise a study's variables with Optuna (docs/design-study.md)")
    s.add_argument("study", help="study TOML with an [optimize] table")
    s.add_argument("--out", required=True, help="study directory (journal, trials.csv, pareto.png, best.toml); "
                   "an existing one is resumed")
    s.add_argument("--trials", type=int, required=True, help="finished trials wanted in all (resumed ones count)")
    s.add_argument("--workers", type=int, default=None, help="local worker processes (default: the cores; 0: this process)")
    s.add_argument("--scheduler", default=None, metavar="ADDRESS", help="run on a Dask cluster (tcp://host:8786)")
    s.set_defaults(func=_cmd_optimize)
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        sys.stderr.write(f"error: {exc.oneline()}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return 130
    except BrokenPipeError:  # output piped into `head` and the like
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:
        # the file system refused (a full disk, a read-only location, a path through a file): one line
        sys.stderr.write(f"error: {exc.filename or 'file system'}: <file>: {exc.strerror or exc}\n")
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
