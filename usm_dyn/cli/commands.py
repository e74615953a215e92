"""The ``usm`` command line.

``usm simulate passive --t-final 10 --save run.npz --plot out``
``usm simulate thesis-motion --controller aidc --save run.npz --plot out``
``usm simulate thesis-valve --controller fc --stuck --sensor-noise 0.1 --save run.npz --plot out``
``usm report thesis-motion --out docs/thesis-motion``
``usm report thesis-valve --out docs/thesis-valve``
``usm simulate thesis-motion --view`` (watch it live in the browser)
``usm view run.npz`` (replay a saved run in the browser)
``usm view run.npz --html replay.html --screenshot end.png``
``usm scenarios``
``usm urdf [--check] [--out DIR]``
``usm codegen --variant thesis --out DIR``
``usm sweep thesis-motion --controller aidc --samples 200 --vary theta=scale:uniform:0.5:2 --out DIR``

Errors print as one line (``error: ...``) and exit with status 2; ``--debug``
shows the traceback instead.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
import threading
from pathlib import Path

from usm_dyn.errors import UsmError


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _path(text: str) -> Path:
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a path, got an empty string")
    return Path(text)


#: Options that take comma-separated numbers, which may start with a minus sign.
_NUMBER_LISTS = ("--theta", "--theta0", "--current")


def _join_negative_numbers(argv: list[str]) -> list[str]:
    """``--theta -1,2`` as ``--theta=-1,2``: argparse would read ``-1,2`` as an option."""
    out, i = [], 0
    while i < len(argv):
        arg = argv[i]
        if arg in _NUMBER_LISTS and i + 1 < len(argv) and re.match(r"-[0-9.]", argv[i + 1]):
            out.append(f"{arg}={argv[i + 1]}")
            i += 2
            continue
        out.append(arg)
        i += 1
    return out


def _check_outputs(args, files=(), folders=()) -> None:
    """Refuse bad output targets before the run, not after it."""
    from usm_dyn.storage import check_output_dir, check_output_path

    for flag in files:
        if getattr(args, flag.lstrip("-").replace("-", "_"), None) is not None:
            check_output_path(getattr(args, flag.lstrip("-").replace("-", "_")), flag)
    for flag in folders:
        if getattr(args, flag.lstrip("-").replace("-", "_"), None) is not None:
            check_output_dir(getattr(args, flag.lstrip("-").replace("-", "_")), flag)


_EPILOG = """examples:
  usm scenarios
  usm simulate thesis-motion --controller aidc --save run.npz --plot out
  usm simulate thesis-valve --controller ic --view
  usm view run.npz
  usm view run.npz --html replay.html --screenshot end.png

