"""casadi model, generated C and the compiled backend.

References: Pinocchio (kinematics, Jacobian time variation), the numpy
backend (itself tested against Pinocchio, finite differences and spec-literal
formulas in test_dynamics_terms), and the Python controller for the AIDC step.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from conftest import random_state

import usm_dyn
from usm_dyn.codegen.build import cache_key, generate
from usm_dyn.codegen.generators.groups import build_functions
from usm_dyn.codegen.generators.symbolic import SymbolicUsm
from usm_dyn.controllers.loop.closed_loop import ClosedLoop
from usm_dyn.controllers.loop.reference import StepReference
from usm_dyn.experiments import c_example as reference
from usm_dyn.experiments.thesis_motion import THESIS_TARGET, make_controller
from usm_dyn.plant.contact import Valve
from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints
from usm_dyn.simulation.observers import RunObserver

CHAIN20 = ("LS" * 10, "yz" * 9 + "y")  # a generated 20-link chain
EXAMPLE = Path(__file__).resolve().parents[2] / "codegen" / "example"


def close(a, b, rtol):
    """``max|a - b| <= rtol * max(1, max|b|)``, with the numbers in the message."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    assert a.size == b.size, f"sizes {a.shape} and {b.shape}"
    a = a.reshape(b.shape)  # casadi returns vectors as (n, 1)
    err, scale = np.max(np.abs(a - b)), max(1.0, np.max(np.abs(b)))
    assert err <= rtol * scale, f"max error {err:.3e} against scale {scale:.3e}"


@pytest.fixture(scope="module")
def compiled():
    return usm_dyn.load("thesis", backend="compiled")


@pytest.fixture(scope="module", params=["thesis", "gripper", "chain20"])
def model(request):
    current = [0.2, -0.1, 0.05]
    if request.param == "chain20":
        return usm_dyn.from_chain(CHAIN20, current=current)
    return usm_dyn.load(request.param, current=current)


@pytest.fixture(scope="module")
def functions(model):
    return {f.name().split("_", 2)[2]: f for f in build_functions(model)}


def test_symbolic_kinematics_match_pinocchio(model, rng):
    sym = SymbolicUsm(model)
    x_s, w_s = ca.SX.sym("x", sym.nx), ca.SX.sym("w", sym.nv)
    kin = sym.kinematics(x_s)
    _, A = sym.link_motion(kin, w_s)
    f = ca.Function("k", [x_s, w_s], kin.R + kin.nu + A)
    m, d = model.pin_model, model.pin_model.createData()
    n = model.n_links
    for _ in range(3):
        x, w = random_state(model, rng), rng.normal(size=model.nv)
        out = [np.array(v) for v in f(x, w)]
        q, v = model.layout.to_pinocchio(x)
        pin.forwardKinematics(m, d, q, v)
        pin.computeJointJacobiansTimeVariation(m, d, q, v)
        for i, j in enumerate(model.link_joint_ids):
            j = int(j)
            close(out[i], d.oMi[j].rotation, 1e-12)
            close(out[n + i][:, 0], d.v[j].vector, 1e-12)
            close(out[2 * n + i][:, 0], pin.getJointJacobianTimeVariation(m, d, j, pin.LOCAL) @ w, 1e-11)


def test_symbolic_terms_match_numpy_backend(model, functions, rng):
    u = model
    for _ in range(3):
        x, zr, zrd = random_state(u, rng), rng.normal(size=u.nv), rng.normal(size=u.nv)
        uT, uJ, h = rng.normal(size=u.n_thrusters), rng.normal(size=u.n_joints), rng.normal(size=6)
        close(functions["phi"](x, zr, u.current), u.drag_regressor(x, zr), 1e-10)
        M, Czr, Dzr, g, B = functions["eom"](x, zr, u.theta, u.current)
        close(M, u.mass_matrix(x), 1e-10)
        close(Czr, u.coriolis_matrix(x) @ zr, 1e-10)
        close(Dzr, u.damping(x, zr), 1e-10)
        close(g, u.restoring(x), 1e-10)
        close(B, u.thrust_matrix(x), 1e-10)
        close(functions["coriolis_matrix"](x), u.coriolis_matrix(x), 1e-10)
        close(functions["inverse_dynamics"](x, zr, zrd), u.inverse_dynamics(x, zr, zrd), 1e-10)
        close(functions["forward_dynamics"](x, uT, uJ, h, u.theta, u.current), u.forward_dynamics(x, uT, uJ, h), 1e-10)
        close(
            functions["state_derivative"](x, uT, uJ, h, 0.7, u.theta, u.current),
            u.state_derivative(x, uT, uJ, h, gamma=0.7),
            1e-10,
        )


def test_rigid_mass_matrix_matches_crba_without_added_mass(rng):
    """The symbolic CRBA-free M (a Jacobian of the inverse dynamics) against pin.crba."""
    usm = usm_dyn.load("thesis")
    sym = SymbolicUsm(usm)
    sym.links = [dataclasses.replace(link, added=None) for link in sym.links]
    x_s, a_s = ca.SX.sym("x", sym.nx), ca.SX.sym("a", sym.nv)
    M = ca.Function("M", [x_s], [ca.jacobian(sym.inverse_dynamics(x_s, ca.SX.zeros(sym.nv), a_s), a_s)])
    x = random_state(usm, rng)
    q, _ = usm.layout.to_pinocchio(x)
    crba = pin.crba(usm.pin_model, usm.pin_model.createData(), q)
    close(M(x), np.triu(crba) + np.triu(crba, 1).T, 1e-12)


