"""``python -m benchmarks.embedded [--out benchmarks/embedded.md]``: the generated controller steps on their target.

Measured in one run, for every motion controller alone and inside each outer
loop (``pinv``) and AIDC with the QP, in double and in float:

- flash and stack on a Cortex-M7 (``arm-none-eabi-gcc -O2``, hard double FPU):
  the flash of the image of ``codegen/example/baremetal`` less the example's
  data, loop and start-up, i.e. the step, its core, DAQP where it is used and
  what they take of libm; the stack from the step's call graph
  (:mod:`usm_dyn.codegen.embedded_measure`);
- the time per step in a plain C loop on this host (``benchmarks/step_timer.c``)
  over 200 recorded samples of thesis-motion's AIDC run from 9 s (the
  reference steps at 10 s, so the QP is solved at about a third of them);
- the instructions per step on the Cortex-M7, counted by QEMU (``-icount
  shift=0,sleep=off``: one SysTick count is 40 instructions; with QEMU's
  default ``sleep=on`` the clock runs with the host's while the CPU waits,
  and the counts are off by tens of thousands), and from them an
  *estimate* of its share of a 1 kHz and a 100 Hz period on a 480 MHz
  Cortex-M7 at one instruction per cycle (the M7 issues up to two; its
  double-precision divide and square root take more);
- the float step's largest error on ``u_T`` against the double step, both
  driven by the measurements of a 100 s ideal-actuator AIDC run.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from usm_dyn.codegen.embedded import HostStep, write_controller
from usm_dyn.codegen.embedded_measure import TARGETS
from usm_dyn.experiments.embedded import controller_step, recorded_measurements, write_example_data
from usm_dyn.experiments.embedded_check import read_samples
from usm_dyn.storage import write_text_atomic

ROOT = Path(__file__).resolve().parent.parent
BAREMETAL = ROOT / "codegen" / "example" / "baremetal"
TIMER = Path(__file__).resolve().parent / "step_timer.c"
OUT = Path(__file__).resolve().parent / "embedded.md"
CONFIGS = [(c, None, "pinv") for c in ("id", "aidc", "aidc-full", "sta", "nrac")]
CONFIGS += [("aidc", None, "qp")]
CONFIGS += [(c, o, "pinv") for o in ("ic", "fc") for c in ("id", "aidc", "aidc-full", "sta", "nrac")]
CFLAGS = ["-std=c99", "-O2", "-fno-math-errno"]
QEMU = ["qemu-system-arm", "-M", "mps2-an500", "-display", "none", "-monitor", "none"]
QEMU += ["-semihosting-config", "enable=on,target=native"]
CPU_HZ = 480e6


def _run(cmd, **kw):
    done = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(map(str, cmd))[:300]}: {done.stderr[-2000:]}")
    return done.stdout


def _data(step, folder: Path, recorded) -> None:
    if step.loop.outer is None:
        t, y, _ = recorded
        r = np.stack([step.reference(ti) for ti in t])
        write_example_data(step, t, y, r, folder / "example_data.h")
    else:  # only linked and sized: two samples at the start
        loop = step.loop
        x0 = controller_step(loop.controller.name, loop.outer.name)[1]
        z0 = loop.initial_state(x0)
        y = np.stack([step.measurement(z0)] * 2)
        r = np.stack([step.reference(0.0)] * 2)
        write_example_data(step, np.zeros(2), y, r, folder / "example_data.h")


def _sources(folder: Path, manifest: dict) -> list[str]:
    return [str(folder / s) for s in manifest["c_sources"]]


def _includes(folder: Path, manifest: dict) -> list[str]:
    return [f"-I{folder / d}" for d in manifest["include_dirs"]] + [f"-I{BAREMETAL}"]


def _defines(manifest: dict) -> list[str]:
    return [f"-D{d}" for d in manifest["defines"]]


def m7_image(folder: Path, manifest: dict) -> tuple[Path, int]:
    """The bare-metal example's image for the step in ``folder``, and the step's flash [bytes]."""
    cc, flags = TARGETS["cortex-m7"]
    elf = folder / "example.elf"
    loop_files = [str(BAREMETAL / f) for f in ("main.c", "platform_mps2.c", "startup_m7.c")]
    link = ["-nostartfiles", f"-T{BAREMETAL / 'mps2_an500.ld'}", "--specs=nano.specs", "--specs=nosys.specs"]
    cmd = [cc, *flags, "-ffunction-sections", "-fdata-sections", *CFLAGS, *_defines(manifest)]
    _run(
        [*cmd, *_includes(folder, manifest), *loop_files, *_sources(folder, manifest), *link, "-Wl,--gc-sections"]
        + ["-lm", "-o", str(elf)]
    )
    total = 0
    for line in _run(["arm-none-eabi-nm", "-S", "--size-sort", str(elf)]).splitlines():
        parts = line.split()
        if len(parts) != 4 or parts[2].lower() not in ("t", "r"):
            continue
        name = parts[3]
        if name.startswith("example_") or name in ("main", "vectors") or name.startswith("platform_"):
            continue
        if name in ("Reset_Handler", "Default_Handler", "SysTick_Handler", "_sbrk"):
            continue
        total += int(parts[1], 16)
    return elf, total


def qemu_instructions(folder: Path, elf: Path) -> tuple[np.ndarray, int]:
    """Instructions of every step of the example's run on the Cortex-M7 (QEMU, -icount shift=0,sleep=off:
    the virtual clock advances by 1 ns per instruction, also while the CPU waits for its tick)."""
    out = folder / "icount.bin"
    # The run's exit status is 1 where a step failed: the statuses say which.
    subprocess.run([*QEMU, "-icount", "shift=0,sleep=off", "-kernel", str(elf), "-serial", f"file:{out}"], timeout=600)
    samples = read_samples(folder, out)
    if samples["status"].size == 0:
        raise RuntimeError(f"{folder.name}: the QEMU run sent nothing")
    ok = samples["status"] == 0
    return samples["elapsed"][ok].astype(float) * 40.0, int((~ok).sum())  # 25 MHz SysTick, 1 ns per instruction


def host_ns(folder: Path, manifest: dict) -> float:
    """Median time per step [ns] in a plain C loop on this host."""
    exe = folder / "step_timer"
    _run(
        ["cc", *CFLAGS, "-march=native", *_defines(manifest), *_includes(folder, manifest), str(TIMER)]
        + _sources(folder, manifest)
        + ["-o", str(exe), "-lm"]
    )
    ns, failed = _run([str(exe), "50"]).split()
    if int(failed):
        raise RuntimeError(f"{folder.name}: {failed} steps failed in the timer")
    return float(ns)


def float_error(recorded_long, tmp: Path, allocation: str) -> tuple[float, int]:
    """Largest |u_T,float - u_T,double| over the run's samples where both succeed, relative to
    the run's largest |u_T,double|, and the number of samples where the float step failed."""
    t, y, _ = recorded_long
    hosts = {}
    for precision in ("double", "float"):
        step, _ = controller_step("aidc", None, allocation=allocation)
        folder = tmp / f"error-{allocation}-{precision}"
        write_controller(step, folder, precision, measure=False)
        hosts[precision] = HostStep(folder)
    params = step.packed_parameters()
    refs = np.stack([step.reference(ti) for ti in t])
    out, ok = {}, {}
    for precision, host in hosts.items():
        s = step.initial_state(y[0])
        u = np.zeros((len(t), step.loop.plant.n_thrusters))
        ok[precision] = np.zeros(len(t), dtype=bool)
        for k in range(len(t)):
            status, u_T, _, s_next = host(y[k], refs[k], s, params)
            if status == 0:  # else the caller keeps its last command and states, as the header says
                s = s_next.astype(float)
                ok[precision][k] = True
            u[k] = u_T if status == 0 else (u[k - 1] if k else 0.0)
        out[precision] = u
    if not ok["double"].all():
        raise RuntimeError(f"the double {allocation} step failed at {int((~ok['double']).sum())} samples")
    both = ok["float"]
    error = np.abs(out["float"][both] - out["double"][both]).max() / np.abs(out["double"]).max()
    return float(error), int((~both).sum())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.embedded", description=__doc__)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    for tool in ("arm-none-eabi-gcc", "qemu-system-arm"):
        if shutil.which(tool) is None:
            print(f"error: {tool} not found: make embedded-tools", file=sys.stderr)
            return 2
    rows = []
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        step0, _ = controller_step("aidc")
        recorded = recorded_measurements(step0, 9.0, 200)
        recorded_long = recorded_measurements(step0, 0.0, 10000)
        for controller, outer, allocation in CONFIGS:
            for precision in ("double", "float"):
                step, _ = controller_step(controller, outer, allocation=allocation)
                folder = tmp / f"{controller}-{outer}-{allocation}-{precision}"
                manifest = write_controller(step, folder, precision)
                _data(step, folder, recorded)
                elf, flash = m7_image(folder, manifest)
                row = {
                    "step": manifest["step"],
                    "allocation": allocation,
                    "precision": precision,
                    "flash_kib": flash / 1024,
                    "stack_b": manifest["stack_bytes"]["cortex-m7"],
                    "work_b": manifest["sizes"]["work"] * (4 if precision == "float" else 8),
                }
                if outer is None:
                    insn, failed = qemu_instructions(folder, elf)
                    row.update(insn_median=float(np.median(insn)), insn_max=float(insn.max()), failed=failed)
                    if precision == "double":
                        row["host_us"] = host_ns(folder, manifest) / 1000
                rows.append(row)
                print(json.dumps(row), flush=True)
        errors = {a: float_error(recorded_long, tmp, a) for a in ("pinv", "qp")}
    write_text_atomic(args.out, report(rows, errors))
    print(f"wrote {args.out}")
    return 0


