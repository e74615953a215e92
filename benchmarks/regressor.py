"""Section 9: the regressor of every dynamic parameter against AIDC's drag regressor.

Thesis variant, compiled backend, at random states: one
``dynamics_regressor(x, zeta_r, zeta_r_dot)`` call (14 x 181) against one
``drag_regressor(x, zeta_r)`` call (14 x 4), each through the public method,
raw (the generated function with its constants bound) and in C (the
``c_timer`` loop); the numpy backend's (casadi's virtual machine) beside
them. Target: the regressor from Python at most 10 times the drag
regressor's cost.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np

import usm_dyn
from benchmarks.compiled_path import build_timer, in_c_us
from benchmarks.timing import per_call_us, random_states

#: The target ratio: the full regressor costs at most this many drag regressors.
TARGET_RATIO = 10.0


def regressor_section(number: int) -> dict:
    usm = usm_dyn.load("thesis", backend="compiled")
    numpy_usm = usm_dyn.load("thesis")
    states = random_states(usm, 64)
    rng = np.random.default_rng(3)
    zr, zrd = 0.1 * rng.normal(size=usm.nv), rng.normal(size=usm.nv)
    out = {"P": usm.parameter_layout.size, "base": usm.base_parameters().count}
    usm.dynamics_regressor(states[0], zr, zrd)  # builds the library on first use, before the timing
    with tempfile.TemporaryDirectory() as tmp:
        exe = build_timer(Path(tmp))
        for key, group, short, args, call, vm in (
            (
                "regressor",
                "regressor",
                "dynamics_regressor",
                [zr, zrd, usm.current],
                lambda x: usm.dynamics_regressor(x, zr, zrd),
                lambda x: numpy_usm.dynamics_regressor(x, zr, zrd),
            ),
            (
                "phi",
                "model",
                "phi",
                [zr, usm.current],
                lambda x: usm.drag_regressor(x, zr),
                lambda x: numpy_usm.drag_regressor(x, zr),
            ),
        ):
            lib = usm.library_of(group)
            raw = lib.function(short).bind(usm.current)
            out[key] = {
                "public_us": per_call_us(call, states, number),
                "raw_us": per_call_us(lambda x: raw(x, *args[:-1]), states, number),
                "c_us": in_c_us(exe, lib, short, [states[0], *args], Path(tmp), number * 5),
                "numpy_us": per_call_us(vm, states, max(number // 10, 50)),
            }
    return out


def render_regressor(r: dict) -> list[str]:
    ratio = r["regressor"]["public_us"] / r["phi"]["public_us"]
    verdict = "**hit**" if ratio <= TARGET_RATIO else "**missed**"
    lines = [
        "## 9. The regressor of every dynamic parameter",
        "",
        f"Thesis variant: `dynamics_regressor` is 14 x {r['P']} ({r['base']} base parameters), "
        "`drag_regressor` 14 x 4. Per call [us]: the public method on the compiled backend, the generated "
        "function with its constants bound (raw), in C, and the numpy backend (casadi's virtual machine for "
        "the regressor, numpy for the drag regressor).",
        "",
        "| function | public, compiled | raw | in C | numpy backend |",
        "|---|---:|---:|---:|---:|",
    ]
    for key, label in (("regressor", "`dynamics_regressor`"), ("phi", "`drag_regressor`")):
        v = r[key]
        lines.append(f"| {label} | {v['public_us']:.2f} | {v['raw_us']:.2f} | {v['c_us']:.2f} | {v['numpy_us']:.1f} |")
    lines += [
        "",
        f"Target: the regressor at most {TARGET_RATIO:g} x the drag regressor from Python on the compiled "
        f"backend: **{ratio:.2f} x**, {verdict}.",
        "",
    ]
    return lines
