"""The ``usm`` command line.

``usm simulate passive --t-final 10 --save run.npz --plot out``
``usm simulate thesis-motion --controller aidc --save run.npz --plot out``
``usm report thesis-motion --out docs/thesis-motion``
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
    sim.add_argument("scenario", help="scenario name (passive, thesis-motion)")
    sim.add_argument("--controller", default=None, help="motion controller of a closed-loop scenario: id, aidc, sta, nrac (default: aidc)")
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
    sim.add_argument("--backend", choices=["numpy", "compiled"], default="numpy", help="model evaluation: numpy, or generated C compiled on first use (default: %(default)s)")
    sim.add_argument("--save", type=Path, default=None, help="write the run to this .npz file")
    sim.add_argument("--plot", type=Path, default=None, metavar="DIR", help="write figures into DIR")
    sim.set_defaults(func=_cmd_simulate)

    rep = sub.add_parser(
        "report", help="run every controller of a scenario and compare",
        description="Run thesis-motion with every controller (and both theta sets, both NRAC starts), "
        "write the runs, the figures of thesis 4.2-4.18 and the comparison table (markdown and CSV).",
    )
    rep.add_argument("scenario", choices=["thesis-motion"])
    rep.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    rep.add_argument("--t-final", type=float, default=100.0, help="duration [s] (default: %(default)g)")
    rep.add_argument("--controllers", default="id,aidc,sta,nrac", help="comma-separated subset (default: %(default)s; aidc always runs)")
    rep.set_defaults(func=_cmd_report)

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


def _simulate_closed_loop(args, scenario, t_final) -> int:
    from controllers.scenario import thesis_motion

    controller = args.controller or "aidc"
    if controller not in scenario.controllers:
        raise UsmError(f"unknown controller {controller!r} for {scenario.name}; expected one of {list(scenario.controllers)}")
    if args.current is not None:
        raise UsmError("thesis-motion runs without current (spec 5); --current does not apply")
    result = thesis_motion(
        controller, theta=args.theta, theta0=args.theta0, t_final=t_final,
        method=args.method, rtol=args.rtol, atol=args.atol, dt_out=args.dt_out or 0.05, fixed_step=args.fixed_step,
        max_step=args.max_step, backend=args.backend,
    )
    _report_run(f"{scenario.name} with {controller}", t_final, result)
    if args.save is not None:
        print(f"saved {result.save(args.save)}")
    if args.plot is not None:
        from controllers.figures import plot_run
        from controllers.metrics import markdown_table, run_metrics, write_tables

        rows = [run_metrics(controller, result)]
        print(markdown_table(rows))
        for path in plot_run(result, args.plot) + write_tables(rows, args.plot, stem=f"{controller}_summary"):
            print(f"saved {path}")
    return 0


def _cmd_report(args) -> int:
    from controllers.report import thesis_motion_report

    chosen = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    unknown = sorted(set(chosen) - {"id", "aidc", "sta", "nrac"})
    if unknown:
        raise UsmError(f"--controllers: unknown {unknown}; expected a subset of id,aidc,sta,nrac")
    log = lambda message: print(message, flush=True)  # noqa: E731  (progress must show when piped)
    for path in thesis_motion_report(args.out, t_final=args.t_final, controllers=chosen, log=log):
        print(f"saved {path}")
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