def report(rows: list[dict], errors: dict) -> str:
    today = datetime.date.today().isoformat()
    lines = [
        "# The generated controller steps on their target",
        "",
        f"`python -m benchmarks.embedded` on {today}, {platform.machine()}, "
        f"{platform.processor() or 'cpu'}; generated at 100 Hz. See the module docstring for what each column is.",
        "",
        "| step | allocation | precision | flash (KiB) | stack (B) | work (B) | host (us/step) "
        "| M7 instructions (median / max) | est. share of 1 kHz / 100 Hz at 480 MHz |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        host = f"{r['host_us']:.1f}" if "host_us" in r else ""
        if "insn_max" in r:
            insn = f"{r['insn_median'] / 1e3:.0f}k / {r['insn_max'] / 1e3:.0f}k"
            if r["failed"]:
                insn += f" ({r['failed']} of 200 steps failed)"
            worst = r["insn_max"] / CPU_HZ
            share = f"{100 * worst * 1e3:.0f} % / {100 * worst * 1e2:.1f} %"
        else:
            insn = share = ""
        lines.append(
            f"| `{r['step']}` | {r['allocation']} | {r['precision']} | {r['flash_kib']:.0f} | {r['stack_b']} "
            f"| {r['work_b']} | {host} | {insn} | {share} |"
        )
    by = {(r["step"], r["allocation"], r["precision"]): r for r in rows}
    pinv, qp = by[("usm_thesis_aidc_step", "pinv", "double")], by[("usm_thesis_aidc_step", "qp", "double")]
    lines += [
        "",
        f"- AIDC with `qp` against `pinv` in the C loop on the host: {qp['host_us'] / pinv['host_us']:.2f} times "
        "(target: at most 2).",
        f"- AIDC with `qp` in double on the Cortex-M7: {qp['flash_kib']:.0f} KiB of flash (target < 256), "
        f"{qp['stack_b']} B of stack (target < 16384).",
        f"- Float against double along a 100 s ideal-actuator AIDC run (10 000 samples): largest |u_T| error "
        f"{errors['pinv'][0]:.2g} of the run's largest |u_T| with pinv ({errors['pinv'][1]} samples failed); "
        f"with qp {errors['qp'][0]:.2g} where it succeeded, and DAQP failed in float at {errors['qp'][1]} "
        "samples (status 3): spec §9's slack weight q_s = 1e6 gives the QP's Hessian 2 (I + q_s B_b^T B_b) a "
        "condition number near 1e7, beyond single precision's 6e-8.",
        "- The shares of a period are estimates: instructions counted by QEMU, at one instruction per cycle.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
