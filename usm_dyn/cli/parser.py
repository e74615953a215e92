"""The ``usm`` command line's parser: every command and option (the run options from their declarations).

The options of ``simulate`` and ``sweep`` are made from
:data:`usm_dyn.experiments.options.OPTIONS` (:func:`add_run_options`): their
flags, types, choices and the defaults in their help. The ``--vary`` names
of ``usm sweep --help`` are :data:`usm_dyn.experiments.sweep.vary.PARAMETERS`.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

from usm_dyn.cli import commands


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
def _number_lists() -> set[str]:
    """The flags that take comma-separated numbers (the vector options), which may start with a minus sign."""
    from usm_dyn.experiments.options import OPTIONS

    return {option.flag_of(name) for name, option in OPTIONS.items() if option.kind == "vector"}


def join_negative_numbers(argv: list[str]) -> list[str]:
    """``--theta -1,2`` as ``--theta=-1,2``: argparse would read ``-1,2`` as an option."""
    out, i, lists = [], 0, _number_lists()
    while i < len(argv):
        arg = argv[i]
        if arg in lists and i + 1 < len(argv) and re.match(r"-[0-9.]", argv[i + 1]):
            out.append(f"{arg}={argv[i + 1]}")
            i += 2
            continue
        out.append(arg)
        i += 1
    return out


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


def _option_help(name: str, option) -> str:
    """An option's help line: where it applies, what it does, its unit and its default (from its declaration)."""
    from usm_dyn.experiments.options import ALL, CLOSED_LOOP

    where = (
        ""
        if option.scenarios == ALL
        else "closed loop"
        if option.scenarios == CLOSED_LOOP
        else ", ".join(option.scenarios)
    )
    if option.controllers is not None and name != "controller":
        where += f" ({', '.join(option.controllers)})"
    unit = f" [{option.unit}]" if option.unit and option.unit != "-" else ""
    return f"{where + ': ' if where else ''}{option.help}{unit} (default: {option.default})"


def add_run_options(parser: argparse.ArgumentParser, seed_flag: str = "--seed") -> None:
    """The flags of :class:`~usm_dyn.experiments.options.RunOptions`, made from their declarations
    (:data:`~usm_dyn.experiments.options.OPTIONS`), shared by ``simulate`` and ``sweep``."""
    from usm_dyn.experiments.options import OPTIONS
    from usm_dyn.experiments.registry import SCENARIOS

    for name, option in OPTIONS.items():
        flag = seed_flag if name == "seed" else option.flag_of(name)
        help_text = _option_help(name, option)
        if option.kind == "mapping":  # the gains: one field of the controller's gains dataclass per flag
            parser.add_argument(
                "--gain",
                dest=name,
                action="append",
                type=_gain,
                default=None,
                metavar="FIELD=VALUE",
                help=f"{help_text}; repeatable; VALUE a number (times I for a matrix gain), a comma-separated "
                "diagonal or a word (a choice), e.g. --gain K_D=50 --gain Lambda=4 --gain mode=sqp",
            )
            continue
        if name == "controller":
            lists = "; ".join(
                f"{sc.name}: {', '.join(sc.controllers)} (default {sc.default_controller})"
                for sc in SCENARIOS.values()
                if sc.controllers
            )
            help_text = f"{option.help} ({lists}; aidc in thesis-valve is AIDC alone)"
        kwargs = {"dest": name, "help": help_text}
        if option.kind == "bool":
            kwargs.update(action="store_true")
        elif option.kind == "toggle":
            kwargs.update(action=argparse.BooleanOptionalAction, default=None)
        else:
            kwargs.update(default=None, metavar=option.metavar)
            kwargs["type"] = {"float": float, "int": int, "vector": _floats, "str": str}[option.kind]
            if option.choices is not None:
                kwargs.update(choices=list(option.choices), metavar=None)
        if name == "backend":
            kwargs["default"] = "numpy"
        parser.add_argument(flag, **kwargs)


