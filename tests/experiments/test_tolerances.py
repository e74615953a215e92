"""The controllers' default tolerances against tight runs (their summary metrics).

Each controller's :attr:`~usm_dyn.controllers.base.Controller.solver` must keep
every summary metric of thesis-motion within 1 % of a run at ``rtol = 1e-10``
(STA, a fixed-step law: of a step ten times smaller), the tracking errors within
:data:`ERROR_FLOOR` besides: ID tracks to about 1e-10 m exactly, so its
default's error of about 1e-6 m is all solver noise, and a relative bound on it
would ask for a tolerance of 1e-12. A short horizon (one second past the step)
on the compiled loops. The complete AIDC shares AIDC's tolerances; its tight
run takes about 45 s, so it is checked in the scenario, not here.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from usm_dyn.experiments.options import RunOptions
from usm_dyn.experiments.registry import get_scenario
from usm_dyn.experiments.runs import run_scenario

#: Differences of the tracking errors below this are numerical [m, rad].
ERROR_FLOOR = 2e-6
#: The step of thesis-motion is at 10 s; the metrics are taken from it.
T_FINAL = 11.0
TIGHT = {"sta": dict(method="RK23", fixed_step=1e-4)}


@pytest.mark.parametrize("controller", ["id", "aidc", "nrac", "sta"])
def test_the_default_tolerances_hold_every_summary_metric_within_1_percent(controller):
    scenario = get_scenario("thesis-motion")

    def metrics(**solver):
        options = RunOptions(controller=controller, t_final=T_FINAL, backend="compiled", **solver)
        return dataclasses.asdict(scenario.metrics(controller, run_scenario("thesis-motion", options)))

    default, tight = metrics(), metrics(**TIGHT.get(controller, dict(rtol=1e-10, atol=1e-12)))
    compared = 0
    for name, value in default.items():
        if name in ("label", "wall_time_s") or not isinstance(value, float):
            continue
        ref = tight[name]
        if np.isnan(ref):
            assert np.isnan(value), name
            continue
        floor = ERROR_FLOOR if "error" in name and name != "error_window_from_s" else 0.0
        assert abs(value - ref) <= 0.01 * abs(ref) + floor, f"{controller} {name}: {value:.6g} against {ref:.6g}"
        compared += 1
    assert compared >= 10