`usm COMMAND --help` describes each command. Errors print as one line
(error: ...) with exit status 2; --debug shows the traceback instead."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are the one ``error:`` line every other
    error is (the usage text is what ``--help`` is for)."""

    def error(self, message: str):
        print(f"error: {message} (see `{self.prog} --help`)", file=sys.stderr)
        raise SystemExit(2)


def add_run_options(parser: argparse.ArgumentParser, controllers: str, seed_flag: str = "--seed") -> None:
    """The options of :class:`usm_dyn.experiments.options.RunOptions`, shared by ``simulate`` and ``sweep``."""
    from usm_dyn.simulation.integrators import _METHODS

    parser.add_argument(
        "--controller",
        default=None,
        metavar="NAME",
        help=f"controller of a closed-loop scenario ({controllers}; aidc in thesis-valve is AIDC alone)",
    )
    parser.add_argument(
        "--theta0",
        type=_floats,
        default=None,
        metavar="C,...",
        help="initial drag estimate: 4 values (aidc) or 5 (nrac)",
    )
    parser.add_argument(
        "--t-final", type=float, default=None, metavar="SECONDS", help="duration [s] (default: the scenario's)"
    )
    parser.add_argument(
        "--theta",
        type=_floats,
        default=None,
        metavar="C_d1,C_d4,C_dC,C_dL",
        help="true drag coefficients [-] (default: spec 3)",
    )
    parser.add_argument(
        "--current",
        type=_floats,
        default=None,
        metavar="VX,VY,VZ",
        help="water velocity in the inertial frame [m/s]; in closed loop the controller does not know it "
        "(default: none)",
    )
    parser.add_argument(
        "--method",
        default=None,
        choices=_METHODS,
        help="scipy.integrate solver, or CVODES for a compiled closed loop "
        "(default: RK45; per controller and backend in closed loop)",
    )
    parser.add_argument(
        "--rtol",
        type=float,
        default=None,
        metavar="TOL",
        help="relative tolerance (default: 1e-6; per controller in closed loop)",
    )
    parser.add_argument(
        "--atol",
        type=float,
        default=None,
        metavar="TOL",
        help="absolute tolerance (default: 1e-8; per controller in closed loop)",
    )
    parser.add_argument(
        "--max-step", type=float, default=float("inf"), metavar="SECONDS", help="largest step [s] (default: none)"
    )
    parser.add_argument(
        "--fixed-step",
        type=float,
        default=None,
        metavar="SECONDS",
        help="closed loop: constant step [s] for an explicit method (default: 5 ms for sta)",
    )
    parser.add_argument(
        "--dt-out",
        type=float,
        default=None,
        metavar="SECONDS",
        help="output sample spacing [s] (default: 0.01; 0.05 in closed loop)",
    )
    parser.add_argument(
        "--stuck",
        action="store_true",
        help="thesis-valve: the valve's shaft locks elastically from t = 30 s (k_lock = 1000 N m/rad)",
    )
    parser.add_argument(
        "--fc-law",
        choices=["rate", "position"],
        default=None,
        help="thesis-valve fc: the force law, the rate form of spec 6 or the pose form (5.5) with the "
        "gains (5.8), unstable on this valve (default: rate)",
    )
    parser.add_argument(
        "--adapt-valve",
        action="store_true",
        help="thesis-valve: put the valve in AIDC's model (its inertia known, its viscosity adapted as "
        "a fifth parameter; default off, as spec 6)",
    )
    parser.add_argument(
        "--projection",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="aidc (and the motion loop of thesis-valve): project the drag estimate onto "
        "0 <= theta_hat_i <= 1.2, or not (default: on in thesis-valve, off in thesis-motion, as the "
        "thesis)",
    )
    parser.add_argument(
        "--sensor-noise",
        type=float,
        default=None,
        metavar="SIGMA",
        help="thesis-valve: white noise on the force/torque sensor, standard deviation [N, N m] (default: 0)",
    )
    parser.add_argument(
        seed_flag,
        dest="seed",
        type=int,
        default=None,
        metavar="N",
        help="seed of thesis-valve's sensor noise and of --model-error's draws (default: 0)",
    )
    parser.add_argument(
        "--model-error",
        type=float,
        default=None,
        metavar="E",
        help="thesis-motion, thesis-valve: the controller's model differs from the plant (spec 10): "
        "an unknown 2 kg payload at the end-effector, and each link's mass, inertia and added mass "
        "scaled by factors drawn from U(1-E, 1+E), its centre of gravity shifted by U(-E r, E r), "
        "buoyancy true; drawn from --seed (default: none, the thesis's exact model)",
    )
    parser.add_argument(
        "--actuators",
        default=None,
        metavar="SET",
        help="thesis-motion, thesis-valve: actuator set of spec 9, ideal (the thesis: instant, unlimited) "
        "or t200 (T200 thrusters at 16 V: limits, dead band, lag; joint motors) (default: ideal)",
    )
    parser.add_argument(
        "--allocation",
        choices=["pinv", "qp"],
        default=None,
        help="thesis-motion, thesis-valve: thrust allocation, the pseudo-inverse (4.3) or the QP of "
        "spec 9 within the thrust limits (DAQP) (default: pinv)",
    )
    parser.add_argument(
        "--control-rate",
        type=float,
        default=None,
        metavar="HZ",
        help="thesis-motion, thesis-valve: run the controller and the allocation at this rate with a "
        "zero-order hold (default: continuous)",
    )
    parser.add_argument(
        "--delay-samples",
        type=int,
        default=None,
        metavar="N",
        help="with --control-rate: samples of computational delay (default: 0)",
    )
    parser.add_argument(
        "--backend",
        choices=["numpy", "compiled"],
        default="numpy",
        help="model evaluation: numpy, or generated C compiled on first use (default: %(default)s)",
    )


_VARY_HELP = """--vary NAME=SPEC. NAME: theta (4 drag coefficients, spec 3), current (3, m/s), run_seed,
model_error, sensor_noise, controller, actuators, allocation, control_rate, delay_samples,
stuck, projection, fc_law, or gain.FIELD (thesis-motion: a field of the controller's gains,
e.g. gain.K_D, gain.Lambda, gain.lambda_). SPEC:
  uniform:A:B        one draw from U[A, B]
  loguniform:A:B     one draw, uniform in log between A and B (0 < A < B)
  normal:MU:SIGMA    one draw from N(MU, SIGMA^2)
  randint:A:B        one integer in [A, B], both included
  choice:V1,V2,...   one of the values, each as likely
  grid:V1,V2,...     every value in turn; grids are crossed with each other
  linspace:A:B:N     a grid of N values from A to B
  scale:SPEC         the base value (the fixed option, else the default) times one factor