def _gain(text: str) -> tuple[str, float | str | tuple[float, ...]]:
    """``FIELD=VALUE`` of ``--gain``: a field name and a number, a comma-separated vector, or a word
    (a choice, e.g. the NMPC's ``mode=sqp``, which the gains dataclass checks)."""
    field, sep, value = text.partition("=")
    if not sep or not field.strip().isidentifier():
        raise argparse.ArgumentTypeError(f"expected FIELD=VALUE (e.g. K_D=50), got {text!r}")
    if value.strip().isidentifier():
        return field.strip(), value.strip()
    values = _floats(value)
    return field.strip(), values[0] if len(values) == 1 else values


def _vary_help() -> str:
    """The ``--vary`` grammar of ``usm sweep --help``, with the names from the options' declarations."""
    import textwrap

    from usm_dyn.experiments.sweep.vary import PARAMETERS

    names = []
    for p in PARAMETERS.values():
        unit = p.unit if p.unit not in ("", "-") else ""
        detail = ", ".join(filter(None, (str(len(p.columns)) if p.kind == "vector" else "", unit)))
        names.append(f"{p.name} ({detail})" if detail else p.name)
    head = textwrap.fill(
        "--vary NAME=SPEC. NAME: " + ", ".join(names) + ", or gain.FIELD (thesis-motion: a field "
        "of the controller's gains, e.g. gain.K_D, gain.Lambda, gain.lambda_). SPEC:",
        width=92,
    )
    return head + "\n" + _VARY_GRAMMAR


