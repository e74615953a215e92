"""``python -m benchmarks.nmpc [--out benchmarks/nmpc.md]``: the NMPC's solve time per sample.

Measured in one run, from Python on this machine, on thesis-motion with the NMPC
(:mod:`usm_dyn.controllers.predictive.nmpc`) on ``t200``, at its default 20 Hz
(a 50 ms period), on the compiled backend (the model's derivatives in C,
the rest in numpy and HPIPM):

- the real-time iteration (``rti``: one Gauss-Newton step, HPIPM) and the same
  SQP to convergence (``sqp``), at two horizons (10 and 20 intervals: 0.5 s and
  1 s), over the first :data:`T_RUN` s (the step at 10 s and the start of the
  move): the median, 99th percentile and worst solve time per sample against
  the period, the samples over it, the SQP steps per sample, and the largest
  tracking error (what the full solve buys over the real-time iteration);
- ipopt to convergence (the same NLP, exact first derivatives, the Gauss-Newton
  Hessian, casadi's virtual machine) on :data:`IPOPT_SAMPLES` samples of the
  move, from the same states (it cannot run in the loop at this rate).

The first sample's solve (a cold start) is in the statistics; the build of the
model's derivatives is not (it is made before the run).
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import time
from pathlib import Path

import numpy as np

from usm_dyn.storage import write_text_atomic

OUT = Path(__file__).resolve().parent / "nmpc.md"
#: The runs' duration [s]: past the step at 10 s, into the move.
T_RUN = 20.0
#: Samples ipopt solves, from states of the rti run during the move.
IPOPT_SAMPLES = 5
CASES = (("rti", 10), ("rti", 20), ("sqp", 10), ("sqp", 20))
#: The NMPC's default rate [Hz] (:attr:`~usm_dyn.controllers.predictive.nmpc.NMPC.default_control_rate`).
RATE = 20.0


def solve_times(mode: str, horizon: int) -> dict:
    """One :data:`T_RUN` s run and its solve-time statistics."""
    from usm_dyn.controllers.loop.actuation import Actuation
    from usm_dyn.experiments.thesis_motion import thesis_motion

    start = time.perf_counter()
    result = thesis_motion(
        "nmpc",
        t_final=T_RUN,
        backend="compiled",
        actuation=Actuation("t200", "qp"),
        gains={"mode": mode, "horizon": horizon},
    )
    wall = time.perf_counter() - start
    S = result.signals
    times = S["nmpc_solve_time"] * 1e3
    err = S["eta_ee"] - S["eta_ee_d"]  # against the filtered reference: what the plan tracks
    period = 1e3 / RATE
    return {
        "mode": mode,
        "horizon": horizon,
        "period_ms": period,
        "samples": int(times.size),
        "median_ms": float(np.median(times)),
        "p99_ms": float(np.percentile(times, 99)),
        "worst_ms": float(times.max()),
        "over_period": int(np.sum(times > period)),
        "failed": int(S["nmpc_failed"].sum()),
        "iterations_median": float(np.median(S["nmpc_iterations"])),
        "iterations_max": float(S["nmpc_iterations"].max()),
        "wall_s": wall,
        "max_tracking_error_m": float(np.linalg.norm(err[:, :3], axis=1).max()),
        "max_tracking_error_rad": float(np.abs(err[:, 3:]).max()),
        "states": [(float(t), x.tolist()) for t, x in zip(result.t[::20], result.x[::20]) if t > 10.5][:IPOPT_SAMPLES],
    }


def ipopt_times(states: list, horizon: int = 10) -> dict:
    """ipopt from the ``(t, x)`` of ``states`` (each from a cold start: it keeps no warm start of its
    multipliers), the filter's state at ``t`` from its step at 10 s."""
    import usm_dyn
    from usm_dyn.controllers.loop.reference import ReferenceFilterGains
    from usm_dyn.controllers.predictive.nmpc import NMPC, NMPCGains, predicted_references
    from usm_dyn.experiments.thesis_motion import THESIS_STEP_TIME, THESIS_TARGET
    from usm_dyn.plant.actuators import Actuators

    usm = usm_dyn.load("thesis", backend="compiled")
    actuators = Actuators.of(usm, "t200")
    gains = NMPCGains(**{**vars(NMPCGains.rule(RATE, True)), "horizon": horizon, "mode": "ipopt"})
    nmpc, period = NMPC(usm, gains), 1.0 / RATE
    nmpc.problem(period, actuators)
    g = ReferenceFilterGains()
    filt = {"A_f": np.linalg.solve(g.M_d, g.G_d), "B_f": np.linalg.solve(g.M_d, g.D_d), "a_max": np.full(6, np.inf)}
    target = np.asarray(THESIS_TARGET, dtype=float)
    times, iterations = [], []
    for t, x in states:
        steps = int(round((t - THESIS_STEP_TIME) / period))
        f = predicted_references(np.zeros(12), target, filt, period, steps)[-1]
        plan = nmpc.plan(
            nmpc.new_memory(), np.asarray(x), predicted_references(f, target, filt, period, horizon), period, actuators
        )
        times.append(plan.solve_time * 1e3)
        iterations.append(plan.iterations)
    return {
        "horizon": horizon,
        "samples": len(times),
        "median_ms": float(np.median(times)),
        "worst_ms": float(np.max(times)),
        "iterations_median": float(np.median(iterations)),
    }


