"""The command line's help: complete and consistent, and documented in the README and the guide."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

import usm_dyn.cli as cli
from usm_dyn.cli.parser import build_parser
from usm_dyn.experiments.registry import SCENARIOS

COMMANDS = {"simulate", "view", "report", "scenarios", "urdf", "codegen", "sweep", "cache"}
ROOT = Path(__file__).resolve().parents[2]
#: Where a reader learns the commands: the README and the site's written pages.
DOCUMENTATION = (
    ROOT / "README.md",
    ROOT / "docs" / "getting-started.md",
    *sorted((ROOT / "docs" / "guide").glob("*.md")),
)


def _commands() -> dict[str, argparse.ArgumentParser]:
    (sub,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def test_every_command_has_a_summary_a_description_and_a_help_per_option():
    commands = _commands()
    assert set(commands) == COMMANDS
    top = build_parser().format_help()
    for name, parser in commands.items():
        assert name in top
        assert parser.description and parser.description[0].isupper(), name
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            where = f"usm {name} {'/'.join(action.option_strings) or action.dest}"
            assert action.help and action.help[0].islower() and not action.help.endswith("."), where
            if action.option_strings and action.nargs != 0 and action.choices is None:
                # A metavar says what to give (SECONDS, FILE, ...), not argparse's echo of the option name.
                assert action.metavar, where


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_help_of_every_command_prints_and_exits_cleanly(name, capsys):
    with pytest.raises(SystemExit) as done:
        cli.main([name, "--help"])
    assert done.value.code == 0
    assert capsys.readouterr().out.startswith(f"usage: usm {name}")


def test_the_help_names_every_scenario_and_controller():
    text = _commands()["simulate"].format_help().replace("\n", " ")
    text = " ".join(text.split())
    for scenario in SCENARIOS.values():
        assert scenario.name in text
        for controller in scenario.controllers:
            assert controller in text
        if scenario.default_controller:
            assert f"default {scenario.default_controller}" in text


def test_the_documentation_shows_every_command():
    text = "\n".join(path.read_text() for path in DOCUMENTATION)
    for name in COMMANDS:
        assert f"usm {name}" in text, name


def test_debug_is_accepted_before_and_after_the_command(tmp_path, capsys):
    missing = str(tmp_path / "missing.npz")
    for argv in (["--debug", "view", missing], ["view", missing, "--debug"]):
        with pytest.raises(cli.UsmError, match="no result file"):
            cli.main(argv)
    assert cli.main(["view", missing]) == 2
    assert capsys.readouterr().err.startswith("error: no result file")
