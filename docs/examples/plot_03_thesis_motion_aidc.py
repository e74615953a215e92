"""
thesis-motion with AIDC on the compiled backend
===============================================

Spec §5 (thesis 4.5): the end-effector steps to ``[2, 0, 3, 0, 0, -0.5]`` at t = 10 s. The
whole closed loop (reference filter, IK, AIDC's law, allocation and plant) is generated C,
stepped by SUNDIALS' CVODES with no Python per step. The first run compiles the loop (it is
cached afterwards).
"""

import time

import matplotlib.pyplot as plt
import numpy as np

from usm_dyn.experiments.options import RunOptions
from usm_dyn.experiments.registry import get_scenario

scenario = get_scenario("thesis-motion")
start = time.perf_counter()
run = scenario.run(RunOptions(controller="aidc", backend="compiled", t_final=40.0))
print(f"40 s simulated in {time.perf_counter() - start:.1f} s of wall (compile included)")

eta = run.signals["eta_ee"]
target = np.array([2, 0, 3, 0, 0, -0.5])
print(f"final pose error: {np.linalg.norm(eta[-1, :3] - target[:3]):.2e} m")

fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
a.plot(run.t, eta[:, :3])
a.set_ylabel("end-effector position [m]")
a.legend(["x", "y", "z"])
b.plot(run.t, run.signals["theta_hat"])
b.set_ylabel("drag estimate")
b.set_xlabel("t [s]")
fig.tight_layout()
