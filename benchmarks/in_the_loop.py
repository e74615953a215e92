"""``python -m benchmarks.in_the_loop [--out benchmarks/in_the_loop.md]``: the realistic loop at the speed of C.

Measured in one run, on thesis-motion with AIDC and its ``realistic`` gains
(spec §11, :mod:`usm_dyn.controllers.gain_sets`), the ``t200`` actuators of
spec §9, the QP and sampled control at 100 Hz with one sample of delay (the
plant at RK23's fixed 1 ms step,
:attr:`~usm_dyn.controllers.loop.closed_loop.ClosedLoop.sampled_fixed_step`):

- the Python sampled loop (numpy backend) against the compiled sampled loop
  (``--backend compiled``: the whole run in C, :mod:`usm_dyn.codegen.sil`) on
  the same :data:`T_RATIO` s, their largest difference, and the ratio per
  simulated second (a fixed step and a fixed rate cost the same in every
  second: the 100 s Python run, about 50 min, is not made);
- the compiled sampled loop over 100 s, in C (the run's own wall time) and
  from Python (the whole call, recording included): the floor and what a user
  waits for;
- the SIL program (a C program of its own, file in, CSV out) over 100 s, and
  processor in the loop (QEMU's Cortex-M7) over 15 s, per simulated second,
  against the SIL run;
- interaction: thesis-valve's FC (AIDC inside it, the realistic sets, the valve and the wall) on the
  same actuators, rate and delay: the Python sampled loop against the compiled one on
  :data:`T_VALVE_RATIO` s, and the compiled one over 100 s;
- continuous control on ``t200`` with the ``qp`` allocation (ID over :data:`T_CONTINUOUS`
  s, the step included): the Python loop (numpy, scipy's BDF) against the generated
  actuated loop (``--backend compiled``: CVODES in C, the default, and scipy's BDF over the
  generated right-hand side), each at the controller's own tolerances, and their largest
  difference (different integrators, so to those tolerances).
"""

from __future__ import annotations

import argparse
import datetime
import platform
import shutil
import sys
import time
from pathlib import Path

import numpy as np

from usm_dyn.storage import write_text_atomic

OUT = Path(__file__).resolve().parent / "in_the_loop.md"
#: The Python loop's horizon for the ratio [s]: past the step at 10 s, so that the runs compared move.
T_RATIO = 12.0
#: The long runs [s], and processor in the loop's [s] (past the step too).
T_LONG, T_PIL = 100.0, 15.0
CONTROLLER = "aidc"
#: The Python interaction loop's horizon for the ratio [s]: past the desired moment's rise at 10 s.
T_VALVE_RATIO = 12.0
#: Continuous control's horizon [s], and its controller (the issue's measure: ID on t200, the step included).
T_CONTINUOUS, CONTINUOUS_CONTROLLER = 20.0, "id"


def _run(backend: str, t_final: float, controller_on: str = "host"):
    from usm_dyn.controllers.loop.actuation import Actuation
    from usm_dyn.experiments.thesis_motion import thesis_motion

    start = time.perf_counter()
    result = thesis_motion(
        CONTROLLER,
        t_final=t_final,
        backend=backend,
        actuation=Actuation("t200", "qp", 100.0, 1),
        fixed_step=1e-3,
        method="RK23",
        dt_out=0.05,
        controller_on=controller_on,
    )
    return result, time.perf_counter() - start


def _run_valve(backend: str, t_final: float):
    from usm_dyn.controllers.loop.actuation import Actuation
    from usm_dyn.experiments.thesis_valve import valve_loop

    loop, x0 = valve_loop("fc", backend=backend, actuation=Actuation("t200", "qp", 100.0, 1))
    start = time.perf_counter()
    result = loop.run(x0, t_final, method="RK23", fixed_step=1e-3, dt_out=0.05)
    return result, time.perf_counter() - start


def _run_continuous(backend: str, t_final: float, method: str | None = None):
    from usm_dyn.controllers.loop.actuation import Actuation
    from usm_dyn.experiments.thesis_motion import thesis_motion

    start = time.perf_counter()
    result = thesis_motion(
        CONTINUOUS_CONTROLLER,
        t_final=t_final,
        backend=backend,
        actuation=Actuation("t200", "qp"),
        dt_out=0.05,
        method=method,
    )
    return result, time.perf_counter() - start


def _difference(a, b) -> float:
    n = min(len(a.x), len(b.x))
    return float(np.abs(a.x[:n] - b.x[:n]).max())