def test_compiled_backend_matches_numpy(compiled, rng):
    current = [0.1, 0.2, -0.1]
    plain, fast = (
        usm_dyn.load("thesis", theta=[0.3, 0.2, 0.6, 0.4], current=current),
        compiled.replace(theta=[0.3, 0.2, 0.6, 0.4], current=current),
    )
    assert fast.backend == "compiled" and fast.library is compiled.library
    for _ in range(3):
        x, zr, zrd = random_state(plain, rng), rng.normal(size=plain.nv), rng.normal(size=plain.nv)
        uT, uJ, h = rng.normal(size=plain.n_thrusters), rng.normal(size=plain.n_joints), rng.normal(size=6)
        for name in (
            "mass_matrix",
            "coriolis",
            "coriolis_matrix",
            "restoring",
            "thrust_matrix",
            "damping",
            "drag_regressor",
        ):
            close(getattr(fast, name)(x), getattr(plain, name)(x), 1e-9)
        close(fast.damping(x, zr), plain.damping(x, zr), 1e-9)
        close(fast.drag_regressor(x, zr), plain.drag_regressor(x, zr), 1e-9)
        close(fast.inverse_dynamics(x, zr, zrd), plain.inverse_dynamics(x, zr, zrd), 1e-9)
        close(fast.forward_dynamics(x, uT, uJ, h), plain.forward_dynamics(x, uT, uJ, h), 1e-9)
        close(fast.state_derivative(x, uT, uJ, h), plain.state_derivative(x, uT, uJ, h), 1e-9)


def test_compiled_inputs_are_validated(compiled, rng):
    x = random_state(compiled, rng)
    with pytest.raises(usm_dyn.StateError, match="zeta_r"):
        compiled.damping(x, [1.0])
    with pytest.raises(usm_dyn.StateError, match="unit norm"):
        compiled.mass_matrix(np.where(np.arange(x.size) == 3, 2.0, x))
    with pytest.raises(usm_dyn.StateError, match="u_T"):
        compiled.forward_dynamics(x, [1.0, 2.0])
    with pytest.raises(usm_dyn.ParameterError, match="backend"):
        usm_dyn.load("thesis", backend="cuda")


def _outputs_by_name(function, values) -> dict:
    """The outputs of a compiled call by name; every declared output must be there."""
    names = [name for name, _, _ in function.outputs]
    assert len(values) == len(names), (names, len(values))
    return dict(zip(names, values))


def test_aidc_step_matches_the_python_controller(compiled):
    """The generated step (errors, law, allocation) against AIDC + ThrustAllocation."""
    step = compiled.library.function("aidc_step")
    cases = [c for c in reference.cases(usm_dyn.load("thesis"), n=2, seed=7) if c["function"] == "aidc_step"]
    assert len(cases) == 2
    for case in cases:
        got = _outputs_by_name(step, step(*[v for _, v in case["inputs"]]))
        want = dict(case["outputs"])
        assert set(want) <= set(got), sorted(set(want) - set(got))
        for name, value in want.items():
            close(got[name], value, 1e-9)


def test_aidc_step_is_the_law_4_10_and_the_update_4_11_written_out(compiled, rng):
    """The generated AIDC step against (4.10)-(4.11) and (4.3) written out here,
    independently of ``tracking_errors`` and ``control_law``: the body-frame
    quaternion error from Pinocchio's quaternion product, the desired velocity
    in the actual frames, and ``zeta_r_dot`` by central differences of
    ``zeta_r`` along the motion of the plant and of the desired state."""
    usm, L = usm_dyn.load("thesis"), compiled.layout
    # spec §11's inertia-scaled derivative gain on too: K_D(q) = K_D + k_s M(q)
    g = dataclasses.replace(make_controller("aidc", usm).gains, k_s=3.0)
    K_theta_inv = np.linalg.inv(g.K_theta)
    x, x_d = random_state(usm, rng), random_state(usm, rng, speed=0.2)
    x_d[L.eta1] = x[L.eta1] + 0.1 * rng.normal(size=3)
    zeta_d_dot, theta_hat = 0.1 * rng.normal(size=usm.nv), rng.uniform(0, 1, 4)

    def quat(p):
        return pin.Quaternion(p[0], p[1], p[2], p[3])

    def errors(x, x_d):
        """(y_tilde (4.73), zeta_d_star) at one instant."""
        R, R_d = quat(x[L.p]).matrix(), quat(x_d[L.p]).matrix()
        eps_t = (quat(x[L.p]).inverse() * quat(x_d[L.p])).vec()
        y = np.concatenate([R.T @ (x_d[L.eta1] - x[L.eta1]), eps_t, x_d[L.q] - x[L.q]])
        z_d = x_d[L.zeta]
        return y, np.concatenate([R.T @ R_d @ z_d[:3], z_d[3:6], z_d[6:]])

    def zeta_r_at(h):
        """zeta_r after h seconds of the plant moving with zeta, the desired state with zeta_d and zeta_d_dot."""
        xh = x.copy()
        q_pin, v = L.to_pinocchio(x)
        xh = L.from_pinocchio(pin.integrate(usm.pin_model, q_pin, h * v), v)
        q_pin_d, v_d = L.to_pinocchio(x_d)
        xdh = L.from_pinocchio(pin.integrate(usm.pin_model, q_pin_d, h * v_d), v_d + h * zeta_d_dot)
        y, zds = errors(xh, xdh)
        return zds + g.Lambda @ y

    y, zeta_d_star = errors(x, x_d)
    s = zeta_d_star - x[L.zeta] + g.Lambda @ y  # (4.12)
    zeta_r = zeta_r_at(0.0)  # (4.14)
    h = 1e-6
    zeta_r_dot = (zeta_r_at(h) - zeta_r_at(-h)) / (2 * h)
    phi = usm.drag_regressor(x, zeta_r)
    tau = (
        (g.K_D + g.k_s * usm.mass_matrix(x)) @ s
        + g.K_P @ y
        + usm.mass_matrix(x) @ zeta_r_dot
        + usm.coriolis_matrix(x) @ zeta_r
        + usm.restoring(x)
        + phi @ theta_hat
    )  # (4.10)
    theta_hat_dot = K_theta_inv @ phi.T @ s  # (4.11)
    B = usm.thrust_matrix(x)
    u_T = np.linalg.pinv(B[:6]) @ tau[:6]  # (4.3)
    u_J = tau[6:] - B[6:] @ u_T

    step = compiled.library.function("aidc_step")
    inputs = {
        "x": x,
        "x_d": x_d,
        "zeta_d_dot": zeta_d_dot,
        "theta_hat": theta_hat,
        "current": np.zeros(3),
        "K_D": g.K_D,
        "K_P": g.K_P,
        "Lambda": g.Lambda,
        "k_s": g.k_s,
        "K_theta_inv": K_theta_inv,
        "theta_lower": np.full(4, -np.inf),
        "theta_upper": np.full(4, np.inf),
        "theta_width": np.ones(4),
    }
    assert [name for name, _, _ in step.inputs] == list(inputs)
    got = _outputs_by_name(step, step(*inputs.values()))
    close(got["s"], s, 1e-12)
    close(got["zeta_r"], zeta_r, 1e-12)
    close(got["tau_c"], np.concatenate([tau[:6], u_J]), 1e-6)  # zeta_r_dot by differences: 1e-6
    close(got["theta_hat_dot"], theta_hat_dot, 1e-9)
    close(got["u_T"], u_T, 1e-6)
    close(got["u_J"], u_J, 1e-6)


