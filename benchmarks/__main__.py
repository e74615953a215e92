"""``python -m benchmarks [--quick] [--out benchmarks/results.md]``

Sections, all measured in one run:

1. Per-call cost on the thesis variant of the drag regressor ``phi``, of all
   equations-of-motion terms together and of forward dynamics: numpy backend,
   the casadi VM (a casadi Function called from Python) and the compiled C
   (the binding), with Pinocchio's ``computeAllTerms`` as the rigid-body floor and
   MuJoCo's ``mj_forward`` (rigid, and with its ellipsoid fluid model) as the
   peer.
2. (The 100 s runs are section 6.)
3. Cost per forward-dynamics evaluation over generated chains of 5 to 40
   links, with the fitted exponent.
4.-6. The compiled path (:mod:`benchmarks.compiled_path`): every
   generated function in C and from Python; batches, rollouts, derivatives;
   the 100 s thesis-motion run of every controller on both backends (skipped
   with ``--quick``) and the compiled motion report.
7. The 100 s thesis-valve runs on both backends (skipped with ``--quick``;
   the numpy runs take minutes each).
8. One thrust allocation, ``pinv`` against the QP of spec §9
   (:mod:`benchmarks.allocation`).
9. The regressor of every dynamic parameter against the drag regressor
   (:mod:`benchmarks.regressor`).
10. A 64-sample sweep serially and on 1 and 2 Dask workers (:mod:`benchmarks.sweep`;
    skipped with ``--quick``).

The performance targets (README, "Benchmarks") are checked at the end, as hit or missed.
"""

from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

import usm_dyn
from benchmarks import allocation, compiled_path, peers, regressor, sweep
from benchmarks.timing import per_call_us, power_law, random_states
from usm_dyn.codegen.build import generate
from usm_dyn.codegen.compiler.binding import Library
from usm_dyn.codegen.compiler.cache import compile_shared
from usm_dyn.codegen.generators.groups import build_functions
from usm_dyn.storage import write_text_atomic

RESULTS = Path(__file__).resolve().parent / "results.md"
CHAIN_LINKS = (5, 10, 20, 40)


def _chain(n_links: int) -> tuple[str, str]:
    links = ("LS" * n_links)[:n_links]
    return links, ("yz" * n_links)[: n_links - 1]


