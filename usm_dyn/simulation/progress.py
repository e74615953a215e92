"""A progress bar for long runs: simulated time against wall time, with an ETA.

Drawn by tqdm on standard error, only when that is a terminal and only once a
run has lasted ``delay`` seconds, so piped output and short runs stay clean.
"""

from __future__ import annotations

import sys
from typing import Mapping

import numpy as np
from tqdm import tqdm

from usm_dyn.simulation.observers import RunObserver

#: Wall time before the bar appears [s].
DELAY = 2.0


class RunProgress(RunObserver):
    """Progress of one integration over ``[0, t_final]``, fed the accepted steps
    (:mod:`usm_dyn.simulation.observers`).

    Args:
        t_final: Simulated duration [s].
        label: What is running.
        stream: Where to draw (default standard error); nothing is drawn
            unless it is a terminal.
        delay: Wall time before the bar appears [s] (default :data:`DELAY`).
    """

    def __init__(self, t_final: float, label: str = "simulating", stream=None, delay: float | None = None):
        stream = sys.stderr if stream is None else stream
        delay = DELAY if delay is None else delay
        tty = bool(getattr(stream, "isatty", lambda: False)())
        self._bar = tqdm(
            total=float(t_final),
            desc=label,
            file=stream,
            delay=delay,
            disable=not tty,
            mininterval=0.5,
            leave=False,
            bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.4g}/{total:.4g} s simulated "
            "[{elapsed} wall, ETA {remaining}]",
        )
        self._t = 0.0

    def update(self, t: float, x: np.ndarray | None = None, signals: Mapping | None = None) -> None:
        """Advance to the solver's time ``t`` [s]; a time not ahead of the last one is ignored
        (a restart at a breakpoint repeats it)."""
        if t > self._t:
            self._bar.update(t - self._t)
            self._t = t

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> "RunProgress":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
