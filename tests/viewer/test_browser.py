"""The offline HTML replay in a real browser: headless Chromium (Debian's
``chromium``, installed by the ``chromium`` fixture when missing) with name
resolution switched off, pictured at two animation times."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import chromium_processes
from PIL import Image

import usm_dyn
from usm_dyn.experiments.registry import get_scenario
from usm_dyn.simulation.result import SimulationResult
from usm_dyn.viewer.meshcat_viewer import export_html
from usm_dyn.viewer.screenshot import rendered_dom, screenshot

#: Chromium is counted machine-wide (no process may be left): one test worker runs them all.
pytestmark = pytest.mark.xdist_group("chromium")


@pytest.fixture(autouse=True)
def no_chromium_left():
    """After every test, passed or failed, no Chromium process of ours is alive."""
    yield
    assert chromium_processes() == []


@pytest.fixture(scope="module")
def moving_run():
    """A 3 s passive run (it rolls back and glides) with a made-up thrust
    signal, so that the arrows have something to draw."""
    usm = usm_dyn.load("thesis")
    run = usm_dyn.simulate(usm, get_scenario("passive").initial_state(usm), 3.0, dt_out=0.02)
    u_T = 15.0 * np.sin(np.outer(run.t, np.arange(1, usm.n_thrusters + 1)))
    return SimulationResult(run.t, run.x, run.layout, {**run.meta, "scenario": "passive"}, {"u_T": u_T})


@pytest.fixture(scope="module")
def replay_html(moving_run, tmp_path_factory):
    return export_html(moving_run, tmp_path_factory.mktemp("browser") / "replay.html")


def _moved(early: np.ndarray, late: np.ndarray) -> float:
    """Share of the pixels that changed clearly between two pictures."""
    return float((np.abs(early - late).max(axis=2) > 40).mean())


def _pixels(path) -> np.ndarray:
    return np.asarray(Image.open(path).convert("RGB"), dtype=int)


def _robot_drawn(image: np.ndarray) -> bool:
    """The background is a grey gradient and a browser's error page is white,
    grey and blue; the robot's orange link and yellow thrust arrows are the
    only warm pixels (about 0.2 % of the picture at the least)."""
    red, blue = image[..., 0], image[..., 2]
    return ((red > 150) & (red - blue > 100)).mean() > 0.001


def test_the_replay_draws_the_robot_and_moves_it(chromium, replay_html, tmp_path):
    early = _pixels(screenshot(replay_html, tmp_path / "early.png", t=0.1, size=(640, 480)))
    late = _pixels(screenshot(replay_html, tmp_path / "late.png", t=3.0, size=(640, 480)))
    for image in (early, late):
        assert image.shape == (480, 640, 3)
        assert len(np.unique(image.reshape(-1, 3), axis=0)) > 50  # not one flat colour
        assert _robot_drawn(image)
    assert _moved(early, late) > 0.005  # the robot has moved between the two times


def test_the_replay_opens_paused_at_the_time_in_its_address(chromium, replay_html):
    assert 'data-usm-time="2.5"' in rendered_dom(replay_html, t=2.5)


def test_the_served_replay_draws_the_robot_and_moves_it(chromium, moving_run, tmp_path, viewers):
    """``usm view``'s server, pictured at two times of the replay, compared as
    the offline page's pictures are."""
    from usm_dyn.viewer.meshcat_viewer import replay
    from usm_dyn.viewer.screenshot import screenshot_url

    server = viewers(replay(moving_run, open_browser=False))
    early, late = (
        _pixels(screenshot_url(f"{server.url}#t={t}", tmp_path / f"served{t}.png", size=(640, 480))) for t in (0.1, 3.0)
    )
    assert _robot_drawn(early) and _robot_drawn(late)
    assert _moved(early, late) > 0.005


def test_a_chromium_that_overruns_its_time_is_ended_with_its_helpers(chromium, replay_html, tmp_path):
    from usm_dyn.errors import ViewerError

    with pytest.raises(ViewerError, match="did not finish within"):
        screenshot(replay_html, tmp_path / "late.png", t=1.0, timeout=0.5)
    assert chromium_processes() == []
