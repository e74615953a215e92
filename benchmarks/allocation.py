"""Section 8: one thrust allocation from Python, ``pinv`` against ``qp`` (DAQP).

Thesis variant, the T200 limits of spec §9, at random states: wrenches small
enough that no limit is active (``qp`` then returns the pseudo-inverse, as
:mod:`usm_dyn.controllers.loop.allocation` explains) and large enough that the
QP runs. Target: one ``qp`` allocation at most 30 us from Python.
"""

from __future__ import annotations

import numpy as np

import usm_dyn
from benchmarks.timing import per_call_us, random_states
from usm_dyn.controllers.loop.allocation import ThrustAllocation
from usm_dyn.plant.actuators import Actuators


def allocation_section(number: int) -> list[dict]:
    usm = usm_dyn.load("thesis")
    t200 = Actuators.of(usm, "t200")
    rng = np.random.default_rng(0)
    cases = [(x, usm.thrust_matrix(x)) for x in random_states(usm, 64)]
    rows = []
    for label, method, scale, actuators in (
        ("pinv, no limits", "pinv", 5.0, None),
        ("pinv, clipped to the limits", "pinv", 150.0, t200),
        ("qp, no limit active", "qp", 5.0, t200),
        ("qp, limits active (DAQP)", "qp", 150.0, t200),
    ):
        alloc = ThrustAllocation(method=method)
        inputs = [(B, rng.normal(0.0, scale, usm.nv)) for _, B in cases]
        active = np.mean([alloc.allocate(B, tau, actuators).active.any() for B, tau in inputs])
        us = per_call_us(lambda case: alloc.allocate(case[0], case[1], actuators), inputs, number=max(number // 4, 100))
        rows.append({"case": label, "us": us, "active_fraction": float(active)})
    return rows


def render_allocation(rows: list[dict]) -> list[str]:
    lines = [
        "## 8. Thrust allocation from Python",
        "",
        "Thesis variant, T200 limits (spec §9), 64 random states and wrenches; the whole `allocate` call "
        "(the pseudo-inverse from the normal equations, or the SVD for an ill-conditioned `B_b`; the QP where "
        "a limit is hit; the records of the achieved force, the slack and the active limits are computed when "
        "read, at the recorded samples, and are not in these times). Target: `qp` at most 30 us.",
        "",
        "| case | per call [us] | draws with a limit active | target [us] | verdict |",
        "|---|---:|---:|---:|---|",
    ]
    for r in rows:
        target = 30.0 if r["case"].startswith("qp") else None
        verdict = ("**hit**" if r["us"] <= target else "**missed**") if target else "-"
        lines.append(
            f"| {r['case']} | {r['us']:.1f} | {100 * r['active_fraction']:.0f} % | "
            f"{target if target else '-'} | {verdict} |"
        )
    return lines + [""]
