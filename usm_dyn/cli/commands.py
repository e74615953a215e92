"""The commands of ``usm``: each takes the parsed arguments and returns the exit status.

Errors are :class:`~usm_dyn.errors.UsmError`: :func:`usm_dyn.cli.main` prints
them as one line. No command branches on a scenario's name: what differs
between scenarios is a method of the scenario (:mod:`usm_dyn.experiments.scenario`).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from usm_dyn.errors import UsmError


def run_options(args):
    """The :class:`~usm_dyn.experiments.options.RunOptions` of parsed arguments."""
    from usm_dyn.experiments.options import OPTIONS, RunOptions

    values = {name: getattr(args, name, None) for name in OPTIONS}
    for name, option in OPTIONS.items():
        if option.kind == "mapping" and values[name] is not None:  # --gain FIELD=VALUE, repeated: the last wins
            values[name] = dict(values[name])
    return RunOptions(**values)


def _check_outputs(args, files=(), folders=()) -> None:
    """Refuse bad output targets before the run, not after it."""
    from usm_dyn.storage import check_output_dir, check_output_path

    for flag in files:
        if getattr(args, flag.lstrip("-").replace("-", "_"), None) is not None:
            check_output_path(getattr(args, flag.lstrip("-").replace("-", "_")), flag)
    for flag in folders:
        if getattr(args, flag.lstrip("-").replace("-", "_"), None) is not None:
            check_output_dir(getattr(args, flag.lstrip("-").replace("-", "_")), flag, keep=False)


def simulate(args) -> int:
    from usm_dyn.experiments.runs import check_run

    options = run_options(args)
    scenario, _ = check_run(args.scenario, options)
    _check_outputs(args, files=("--save", "--html"), folders=("--plot",))
    live = _live_view(args, scenario)
    result = scenario.run(options, progress=not args.quiet, observers=() if live is None else (live,))
    _report_run(scenario.title(options), scenario.duration(options), result)
    if args.save is not None:
        print(f"saved {result.save(args.save)}")
    if args.plot is not None:
        paths, summary = scenario.plot(options, result, args.plot)
        if summary:
            print(summary)
        for path in paths:
            print(f"saved {path}")
    _after_run(args, result, live)
    return 0


#: Exit status of ``usm sweep`` (documented in its --help).
SWEEP_OK, SWEEP_SOME_FAILED, SWEEP_ENGINE_LOST = 0, 1, 3


def sweep(args) -> int:
    from usm_dyn.errors import EngineInterrupted
    from usm_dyn.experiments.sweep import LocalEngine, SchedulerEngine, SerialEngine, SweepDefinition, run_sweep

    definition = SweepDefinition(args.scenario, run_options(args), tuple(args.vary), args.samples, args.sweep_seed)
    n = len(definition.draw())  # every sample checked before anything is printed or written
    if args.serial:
        engine = SerialEngine()
    elif args.scheduler is not None:
        engine = SchedulerEngine(args.scheduler)
    else:
        engine = LocalEngine(args.workers)
    print(f"sweep of {args.scenario}: {n} samples into {args.out} ({engine.label})", flush=True)
    try:
        result = run_sweep(
            definition,
            args.out,
            engine=engine,
            resume=args.resume,
            retry_failed=args.retry_failed,
            keep_runs=args.keep_runs,
            progress=not args.quiet,
        )
    except EngineInterrupted as exc:
        print(f"error: {exc}", file=sys.stderr)
        return SWEEP_ENGINE_LOST
    print(
        f"ran {result.n_ran} samples in {result.wall_time_s:.1f} s on {result.engine}: {result.n_ok} ok, "
        f"{result.n_failed} failed of {result.n_samples}"
    )
    for path in (result.table, *result.files):
        print(f"saved {path}")
    return SWEEP_OK if result.n_failed == 0 else SWEEP_SOME_FAILED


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
    valve, wall = surroundings(scenario.surroundings(), usm.ee_placement(x0).translation)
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
    gains, replaced = result.meta.get("gain_set"), result.meta.get("gain_overrides") or []
    said = "" if gains is None else f" ({gains} gains" + (f", {', '.join(replaced)} replaced)" if replaced else ")")
    print(
        f"simulated {name}{said}: {t_final:g} s in "
        f"{result.meta['wall_time_s']:.2f} s wall ({result.meta['solver']['nfev']} evaluations)"
    )


def report(args) -> int:
    from usm_dyn.experiments.reports import REPORTS

    _check_outputs(args, folders=("--out",))
    controllers = (
        None if args.controllers is None else tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    )
    paths = REPORTS[args.scenario].make(
        args.out,
        t_final=args.t_final,
        backend=args.backend,
        jobs=args.jobs,
        controllers=controllers,
        log=lambda message: print(message, flush=True),
    )
    for path in paths:
        print(f"saved {path}")
    return 0


def view(args) -> int:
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


def scenarios(args) -> int:
    from usm_dyn.experiments.registry import SCENARIOS

    for sc in SCENARIOS.values():
        controllers = (
            ", ".join(c + ("*" if c == sc.default_controller else "") for c in sc.controllers) or "none (passive)"
        )
        print(f"{sc.name:<14} {sc.variant:<8} {sc.t_final:>5g} s  controllers: {controllers:<22}  {sc.summary}")
    return 0


def urdf(args) -> int:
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


def codegen(args) -> int:
    import usm_dyn
    from usm_dyn.codegen.build import generate
    from usm_dyn.codegen.generators.groups import GROUPS

    _check_outputs(args, folders=("--out",))
    if args.controller is not None:
        return _codegen_step(args)
    group = args.group or "model"
    for flag in ("outer", "rate", "allocation", "actuators", "precision", "sil"):
        if getattr(args, flag) is not None:
            raise UsmError(f"--{flag} belongs to an embedded controller step: give --controller too")
    if group != "all" and group not in GROUPS:
        raise UsmError(f"--group: expected one of {list(GROUPS) + ['all']}, got {group!r}")
    usm = usm_dyn.load(args.variant)
    for each in GROUPS if group == "all" else (group,):
        out = args.out if group != "all" else args.out / each
        manifest = generate(usm, out, each)
        for name in (manifest["source"], manifest["header"], "manifest.json"):
            print(f"wrote {out / name}")
        print("functions: " + ", ".join(f["name"] for f in manifest["functions"]))
    return 0


def _codegen_step(args) -> int:
    from usm_dyn.codegen.embedded import write_controller
    from usm_dyn.experiments.embedded import controller_step

    if args.group is not None:
        raise UsmError("--group and --controller exclude each other: a controller step is a folder of its own")
    if args.rate is None:
        raise UsmError("--rate: an embedded controller step needs its sample rate [Hz], e.g. --rate 100")
    if args.sil and (args.outer is not None or (args.precision or "double") != "double"):
        raise UsmError("--sil: software in the loop simulates thesis-motion in double: no --outer, no --precision")
    allocation = args.allocation or "pinv"
    step, _ = controller_step(
        args.controller, args.outer, rate=args.rate, allocation=allocation, actuators=args.actuators
    )
    if args.sil:
        from usm_dyn.codegen.sil import build, write_sil

        manifest = write_sil(step, args.out, measure=True)
        library, program = build(args.out)
        manifest["files"].update({library.name: None, program.name: None})
    else:
        manifest = write_controller(step, args.out, args.precision or "double")
    for rel in sorted(manifest["files"]):
        print(f"wrote {args.out / rel}")
    sizes, stack = manifest["sizes"], ", ".join(f"{b} B on {t}" for t, b in manifest["stack_bytes"].items())
    print(
        f"{manifest['step']}: {manifest['precision']}, {manifest['rate_hz']:g} Hz, "
        f"allocation {manifest['allocation']}; work {sizes['work']} reals, stack {stack or 'not measured'}; "
        f"call it as {manifest['header']} says"
    )
    return 0


def _bytes(n: float) -> str:
    """``n`` bytes in binary units, for a reader."""
    for unit in ("B", "KiB", "MiB"):
        if n < 1024:
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} GiB"


def cache(args) -> int:
    import datetime

    from usm_dyn.codegen.compiler.cache import entries, max_cache_bytes, remove_entry
    from usm_dyn.codegen.compiler.toolchain import cache_root

    root = cache_root()
    found = entries(root)
    if args.action == "list":
        for e in found:
            used = datetime.datetime.fromtimestamp(e.last_used).strftime("%Y-%m-%d %H:%M")
            print(f"{e.key}  {e.group:<32} {e.variant:<10} {_bytes(e.size_bytes):>10}  used {used}")
        print(f"{len(found)} entries, {_bytes(sum(e.size_bytes for e in found))} in {root}")
    elif args.action == "size":
        total = sum(e.size_bytes for e in found)
        bound = _bytes(max_cache_bytes())
        print(f"{_bytes(total)} in {len(found)} entries in {root}; bound {bound} ($USM_DYN_CACHE_SIZE)")
    else:
        for e in found:
            remove_entry(root, e)
        print(f"removed {len(found)} entries ({_bytes(sum(e.size_bytes for e in found))}) from {root}")
    return 0
