"""Simulation: integrating a model in time, and what a run gives back.

:func:`~usm_dyn.simulation.open_loop.simulate` (open loop), the integrators
(scipy's, restarted at breakpoints: :mod:`~usm_dyn.simulation.integrators`;
a generated right-hand side stepped natively: :mod:`~usm_dyn.simulation.native`),
:func:`~usm_dyn.simulation.rollout.rollout` of many robots at once, the
result and its file (:mod:`~usm_dyn.simulation.result`), and the observers
that watch a run's accepted steps (the progress bar among them).

Layer: simulation may import the core and the plant.
"""

#: The names of the old module ``usm_dyn.simulation`` and their new modules (deprecated here).
_MOVED = {
    **dict.fromkeys(("simulate", "InputFunction"), "open_loop"),
    **dict.fromkeys(("SimulationResult", "load_result", "versions", "run_metadata"), "result"),
    **dict.fromkeys(
        ("integrate", "check_solver_options", "output_times", "IMPLICIT_METHODS", "MAX_SAMPLES", "MAX_STEPS"),
        "integrators",
    ),
    "check_observers": "observers",
}


def __getattr__(name: str):
    if name in _MOVED:
        import importlib

        from usm_dyn._compat import warn_moved

        new = f"usm_dyn.simulation.{_MOVED[name]}"
        warn_moved(f"usm_dyn.simulation.{name}", f"{new}.{name}")
        return getattr(importlib.import_module(new), name)
    raise AttributeError(f"module 'usm_dyn.simulation' has no attribute {name!r}")
