"""Every bad input raises a UsmError subclass whose message says what was expected."""

from __future__ import annotations

import numpy as np
import pytest

import usm_dyn
from usm_dyn.experiments.registry import get_scenario
from usm_dyn.plant.parameters import data_dir


@pytest.fixture(scope="module")
def x0(thesis):
    return get_scenario("passive").initial_state(thesis)


def test_every_error_is_a_usm_error():
    for cls in (
        usm_dyn.StateError,
        usm_dyn.ParameterError,
        usm_dyn.VariantError,
        usm_dyn.ModelError,
        usm_dyn.NonFiniteError,
        usm_dyn.ResultFileError,
    ):
        assert issubclass(cls, usm_dyn.UsmError)


def test_wrong_state_length(thesis, x0):
    with pytest.raises(usm_dyn.StateError, match=r"length 29, got shape \(28,\)"):
        thesis.mass_matrix(x0[:-1])
    with pytest.raises(usm_dyn.StateError, match=r"state 0 of the batch: .*length 29, got shape \(28,\)"):
        thesis.forward_dynamics(np.zeros((2, 28)))  # a batch of two too-short states
    with pytest.raises(usm_dyn.StateError, match=r"length 29, got shape \(2, 3, 29\)"):
        thesis.forward_dynamics(np.zeros((2, 3, 29)))  # a batch has one leading axis


def test_non_finite_state(thesis, x0):
    x = x0.copy()
    x[-3] = np.nan
    with pytest.raises(usm_dyn.StateError, match=r"finite values, got \[nan\] at indices \[26\]"):
        thesis.damping(x)
    x[-3] = np.inf
    with pytest.raises(usm_dyn.StateError, match="finite"):
        usm_dyn.simulate(thesis, x, 1.0)


def test_quaternion_far_from_unit(thesis, x0):
    x = x0.copy()
    x[3:7] *= 1.01
    with pytest.raises(usm_dyn.StateError, match=r"unit norm.*\|p\| = 1.01"):
        thesis.coriolis(x)


def test_unknown_variant():
    with pytest.raises(usm_dyn.VariantError, match=r"unknown variant 'snake'; expected one of \['gripper', 'thesis'\]"):
        usm_dyn.load("snake")


def test_urdf_without_the_links_the_parameters_name(tmp_path):
    text = (data_dir() / "usm_thesis.urdf").read_text().replace('"link_3"', '"link_three"')
    bad = tmp_path / "renamed.urdf"
    bad.write_text(text)
    with pytest.raises(usm_dyn.ModelError, match=r"lacks links \['link_3'\]"):
        usm_dyn.load("thesis", urdf=bad)


def test_urdf_whose_link_disagrees_with_its_kind(tmp_path):
    text = (
        (data_dir() / "usm_thesis.urdf").read_text().replace('<mass value="31.41592653589793"/>', '<mass value="30"/>')
    )
    bad = tmp_path / "heavy.urdf"
    bad.write_text(text)
    with pytest.raises(usm_dyn.ModelError, match="link_4 should be a kind-M link"):
        usm_dyn.load("thesis", urdf=bad)


def test_urdf_of_another_variant(tmp_path):
    with pytest.raises(usm_dyn.ModelError, match="9 joints, chain 'LSLSMSLSL' needs 8"):
        usm_dyn.load("thesis", urdf=data_dir() / "usm_gripper.urdf")


def test_missing_or_broken_urdf(tmp_path):
    with pytest.raises(usm_dyn.ModelError, match="cannot read URDF"):
        usm_dyn.load("thesis", urdf=tmp_path / "none.urdf")
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(usm_dyn.ModelError, match="cannot load URDF|cannot parse URDF"):
        usm_dyn.load("thesis", urdf=broken)


def test_bad_theta_and_current():
    with pytest.raises(usm_dyn.ParameterError, match=r"theta \[C_d1, C_d4, C_dC, C_dL\]: expected 4 numbers, got 3"):
        usm_dyn.load("thesis", theta=[0.1, 0.2, 0.3])
    with pytest.raises(usm_dyn.ParameterError, match=r"C_dC: expected a number >= 0, got -0.5"):
        usm_dyn.load("thesis", theta=[0.1, 0.2, -0.5, 0.1])
    with pytest.raises(usm_dyn.ParameterError, match="current: expected finite numbers"):
        usm_dyn.load("thesis", current=[0, np.nan, 0])


def test_bad_chain():
    with pytest.raises(usm_dyn.ParameterError, match="3 links need 2 joint axes, got 1"):
        usm_dyn.from_chain(("LSL", "y"))
    with pytest.raises(usm_dyn.ParameterError, match=r"unknown link kinds \['Q'\]"):
        usm_dyn.from_chain(("LQ", "y"))
    with pytest.raises(usm_dyn.ParameterError, match="joint axes must be x, y or z"):
        usm_dyn.from_chain(("LL", "w"))


def test_bad_link_index_is_not_an_index_error(thesis, x0):
    for i in (9, -1, 1.5, True):
        with pytest.raises(usm_dyn.StateError, match=r"link index: expected an integer in 0..8"):
            thesis.link_jacobian(x0, i)


