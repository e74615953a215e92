"""The ``usm`` command line.

``usm simulate passive --t-final 10 --save run.npz --plot out``
``usm urdf [--check] [--out DIR]``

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
    sim.add_argument("scenario", help="scenario name (passive)")
    sim.add_argument("--t-final", type=float, default=None, help="duration [s] (default: the scenario's)")
    sim.add_argument("--theta", type=_floats, default=None, help="true drag coefficients C_d1,C_d4,C_dC,C_dL")
    sim.add_argument("--current", type=_floats, default=None, help="water velocity vx,vy,vz in the inertial frame [m/s]")
    sim.add_argument("--method", default="RK45", choices=_METHODS, help="solve_ivp method (default: %(default)s)")
    sim.add_argument("--rtol", type=float, default=1e-6, help="relative tolerance (default: %(default)g)")
    sim.add_argument("--atol", type=float, default=1e-8, help="absolute tolerance (default: %(default)g)")
    sim.add_argument("--max-step", type=float, default=float("inf"), help="largest step [s] (default: none)")
    sim.add_argument("--dt-out", type=float, default=0.01, help="output sample spacing [s] (default: %(default)g)")
    sim.add_argument("--save", type=Path, default=None, help="write the run to this .npz file")
    sim.add_argument("--plot", type=Path, default=None, metavar="DIR", help="write figures into DIR")
    sim.set_defaults(func=_cmd_simulate)

    urdf = sub.add_parser("urdf", help="regenerate the URDF files", description="Write urdf/*.urdf from usm_params.toml.")
    urdf.add_argument("--out", type=Path, default=None, help="folder (default: the repository's urdf/)")
    urdf.add_argument("--check", action="store_true", help="only check that the files are up to date")
    urdf.set_defaults(func=_cmd_urdf)
    return parser


def _cmd_simulate(args) -> int:
    import usm_dyn
    from usm_dyn.scenarios import get_scenario

    scenario = get_scenario(args.scenario)
    usm = usm_dyn.load(scenario.variant, theta=args.theta, current=args.current)
    t_final = scenario.t_final if args.t_final is None else args.t_final
    result = usm_dyn.simulate(
        usm,
        scenario.initial_state(usm),
        t_final,
        method=args.method,
        rtol=args.rtol,
        atol=args.atol,
        max_step=args.max_step,
        dt_out=args.dt_out,
    )
    result = type(result)(result.t, result.x, result.layout, {**result.meta, "scenario": scenario.name}, result.signals)
    print(f"simulated {scenario.name}: {t_final:g} s in {result.meta['wall_time_s']:.2f} s wall ({result.meta['solver']['nfev']} evaluations)")
    if args.save is not None:
        print(f"saved {result.save(args.save)}")
    if args.plot is not None:
        from usm_dyn.plotting import plot_passive

        for path in plot_passive(usm, result, args.plot):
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