A vector without scale: draws each component (current=normal:0:0.1). Samples: the grid
points times --samples random draws each; sample i is grid point i // N, draw i % N.

examples:
  usm sweep thesis-motion --controller aidc --samples 200 --seed 0 \\
      --vary theta=scale:uniform:0.5:2 --vary current=normal:0:0.1 --t-final 100 \\
      --backend compiled --out sweeps/aidc-theta
  usm sweep thesis-motion --controller aidc --backend compiled --t-final 60 \\
      --vary model_error=grid:0,0.1,0.3 --vary run_seed=randint:0:999999 --samples 20 --out sweeps/e
  usm sweep thesis-motion --scheduler tcp://10.0.0.5:8786 ... (an existing Dask cluster)"""


def build_parser() -> argparse.ArgumentParser:
    from usm_dyn.experiments.scenarios import SCENARIOS

    parser = _Parser(
        prog="usm",
        description="Model, simulate, control and view underwater swimming manipulators (USMs).",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    # --debug also after the command; SUPPRESS keeps an absent one from resetting the top-level flag.
    common = _Parser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_parser = sub.add_parser

    def command(name, **kwargs):
        return add_parser(name, parents=[common], **kwargs)

    sub.add_parser = command

    controllers = "; ".join(
        f"{sc.name}: {', '.join(sc.controllers)} (default {sc.default_controller})"
        for sc in SCENARIOS.values()
        if sc.controllers
    )
    sim = sub.add_parser(
        "simulate",
        help="run a scenario",
        description="Run a named scenario (see `usm scenarios`); save, plot and view the run.",
    )
    sim.add_argument("scenario", help="scenario name: " + ", ".join(SCENARIOS))
    add_run_options(sim, controllers)
    sim.add_argument(
        "--quiet", action="store_true", help="no progress bar (it shows only on a terminal, for runs longer than 2 s)"
    )
    sim.add_argument("--save", type=_path, default=None, metavar="FILE", help="write the run to this .npz file")
    sim.add_argument("--plot", type=_path, default=None, metavar="DIR", help="write figures into DIR")
    sim.add_argument(
        "--view",
        action="store_true",
        help="watch the run in the browser while it integrates (meshcat), then serve its replay until Ctrl-C",
    )
    sim.add_argument(
        "--html",
        type=_path,
        default=None,
        metavar="FILE",
        help="write a self-contained HTML replay of the run (works offline, no server)",
    )
    sim.add_argument(
        "--no-browser", action="store_true", help="with --view: print the viewer's address, do not open a browser"
    )
    sim.set_defaults(func=_cmd_simulate)

    sweep = sub.add_parser(
        "sweep",
        help="run a scenario many times over varied parameters (Dask)",
        description="Run a closed-loop scenario over drawn or gridded parameters: every option of `usm simulate` "
        "can be fixed, and --vary draws others per sample, all up front from --seed. The samples run on a Dask "
        "LocalCluster (--workers), an existing Dask cluster (--scheduler) or in this process (--serial); the "
        "rows stream into OUT/results.parquet, then OUT/summary.md and figures are written. An interrupted sweep "
        "keeps its rows; --resume runs only the missing samples. The exit status is 0 when every sample has its row, "
        "failed samples included (their status and message are in the table and in summary.md).",
        epilog=_VARY_HELP,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sweep.add_argument("scenario", choices=["thesis-motion", "thesis-valve"], help="the scenario to sweep")
    sweep.add_argument(
        "--vary",
        action="append",
        default=[],
        metavar="NAME=SPEC",
        help="a varied parameter (repeatable; grammar below)",
    )
    sweep.add_argument(
        "--samples",
        type=int,
        default=None,
        metavar="N",
        help="random draws (per grid point, with grids); needed with a random --vary",
    )
    sweep.add_argument(
        "--seed",
        dest="sweep_seed",
        type=int,
        default=0,
        metavar="N",
        help="seed of the draws (default: %(default)s); the run's own seed is --run-seed",
    )
    sweep.add_argument("--out", type=_path, required=True, metavar="DIR", help="the sweep's folder")
    engine = sweep.add_mutually_exclusive_group()
    engine.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="K",
        help="worker processes of a local Dask cluster (default: the number of cores)",
    )
    engine.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="run on an existing Dask cluster through its scheduler",
    )
    engine.add_argument("--serial", action="store_true", help="run every sample in this process, without Dask")
    sweep.add_argument("--resume", action="store_true", help="finish the sweep in --out: run the missing samples")
    sweep.add_argument("--keep-runs", action="store_true", help="also write every run as OUT/runs/*.npz")
    sweep.add_argument("--quiet", action="store_true", help="no progress bar (it shows only on a terminal)")
    add_run_options(sweep, controllers, seed_flag="--run-seed")
    sweep.set_defaults(func=_cmd_sweep)

    view = sub.add_parser(
        "view",
        help="replay a saved run in the browser (meshcat)",
        description="Serve a saved run in a meshcat viewer and open it in the browser, until Ctrl-C: link cylinders, "
        "a thrust arrow per thruster (length and sign of u_T), the end-effector frame and its reference, the "
        "end-effector trail, and the valve and wall of valve runs. Play, pause, time and speed (timeScale) are in "
        "the viewer's Open Controls > Animations panel. With --html or --screenshot, write those files instead of "
        "serving.",
    )
    view.add_argument("run", type=_path, help="a run saved by `usm simulate --save` (.npz)")
    view.add_argument(
        "--html",
        type=_path,
        default=None,
        metavar="FILE",
        help="write a self-contained HTML replay (offline, no server; FILE#t=12.5 opens it at 12.5 s)",
    )
    view.add_argument(
        "--screenshot",
        type=_path,
        default=None,
        metavar="PNG",
        help="write a picture of the replay, taken by headless Chromium",
    )
    view.add_argument(
        "--at", type=float, default=None, metavar="T", help="time of the screenshot [s] (default: the end)"
    )
    view.add_argument(
        "--max-fps",
        type=float,
        default=10.0,
        metavar="FPS",
        help="most animation frames per simulated second (default: %(default)g)",
    )
    view.add_argument("--no-browser", action="store_true", help="print the viewer's address, do not open a browser")
    view.set_defaults(func=_cmd_view)

    rep = sub.add_parser(
        "report",
        help="run every controller of a scenario and compare",
        description="Run every case of a scenario and compare. thesis-motion: run every controller (and both "
        "theta sets, both NRAC starts), write the runs, "
        "the figures of thesis 4.2-4.18 and the comparison table. thesis-valve: run AIDC alone, IC and FC, IC without "
        "the valve, and IC and FC with a stuck valve; write the runs, the figures of thesis 5.5-5.13, the stuck-valve "
        "figure and the summary table (markdown and CSV).",
    )
    rep.add_argument("scenario", choices=["thesis-motion", "thesis-valve"], help="the scenario whose cases to run")
    rep.add_argument("--out", type=_path, required=True, metavar="DIR", help="output folder")
    rep.add_argument(
        "--t-final", type=float, default=100.0, metavar="SECONDS", help="duration [s] (default: %(default)g)"
    )
    rep.add_argument(
        "--jobs",
        type=int,
        default=1,
        metavar="N",
        help="thesis-valve: runs in parallel processes (default: %(default)s)",
    )
    rep.add_argument(
        "--controllers",
        default=None,
        metavar="LIST",
        help="thesis-motion only: comma-separated subset of id,aidc,sta,nrac (default: all; aidc always runs)",
    )
    rep.add_argument(
        "--backend",
        choices=["numpy", "compiled"],
        default="numpy",
        help="model evaluation: numpy, or generated C (the motion loops then run compiled) (default: %(default)s)",
    )
    rep.set_defaults(func=_cmd_report)

    sc = sub.add_parser(
        "scenarios",
        help="list the scenarios and their controllers",
        description="One line per scenario: name, robot variant, default duration, controllers "
        "(* marks the default) and what it is.",
    )
    sc.set_defaults(func=_cmd_scenarios)

    urdf = sub.add_parser(
        "urdf", help="regenerate the URDF files", description="Write urdf/*.urdf from usm_params.toml."
    )
    urdf.add_argument("--out", type=_path, default=None, metavar="DIR", help="folder (default: the repository's urdf/)")
    urdf.add_argument("--check", action="store_true", help="only check that the files are up to date")
    urdf.set_defaults(func=_cmd_urdf)

    cg = sub.add_parser(
        "codegen",
        help="write the generated C sources of a variant",
        description="Write <prefix><group>.c, <prefix><group>.h and manifest.json (casadi version, URDF and parameter "
        "hashes, function signatures) for an embedded project; see codegen/README.md. The Python compiled "
        "backend generates the same sources into its cache by itself.",
    )
    cg.add_argument("--variant", default="thesis", metavar="NAME", help="robot variant (default: %(default)s)")
    cg.add_argument(
        "--group",
        default="model",
        metavar="NAME",
        help="function group: model (the equations of motion and AIDC), derivatives (exact Jacobians), "
        "steps (RK4 and semi-implicit Euler), a closed loop (id_loop, aidc_loop, sta_loop, nrac_loop), "
        "its exact Jacobian (<loop>_jacobian), or all (default: %(default)s)",
    )
    cg.add_argument("--out", type=_path, required=True, metavar="DIR", help="output folder")
    cg.set_defaults(func=_cmd_codegen)
    return parser