def test_regression_guard_the_harness_data_equal_the_numpy_backend():
    """A regression guard: the harness's data file, written by this code, equals
    what the numpy backend computes now. The quantities it holds are checked
    independently elsewhere: phi against the spec-literal drag
    (test_dynamics_terms.py) and the AIDC step against (4.10)-(4.11) written
    out (test_aidc_step_is_the_law_4_10_and_the_update_4_11_written_out)."""
    lines = reference.render(reference.cases(usm_dyn.load("thesis"))).splitlines()
    stored = (EXAMPLE / "reference_thesis.txt").read_text().splitlines()
    assert [ln.split()[:3] for ln in lines] == [ln.split()[:3] for ln in stored]
    for new, old in zip(lines, stored):
        if new.startswith(("in ", "out ")):
            close([float(v) for v in new.split()[3:]], [float(v) for v in old.split()[3:]], 1e-12)


def test_c_harness_passes(compiled, tmp_path):
    """The embedded example, built with -std=c99 -Wall -Wextra -Werror -pedantic at -O2
    (as `make example` and a user's cache build it: some warnings need the optimiser),
    reproduces the numpy reference values."""
    gen = Path(compiled.library.path).parent
    proc = subprocess.run(
        ["make", "-C", str(EXAMPLE), f"GEN={gen}", f"BUILD={tmp_path}", "OPT=-O2"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "6 of 6 cases passed" in proc.stdout


def test_the_suite_builds_in_its_own_cache(compiled, isolated_codegen_cache):
    from pathlib import Path

    assert Path(compiled.library.path).resolve().is_relative_to(isolated_codegen_cache.resolve())


def test_cache_key_tracks_parameters_and_urdf(tmp_path, rng):
    def entries():  # the libraries' entries (the binding's extension has one of its own; the build locks theirs)
        return [p.name for p in tmp_path.iterdir() if not p.name.startswith("fastcall-") and p.name != ".locks"]

    small = usm_dyn.from_chain(("LSL", "yz"), backend="compiled", cache_dir=tmp_path)
    assert entries() == []  # built on first use (or compile()), not by the constructor
    small.mass_matrix(random_state(small, rng))
    assert entries() == [cache_key(small)]
    again = usm_dyn.from_chain(("LSL", "yz"), backend="compiled", cache_dir=tmp_path)
    assert again.library.path == small.library.path and len(entries()) == 1

    # A parameter baked into the code (drag coefficients of the parameter file,
    # water density) gives a new key and a library with the new values.
    params = small.params
    for changed in (
        dataclasses.replace(params, hydro=params.hydro.with_theta([0.5, 0.1, 0.8, 0.1])),
        dataclasses.replace(params, environment=dataclasses.replace(params.environment, rho=1025.0)),
    ):
        other = usm_dyn.from_chain(("LSL", "yz"), params=changed, backend="compiled", cache_dir=tmp_path)
        assert cache_key(other) != cache_key(small)
        ref = usm_dyn.from_chain(("LSL", "yz"), params=changed)
        x = random_state(ref, rng)
        close(other.mass_matrix(x), ref.mass_matrix(x), 1e-9)
        close(other.forward_dynamics(x), ref.forward_dynamics(x), 1e-9)
    # The URDF text enters through its hash.
    edited = usm_dyn.UsmModel(small.urdf_text.replace("<robot", "<!-- edited -->\n<robot", 1), small.chain, params)
    assert cache_key(edited) != cache_key(small)
    assert len(entries()) == 3


def test_cache_key_tracks_the_generator_sources(tmp_path, monkeypatch):
    """A change to any generator source gives a new key: the sources are
    copied, one copy is edited, and the key is recomputed over the copies."""
    from usm_dyn.codegen import build

    usm = usm_dyn.from_chain(("LSL", "yz"))
    originals = build.generator_sources()
    assert {p.name for p in originals} >= {
        "symbolic.py",
        "aidc.py",
        "aidc_full.py",
        "projection.py",
        "hydrodynamics.py",
    }
    copies = []
    for i, path in enumerate(originals):
        copy = tmp_path / f"{i}_{path.name}"
        copy.write_bytes(path.read_bytes())
        copies.append(copy)
    key = cache_key(usm)
    monkeypatch.setattr(build, "generator_sources", lambda: copies)
    assert cache_key(usm) == key  # the same bytes, the same key
    for name in ("aidc_full.py", "force.py"):  # the complete AIDC's law, and a module deeper in the closure
        edited = next(c for c, o in zip(copies, originals) if o.name == name)
        before = edited.read_text()
        edited.write_text(before + "\n# edited\n")
        assert cache_key(usm) != key, name
        edited.write_text(before)


def test_the_key_sources_are_the_import_closure_of_the_generators():
    """The generators' closure, found by codegen, equals the one the layer test's own
    import reader finds from the same roots (every project import, lazy ones too)."""
    from import_graph import MODULES, imports_of

    from usm_dyn.codegen.generators.groups import GENERATOR_ROOTS, generator_modules

    todo = [m for m in MODULES if any(m == r or m.startswith(r + ".") for r in GENERATOR_ROOTS)]
    seen = set()
    while todo:
        name = todo.pop()
        if name not in seen:
            seen.add(name)
            todo += [t for t, _ in imports_of(name, MODULES[name])]
    assert set(generator_modules()) == seen
    assert "usm_dyn.controllers.motion.aidc_full" in seen and "usm_dyn.viewer.scene" not in seen


def test_missing_compiler_is_a_clear_error(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.raises(usm_dyn.CodegenError, match="apt-get install gcc"):
        usm_dyn.from_chain(("LSL", "yz"), backend="compiled", cache_dir=tmp_path)
    assert not list(tmp_path.iterdir())


def test_generated_sources_are_reproducible_and_documented(tmp_path):
    usm = usm_dyn.from_chain(("LSL", "yz"))
    first, second = generate(usm, tmp_path / "a"), generate(usm, tmp_path / "b")
    assert first == second
    for name in (first["source"], first["header"], "manifest.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    head = (tmp_path / "a" / first["source"]).read_text()[:400]
    assert "GENERATED" in head and "DO NOT EDIT" in head and "usm codegen" in head
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert manifest["casadi_version"] == ca.__version__ and manifest["pinocchio_version"] == pin.__version__
    assert manifest["urdf_sha256"] == hashlib.sha256(usm.urdf_text.encode()).hexdigest()
    assert manifest["params_sha256"] == usm.params.digest()
    phi = next(f for f in manifest["functions"] if f["name"].endswith("_phi"))
    assert [i["name"] for i in phi["inputs"]] == ["x", "zeta_r", "current"]
    assert phi["outputs"] == [{"name": "phi", "rows": usm.nv, "cols": 4}]


def _same_at_perturbed_states(num, comp, z0, times, scale, seed, contact_state=None, tol=1e-9):
    """The compiled loop's right-hand side and signals equal the numpy loop's
    (``tol``) at ``z0`` perturbed by ``scale`` normal noise, at each time (with
    what a run latched, ``contact_state``)."""
    rng = np.random.default_rng(seed)
    L = num.plant.layout
    num_run, comp_run = num.new_run(contact_state), comp.new_run(contact_state)
    assert num_run.compiled is None and comp_run.compiled is not None
    for t in times:
        z = z0 + scale * rng.standard_normal(z0.size)
        z[L.p] /= np.linalg.norm(z[L.p])
        z_dot, _, expected = num.evaluate(t, z, contact_state=contact_state)
        expected.update(num_run.signals(t, z))
        close(comp_run.rhs(t, z), z_dot, tol)
        got = comp_run.signals(t, z)
        assert sorted(got) == sorted(expected)
        for key in expected:
            close(got[key], expected[key], tol)


#: The robot of each compiled-loop check: AIDC on thesis (the CLI tests build
#: the same library), the others on a small chain that compiles quickly.
LOOP_ROBOTS = {
    "aidc": "thesis",
    "id": ("LSL", "yz"),
    "sta": ("LSL", "yz"),
    "nrac": ("LSL", "yz"),
    "aidc-full": ("LSL", "yz"),
}


def _loop_pair(name):
    loops = {}
    for backend in ("numpy", "compiled"):
        robot = LOOP_ROBOTS[name]
        plant = (
            usm_dyn.load(robot, backend=backend)
            if isinstance(robot, str)
            else usm_dyn.from_chain(robot, backend=backend)
        )
        loops[backend] = ClosedLoop(plant, make_controller(name, plant), StepReference(THESIS_TARGET, 0.0))
    return loops


@pytest.mark.parametrize("name", sorted(LOOP_ROBOTS))
def test_compiled_closed_loop_matches_numpy(name):
    """Each controller's generated loop (filter, IK with its jtimes
    derivative, the law, allocation, plant) against the Python loop on numpy,
    at perturbed states: the right-hand side and every recorded signal. The
    smooth laws also give the same run (fixed 1 ms RK23 steps, so that
    rounding cannot change step choices); STA's sgn turns rounding into
    different switching, so its runs are compared by the states alone."""
    loops = _loop_pair(name)
    num, comp = loops["numpy"], loops["compiled"]
    assert comp.compiled and not num.compiled
    x0 = state_with_ee_at(num.plant, thesis_initial_joints(num.plant))
    _same_at_perturbed_states(num, comp, num.initial_state(x0), (0.1, 0.7, 2.0), 0.05, seed=3)
    if name == "sta":
        return
    runs = {b: loop.run(x0, 0.3, method="RK23", fixed_step=1e-3, dt_out=0.05) for b, loop in loops.items()}
    a, b = runs["compiled"], runs["numpy"]
    assert np.max(np.abs(b.x[-1] - b.x[0])) > 1e-3  # the robot moved
    close(a.x, b.x, 1e-9)
    assert sorted(a.signals) == sorted(b.signals)
    for key in b.signals:
        close(a.signals[key], b.signals[key], 1e-9)


@pytest.mark.parametrize("allocation, tol", [("pinv", 1e-9), ("qp", 1e-8)])
def test_the_actuated_loop_equals_the_python_loop_through_the_limits_and_the_lags(allocation, tol):
    """Continuous control with spec §9's lagged, limited T200s is a generated loop too
    (``id_actuated_loop``, ``id_qp_actuated_loop``): right-hand side and signals as the Python
    loop's at perturbed states, and the same run at fixed 1 ms steps, while thrusters' commands
    pass their limits (the step's first second) and the law's states stop there (conditional
    integration). The QP's loop calls DAQP's C where the Python loop calls DAQP's binding: to
    DAQP's own tolerance (1e-8, as the sampled loop's)."""
    from usm_dyn.controllers.loop.allocation import ThrustAllocation
    from usm_dyn.plant.actuators import Actuators

    loops = {}
    for backend in ("numpy", "compiled"):
        plant = usm_dyn.from_chain(LOOP_ROBOTS["id"], backend=backend)
        loops[backend] = ClosedLoop(
            plant,
            make_controller("id", plant),
            StepReference(THESIS_TARGET, 0.0),
            actuators=Actuators.of(plant, "t200"),
            allocation=ThrustAllocation(method=allocation),
        )
    num, comp = loops["numpy"], loops["compiled"]
    assert comp.compiled and not num.compiled and comp.actuators.n_states > 0
    x0 = state_with_ee_at(num.plant, thesis_initial_joints(num.plant))
    z0 = num.initial_state(x0)
    num.layout.split(z0).actuators[:] = 30.0 * np.random.default_rng(5).standard_normal(comp.actuators.n_states)
    _same_at_perturbed_states(num, comp, z0, (0.1, 0.7), 0.05, seed=6, tol=tol)
    runs = {b: loop.run(x0, 0.3, method="RK23", fixed_step=1e-3, dt_out=0.05) for b, loop in loops.items()}
    a, b = runs["compiled"], runs["numpy"]
    assert b.signals["saturated"].any()  # the limits were in play
    assert np.max(np.abs(b.signals["u_T_cmd"] - b.signals["u_T"])) > 1.0  # and the lags
    close(a.x, b.x, tol)
    assert sorted(a.signals) == sorted(b.signals)
    for key in b.signals:
        close(a.signals[key], b.signals[key], tol)


def test_the_generated_complete_aidc_loop_serves_a_controller_with_a_wrong_model():
    """aidc-full reads its model only through the regressor (the plant's
    structure) and its initial estimate, so the plant's generated loop runs it
    when its model is wrong (spec §10): right-hand side and signals as the
    Python loop on numpy, whose controller evaluates the wrong model itself."""
    from usm_dyn.plant.model_error import ModelMismatch

    me = ModelMismatch(0.3, seed=1)
    loops = {}
    for backend in ("numpy", "compiled"):
        base = usm_dyn.from_chain(LOOP_ROBOTS["aidc-full"], backend=backend)
        plant, model = me.plant(base), me.controller_model(base)
        loops[backend] = ClosedLoop(plant, make_controller("aidc-full", model), StepReference(THESIS_TARGET, 0.0))
    num, comp = loops["numpy"], loops["compiled"]
    assert comp.compiled and not num.compiled
    x0 = state_with_ee_at(num.plant, thesis_initial_joints(num.plant))
    _same_at_perturbed_states(num, comp, num.initial_state(x0), (0.1, 0.7), 0.05, seed=4)


def test_the_generated_aidc_loop_takes_a_wrong_model_as_inputs_and_compiles_once():
    """AIDC's model enters its generated loop as inputs (``pi_model``, spec §10):
    the plant's loop runs a controller with a wrong model (right-hand side and
    signals as the Python loop on numpy, which evaluates the wrong model term by
    term), and a second draw compiles nothing."""
    from usm_dyn.controllers.motion.aidc import AIDC, AIDCGains
    from usm_dyn.plant.model_error import ModelMismatch

    def loop(backend, seed):
        base = usm_dyn.from_chain(LOOP_ROBOTS["id"], backend=backend)
        me = ModelMismatch(0.3, seed=seed)
        plant, model = me.plant(base), me.controller_model(base)
        return ClosedLoop(plant, AIDC(model, AIDCGains.thesis(model.n_joints)), StepReference(THESIS_TARGET, 0.0))

    num, comp = loop("numpy", 1), loop("compiled", 1)
    assert comp.compiled and not num.compiled
    x0 = state_with_ee_at(num.plant, thesis_initial_joints(num.plant))
    _same_at_perturbed_states(num, comp, num.initial_state(x0), (0.1, 0.7), 0.05, seed=4)
    other = loop("compiled", 2)
    group = comp.compile(progress=False).name
    # the suite's other workers share the cache: ask for this loop's entries, not for the cache's whole set
    assert other.plant.library_built(group)  # the first draw's library serves the second
    assert np.all(np.isfinite(other.compile(progress=False).rhs(0.1, other.initial_state(x0))))
    assert other.compile(progress=False)._lib.path == comp.compile(progress=False)._lib.path
    assert "library" not in other.controller.usm.__dict__  # the wrong model itself never compiled


def _interaction_pair(make_outer, stuck_time: float | None, reference):
    """Numpy and compiled loops of AIDC inside ``make_outer()`` on the spec §6
    valve and wall (small chain; the valve placed at its end-effector's start)."""
    from usm_dyn.controllers.motion.aidc import AIDC, DRAG_BOX, AIDCGains
    from usm_dyn.plant.contact import thesis_valve_contact

    loops = {}
    for backend in ("numpy", "compiled"):
        plant = usm_dyn.from_chain(LOOP_ROBOTS["id"], backend=backend)
        aidc = AIDC(plant, AIDCGains.thesis(plant.n_joints, projection=DRAG_BOX))
        contact = thesis_valve_contact(stuck_time)
        loops[backend] = ClosedLoop(
            plant, aidc, reference, outer=None if make_outer is None else make_outer(), contact=contact
        )
    return loops


def test_the_compiled_grasp_loop_equals_the_python_loop_through_a_loss_and_a_regrasp():
    """AIDC inside supervised impedance control on spec §12's grasp (small chain, the handle at
    the end-effector's start, a step of roll at 0.05 s) with a gripper fault at 0.4 s that may close
    again from 0.45 s, and a supervisor scaled to the small chain's wrench (threshold 2 mN, holds and
    approaches of 50 ms): the generated ``aidc_ic_supervised_grasp_loop`` and the Python loop on
    numpy, both stepped by scipy's RK23 at a fixed 1 ms with the same located events, go through
    the same switches at the same times (the grip opens and closes; the supervisor detects the loss,
    resumes, detects it again while the grip is still open, and resumes on the closed grip) and
    agree to 1e-9."""
    from usm_dyn.controllers.interaction.impedance import ImpedanceControl
    from usm_dyn.controllers.interaction.supervisor import ContactSupervisor, SupervisorParameters
    from usm_dyn.controllers.motion.aidc import AIDC, DRAG_BOX, AIDCGains
    from usm_dyn.plant.contact import Contact, EndEffectorMotion
    from usm_dyn.plant.grasp import Grasp, GraspParameters

    runs = {}
    for backend in ("numpy", "compiled"):
        plant = usm_dyn.from_chain(LOOP_ROBOTS["id"], backend=backend)
        x0 = state_with_ee_at(plant, thesis_initial_joints(plant))
        handle = tuple(EndEffectorMotion.of(plant, x0).position)
        grasp = Grasp(GraspParameters(handle=handle, fault_time=0.4, fault_duration=0.05))
        supervisor = ContactSupervisor(
            SupervisorParameters(handle=handle, threshold=0.002, resume_hold=0.05, approach_time=0.05)
        )
        loop = ClosedLoop(
            plant,
            AIDC(plant, AIDCGains.thesis(plant.n_joints, projection=DRAG_BOX)),
            StepReference((0.0, 0.0, 0.0, 0.05, 0.0, 0.0), 0.05),
            outer=ImpedanceControl(supervisor=supervisor),
            contact=Contact([grasp]),
        )
        assert loop.compiled == (backend == "compiled")
        runs[backend] = loop.run(x0, 0.8, method="RK23", fixed_step=1e-3, dt_out=0.05)
    a, b = runs["compiled"], runs["numpy"]
    assert a.meta["compiled_loop"] and not b.meta["compiled_loop"]
    opened, closed = a.meta["contact"][0]["openings"], a.meta["contact"][0]["closings"]
    assert opened == pytest.approx([0.4]) and len(closed) == 1 and 0.45 + 0.2 <= closed[0] < 0.8
    assert (opened, closed) == (b.meta["contact"][0]["openings"], b.meta["contact"][0]["closings"])
    switches = a.meta["supervisor"]["detections"]
    modes = [mode for _, mode in switches]
    assert modes[:3] == ["lost", "resuming", "lost"] and modes[-2:] == ["resuming", "task"]
    assert modes == [mode for _, mode in b.meta["supervisor"]["detections"]]
    assert 0.4 < switches[0][0] < 0.4 + 0.2 and switches[-1][0] >= closed[0]
    np.testing.assert_allclose(
        [t for t, _ in switches], [t for t, _ in b.meta["supervisor"]["detections"]], atol=1e-9, rtol=0
    )
    assert set(b.signals["grip_state"]) >= {0.0, 1.0}
    np.testing.assert_allclose(a.x, b.x, atol=1e-9, rtol=0)
    for name in ("h_ee", "grip_moment", "valve_angle", "u_T", "contact_mode", "h_ee_expected", "task_time"):
        np.testing.assert_allclose(a.signals[name], b.signals[name], atol=1e-9, rtol=0, err_msg=name)


def test_a_gust_is_met_by_the_plant_alike_in_the_compiled_and_the_python_loop():
    """AIDC on a small chain through a current gust from 0.1 s to 0.3 s (spec §12's kind): in the
    window the plant is the model loaded with the gust's current (its drag is that model's), the
    run feels it, and the generated loop (bound to the gust's current in the window) equals the
    Python loop to 1e-9 at a fixed step."""
    from usm_dyn.controllers.motion.aidc import AIDC, DRAG_BOX, AIDCGains
    from usm_dyn.plant.water import CurrentGust

    gust = CurrentGust((-0.3, 0.1, 0.0), 0.1, 0.3)
    runs = {}
    for backend in ("numpy", "compiled"):
        plant = usm_dyn.from_chain(LOOP_ROBOTS["id"], backend=backend)
        x0 = state_with_ee_at(plant, thesis_initial_joints(plant))
        aidc = AIDC(plant, AIDCGains.thesis(plant.n_joints, projection=DRAG_BOX))
        loop = ClosedLoop(plant, aidc, StepReference((0.1, 0.0, 0.0, 0.0, 0.0, 0.0), 0.05), gust=gust)
        runs[backend] = loop.run(x0, 0.5, method="RK23", fixed_step=1e-3, dt_out=0.05)
        if backend == "numpy":
            windy = usm_dyn.from_chain(LOOP_ROBOTS["id"], current=(-0.3, 0.1, 0.0))
            x = runs[backend].x[4].copy()
            np.testing.assert_array_equal(loop.plant_at(0.2).current, windy.current)
            np.testing.assert_allclose(loop.plant_at(0.2).damping(x), windy.damping(x), rtol=1e-14)
            assert loop.plant_at(0.3) is loop.plant and loop.plant_at(0.05) is loop.plant
            calm = ClosedLoop(plant, aidc, StepReference((0.1, 0.0, 0.0, 0.0, 0.0, 0.0), 0.05))
            still = calm.run(x0, 0.5, method="RK23", fixed_step=1e-3, dt_out=0.05)
            assert np.abs(still.x - runs[backend].x).max() > 1e-4  # the gust is felt
    a, b = runs["compiled"], runs["numpy"]
    assert a.meta["compiled_loop"] and a.meta["gust"] == gust.describe()
    np.testing.assert_allclose(a.x, b.x, atol=1e-9, rtol=0)
    np.testing.assert_allclose(a.signals["D_true"], b.signals["D_true"], atol=1e-9, rtol=0)


@pytest.mark.parametrize("outer", ["ic", "fc_rate", None])
def test_compiled_interaction_loop_matches_numpy(outer):
    """AIDC inside impedance control (a step of roll, the valve locking at
    0.2 s), inside rate-form force control (spec §6's rising moment, scaled
    to the short run) and alone on the valve (a step of roll), with the
    valve's inertia, its viscosity and lock, the wall and the sensor,
    generated (``aidc_[<outer>_]valve_wall_loop``) against the Python loop on
    numpy: the right-hand side and every signal at perturbed states, before
    and after the lock, then a run. IC's inputs are piecewise constant, so it
    runs in CVODES against scipy's BDF on numpy, to the tolerances; FC's
    desired wrench moves, so both run fixed 1 ms RK23 steps (scipy's), and
    AIDC alone runs the same scheme stepped in casadi against scipy's."""
    from usm_dyn.controllers.interaction.force import RateForceControl, WrenchProfile
    from usm_dyn.controllers.interaction.impedance import ImpedanceControl

    if outer == "ic":
        reference, stuck, make_outer = StepReference((0.0, 0.0, 0.0, 0.3, 0.0, 0.0), 0.05), 0.2, ImpedanceControl
    elif outer is None:
        reference, stuck, make_outer = StepReference((0.0, 0.0, 0.0, 0.3, 0.0, 0.0), 0.05), None, None
    else:
        reference, stuck = StepReference((0.0,) * 6, 0.0), None

        def make_outer():
            return RateForceControl(WrenchProfile((0.0, 0.0, 0.0, 20.0, 0.0, 0.0), 0.02, 0.1, 0.2, 0.1))

    loops = _interaction_pair(make_outer, stuck, reference)
    num, comp = loops["numpy"], loops["compiled"]
    assert comp.compiled and not num.compiled
    assert comp.compile().name == ("aidc_valve_wall_loop" if outer is None else f"aidc_{outer}_valve_wall_loop")
    x0 = state_with_ee_at(num.plant, thesis_initial_joints(num.plant))
    locked = {"valve": Valve.locked_at(0.05), "wall": {}}
    _same_at_perturbed_states(num, comp, num.initial_state(x0), (0.03, 0.1, 0.25), 0.02, seed=5, contact_state=locked)
    if outer == "ic":
        a = comp.run(x0, 0.4, method="CVODES", rtol=1e-9, atol=1e-11, dt_out=0.05)
        b = num.run(x0, 0.4, method="BDF", rtol=1e-9, atol=1e-11, dt_out=0.05)
        assert a.meta["solver"]["stepping"] == "native"
        tol = 1e-6
    else:
        a, b = (loop.run(x0, 0.4, method="RK23", fixed_step=1e-3, dt_out=0.05) for loop in (comp, num))
        assert a.meta["solver"]["stepping"] == ("native" if outer is None else "scipy")
        tol = 1e-9
    assert np.max(np.abs(b.signals["h_ee"][:, 3])) > 0.02  # the valve was turned
    locks = [run.meta["contact"][0]["lock_angle"] for run in (a, b)]
    assert locks == [None, None] if stuck is None else locks[0] == pytest.approx(locks[1], abs=1e-6)
    close(a.x, b.x, tol)
    assert sorted(a.signals) == sorted(b.signals)
    for key in b.signals:
        close(a.signals[key], b.signals[key], tol)


def test_cli_codegen_writes_sources(tmp_path, capsys):
    from usm_dyn.cli import main

    assert main(["codegen", "--variant", "gripper", "--out", str(tmp_path)]) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["manifest.json", "usm_gripper_model.c", "usm_gripper_model.h"]
    assert "usm_gripper_aidc_step" in capsys.readouterr().out


def test_loop_jacobian_is_the_derivative_of_the_python_loop():
    """The generated ``<loop>_jacobian`` (evaluated in casadi's virtual
    machine: the same Function the C is generated from) against central
    differences of the Python loop on numpy, at a perturbed state."""
    usm = usm_dyn.from_chain(LOOP_ROBOTS["id"])
    loop = ClosedLoop(usm, make_controller("id", usm), StepReference(THESIS_TARGET, 0.0))
    (jac,) = build_functions(usm, ("id_loop_jacobian",))
    z0 = loop.initial_state(state_with_ee_at(usm, thesis_initial_joints(usm)))
    z = z0 + 0.05 * np.random.default_rng(4).standard_normal(z0.size)
    L = usm.layout
    z[L.p] /= np.linalg.norm(z[L.p])
    fg, ctrl = loop.ref_filter.gains, loop.controller
    M_inv = np.linalg.inv(fg.M_d)
    J = np.array(
        jac(
            z,
            loop.reference(1.0),
            usm.theta,
            usm.current,
            usm.theta,
            usm.current,
            usm.dynamic_parameters(),
            loop.quaternion_gain,
            M_inv @ fg.G_d,
            M_inv @ fg.D_d,
            np.array(fg.acceleration_limit),
            np.ones(usm.nv),
            loop.ik.damping,
            *ctrl.parameters.values(),
        )
    )
    h = 1e-6
    J_fd = np.column_stack([(loop.rhs(1.0, z + h * e) - loop.rhs(1.0, z - h * e)) / (2 * h) for e in np.eye(z.size)])
    assert np.max(np.abs(J)) > 1.0
    close(J, J_fd, 1e-5)


def test_cvodes_on_the_generated_loop_matches_scipy_bdf():
    """CVODES stepping in C over the generated AIDC loop against scipy's BDF
    over the same loop, to the tolerances; with an observer (chunks of 1 s)
    the samples agree too and the observer sees every output time."""
    plant = usm_dyn.load("thesis", backend="compiled")
    loop = ClosedLoop(plant, make_controller("aidc", plant), StepReference(THESIS_TARGET, 0.5))
    x0 = state_with_ee_at(plant, thesis_initial_joints(plant))
    options = dict(rtol=1e-8, atol=1e-10, dt_out=0.1)
    bdf = loop.run(x0, 2.5, method="BDF", **options)
    cvodes = loop.run(x0, 2.5, method="CVODES", **options)
    seen = []

    class Watch(RunObserver):
        def update(self, t, x, signals):
            seen.append((t, signals["u_T"].copy()))

    watched = loop.run(x0, 2.5, method="CVODES", observers=(Watch(),), **options)
    np.testing.assert_array_equal(cvodes.t, bdf.t)
    assert np.max(np.abs(bdf.x[-1, :3] - bdf.x[0, :3])) > 1e-2  # the base moved
    assert np.max(np.abs(cvodes.x - bdf.x)) < 1e-6
    assert np.max(np.abs(watched.x - cvodes.x)) < 1e-6
    np.testing.assert_allclose([t for t, _ in seen], bdf.t)  # every output time, in order
    np.testing.assert_allclose(seen[-1][1], watched.signals["u_T"][-1])
    assert cvodes.meta["solver"]["method"] == "CVODES" and cvodes.meta["compiled_loop"]


def test_cvodes_needs_a_compiled_loop():
    usm = usm_dyn.from_chain(LOOP_ROBOTS["id"])
    loop = ClosedLoop(usm, make_controller("id", usm), StepReference(THESIS_TARGET, 0.0))
    with pytest.raises(usm_dyn.ParameterError, match="CVODES integrates a generated right-hand side"):
        loop.run(state_with_ee_at(usm, thesis_initial_joints(usm)), 0.1, method="CVODES")


def test_fixed_step_rk23_in_casadi_is_scipys_scheme():
    """The generated AIDC loop stepped at a fixed 1 ms by the Bogacki-Shampine
    scheme in casadi against scipy's RK23 with its error control off, over the
    same generated right-hand side: the same scheme, so the same numbers to
    rounding; a reference step at 0.5 s is a breakpoint of both."""
    from usm_dyn.simulation.integrators import integrate

    plant = usm_dyn.load("thesis", backend="compiled")
    loop = ClosedLoop(plant, make_controller("aidc", plant), StepReference(THESIS_TARGET, 0.5))
    z0 = loop.initial_state(state_with_ee_at(plant, thesis_initial_joints(plant)))
    ode = (loop.compile().ode_function(), loop.reference)
    common = dict(rtol=1e-6, atol=1e-8, max_step=np.inf, dt_out=0.1, breakpoints=loop.breakpoints, fixed_step=1e-3)
    t_s, Z_s, nfev_s, _ = integrate(loop.rhs, z0, 1.0, "RK23", **common)
    t_n, Z_n, nfev_n, _ = integrate(loop.rhs, z0, 1.0, "RK23", ode=ode, **common)
    np.testing.assert_allclose(t_n, t_s)
    assert np.max(np.abs(Z_s[-1] - Z_s[0])) > 1e-3
    close(Z_n, Z_s, 1e-10)
    assert nfev_n == 3 * 1000
    run = loop.run(loop.plant_state(z0), 1.0, method="RK23", fixed_step=1e-3, dt_out=0.1)
    assert run.meta["solver"]["stepping"] == "native"
    close(run.x, loop.plant_state(Z_s), 1e-10)