_VARY_GRAMMAR = """  uniform:A:B        one draw from U[A, B]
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
    from usm_dyn.codegen.embedded import PRECISIONS
    from usm_dyn.codegen.generators.groups import LOOPS
    from usm_dyn.controllers.loop.allocation import ALLOCATION_METHODS
    from usm_dyn.controllers.registry import MOTION_CONTROLLERS, OUTER_NAMES
    from usm_dyn.experiments.registry import SCENARIOS, sweepable
    from usm_dyn.experiments.reports import REPORTS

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

    sim = sub.add_parser(
        "simulate",
        help="run a scenario",
        description="Run a named scenario (see `usm scenarios`); save, plot and view the run.",
    )
    sim.add_argument("scenario", help="scenario name: " + ", ".join(SCENARIOS))
    add_run_options(sim)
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
    sim.set_defaults(func=commands.simulate)

    sweep = sub.add_parser(
        "sweep",
        help="run a scenario many times over varied parameters (Dask)",
        description="Run a closed-loop scenario over drawn or gridded parameters: every option of `usm simulate` "
        "can be fixed, and --vary draws others per sample, all up front from --seed. The samples run on a Dask "
        "LocalCluster (--workers), an existing Dask cluster (--scheduler) or in this process (--serial); the "
        "rows stream into OUT/results.parquet, then OUT/summary.md and figures are written. An interrupted sweep "
        "keeps its rows; --resume runs only the missing samples (--retry-failed: the failed ones too). Exit status: 0 "
        "every sample ran and succeeded; 1 the sweep ran but some samples failed (their messages are in the table "
        "and in summary.md); 2 a bad option or folder, nothing ran; 3 the Dask scheduler went away (the finished "
        "rows are kept, --resume runs the rest); 130 interrupted (Ctrl-C, SIGTERM; the rows are kept).",
        epilog=_vary_help(),
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sweep.add_argument("scenario", choices=sweepable(), help="the scenario to sweep")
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
    sweep.add_argument("--retry-failed", action="store_true", help="with --resume: run the failed samples again too")
    sweep.add_argument("--keep-runs", action="store_true", help="also write every run as OUT/runs/*.npz")
    sweep.add_argument("--quiet", action="store_true", help="no progress bar (it shows only on a terminal)")
    add_run_options(sweep, seed_flag="--run-seed")
    sweep.set_defaults(func=commands.sweep)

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
    view.set_defaults(func=commands.view)

    rep = sub.add_parser(
        "report",
        help="run every case of a scenario and compare",
        description="Run every case of a scenario (as a batch of named runs, kept in OUT/batch, where an interrupted "
        "report resumes), then write the figures and tables into OUT. "
        + " ".join(f"{name}: {r.summary}." for name, r in REPORTS.items()),
    )
    rep.add_argument("scenario", choices=sorted(REPORTS), help="the scenario whose cases to run")
    rep.add_argument("--out", type=_path, required=True, metavar="DIR", help="output folder")
    rep.add_argument(
        "--t-final", type=float, default=100.0, metavar="SECONDS", help="duration [s] (default: %(default)g)"
    )
    rep.add_argument(
        "--jobs",
        type=int,
        default=1,
        metavar="N",
        help="runs at once, on a local Dask cluster of that many workers (default: %(default)s, in this process)",
    )
    rep.add_argument(
        "--controllers",
        default=None,
        metavar="LIST",
        help="thesis-motion: a comma-separated subset of its report's controllers (default: all; aidc always runs)",
    )
    rep.add_argument(
        "--backend",
        choices=["numpy", "compiled"],
        default="numpy",
        help="model evaluation: numpy, or generated C (the motion loops then run compiled) (default: %(default)s)",
    )
    rep.set_defaults(func=commands.report)

    sc = sub.add_parser(
        "scenarios",
        help="list the scenarios and their controllers",
        description="One line per scenario: name, robot variant, default duration, controllers "
        "(* marks the default) and what it is.",
    )
    sc.set_defaults(func=commands.scenarios)

    urdf = sub.add_parser(
        "urdf", help="regenerate the URDF files", description="Write urdf/*.urdf from usm_params.toml."
    )
    urdf.add_argument("--out", type=_path, default=None, metavar="DIR", help="folder (default: the repository's urdf/)")
    urdf.add_argument("--check", action="store_true", help="only check that the files are up to date")
    urdf.set_defaults(func=commands.urdf)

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
        default=None,
        metavar="NAME",
        help="function group: model (the equations of motion and AIDC), derivatives (exact Jacobians), "
        "regressor (every dynamic parameter), steps (RK4 and semi-implicit Euler), a closed loop "
        f"({', '.join(LOOPS)}, or one inside an outer loop, e.g. aidc_ic_valve_wall_loop, or with lagged actuators, "
        "e.g. aidc_actuated_loop, aidc_qp_actuated_loop), its exact Jacobian "
        "(<loop>_jacobian), or all (default: model)",
    )
    step = cg.add_argument_group(
        "embedded controller step",
        "With --controller, write instead one sample of that discrete-time controller (reference filter, IK, law, "
        "allocation, the update of its states) as a self-contained C folder for a microcontroller: "
        "<step>.h says how to call it (codegen/README.md).",
    )
    step.add_argument(
        "--controller", choices=tuple(MOTION_CONTROLLERS), default=None, help="the motion controller of the step"
    )
    step.add_argument(
        "--outer",
        choices=OUTER_NAMES,
        default=None,
        help="an outer loop around it, as thesis-valve's (fc: the rate form, spec §6's default; default none)",
    )
    step.add_argument("--rate", type=float, default=None, metavar="HZ", help="sample rate [Hz] (required)")
    step.add_argument("--allocation", choices=ALLOCATION_METHODS, default=None, help="default: pinv")
    step.add_argument(
        "--actuators", default=None, metavar="NAME", help="actuator set whose limits the QP reads (default t200)"
    )
    step.add_argument("--precision", choices=PRECISIONS, default=None, help="default: double")
    step.add_argument(
        "--sil",
        action="store_true",
        default=None,
        help="software in the loop: add the simulated robot (spec §9 actuators), the sampled loop's driver and "
        "the SIL program, and build them (DIR/sil INPUT.bin OUT.csv; thesis-motion's controllers, double)",
    )
    cg.add_argument("--out", type=_path, required=True, metavar="DIR", help="output folder")
    cg.set_defaults(func=commands.codegen)

    cache = sub.add_parser(
        "cache",
        help="show or empty the compiled backend's cache",
        description="The compiled libraries of the compiled backend (codegen/README.md): in $USM_DYN_CACHE, "
        "else $XDG_CACHE_HOME/usm-dyn, else ~/.cache/usm-dyn. After each build the least recently used "
        "entries are removed beyond $USM_DYN_CACHE_SIZE (e.g. 500M, 4G; default 1G). list: one line per "
        "entry (key, group, variant, size, last use), least recently used first; size: the total and the "
        "bound; clear: remove every entry (a running process keeps what it has loaded).",
    )
    cache.add_argument("action", choices=("list", "size", "clear"), help="what to do")
    cache.set_defaults(func=commands.cache)
    return parser