def run_options(args):
    """The :class:`~usm_dyn.experiments.options.RunOptions` of parsed arguments."""
    import dataclasses

    from usm_dyn.experiments.options import RunOptions

    return RunOptions(**{f.name: getattr(args, f.name) for f in dataclasses.fields(RunOptions) if f.name != "gains"})


def _cmd_simulate(args) -> int:
    from usm_dyn.experiments.runs import check_run, run_scenario

    options = run_options(args)
    scenario, controller = check_run(args.scenario, options)
    _check_outputs(args, files=("--save", "--html"), folders=("--plot",))
    t_final = scenario.t_final if args.t_final is None else args.t_final
    live = _live_view(args, scenario)
    result = run_scenario(scenario.name, options, progress=not args.quiet, observers=() if live is None else (live,))
    tag = (controller or "") + ("_stuck" if args.stuck else "")
    what = (
        scenario.name
        if not scenario.controllers
        else f"{scenario.name} with {controller}" + (" (stuck valve)" if args.stuck else "")
    )
    _report_run(what, t_final, result)
    if args.save is not None:
        print(f"saved {result.save(args.save)}")
    if args.plot is not None:
        if scenario.controllers:
            paths = _plot_closed_loop(scenario.name, tag, result, args.plot)
        else:
            import usm_dyn
            from usm_dyn.experiments.figures.passive import plot_passive

            paths = plot_passive(
                usm_dyn.load(scenario.variant, theta=args.theta, current=args.current), result, args.plot
            )
        for path in paths:
            print(f"saved {path}")
    _after_run(args, result, live)
    return 0


