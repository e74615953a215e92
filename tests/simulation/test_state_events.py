"""State events located by the integrator, against closed forms: a ball bouncing on the floor
(the event resets the state) and a timer started by an event (it adds a breakpoint)."""

from __future__ import annotations

import numpy as np
import pytest

from usm_dyn.errors import ParameterError
from usm_dyn.plant.events import StateEvent
from usm_dyn.simulation.integrators import integrate

G, E = 9.81, 0.8  # gravity [m/s^2], coefficient of restitution [-]


def _falling(t, z):
    return np.array([z[1], -G])


def _bounces(n: int, h0: float = 1.0) -> list[float]:
    """The first ``n`` impact times of a ball dropped from ``h0`` with restitution ``E`` [s]."""
    t, v, out = np.sqrt(2 * h0 / G), np.sqrt(2 * G * h0), []
    for _ in range(n):
        out.append(t)
        v *= E
        t += 2 * v / G
    return out


@pytest.mark.parametrize("method", ["RK45", "BDF"])
def test_a_bouncing_ball_hits_the_floor_at_the_closed_form_times(method):
    impacts = []

    def bounce(t, z):
        impacts.append(t)
        return np.array([0.0, -E * z[1]]), ()

    floor = StateEvent(lambda t, z: z[0], -1, bounce, "floor")
    t, z, _, _ = integrate(_falling, [1.0, 0.0], 3.0, method, 1e-10, 1e-12, np.inf, 0.01, events=lambda t, z: (floor,))
    expected = [b for b in _bounces(10) if b < 3.0]
    assert len(impacts) == len(expected) >= 3
    assert np.allclose(impacts, expected, atol=1e-8)
    assert z[:, 0].min() > -1e-8  # never below the floor at an output time
    assert np.all(np.diff(t) > 0) and t[-1] == pytest.approx(3.0)


def test_an_event_that_starts_a_timer_adds_a_breakpoint_where_the_segment_restarts():
    """z falls at 1/s from 1: the event at z = 0.5 (t = 0.5 s) starts a 0.2 s timer; the
    restart at 0.7 s (on_segment) stops the fall."""
    state = {"stopped": False}
    starts = []

    def on_segment(t, z):
        starts.append(round(t, 12))
        if t == pytest.approx(0.7):
            state["stopped"] = True

    half = StateEvent(lambda t, z: z[0] - 0.5, -1, lambda t, z: (z, (t + 0.2,)), "half")

    def rhs(t, z):
        return np.array([0.0 if state["stopped"] else -1.0])

    t, z, _, _ = integrate(
        rhs, [1.0], 1.0, "RK45", 1e-10, 1e-12, np.inf, 0.1, on_segment=on_segment, events=lambda t, z: (half,)
    )
    assert starts[:1] == [0.0] and starts[1] == pytest.approx(0.5) and starts[2] == pytest.approx(0.7)
    assert z[-1, 0] == pytest.approx(0.3, abs=1e-9)


def test_state_events_are_refused_where_the_stepping_is_native():
    floor = StateEvent(lambda t, z: z[0], -1, lambda t, z: (z, ()))
    with pytest.raises(ParameterError, match="state events"):
        integrate(
            _falling, [1.0, 0.0], 1.0, "CVODES", 1e-6, 1e-8, np.inf, 0.1, ode=(None, None), events=lambda t, z: (floor,)
        )