def measure() -> dict:
    embedded = bool(shutil.which("qemu-system-arm") and shutil.which("arm-none-eabi-gcc"))
    for where in ("host", "sil") + (("qemu",) if embedded else ()):  # the builds, outside the timings
        _run("compiled", 0.1, where)
    python, python_wall = _run("numpy", T_RATIO)
    compiled, compiled_wall = _run("compiled", T_RATIO)
    long, long_wall = _run("compiled", T_LONG)
    out = {
        "gain_set": long.meta["gain_set"],
        "ratio": {
            "python_wall_s": python_wall,
            "compiled_wall_s": compiled_wall,
            "compiled_in_c_s": compiled.meta["wall_time_s"],
            "max_state_difference": _difference(python, compiled),
        },
        "long": {"wall_s": long_wall, "in_c_s": long.meta["wall_time_s"]},
    }
    sil, sil_wall = _run("compiled", T_LONG, "sil")
    out["sil"] = {"wall_s": sil_wall, "max_state_difference_to_compiled": _difference(sil, long)}
    if embedded:
        pil, pil_wall = _run("compiled", T_PIL, "qemu")
        out["pil"] = {"wall_per_simulated_s": pil_wall / T_PIL, "max_state_difference_to_sil": _difference(pil, sil)}
    _run_valve("compiled", 0.1)  # the interaction step's build, outside the timing
    v_python, v_python_wall = _run_valve("numpy", T_VALVE_RATIO)
    v_compiled, v_compiled_wall = _run_valve("compiled", T_VALVE_RATIO)
    v_long, v_long_wall = _run_valve("compiled", T_LONG)
    out["valve"] = {
        "gain_set": "realistic",  # valve_loop's default on t200 at a rate (valve_gain_set)
        "python_wall_s": v_python_wall,
        "compiled_wall_s": v_compiled_wall,
        "compiled_in_c_s": v_compiled.meta["wall_time_s"],
        "max_state_difference": _difference(v_python, v_compiled),
        "long": {"wall_s": v_long_wall, "in_c_s": v_long.meta["wall_time_s"]},
    }
    _run_continuous("compiled", 0.1)  # the actuated loop's build, outside the timing
    c_python, c_python_wall = _run_continuous("numpy", T_CONTINUOUS)
    runs = {
        "CVODES": _run_continuous("compiled", T_CONTINUOUS),
        "BDF": _run_continuous("compiled", T_CONTINUOUS, "BDF"),
    }
    n = len(c_python.x)
    out["continuous"] = {
        "gain_set": c_python.meta["gain_set"],
        "rtol": c_python.meta["solver"]["rtol"],
        "python": {
            "method": c_python.meta["solver"]["method"],
            "wall_s": c_python_wall,
            "nfev": c_python.meta["solver"]["nfev"],
        },
        "compiled": {
            method: {
                "wall_s": wall,
                "integration_s": r.meta["wall_time_s"],
                "nfev": r.meta["solver"]["nfev"],
                "max_position_difference": float(np.abs(c_python.x[:, :3] - r.x[:n, :3]).max()),
            }
            for method, (r, wall) in runs.items()
        },
    }
    return out


