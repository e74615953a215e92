"""One declaration per concept: everything derived from it agrees with it (after python-control's ``kwargs_test``)."""

from __future__ import annotations

import io
from contextlib import redirect_stdout

import pytest

from usm_dyn.cli.parser import build_parser
from usm_dyn.codegen.generators.groups import GROUPS, INTERACTION_LOOPS, LOOPS
from usm_dyn.controllers.registry import GENERATED_LOOPS, MOTION, MOTION_CONTROLLERS, OUTER, OUTER_LOOPS, OUTER_NAMES
from usm_dyn.experiments.options import ALL, OPTIONS, RunOptions
from usm_dyn.experiments.registry import SCENARIOS
from usm_dyn.experiments.runs import run_scenario
from usm_dyn.experiments.sweep.vary import PARAMETERS


def _help(*argv) -> str:
    out = io.StringIO()
    with redirect_stdout(out), pytest.raises(SystemExit):
        build_parser().parse_args([*argv, "--help"])
    return " ".join(out.getvalue().split())


def test_every_option_has_its_flag_and_its_default_in_the_help_and_varies_as_declared():
    simulate, sweep = _help("simulate"), _help("sweep", "thesis-motion")
    for name, option in OPTIONS.items():
        if option.kind == "mapping":  # the Python API's (a gains dataclass's fields)
            continue
        flag = option.flag_of(name)
        assert flag in simulate, f"{flag} is not in `usm simulate --help`"
        assert ("--run-seed" if name == "seed" else flag) in sweep, f"{flag} is not in `usm sweep --help`"
        assert f"(default: {option.default})" in simulate, f"{flag}: its default is not in the help"
        if option.vary is not None:  # else it is declared not to vary
            assert PARAMETERS[option.vary].option == name and option.vary in sweep
    assert set(PARAMETERS) == {o.vary for o in OPTIONS.values() if o.vary is not None}
    assert list(RunOptions().to_dict()) == list(OPTIONS)


def test_every_scenario_an_option_names_is_registered_and_every_scenario_takes_the_common_ones():
    assert set(ALL) == set(SCENARIOS)
    for name, option in OPTIONS.items():
        assert set(option.scenarios) <= set(SCENARIOS), name
        if option.controllers is not None:
            known = {c for sc in SCENARIOS.values() for c in sc.controllers}
            assert set(option.controllers) <= known, name


def test_the_registry_is_the_one_list_of_controllers():
    """The scenarios' controllers, the generated loops and the CLI help all come from it."""
    assert SCENARIOS["thesis-motion"].controllers == tuple(c.name for c in MOTION)
    assert SCENARIOS["thesis-valve"].controllers == ("aidc", *OUTER_NAMES)
    assert LOOPS == GENERATED_LOOPS == {c.loop: c.name for c in MOTION if c.generated}
    for loop in LOOPS:
        assert loop in GROUPS and f"{loop}_jacobian" in GROUPS
    supervised = {f"{c.key}_supervised" for c in OUTER}
    assert set(OUTER_LOOPS) == {c.key for c in OUTER} | supervised
    assert {outer for _, outer, _ in INTERACTION_LOOPS.values()} == {None, *OUTER_LOOPS}
    assert {contact for _, outer, contact in INTERACTION_LOOPS.values() if outer in supervised} == {"grasp"}
    assert all(loop in _help("codegen") for loop in LOOPS)
    simulate = _help("simulate")
    assert all(c.name in simulate for c in MOTION)


@pytest.mark.parametrize(
    "scenario, controller",
    [*(("thesis-motion", c) for c in MOTION_CONTROLLERS), *(("thesis-valve", c) for c in ("aidc", *OUTER_NAMES))],
)
def test_every_registered_controller_runs_in_its_scenario(scenario, controller):
    result = run_scenario(scenario, RunOptions(controller=controller, t_final=0.05, dt_out=0.05))
    assert result.t[-1] == 0.05 and result.meta["scenario"] == scenario
    ran = result.meta["outer_loop"]["name"] if controller in OUTER_NAMES else result.meta["controller"]["name"]
    assert ran == controller