def _cmd_sweep(args) -> int:
    from usm_dyn.experiments.sweep import LocalEngine, SchedulerEngine, SerialEngine, SweepDefinition, run_sweep

    definition = SweepDefinition(args.scenario, run_options(args), tuple(args.vary), args.samples, args.sweep_seed)
    n = definition.size()
    if args.serial:
        engine = SerialEngine()
    elif args.scheduler is not None:
        engine = SchedulerEngine(args.scheduler)
    else:
        engine = LocalEngine(args.workers)
    print(f"sweep of {args.scenario}: {n} samples into {args.out} ({engine.label})", flush=True)
    result = run_sweep(
        definition, args.out, engine=engine, resume=args.resume, keep_runs=args.keep_runs, progress=not args.quiet
    )
    print(
        f"ran {result.n_ran} samples in {result.wall_time_s:.1f} s on {result.engine}: {result.n_ok} ok, "
        f"{result.n_failed} failed of {result.n_samples}"
    )
    for path in (result.table, *result.files):
        print(f"saved {path}")
    return 0


def _live_view(args, scenario):
    """The live view of ``--view`` (None without it)."""
    if args.no_browser and not args.view:
        raise UsmError("--no-browser applies with --view")
    if not args.view:
        return None
    import usm_dyn
    from usm_dyn.viewer.meshcat_viewer import LiveView
    from usm_dyn.viewer.scene import surroundings

    usm = usm_dyn.load(scenario.variant)
    x0 = scenario.initial_state(usm)
    contact = None
    if scenario.name == "thesis-valve":
        from usm_dyn.plant.contact import thesis_valve_contact

        contact = thesis_valve_contact().describe()
    valve, wall = surroundings(contact, usm.ee_placement(x0).translation)
    live = LiveView(usm, valve=valve, wall=wall, x0=x0, open_browser=not args.no_browser)
    print(f"live view at {live.url}", flush=True)
    return live