def test_bad_inputs(thesis, x0):
    with pytest.raises(usm_dyn.StateError, match="u_T: expected 10 thruster inputs"):
        thesis.forward_dynamics(x0, np.zeros(9), np.zeros(8))
    with pytest.raises(usm_dyn.StateError, match="u_J: expected 8 joint torques"):
        thesis.state_derivative(x0, np.zeros(10), np.zeros(7))
    with pytest.raises(usm_dyn.StateError, match="h_ee: expected end-effector wrench"):
        thesis.forward_dynamics(x0, h_ee=[1, 2, 3])
    with pytest.raises(usm_dyn.StateError, match="inputs"):
        usm_dyn.simulate(thesis, x0, 1.0, inputs=lambda t, x: np.zeros(10))
    with pytest.raises(usm_dyn.StateError, match="u_T"):
        usm_dyn.simulate(thesis, x0, 1.0, inputs=lambda t, x: (np.zeros(3), np.zeros(8)))


def test_bad_solver_options(thesis, x0):
    with pytest.raises(usm_dyn.ParameterError, match="method: expected one of"):
        usm_dyn.simulate(thesis, x0, 1.0, method="Euler")
    with pytest.raises(usm_dyn.ParameterError, match=r"t_final \[s\]: expected a number > 0"):
        usm_dyn.simulate(thesis, x0, -1.0)
    with pytest.raises(usm_dyn.ParameterError, match="rtol"):
        usm_dyn.simulate(thesis, x0, 1.0, rtol=0)


def test_missing_or_corrupt_result_file(tmp_path):
    with pytest.raises(usm_dyn.ResultFileError, match="no result file"):
        usm_dyn.load_result(tmp_path / "none.npz")
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(usm_dyn.ResultFileError, match="not a .npz archive|not a readable .npz"):
        usm_dyn.load_result(corrupt)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, a=np.zeros(3))
    with pytest.raises(usm_dyn.ResultFileError, match=r"lacks \['t', 'x', 'meta'\]"):
        usm_dyn.load_result(foreign)


@pytest.fixture
def good_toml():
    from usm_dyn.plant.parameters import data_dir

    return (data_dir() / "usm_params.toml").read_text()


@pytest.mark.parametrize(
    "edit, where",
    [
        (lambda t: None, "not found"),
        (lambda t: "rho = [1,", "cannot read parameter file"),
        (lambda t: t.replace("[environment]", "[environs]"), "lacks the tables ['[environment]']"),
        (lambda t: t.replace("rho = 1000.0", "rho = -1000.0"), "[environment] rho: expected a number > 0"),
        (lambda t: t.replace("rho = 1000.0", 'rho = "water"'), "[environment] rho: expected a finite number"),
        (lambda t: t.replace("rho = 1000.0", "rho = 1000.0\nrhoo = 3.0"), "[environment] has unknown fields ['rhoo']"),
        (lambda t: t.replace("C_dL = 0.1 ", "# C_dL = 0.1 "), "[hydrodynamics] lacks the fields ['C_dL']"),
        (
            lambda t: t.replace("direction = [0.0, 1.0, 0.0]", "direction = [0.0, 2.0, 0.0]", 1),
            "[link_kinds.L.thrusters[0]] thruster direction: expected a unit vector",
        ),
        (lambda t: t.replace("length = 0.75", "length = 0.0", 1), "[link_kinds.L] link kind 'L' length"),
        (lambda t: t.replace('links = "LSLSMSLSL"', 'links = "LSLQMSLSL"', 1), "unknown link kinds ['Q']"),
    ],
    ids=[
        "missing",
        "malformed",
        "no-table",
        "negative",
        "string",
        "unknown-field",
        "incomplete",
        "thruster",
        "zero-length",
        "unknown-kind",
    ],
)
def test_bad_parameter_files_name_the_file_and_the_field(tmp_path, good_toml, edit, where):
    from usm_dyn.errors import ParameterError, ParameterFileError
    from usm_dyn.plant.parameters import load_parameters

    path = tmp_path / "params.toml"
    text = edit(good_toml)
    if text is not None:
        path.write_text(text)
    with pytest.raises(ParameterFileError) as info:
        load_parameters(path)
    assert isinstance(info.value, ParameterError) and str(path) in str(info.value) and where in str(info.value)


def test_a_custom_parameter_file_is_used(tmp_path, good_toml, rng):
    """A denser sea, written to a copy: the drag, proportional to rho (spec §3),
    follows the file, and so does the parameter digest."""
    from conftest import random_state

    from usm_dyn.plant.parameters import load_parameters

    path = tmp_path / "params.toml"
    path.write_text(good_toml.replace("rho = 1000.0", "rho = 1025.0"))
    params = load_parameters(path)
    assert params.environment.rho == 1025.0 and params.source == str(path)
    assert params.digest() != load_parameters().digest()
    sea, lake = usm_dyn.load("thesis", params=params), usm_dyn.load("thesis")
    x = random_state(lake, rng)
    np.testing.assert_allclose(sea.damping(x), 1.025 * lake.damping(x), rtol=1e-12)
