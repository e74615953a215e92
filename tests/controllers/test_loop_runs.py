"""A closed loop is a constant system: its runs own their state, and compiling is explicit."""

from __future__ import annotations

import threading

import numpy as np

import usm_dyn
from usm_dyn.controllers.loop.closed_loop import ClosedLoop
from usm_dyn.controllers.loop.reference import StepReference
from usm_dyn.experiments.thesis_motion import make_controller
from usm_dyn.experiments.thesis_valve import ValveTask, valve_loop
from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints


def _runs_at_once(loop, x0, **options):
    """Two runs of one loop object in two threads, started together."""
    results, errors, barrier = [None, None], [], threading.Barrier(2)

    def one(k):
        try:
            barrier.wait()
            results[k] = loop.run(x0, **options)
        except Exception as exc:  # noqa: BLE001  (reported by the assertion below)
            errors.append(exc)

    threads = [threading.Thread(target=one, args=(k,)) for k in (0, 1)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert not errors, errors
    return results


def test_one_loop_runs_twice_at_once_as_it_runs_twice_in_turn():
    """A stuck valve (what the contact latches is the run's) under sampled control
    (the holds are the run's): two threads on one loop object give the runs
    that one thread gives one after the other, to the last bit."""
    task = ValveTask(ramp_start=0.0, ramp_end=0.15, stuck_time=0.05)
    loop, x0 = valve_loop("ic", task=task, stuck=True, actuation=None)
    options = dict(t_final=0.15, method="BDF", rtol=1e-6, atol=1e-8, dt_out=0.01)
    first, second = loop.run(x0, **options), loop.run(x0, **options)
    np.testing.assert_array_equal(first.x, second.x)
    together = _runs_at_once(loop, x0, **options)
    for run in together:
        np.testing.assert_array_equal(run.x, first.x)
        np.testing.assert_array_equal(run.signals["h_ee"], first.signals["h_ee"])
        assert run.meta["contact"][0]["lock_angle"] == first.meta["contact"][0]["lock_angle"] is not None
    # The thesis's gains hold at 1 kHz without a delay over this short run (not at 100 Hz, spec §9).
    sampled = ClosedLoop(
        loop.plant,
        loop.controller,
        loop.reference,
        ik=loop.ik,
        outer=loop.outer,
        contact=loop.contact,
        control_rate=1000.0,
    )
    options.update(t_final=0.012, dt_out=0.002)  # 12 samples
    alone = sampled.run(x0, **options)
    for run in _runs_at_once(sampled, x0, **options):
        np.testing.assert_array_equal(run.x, alone.x)
        np.testing.assert_array_equal(run.signals["u_T_cmd"], alone.signals["u_T_cmd"])


def test_making_a_compiled_loop_builds_nothing_until_it_runs(tmp_path):
    plant = usm_dyn.from_chain(("LSL", "yz"), backend="compiled", cache_dir=tmp_path)
    built = sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith("."))
    loop = ClosedLoop(plant, make_controller("id", plant), StepReference((0.1, 0, 0, 0, 0, 0), 0.0))
    assert loop.compiled  # it applies: a generated loop serves it
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".")) == built  # nothing built yet
    compiled = loop.compile(progress=False)
    assert compiled.name == "id_loop" and len(list(tmp_path.iterdir())) > len(built)
    assert loop.compile() is compiled  # built once
    x0 = state_with_ee_at(plant, thesis_initial_joints(plant))
    run = loop.run(x0, 0.2, method="RK23", fixed_step=1e-3, dt_out=0.05)
    assert run.meta["compiled_loop"] and run.meta["solver"]["stepping"] == "native"