def report(m: dict) -> str:
    r, long = m["ratio"], m["long"]
    per_s_python = r["python_wall_s"] / T_RATIO
    lines = [
        "# The realistic loop at the speed of C",
        "",
        f"Measured {datetime.date.today().isoformat()} on {platform.processor() or platform.machine()}, "
        f"Python {sys.version.split()[0]}, by `python -m benchmarks.in_the_loop` (all in one run).",
        f"thesis-motion with {CONTROLLER} and its `{m['gain_set']}` gains, `t200` actuators, `qp`, 100 Hz with one "
        "sample of delay, the plant at RK23's fixed 1 ms step.",
        "",
        "| run | wall [s] | in C [s] | wall per simulated s [s] |",
        "|---|---:|---:|---:|",
        f"| {T_RATIO:g} s, Python sampled loop (numpy) | {r['python_wall_s']:.1f} | | {per_s_python:.2f} |",
        f"| {T_RATIO:g} s, compiled sampled loop | {r['compiled_wall_s']:.3f} | {r['compiled_in_c_s']:.3f} | "
        f"{r['compiled_wall_s'] / T_RATIO:.4f} |",
        f"| {T_LONG:g} s, compiled sampled loop | {long['wall_s']:.2f} | {long['in_c_s']:.2f} | "
        f"{long['wall_s'] / T_LONG:.4f} |",
        f"| {T_LONG:g} s, SIL program (C, file in, CSV out) | {m['sil']['wall_s']:.2f} | | "
        f"{m['sil']['wall_s'] / T_LONG:.4f} |",
    ]
    if "pil" in m:
        p = m["pil"]
        lines.append(
            f"| {T_PIL:g} s, processor in the loop (QEMU's Cortex-M7, the serial port) | "
            f"{p['wall_per_simulated_s'] * T_PIL:.1f} | | {p['wall_per_simulated_s']:.2f} |"
        )
    lines += [
        "",
        f"- Compiled against Python on the same {T_RATIO:g} s: **{r['python_wall_s'] / r['compiled_wall_s']:.0f}x** "
        f"faster from Python, {r['python_wall_s'] / r['compiled_in_c_s']:.0f}x in C; largest state difference "
        f"{r['max_state_difference']:.1e}.",
        f"- The {T_LONG:g} s run against the Python loop per simulated second: "
        f"**{per_s_python / (long['wall_s'] / T_LONG):.0f}x** from Python "
        f"({long['wall_s']:.2f} s of wall), {per_s_python / (long['in_c_s'] / T_LONG):.0f}x in C.",
        f"- The SIL program's {T_LONG:g} s against the compiled loop's: largest state difference "
        f"{m['sil']['max_state_difference_to_compiled']:.1e} (the same C).",
    ]
    if "pil" in m:
        lines.append(
            f"- Processor in the loop against the SIL run over its {T_PIL:g} s: largest state difference "
            f"{m['pil']['max_state_difference_to_sil']:.1e}."
        )
    v = m.get("valve")
    if v is not None:
        per_s = v["python_wall_s"] / T_VALVE_RATIO
        lines += [
            "",
            f"Interaction: thesis-valve with FC and AIDC inside it, their `{v['gain_set']}` gains, on the same "
            "actuators, rate and delay (the valve, the wall and the sensor's filter the robot's, in C).",
            "",
            "| run | wall [s] | in C [s] | wall per simulated s [s] |",
            "|---|---:|---:|---:|",
            f"| {T_VALVE_RATIO:g} s, Python sampled loop (numpy) | {v['python_wall_s']:.1f} | | {per_s:.2f} |",
            f"| {T_VALVE_RATIO:g} s, compiled sampled loop | {v['compiled_wall_s']:.3f} | {v['compiled_in_c_s']:.3f} | "
            f"{v['compiled_wall_s'] / T_VALVE_RATIO:.4f} |",
            f"| {T_LONG:g} s, compiled sampled loop | {v['long']['wall_s']:.2f} | {v['long']['in_c_s']:.2f} | "
            f"{v['long']['wall_s'] / T_LONG:.4f} |",
            "",
            f"- Compiled against Python on the same {T_VALVE_RATIO:g} s: "
            f"**{v['python_wall_s'] / v['compiled_wall_s']:.0f}x** faster from Python, "
            f"{v['python_wall_s'] / v['compiled_in_c_s']:.0f}x in C; largest state difference "
            f"{v['max_state_difference']:.1e}; the {T_LONG:g} s run per simulated second "
            f"**{per_s / (v['long']['wall_s'] / T_LONG):.0f}x** from Python.",
        ]
    c = m.get("continuous")
    if c is not None:
        py = c["python"]
        lines += [
            "",
            f"Continuous control: thesis-motion with {CONTINUOUS_CONTROLLER} and its `{c['gain_set']}` gains, `t200`, "
            f"`qp`, {T_CONTINUOUS:g} s (the step at 10 s included), each loop at the controller's tolerances "
            f"(rtol {c['rtol']:g}).",
            "",
            "| run | wall [s] | integration [s] | evaluations | largest base position difference [m] |",
            "|---|---:|---:|---:|---:|",
            f"| Python loop (numpy, scipy's {py['method']}) | {py['wall_s']:.2f} | | {py['nfev']} | |",
        ]
        for method, r in c["compiled"].items():
            where = "in C" if method == "CVODES" else "scipy's, over the generated right-hand side"
            lines.append(
                f"| generated actuated loop ({method}, {where}) | {r['wall_s']:.2f} | {r['integration_s']:.2f} | "
                f"{r['nfev']} | {r['max_position_difference']:.1e} |"
            )
        lines.append("")
        for method, r in c["compiled"].items():
            lines.append(
                f"- Compiled ({method}) against Python: **{py['wall_s'] / r['wall_s']:.0f}x** from Python, "
                f"{py['wall_s'] / r['integration_s']:.0f}x on the integration alone."
            )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.in_the_loop", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    text = report(measure())
    write_text_atomic(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
