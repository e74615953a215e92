"""The progress bar: drawn on a terminal only, never when output is piped or with --quiet."""

from __future__ import annotations

import io

import pytest

from usm_dyn.cli import main
from usm_dyn.simulation import progress
from usm_dyn.simulation.progress import RunProgress


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_bar_shows_simulated_time_wall_time_and_eta_on_a_terminal():
    out = Terminal()
    with RunProgress(10.0, "aidc", stream=out, delay=0.0) as bar:
        for t in (1.0, 0.5, 4.0, 3.0, 5.0):  # only progress counts
            bar.update(t)
        assert bar._bar.n == pytest.approx(5.0)
    text = out.getvalue()
    assert "aidc" in text and "s simulated" in text and "ETA" in text and "wall" in text


def test_bar_is_absent_when_the_stream_is_not_a_terminal():
    out = io.StringIO()
    with RunProgress(10.0, stream=out, delay=0.0) as bar:
        bar.update(5.0)
    assert out.getvalue() == ""


@pytest.mark.parametrize(
    "stream, quiet, shown", [(Terminal, False, True), (io.StringIO, False, False), (Terminal, True, False)]
)
def test_cli_draws_the_bar_only_on_a_terminal_and_not_with_quiet(monkeypatch, capsys, tmp_path, stream, quiet, shown):
    err = stream()
    monkeypatch.setattr(progress, "DELAY", 0.0)
    monkeypatch.setattr(progress.sys, "stderr", err)
    argv = ["simulate", "passive", "--t-final", "0.2"] + (["--quiet"] if quiet else [])
    assert main(argv) == 0
    assert ("s simulated" in err.getvalue()) is shown
    assert "simulated passive" in capsys.readouterr().out  # the one-line summary is always printed
