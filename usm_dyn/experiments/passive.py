"""Scenario ``passive``: the thesis robot released rolled, with no input (restoring swing and drag decay)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from usm_dyn.api import load
from usm_dyn.experiments.options import RunOptions
from usm_dyn.experiments.scenario import Scenario
from usm_dyn.plant.model import UsmModel
from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints
from usm_dyn.simulation.open_loop import simulate
from usm_dyn.simulation.result import SimulationResult


class Passive(Scenario):
    """The thesis-motion shape released with the base rolled by 0.5 rad about
    its own axis and a 0.3 m/s surge: the restoring moment (centre of gravity
    r/2 below the centre of buoyancy) swings the body back, and drag damps the
    swing and the glide. Solver defaults: RK45, ``rtol = 1e-6``, ``atol =
    1e-8``, samples every 0.01 s."""

    name = "passive"
    summary = "thesis robot released rolled by 0.5 rad with 0.3 m/s surge, no inputs: restoring swing and drag decay"
    variant = "thesis"
    t_final = 10.0
    dt_out = 0.01

    def initial_state(self, usm: UsmModel) -> np.ndarray:
        x = state_with_ee_at(usm, thesis_initial_joints(usm))
        L = usm.layout
        roll = pin.Quaternion(pin.AngleAxis(0.5, np.array([1.0, 0.0, 0.0])))
        w, v = x[L.p][0], x[L.p][1:]
        base = pin.Quaternion(w, *v) * roll
        x[L.p] = [base.w, base.x, base.y, base.z]
        x[L.nq] = 0.3  # surge u, the first entry of zeta
        return x

    def _model(self, options: RunOptions) -> UsmModel:
        return load(self.variant, theta=options.theta, current=options.current, backend=options.backend)

    def run(self, options: RunOptions, *, progress: bool = False, observers: tuple = ()) -> SimulationResult:
        usm = self._model(options)
        result = simulate(
            usm,
            self.initial_state(usm),
            self.duration(options),
            method=options.method or "RK45",
            rtol=1e-6 if options.rtol is None else options.rtol,
            atol=1e-8 if options.atol is None else options.atol,
            max_step=options.solver_max_step(),
            dt_out=self.dt_out if options.dt_out is None else options.dt_out,
            progress=progress,
            observers=observers,
        )
        meta = {**result.meta, "scenario": self.name}
        return SimulationResult(result.t, result.x, result.layout, meta, result.signals)

    def plot(self, options: RunOptions, result: SimulationResult, out_dir: Path) -> tuple[list[Path], str]:
        from usm_dyn.experiments.figures.passive import plot_passive

        return plot_passive(self._model(options), result, out_dir), ""