def per_call_section(number: int) -> dict:
    """Section 1: times [us] keyed by (quantity, implementation)."""
    plain = usm_dyn.load("thesis")
    fast = usm_dyn.load("thesis", backend="compiled")
    vm = {f.name().split("_", 2)[2]: f for f in build_functions(plain, ("phi", "eom", "forward_dynamics"))}
    states = random_states(plain, 64)
    zr = np.random.default_rng(1).normal(size=plain.nv)
    uT, uJ, h0 = np.zeros(plain.n_thrusters), np.zeros(plain.n_joints), np.zeros(6)
    theta, cur = plain.theta, np.zeros(3)
    phi_c, eom_c, fd_c = (fast.library.function(n) for n in ("phi", "eom", "forward_dynamics"))

    def numpy_eom(x):
        return (
            plain.mass_matrix(x),
            plain.coriolis_matrix(x) @ zr,
            plain.damping(x, zr),
            plain.restoring(x),
            plain.thrust_matrix(x),
        )

    model, data = plain.pin_model, plain.pin_model.createData()
    pin_pool = {id(x): plain.layout.to_pinocchio(x) for x in states}

    t = {}
    t["phi", "numpy"] = per_call_us(lambda x: plain.drag_regressor(x, zr), states, number)
    t["phi", "casadi VM"] = per_call_us(lambda x: vm["phi"](x, zr, cur), states, number)
    t["phi", "compiled C"] = per_call_us(lambda x: phi_c(x, zr, cur), states, number)
    t["eom", "numpy"] = per_call_us(numpy_eom, states, number // 4)
    t["eom", "casadi VM"] = per_call_us(lambda x: vm["eom"](x, zr, theta, cur), states, number)
    t["eom", "compiled C"] = per_call_us(lambda x: eom_c(x, zr, theta, cur), states, number)
    t["fd", "numpy"] = per_call_us(lambda x: plain.forward_dynamics(x, uT, uJ), states, number // 2)
    t["fd", "casadi VM"] = per_call_us(lambda x: vm["forward_dynamics"](x, uT, uJ, h0, theta, cur), states, number)
    t["fd", "compiled C"] = per_call_us(lambda x: fd_c(x, uT, uJ, h0, theta, cur), states, number)
    t["fd", "compiled, validated API"] = per_call_us(lambda x: fast.forward_dynamics(x, uT, uJ), states, number)
    t["floor", "pin.computeAllTerms"] = per_call_us(
        lambda x: pin.computeAllTerms(model, data, *pin_pool[id(x)]), states, number
    )
    t["floor", "pin.aba (rigid)"] = per_call_us(
        lambda x: pin.aba(model, data, *pin_pool[id(x)], np.zeros(plain.nv)), states, number
    )
    t["mujoco_version"] = None
    if peers.available():
        t["mujoco", "mj_forward rigid"], version = peers.forward_us(plain, fluid=False)
        t["mujoco", "mj_forward fluid"], _ = peers.forward_us(plain, fluid=True)
        t["mujoco_version"] = version
    return t


def scaling_section(number: int) -> dict:
    """Section 3: forward dynamics per evaluation [us] against the number of links."""
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in CHAIN_LINKS:
            usm = usm_dyn.UsmModel.from_chain(_chain(n))
            folder = Path(tmp) / f"chain{n}"
            start = time.perf_counter()
            manifest = generate(usm, folder, only=("forward_dynamics",))
            compile_shared(folder / manifest["source"], folder / "lib.so")
            build_s = time.perf_counter() - start
            lib = Library(str(folder / "lib.so"))
            lib.attach_manifest(manifest)
            fd = lib.function("forward_dynamics")
            states = random_states(usm, 32)
            uT, uJ, h0, cur = np.zeros(usm.n_thrusters), np.zeros(usm.n_joints), np.zeros(6), np.zeros(3)
            rows[n] = {
                "nv": usm.nv,
                "numpy_us": per_call_us(lambda x: usm.forward_dynamics(x, uT, uJ), states, max(number // 10, 50), 3),
                "compiled_us": per_call_us(lambda x: fd(x, uT, uJ, h0, usm.theta, cur), states, number, 3),
                "instructions": manifest["functions"][0]["instructions"],
                "build_s": build_s,
            }
    return rows


def render(
    t: dict,
    loop: dict | None,
    scale: dict,
    functions: list[dict],
    batch: dict,
    valve: dict | None = None,
    alloc: list[dict] | None = None,
    reg: dict | None = None,
    sweeps: dict | None = None,
) -> str:
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# Benchmark results",
        "",
        f"Made by `python -m benchmarks` (`make bench`) on {now}: {platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}, usm-dyn {usm_dyn.__version__}, pin {pin.__version__}, "
        f"casadi {ca.__version__}, "
        f"numpy {np.__version__}"
        + (f", mujoco {t['mujoco_version']}" if t["mujoco_version"] else ", mujoco not installed")
        + ".",
        "All numbers below come from this one run; the machine is shared, so the ratios are the numbers to quote.",
        "Times are the best of several repeats, per call from Python, cycling through 64 random states.",
        "",
        "## 1. Per-call cost, thesis variant (nv = 14, 9 links, 10 thrusters)",
        "",
        "| quantity | numpy | casadi VM | compiled C | numpy / compiled |",
        "|---|---:|---:|---:|---:|",
    ]
    labels = {
        "phi": "drag regressor phi(q, zeta, zeta_r)",
        "eom": "all EOM terms: M, C zeta_r, D zeta_r, g, B",
        "fd": "forward dynamics zeta_dot (with hydrodynamics)",
    }
    for key, label in labels.items():
        a, b, c = t[key, "numpy"], t[key, "casadi VM"], t[key, "compiled C"]
        lines.append(f"| {label} | {a:.1f} us | {b:.1f} us | {c:.2f} us | {a / c:.0f}x |")
    fd = t["fd", "compiled C"]
    lines += [
        "",
        "| reference | us/call | compiled forward dynamics / reference |",
        "|---|---:|---:|",
        f"| `UsmModel.forward_dynamics` on the compiled backend (validates x, u_T, u_J first) | "
        f"{t['fd', 'compiled, validated API']:.2f} | {fd / t['fd', 'compiled, validated API']:.2f} |",
        f"| Pinocchio `computeAllTerms` (rigid floor: M, nle, g, Jacobians) | "
        f"{t['floor', 'pin.computeAllTerms']:.2f} | "
        f"{fd / t['floor', 'pin.computeAllTerms']:.2f} |",
        f"| Pinocchio `aba` (rigid forward dynamics) | {t['floor', 'pin.aba (rigid)']:.2f} | "
        f"{fd / t['floor', 'pin.aba (rigid)']:.2f} |",
    ]
    if t["mujoco_version"]:
        lines += [
            f"| MuJoCo `mj_forward`, rigid | {t['mujoco', 'mj_forward rigid']:.2f} | "
            f"{fd / t['mujoco', 'mj_forward rigid']:.2f} |",
            f"| MuJoCo `mj_forward`, ellipsoid fluid model | {t['mujoco', 'mj_forward fluid']:.2f} | "
            f"{fd / t['mujoco', 'mj_forward fluid']:.2f} |",
        ]
    sizes = sorted(scale)
    k_c = power_law(sizes, [scale[n]["compiled_us"] for n in sizes])
    k_n = power_law(sizes, [scale[n]["numpy_us"] for n in sizes])
    k_i = power_law(sizes, [scale[n]["instructions"] for n in sizes])
    lines += [
        "",
        "## 3. Forward dynamics against the number of links (generated chains LSLS..., axes yzyz...)",
        "",
        "| links | nv | numpy [us] | compiled C [us] | C instructions | generate + compile [s] |",
        "|---:|---:|---:|---:|---:|---:|",
    ]
    for n in sizes:
        r = scale[n]
        lines.append(
            f"| {n} | {r['nv']} | {r['numpy_us']:.0f} | {r['compiled_us']:.2f} | {r['instructions']} | "
            f"{r['build_s']:.1f} |"
        )
    lines += [
        "",
        f"Fitted exponents, cost ~ links^k: generated instructions k = {k_i:.2f} (the arithmetic: the articulated-body",
        f"recursion is O(n)); compiled C time per call k = {k_c:.2f}; numpy time per call k = {k_n:.2f}. "
        "At these sizes",
        "both timed exponents stay below 1 because a fixed cost per call from Python (argument copies, the foreign",
        "call; Pinocchio passes and numpy dispatch for numpy) is a large share of each call.",
        "",
    ]
    lines += compiled_path.render(functions, batch, loop)
    lines += compiled_path.render_valve(valve)
    lines += allocation.render_allocation(alloc) if alloc else []
    lines += regressor.render_regressor(reg) if reg else []
    lines += sweep.render_sweep(sweeps) if sweeps else []
    lines += _targets(t, loop)
    return "\n".join(lines) + "\n"


def _targets(t: dict, loop: dict | None) -> list[str]:
    def verdict(ok):
        return "**hit**" if ok else "**missed**"

    phi_ratio = t["phi", "numpy"] / t["phi", "compiled C"]
    out = [
        "## Targets",
        "",
        "| target | measured | verdict |",
        "|---|---|---|",
        f"| compiled phi >= 100x faster than numpy, both from Python | {phi_ratio:.0f}x | "
        f"{verdict(phi_ratio >= 100)} |",
    ]
    if t["mujoco_version"]:
        r = t["fd", "compiled C"] / t["mujoco", "mj_forward fluid"]
        out.append(
            f"| compiled forward dynamics with hydrodynamics <= 1.5x MuJoCo mj_forward with fluid | {r:.2f}x | "
            f"{verdict(r <= 1.5)} |"
        )
    else:
        out.append("| compiled forward dynamics <= 1.5x MuJoCo with fluid | mujoco not installed | not measured |")
    if loop:
        w = loop["aidc", "compiled"]["wall_s"]
        out.append(f"| 100 s AIDC run under 2 s wall, compiled backend | {w:.1f} s | {verdict(w < 2.0)} |")
    else:
        out.append("| 100 s AIDC run under 2 s wall, compiled backend | skipped (--quick) | not measured |")
    out += [
        "",
        f"- phi: compiled C costs {t['phi', 'compiled C']:.2f} us a call from Python (section 4 gives its time in C);",
        f"  100x would need {t['phi', 'numpy'] / 100:.2f} us.",
    ]
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__.split("\n\n")[1])
    parser.add_argument("--quick", action="store_true", help="skip the 100 s closed-loop runs")
    parser.add_argument("--number", type=int, default=2000, help="calls per timing repeat (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=RESULTS, help="results file (default: benchmarks/results.md)")
    args = parser.parse_args(argv)
    print("1/9 per-call cost ...", flush=True)
    t = per_call_section(args.number)
    print("2/9 scaling over 5-40 links ...", flush=True)
    scale = scaling_section(args.number)
    print("3/9 every generated function, in C and from Python ...", flush=True)
    functions = compiled_path.function_section(args.number)
    print("4/9 batches, rollouts, derivatives ...", flush=True)
    batch = compiled_path.batch_rollout_derivative_section(args.number)
    print("5/9 thesis-motion, 100 s, every controller and backend ...", flush=True)
    loop = None if args.quick else compiled_path.closed_loop_section()
    print("6/9 thesis-valve, 100 s, every controller and backend ...", flush=True)
    valve = None if args.quick else compiled_path.valve_section()
    print("7/9 thrust allocation ...", flush=True)
    alloc = allocation.allocation_section(args.number)
    print("8/9 the dynamics regressor ...", flush=True)
    reg = regressor.regressor_section(args.number)
    print("9/9 a 64-sample sweep on 1 and 2 Dask workers ...", flush=True)
    sweeps = None if args.quick else sweep.sweep_section()
    text = render(t, loop, scale, functions, batch, valve, alloc, reg, sweeps)
    print(text)
    print(f"wrote {write_text_atomic(args.out, text)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
