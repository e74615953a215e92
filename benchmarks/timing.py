"""Timing helpers shared by the benchmark sections."""

from __future__ import annotations

import itertools
import timeit

import numpy as np


def random_states(usm, n: int, seed: int = 0) -> list[np.ndarray]:
    """``n`` seeded random states (any orientation, joints within +-1 rad)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        p = rng.normal(size=4)
        p /= np.linalg.norm(p)
        out.append(usm.layout.pack(rng.normal(size=3), p, rng.uniform(-1, 1, usm.n_joints), 0.5 * rng.normal(size=usm.nv)))
    return out


def per_call_us(fn, states, number: int = 1000, repeat: int = 5) -> float:
    """Best time per call [us] of ``fn(x)`` over ``repeat`` runs of ``number``
    calls, cycling through ``states`` so that no one-state cache hides the cost."""
    pool = itertools.cycle(states)
    return min(timeit.repeat(lambda: fn(next(pool)), number=number, repeat=repeat)) / number * 1e6


def power_law(sizes, times) -> float:
    """Exponent k of ``time ~ size^k`` by least squares in log-log."""
    return float(np.polyfit(np.log(sizes), np.log(times), 1)[0])
