"""The URDF files against their generator, the spec's table, Pinocchio and yourdfpy."""

from __future__ import annotations

import io

import numpy as np
import pinocchio as pin
import pytest
import yourdfpy

import usm_dyn
from usm_dyn.plant.parameters import ChainSpec, data_dir, load_parameters
from usm_dyn.plant.urdf import urdf_xml, variant_urdfs


def test_regression_guard_committed_urdfs_equal_the_generator():
    """A regression guard: the committed files are what the generator writes.
    The URDF's content is checked independently by the spec table and the
    cylinder-plus-rod inertias below and by MuJoCo's engine (test_mujoco.py)."""
    for name, text in variant_urdfs().items():
        assert (data_dir() / name).read_text() == text, f"{name} is stale: run `make urdf`"


def test_thesis_variant_matches_spec_table(thesis):
    # Spec §2 and thesis 3.1: 9 links, 8 joints, 4.08 m, 126.06 kg, 10 thrusters.
    assert thesis.n_links == 9
    assert thesis.n_joints == 8
    assert thesis.nv == 14
    assert thesis.n_thrusters == 10
    assert sum(k.length for k in thesis.kinds) == pytest.approx(4.08, abs=1e-12)
    data = thesis.pin_model.createData()
    total_mass = pin.computeTotalMass(thesis.pin_model, data)
    assert total_mass == pytest.approx(126.06, abs=0.005)
    assert thesis.chain.links == "LSLSMSLSL"
    assert thesis.chain.joint_axes == "yzyzzyzy"


def test_gripper_variant_adds_an_x_joint(gripper):
    assert (gripper.n_links, gripper.n_joints, gripper.nv, gripper.n_thrusters) == (10, 9, 15, 10)
    assert gripper.chain.joint_axes[-1] == "x"


def test_link_masses_are_neutrally_buoyant_cylinders():
    params = load_parameters()
    rho = params.environment.rho
    for name in "LM":
        k = params.link_kinds[name]
        assert k.mass == pytest.approx(rho * np.pi * k.radius**2 * k.length, rel=1e-15)


@pytest.mark.parametrize("variant", ["thesis", "gripper"])
def test_inertias_are_cylinder_plus_ballast_rod(variant):
    """Spec §2 builds each link from a uniform cylinder (m/2) and a thin rod (m/2)
    along y = 0, z = -r. Compose that with Pinocchio's own inertia algebra and
    compare with what Pinocchio read from the URDF."""
    usm = usm_dyn.load(variant)
    along_x = pin.SE3(pin.utils.rpyToMatrix(0, np.pi / 2, 0), np.zeros(3))
    for i, kind in enumerate(usm.kinds):
        m, r, l = kind.mass, kind.radius, kind.length
        cyl = pin.SE3(np.eye(3), np.array([l / 2, 0, 0])).act(along_x.act(pin.Inertia.FromCylinder(m / 2, r, l)))
        rod = pin.SE3(np.eye(3), np.array([l / 2, 0, -r])).act(along_x.act(pin.Inertia.FromCylinder(m / 2, 0.0, l)))
        expected = cyl + rod
        got = usm.pin_model.inertias[int(usm._joint_ids[i])]
        assert got.mass == pytest.approx(m, rel=1e-14)
        np.testing.assert_allclose(got.lever, [l / 2, 0, -r / 2], atol=1e-15)
        np.testing.assert_allclose(got.inertia, expected.inertia, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("variant", ["thesis", "gripper"])
def test_urdf_loads_with_free_flyer_and_parses_with_yourdfpy(variant):
    params = load_parameters()
    spec = params.variants[variant]
    path = data_dir() / spec.urdf
    model = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
    assert model.joints[1].shortname() == "JointModelFreeFlyer"
    assert model.nq == 7 + spec.chain.n_joints and model.nv == 6 + spec.chain.n_joints
    robot = yourdfpy.URDF.load(str(path), load_meshes=False)
    assert len(robot.actuated_joints) == spec.chain.n_joints
    axes = [tuple(j.axis) for j in robot.actuated_joints]
    letters = "".join("xyz"[int(np.argmax(a))] for a in axes)
    assert letters == spec.chain.joint_axes
    # Joint i sits at x = l_{i-1} of link i-1 (spec §1).
    for i, joint in enumerate(robot.actuated_joints, start=1):
        assert joint.origin[0, 3] == pytest.approx(params.link_kinds[spec.chain.links[i - 1]].length)


def test_generator_builds_other_chains_in_one_call():
    one = usm_dyn.from_chain(("L", ""))
    assert (one.n_links, one.nv, one.n_thrusters) == (1, 6, 2)
    long = usm_dyn.from_chain(ChainSpec("LS" * 10 + "L", "yz" * 10))
    assert (long.n_links, long.n_joints) == (21, 20)
    robot = yourdfpy.URDF.load(io.BytesIO(urdf_xml(ChainSpec("MSM", "zy")).encode()), load_meshes=False)
    assert {"link_0", "link_1", "link_2", "ee"} <= set(robot.link_map)


def test_thruster_data_from_the_spec(thesis):
    # L links: two thrusters at [l/2, 0, 0] along +y, +z; M: two surge at y = +-0.15 (spec §2).
    L, M = thesis.params.link_kinds["L"], thesis.params.link_kinds["M"]
    assert [t.direction for t in L.thrusters] == [(0, 1, 0), (0, 0, 1)]
    assert all(t.point == (L.length / 2, 0, 0) for t in L.thrusters)
    assert [t.point for t in M.thrusters] == [(0, 0.15, 0), (0, -0.15, 0)]
    assert all(t.direction == (1, 0, 0) for t in M.thrusters)
    # Column order: by link tail -> head, table order within a link.
    assert thesis._thruster_links.tolist() == [0, 0, 2, 2, 4, 4, 6, 6, 8, 8]