def _after_run(args, result, live) -> None:
    """``--html`` and, with ``--view``, the replay served until Ctrl-C."""
    if args.html is not None:
        from usm_dyn.viewer.meshcat_viewer import export_html

        print(f"saved {export_html(result, args.html)}")
    if live is not None:
        from usm_dyn.viewer.meshcat_viewer import replay

        # The live page keeps the run's last state; the replay is a page of its own.
        try:
            serve(replay(result, open_browser=not args.no_browser), "the run's replay")
        finally:
            live.close()


def serve(viewer, what: str) -> None:
    """Keep ``viewer``'s server up until Ctrl-C, then stop it."""
    import time

    print(f"{what} at {viewer.url} (Ctrl-C to stop)", flush=True)
    try:
        while viewer.running():
            time.sleep(0.5)
        raise UsmError("the viewer's server stopped")
    except KeyboardInterrupt:
        print("stopped", file=sys.stderr)
    finally:
        viewer.close()


def _report_run(name: str, t_final: float, result) -> None:
    print(
        f"simulated {name}: {t_final:g} s in {result.meta['wall_time_s']:.2f} s wall "
        f"({result.meta['solver']['nfev']} evaluations)"
    )


def _plot_closed_loop(scenario: str, tag: str, result, out_dir) -> list:
    """Figures and the one-row summary table of a closed-loop run; prints the table."""
    if scenario == "thesis-valve":
        from usm_dyn.experiments.figures.valve import plot_valve_run
        from usm_dyn.experiments.metrics import valve_markdown, valve_metrics, write_valve_tables

        rows = [valve_metrics(tag, result)]
        print(valve_markdown(rows))
        return plot_valve_run(result, out_dir, tag=tag) + write_valve_tables(rows, out_dir, stem=f"{tag}_summary")
    from usm_dyn.experiments.figures.motion import plot_run
    from usm_dyn.experiments.metrics import markdown_table, run_metrics, write_tables

    rows = [run_metrics(tag, result)]
    print(markdown_table(rows))
    return plot_run(result, out_dir) + write_tables(rows, out_dir, stem=f"{tag}_summary")


def _cmd_report(args) -> int:
    _check_outputs(args, folders=("--out",))
    log = lambda message: print(message, flush=True)  # noqa: E731  (progress must show when piped)
    if args.scenario == "thesis-valve":
        from usm_dyn.experiments.reports import thesis_valve_report

        if args.controllers is not None:
            raise UsmError(
                "--controllers applies to thesis-motion only; the valve report runs every case of thesis 5.5"
            )
        paths = thesis_valve_report(args.out, t_final=args.t_final, log=log, jobs=args.jobs, backend=args.backend)
    else:
        from usm_dyn.experiments.reports import thesis_motion_report

        if args.jobs != 1:
            raise UsmError("--jobs applies to thesis-valve only")
        chosen = tuple(c.strip() for c in (args.controllers or "id,aidc,sta,nrac").split(",") if c.strip())
        unknown = sorted(set(chosen) - {"id", "aidc", "sta", "nrac"})
        if unknown:
            raise UsmError(f"--controllers: unknown {unknown}; expected a subset of id,aidc,sta,nrac")
        paths = thesis_motion_report(args.out, t_final=args.t_final, controllers=chosen, log=log, backend=args.backend)
    for path in paths:
        print(f"saved {path}")
    return 0


