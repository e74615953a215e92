"""The ``usm`` command line.

``usm simulate passive --t-final 10 --save run.npz --plot out``
``usm simulate thesis-motion --controller aidc --save run.npz --plot out``
``usm simulate thesis-valve --controller fc --stuck --sensor-noise 0.1 --save run.npz --plot out``
``usm report thesis-motion --out docs/thesis-motion``
``usm report thesis-valve --out docs/thesis-valve``
``usm scenarios``
``usm urdf [--check] [--out DIR]``
``usm codegen --variant thesis --out DIR``

Errors print as one line (``error: ...``) and exit with status 2; ``--debug``
shows the traceback instead.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from usm_dyn.errors import UsmError


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    from usm_dyn.simulation import _METHODS

    parser = argparse.ArgumentParser(prog="usm", description="Model and simulate underwater swimming manipulators.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    sim = sub.add_parser("simulate", help="run a scenario", description="Run a named scenario and save the run.")
    sim.add_argument("scenario", help="scenario name (passive, thesis-motion, thesis-valve)")
    sim.add_argument("--controller", default=None,
                     help="controller of a closed-loop scenario: thesis-motion id, aidc, sta, nrac (default: aidc); "
                     "thesis-valve aidc (alone), ic, fc (default: ic)")
    sim.add_argument("--theta0", type=_floats, default=None, help="initial estimate: 4 values (aidc) or 5 (nrac)")
    sim.add_argument("--t-final", type=float, default=None, help="duration [s] (default: the scenario's)")
    sim.add_argument("--theta", type=_floats, default=None, help="true drag coefficients C_d1,C_d4,C_dC,C_dL")
    sim.add_argument("--current", type=_floats, default=None, help="water velocity vx,vy,vz in the inertial frame [m/s]")
    sim.add_argument("--method", default=None, choices=_METHODS, help="solve_ivp method (default: RK45; per controller in closed loop)")
    sim.add_argument("--rtol", type=float, default=None, help="relative tolerance (default: 1e-6; per controller in closed loop)")
    sim.add_argument("--atol", type=float, default=None, help="absolute tolerance (default: 1e-8; per controller in closed loop)")
    sim.add_argument("--max-step", type=float, default=float("inf"), help="largest step [s] (default: none)")
    sim.add_argument("--fixed-step", type=float, default=None, help="closed loop: constant step [s] for an explicit method (default: 5 ms for sta)")
    sim.add_argument("--dt-out", type=float, default=None, help="output sample spacing [s] (default: 0.01; 0.05 in closed loop)")
    sim.add_argument("--stuck", action="store_true", help="thesis-valve: the valve sticks from t = 30 s")
    sim.add_argument("--sensor-noise", type=float, default=None, metavar="SIGMA",
                     help="thesis-valve: white noise on the force/torque sensor, standard deviation [N, N m] (default: 0)")
    sim.add_argument("--seed", type=int, default=None, help="thesis-valve: seed of the sensor noise (default: 0)")
    sim.add_argument("--backend", choices=["numpy", "compiled"], default="numpy", help="model evaluation: numpy, or generated C compiled on first use (default: %(default)s)")
    sim.add_argument("--quiet", action="store_true",
                     help="no progress bar (it shows only on a terminal, for runs longer than 2 s)")
    sim.add_argument("--save", type=Path, default=None, help="write the run to this .npz file")
    sim.add_argument("--plot", type=Path, default=None, metavar="DIR", help="write figures into DIR")
    sim.set_defaults(func=_cmd_simulate)

    rep = sub.add_parser(
        "report", help="run every controller of a scenario and compare",
        description="thesis-motion: run every controller (and both theta sets, both NRAC starts), write the runs, "
        "the figures of thesis 4.2-4.18 and the comparison table. thesis-valve: run AIDC alone, IC and FC, IC without "
        "the valve, and IC and FC with a stuck valve; write the runs, the figures of thesis 5.5-5.13, the stuck-valve "
        "figure and the summary table (markdown and CSV).",
    )
    rep.add_argument("scenario", choices=["thesis-motion", "thesis-valve"])
    rep.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    rep.add_argument("--t-final", type=float, default=100.0, help="duration [s] (default: %(default)g)")
    rep.add_argument("--jobs", type=int, default=1, help="thesis-valve: runs in parallel processes (default: %(default)s)")
    rep.add_argument("--controllers", default=None,
                     help="thesis-motion only: comma-separated subset of id,aidc,sta,nrac (default: all; aidc always runs)")
    rep.set_defaults(func=_cmd_report)

    sc = sub.add_parser("scenarios", help="list the scenarios and their controllers",
                        description="One line per scenario: name, robot variant, default duration, controllers "
                        "(* marks the default) and what it is.")
    sc.set_defaults(func=_cmd_scenarios)

    urdf = sub.add_parser("urdf", help="regenerate the URDF files", description="Write urdf/*.urdf from usm_params.toml.")
    urdf.add_argument("--out", type=Path, default=None, help="folder (default: the repository's urdf/)")
    urdf.add_argument("--check", action="store_true", help="only check that the files are up to date")
    urdf.set_defaults(func=_cmd_urdf)

    cg = sub.add_parser(
        "codegen", help="write the generated C sources of a variant",
        description="Write <prefix>model.c, <prefix>model.h and manifest.json (casadi version, URDF and parameter "
        "hashes, function signatures) for an embedded project; see codegen/README.md. The Python compiled "
        "backend generates the same sources into its cache by itself.",
    )
    cg.add_argument("--variant", default="thesis", help="robot variant (default: %(default)s)")
    cg.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    cg.set_defaults(func=_cmd_codegen)
    return parser


def _cmd_simulate(args) -> int:
    import usm_dyn
    from usm_dyn.scenarios import get_scenario

    scenario = get_scenario(args.scenario)
    t_final = scenario.t_final if args.t_final is None else args.t_final
    if scenario.controllers:
        return _simulate_closed_loop(args, scenario, t_final)
    if args.controller is not None or args.theta0 is not None or args.fixed_step is not None:
        raise UsmError(f"scenario {scenario.name!r} has no controller; --controller, --theta0 and --fixed-step do not apply")
    _valve_only(args, scenario)
    usm = usm_dyn.load(scenario.variant, theta=args.theta, current=args.current, backend=args.backend)
    result = usm_dyn.simulate(
        usm,
        scenario.initial_state(usm),
        t_final,
        method=args.method or "RK45",
        rtol=args.rtol or 1e-6,
        atol=args.atol or 1e-8,
        max_step=args.max_step,
        dt_out=args.dt_out or 0.01,
        progress=not args.quiet,
    )
    result = type(result)(result.t, result.x, result.layout, {**result.meta, "scenario": scenario.name}, result.signals)
    _report_run(scenario.name, t_final, result)
    if args.save is not None:
        print(f"saved {result.save(args.save)}")
    if args.plot is not None:
        from usm_dyn.plotting import plot_passive

        for path in plot_passive(usm, result, args.plot):
            print(f"saved {path}")
    return 0


def _report_run(name: str, t_final: float, result) -> None:
    print(f"simulated {name}: {t_final:g} s in {result.meta['wall_time_s']:.2f} s wall ({result.meta['solver']['nfev']} evaluations)")


def _valve_only(args, scenario) -> None:
    used = [flag for flag, value in (("--stuck", args.stuck), ("--sensor-noise", args.sensor_noise), ("--seed", args.seed))
            if value not in (None, False)]
    if used and scenario.name != "thesis-valve":
        raise UsmError(f"{', '.join(used)}: for thesis-valve only, not {scenario.name!r}")


def _simulate_closed_loop(args, scenario, t_final) -> int:
    controller = args.controller or scenario.default_controller
    if controller not in scenario.controllers:
        raise UsmError(f"unknown controller {controller!r} for {scenario.name}; expected one of {list(scenario.controllers)}")
    if args.current is not None:
        raise UsmError(f"{scenario.name} runs without current (spec 5-6); --current does not apply")
    _valve_only(args, scenario)
    solver = dict(method=args.method, rtol=args.rtol, atol=args.atol, dt_out=args.dt_out or 0.05, max_step=args.max_step,
                  backend=args.backend, progress=not args.quiet)
    if scenario.name == "thesis-valve":
        from controllers.valve import thesis_valve

        if args.theta0 is not None or args.fixed_step is not None:
            raise UsmError("--theta0 and --fixed-step do not apply to thesis-valve")
        result = thesis_valve(controller, stuck=args.stuck, sensor_noise=args.sensor_noise or 0.0, seed=args.seed or 0,
                              t_final=t_final, theta=args.theta, **solver)
    else:
        from controllers.scenario import thesis_motion

        result = thesis_motion(controller, theta=args.theta, theta0=args.theta0, t_final=t_final,
                               fixed_step=args.fixed_step, **solver)
    tag = controller + ("_stuck" if args.stuck else "")
    _report_run(f"{scenario.name} with {controller}" + (" (stuck valve)" if args.stuck else ""), t_final, result)
    if args.save is not None:
        print(f"saved {result.save(args.save)}")
    if args.plot is not None:
        for path in _plot_closed_loop(scenario.name, tag, result, args.plot):
            print(f"saved {path}")
    return 0


def _plot_closed_loop(scenario: str, tag: str, result, out_dir) -> list:
    """Figures and the one-row summary table of a closed-loop run; prints the table."""
    if scenario == "thesis-valve":
        from controllers.metrics import valve_markdown, valve_metrics, write_valve_tables
        from controllers.valve_figures import plot_valve_run

        rows = [valve_metrics(tag, result)]
        print(valve_markdown(rows))
        return plot_valve_run(result, out_dir, tag=tag) + write_valve_tables(rows, out_dir, stem=f"{tag}_summary")
    from controllers.figures import plot_run
    from controllers.metrics import markdown_table, run_metrics, write_tables

    rows = [run_metrics(tag, result)]
    print(markdown_table(rows))
    return plot_run(result, out_dir) + write_tables(rows, out_dir, stem=f"{tag}_summary")


def _cmd_report(args) -> int:
    log = lambda message: print(message, flush=True)  # noqa: E731  (progress must show when piped)
    if args.scenario == "thesis-valve":
        from controllers.report import thesis_valve_report

        if args.controllers is not None:
            raise UsmError("--controllers applies to thesis-motion only; the valve report runs every case of thesis 5.5")
        paths = thesis_valve_report(args.out, t_final=args.t_final, log=log, jobs=args.jobs)
    else:
        from controllers.report import thesis_motion_report

        if args.jobs != 1:
            raise UsmError("--jobs applies to thesis-valve only")
        chosen = tuple(c.strip() for c in (args.controllers or "id,aidc,sta,nrac").split(",") if c.strip())
        unknown = sorted(set(chosen) - {"id", "aidc", "sta", "nrac"})
        if unknown:
            raise UsmError(f"--controllers: unknown {unknown}; expected a subset of id,aidc,sta,nrac")
        paths = thesis_motion_report(args.out, t_final=args.t_final, controllers=chosen, log=log)
    for path in paths:
        print(f"saved {path}")
    return 0


def _cmd_scenarios(args) -> int:
    from usm_dyn.scenarios import SCENARIOS

    for sc in SCENARIOS.values():
        controllers = ", ".join(c + ("*" if c == sc.default_controller else "") for c in sc.controllers) or "none (passive)"
        print(f"{sc.name:<14} {sc.variant:<8} {sc.t_final:>5g} s  controllers: {controllers:<22}  {sc.summary}")
    return 0


def _cmd_urdf(args) -> int:
    from usm_dyn.parameters import data_dir
    from usm_dyn.storage import write_text_atomic
    from usm_dyn.urdf import variant_urdfs

    out = args.out or data_dir()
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
    from codegen.build import generate

    manifest = generate(usm_dyn.load(args.variant), args.out)
    for name in (manifest["source"], manifest["header"], "manifest.json"):
        print(f"wrote {args.out / name}")
    print("functions: " + ", ".join(f["name"] for f in manifest["functions"]))
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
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


if __name__ == "__main__":
    sys.exit(main())
