"""
Turning a valve: force control, and a valve that is stuck
=========================================================

Spec §6 (thesis 5.5): the end-effector grips a valve handle and turns it by pi/4 while pushing
on the wall. FC, the PI force controller of thesis (5.11), commands the moment, and the valve
turns as its damping lets it. On the stuck valve (spec §6, revised 2026-12-18) it does not
turn at all, and the moment FC commands is what the grip must transmit.
"""

import time

import matplotlib.pyplot as plt

from usm_dyn.experiments.thesis_valve import thesis_valve

fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
for stuck in (False, True):
    start = time.perf_counter()
    run = thesis_valve("fc", stuck=stuck, backend="compiled", t_final=60.0)
    label = "stuck" if stuck else "free"
    print(f"{label}: 60 s in {time.perf_counter() - start:.1f} s; valve at {run.signals['valve_angle'][-1]:.3f} rad")
    a.plot(run.t, run.signals["valve_angle"], label=label)
    b.plot(run.t, run.signals["h_ee"][:, 3], label=f"{label}: exerted")
    b.plot(run.t, run.signals["h_ee_d"][:, 3], "--", label=f"{label}: commanded")
a.set_ylabel("valve angle [rad]")
a.legend()
b.set_ylabel("moment about the valve axis [N m]")
b.legend(fontsize="small")
b.set_xlabel("t [s]")
fig.tight_layout()
