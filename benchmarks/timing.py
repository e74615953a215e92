"""Timing helpers shared by the benchmark sections."""

from __future__ import annotations

import itertools
import timeit

import numpy as np

from usm_dyn.plant.state import random_state


def random_states(usm, n: int, seed: int = 0) -> list[np.ndarray]:
    """``n`` seeded random states (:func:`usm_dyn.plant.state.random_state`)."""
    rng = np.random.default_rng(seed)
    return [random_state(usm.layout, rng) for _ in range(n)]


def per_call_us(fn, states, number: int = 1000, repeat: int = 5) -> float:
    """Best time per call [us] of ``fn(x)`` over ``repeat`` runs of ``number``
    calls, cycling through ``states`` so that no one-state cache hides the cost."""
    pool = itertools.cycle(states)
    return min(timeit.repeat(lambda: fn(next(pool)), number=number, repeat=repeat)) / number * 1e6


def power_law(sizes, times) -> float:
    """Exponent k of ``time ~ size^k`` by least squares in log-log."""
    return float(np.polyfit(np.log(sizes), np.log(times), 1)[0])
