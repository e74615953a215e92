"""``python -m benchmarks.in_the_loop [--out benchmarks/in_the_loop.md]``: the realistic loop at the speed of C.

Measured in one run, on thesis-motion with the ``t200`` actuators of spec §9, the QP
and sampled control at 100 Hz with one sample of delay (the plant at RK23's fixed
1 ms step, :attr:`~usm_dyn.controllers.loop.closed_loop.ClosedLoop.sampled_fixed_step`):

- the Python sampled loop (numpy backend) against the compiled sampled loop
  (``--backend compiled``: the whole run in C, :mod:`usm_dyn.codegen.sil`) on the
  same run, ID for :data:`T_RATIO` s (the thesis's gains, which ID's hold and
  AIDC's do not at this rate: spec §11), and their largest difference;
- the compiled sampled loop over 100 s with ID, in C (the run's own wall time)
  and from Python (the whole call, recording included), the floor and what a
  user waits for;
- AIDC's 100 s run: how far it gets (it diverges with the thesis's gains, spec
  §11) and how long that takes;
- the SIL program (a C program of its own, file in, CSV out) over 100 s, and
  processor in the loop (QEMU's Cortex-M7) per simulated second.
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

from usm_dyn.errors import DivergedError
from usm_dyn.storage import write_text_atomic

OUT = Path(__file__).resolve().parent / "in_the_loop.md"
#: The Python loop's horizon for the ratio [s] (it takes about 30 s of wall per simulated second).
T_RATIO = 5.0


def _run(controller: str, backend: str, t_final: float, controller_on: str = "host"):
    from usm_dyn.controllers.loop.actuation import Actuation
    from usm_dyn.experiments.thesis_motion import thesis_motion

    start = time.perf_counter()
    result = thesis_motion(
        controller,
        t_final=t_final,
        backend=backend,
        actuation=Actuation("t200", "qp", 100.0, 1),
        fixed_step=1e-3,
        method="RK23",
        dt_out=0.05,
        controller_on=controller_on,
    )
    return result, time.perf_counter() - start


def measure() -> dict:
    out = {}
    for controller in ("id", "aidc"):  # the builds, outside the timings
        _run(controller, "compiled", 0.1)
    python, python_wall = _run("id", "numpy", T_RATIO)
    compiled, compiled_wall = _run("id", "compiled", T_RATIO)
    out["ratio"] = {
        "python_wall_s": python_wall,
        "compiled_wall_s": compiled_wall,
        "compiled_in_c_s": compiled.meta["wall_time_s"],
        "max_state_difference": float(np.abs(python.x - compiled.x).max()),
    }
    long, long_wall = _run("id", "compiled", 100.0)
    out["id_100s"] = {"wall_s": long_wall, "in_c_s": long.meta["wall_time_s"]}
    start = time.perf_counter()
    try:
        _run("aidc", "compiled", 100.0)
        out["aidc_100s"] = {"diverged_at_s": None, "wall_s": time.perf_counter() - start}
    except DivergedError as exc:
        out["aidc_100s"] = {"diverged_at_s": exc.t, "wall_s": time.perf_counter() - start}
    _run("id", "compiled", 0.1, "sil")
    sil, sil_wall = _run("id", "compiled", 100.0, "sil")
    out["sil_100s"] = {"wall_s": sil_wall, "max_state_difference_to_compiled": float(np.abs(sil.x - long.x).max())}
    if shutil.which("qemu-system-arm") and shutil.which("arm-none-eabi-gcc"):
        _run("id", "compiled", 0.1, "qemu")  # the image's build
        pil, pil_wall = _run("id", "compiled", 10.0, "qemu")
        out["pil"] = {
            "wall_per_simulated_s": pil_wall / 10.0,
            "max_state_difference_to_sil": float(np.abs(pil.x - sil.x[: len(pil.x)]).max()),
        }
    return out


def report(m: dict) -> str:
    r = m["ratio"]
    lines = [
        "# The realistic loop at the speed of C",
        "",
        f"Measured {datetime.date.today().isoformat()} on {platform.processor() or platform.machine()}, "
        f"Python {sys.version.split()[0]}, by `python -m benchmarks.in_the_loop` (all in one run).",
        "thesis-motion, `t200` actuators, `qp`, 100 Hz with one sample of delay, the plant at RK23's fixed 1 ms step.",
        "",
        "| run | wall [s] | in C [s] |",
        "|---|---:|---:|",
        f"| ID, {T_RATIO:g} s, Python sampled loop (numpy) | {r['python_wall_s']:.1f} | |",
        f"| ID, {T_RATIO:g} s, compiled sampled loop | {r['compiled_wall_s']:.3f} | {r['compiled_in_c_s']:.3f} |",
        f"| ID, 100 s, compiled sampled loop | {m['id_100s']['wall_s']:.2f} | {m['id_100s']['in_c_s']:.2f} |",
        f"| ID, 100 s, SIL program (C, file in, CSV out) | {m['sil_100s']['wall_s']:.2f} | |",
        "",
        f"- Compiled against Python on the same {T_RATIO:g} s: **{r['python_wall_s'] / r['compiled_wall_s']:.0f}x** "
        f"faster from Python, {r['python_wall_s'] / r['compiled_in_c_s']:.0f}x in C; largest state difference "
        f"{r['max_state_difference']:.1e}.",
        f"- The SIL program's 100 s against the compiled loop's: largest state difference "
        f"{m['sil_100s']['max_state_difference_to_compiled']:.1e} (the same C).",
    ]
    a = m["aidc_100s"]
    if a["diverged_at_s"] is not None:
        lines.append(
            f"- AIDC with the thesis's gains diverges at t = {a['diverged_at_s']:.2f} s on this run "
            f"(spec §11: gains for an embedded rate are the next issue's); the compiled loop says so in "
            f"{a['wall_s']:.2f} s of wall."
        )
    else:
        lines.append(f"- AIDC's 100 s: {a['wall_s']:.2f} s of wall.")
    if "pil" in m:
        p = m["pil"]
        lines.append(
            f"- Processor in the loop (QEMU's Cortex-M7, the serial port, the plant on the host): "
            f"{p['wall_per_simulated_s']:.2f} s of wall per simulated second; largest state difference to "
            f"the SIL run {p['max_state_difference_to_sil']:.1e}."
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