def render(rows: list[dict], ipopt: dict, stamp: str) -> str:
    lines = [
        "# The NMPC's solve time per sample",
        "",
        f"Generated by `python -m benchmarks.nmpc` ({stamp}). thesis-motion with the NMPC on `t200`, "
        f"20 Hz (50 ms), the compiled backend, from Python; the first {T_RUN:g} s (the step at 10 s "
        "and the start of the move), every sample (the first one cold); the tracking error is the "
        "end-effector's against the filtered reference over the run (in simulation a solve's time does not "
        "delay its command: on the robot the `sqp` rows would miss most of their samples). The method is in "
        "`docs/nmpc.md`.",
        "",
        "| mode | horizon | samples | median [ms] | 99th percentile [ms] | worst [ms] | over 50 ms | "
        "failed QPs | SQP steps median / max | largest tracking error [m, rad] | run wall [s] |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['mode']} | {r['horizon']} | {r['samples']} | {r['median_ms']:.1f} | {r['p99_ms']:.1f} | "
            f"{r['worst_ms']:.1f} | {r['over_period']} | {r['failed']} | "
            f"{r['iterations_median']:.0f} / {r['iterations_max']:.0f} | "
            f"{r['max_tracking_error_m']:.2e}, {r['max_tracking_error_rad']:.2e} | {r['wall_s']:.0f} |"
        )
    lines += [
        "",
        f"ipopt to convergence (horizon {ipopt['horizon']}, {ipopt['samples']} states of the move, each from "
        f"a cold start): median {ipopt['median_ms']:.0f} ms, worst {ipopt['worst_ms']:.0f} ms, "
        f"{ipopt['iterations_median']:.0f} iterations.",
        "",
        f"Machine: {platform.processor() or platform.machine()}, Python {platform.python_version()}; "
        "shared and noisy, so compare the rows of one run, not runs.",
        "",
    ]
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.nmpc", description=__doc__)
    parser.add_argument("--out", type=Path, default=OUT)
    args = parser.parse_args(argv)
    rows = [solve_times(mode, horizon) for mode, horizon in CASES]
    ipopt = ipopt_times(rows[0]["states"])
    stamp = datetime.date.today().isoformat()
    for r in rows:
        r.pop("states")
    write_text_atomic(args.out.with_suffix(".json"), json.dumps({"rows": rows, "ipopt": ipopt}, indent=1) + "\n")
    write_text_atomic(args.out, render(rows, ipopt, stamp))
    print(args.out.read_text())


if __name__ == "__main__":
    main()