def _cmd_view(args) -> int:
    import usm_dyn
    from usm_dyn.viewer.scene import SceneStyle

    _check_outputs(args, files=("--html", "--screenshot"))
    result = usm_dyn.load_result(args.run)
    style = SceneStyle(max_fps=args.max_fps)
    if args.at is not None and args.screenshot is None:
        raise UsmError("--at applies with --screenshot")
    if args.at is not None and not (math.isfinite(args.at) and result.t[0] <= args.at <= result.t[-1]):
        raise UsmError(f"--at: expected a time in the run, {result.t[0]:g} to {result.t[-1]:g} s, got {args.at!r}")
    if args.html is None and args.screenshot is None:
        from usm_dyn.viewer.meshcat_viewer import replay

        serve(replay(result, style, open_browser=not args.no_browser), f"replay of {args.run}")
        return 0
    import tempfile

    from usm_dyn.viewer.meshcat_viewer import export_html
    from usm_dyn.viewer.screenshot import screenshot

    with tempfile.TemporaryDirectory(prefix="usm-view-") as tmp:
        html = export_html(result, args.html or Path(tmp) / "replay.html", style)
        if args.html is not None:
            print(f"saved {html}")
        if args.screenshot is not None:
            at = float(result.t[-1]) if args.at is None else args.at
            print(f"saved {screenshot(html, args.screenshot, at)}")
    return 0


def _cmd_scenarios(args) -> int:
    from usm_dyn.experiments.scenarios import SCENARIOS

    for sc in SCENARIOS.values():
        controllers = (
            ", ".join(c + ("*" if c == sc.default_controller else "") for c in sc.controllers) or "none (passive)"
        )
        print(f"{sc.name:<14} {sc.variant:<8} {sc.t_final:>5g} s  controllers: {controllers:<22}  {sc.summary}")
    return 0


def _cmd_urdf(args) -> int:
    from usm_dyn.plant.parameters import data_dir
    from usm_dyn.plant.urdf import variant_urdfs
    from usm_dyn.storage import write_text_atomic

    out = args.out or data_dir()
    if args.check and not out.is_dir():
        raise UsmError(f"--out {out}: no such folder to check")
    _check_outputs(args, folders=("--out",))
    stale = []
    for name, text in variant_urdfs().items():
        path = out / name
        if args.check:
            if not path.is_file() or path.read_text() != text:
                stale.append(str(path))
        else:
            print(f"wrote {write_text_atomic(path, text)}")
    if stale:
        raise UsmError("out of date, run `make urdf`: " + ", ".join(stale))
    if args.check:
        print("URDF files are up to date")
    return 0


def _cmd_codegen(args) -> int:
    import usm_dyn
    from usm_dyn.codegen.build import generate
    from usm_dyn.codegen.generators.groups import GROUPS

    _check_outputs(args, folders=("--out",))
    if args.group != "all" and args.group not in GROUPS:
        raise UsmError(f"--group: expected one of {list(GROUPS) + ['all']}, got {args.group!r}")
    usm = usm_dyn.load(args.variant)
    for group in GROUPS if args.group == "all" else (args.group,):
        out = args.out if args.group != "all" else args.out / group
        manifest = generate(usm, out, group)
        for name in (manifest["source"], manifest["header"], "manifest.json"):
            print(f"wrote {out / name}")
        print("functions: " + ", ".join(f["name"] for f in manifest["functions"]))
    return 0


def _terminate(signum, frame):
    """SIGTERM as Ctrl-C: the atomic writes then remove their temporary files."""
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    import signal

    parser = build_parser()
    args = parser.parse_args(_join_negative_numbers(sys.argv[1:] if argv is None else list(argv)))
    previous = (
        signal.signal(signal.SIGTERM, _terminate) if threading.current_thread() is threading.main_thread() else None
    )
    try:
        return args.func(args)
    except UsmError as exc:
        if args.debug:
            raise
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
