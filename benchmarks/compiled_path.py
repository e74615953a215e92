"""Sections 4 to 6: everything on the compiled path, measured in one run.

4. Every generated function: its time in a plain C loop (``benchmarks/c_timer.c``,
   compiled here and run on the cached library) next to the same call from
   Python, raw (the binding) and through the public method where there is one.
5. Batches, rollouts and derivatives against their floors and peers: a batch
   of forward dynamics per state against one call in C; ``usm_dyn.rollout``
   per robot-step against ``mujoco.rollout`` with fluid; the rigid
   ``forward_dynamics_derivatives`` against Pinocchio's ``computeABADerivatives``.
6. The 100 s thesis-motion runs of every controller on both backends, and
   ``usm report thesis-motion --backend compiled``.
7. The 100 s thesis-valve runs (AIDC alone, IC, FC, and FC on the stuck
   valve) on both backends: the interaction loops generated with the contact,
   the valve's inertia and the sensor.
"""

from __future__ import annotations

import subprocess
import tempfile
import time
import timeit
from pathlib import Path

import numpy as np
import pinocchio as pin

import usm_dyn
from benchmarks import peers
from benchmarks.timing import per_call_us, random_states
from usm_dyn.codegen.compiler.toolchain import compiler
from usm_dyn.codegen.generators.groups import LOOPS
from usm_dyn.controllers.motion.aidc import AIDC, AIDCGains

C_TIMER = Path(__file__).resolve().parent / "c_timer.c"
#: The public method that calls each model function (None: no public method of its own).
PUBLIC = {
    "phi": "drag_regressor",
    "eom": "mass_matrix",
    "coriolis_matrix": "coriolis_matrix",
    "inverse_dynamics": "inverse_dynamics",
    "forward_dynamics": "forward_dynamics",
    "state_derivative": "state_derivative",
    "fd_derivatives": "forward_dynamics_derivatives",
    "xdot_jacobian": "state_derivative_jacobian",
}
CONTROLLERS = ("id", "aidc", "sta", "nrac")


def build_timer(folder: Path) -> Path:
    exe = folder / "c_timer"
    cmd = compiler() + [
        "-std=c99",
        "-O2",
        "-Wall",
        "-Wextra",
        "-Werror",
        "-pedantic",
        str(C_TIMER),
        "-o",
        str(exe),
        "-ldl",
    ]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return exe


def in_c_us(exe: Path, lib, short_name: str, args, folder: Path, number: int) -> float:
    """Best time per call [us] of ``short_name`` in the C loop of ``c_timer``, on ``args``."""
    fn = lib.function(short_name)
    path = folder / f"{short_name}.bin"
    with open(path, "wb") as out:
        for (_, rows, cols), value in zip(fn.inputs, args, strict=True):
            np.asarray(value, dtype=float).reshape(rows, cols, order="C").ravel(order="F").tofile(out)
    symbol = lib.manifest["prefix"] + short_name
    proc = subprocess.run(
        [str(exe), lib.path, symbol, str(path), str(number), "5"], capture_output=True, text=True, check=True
    )
    return float(proc.stdout) / 1e3


def _model_arguments(usm, x, short_name: str, lib) -> list:
    """Realistic inputs of a model-group function, by input name."""
    rng = np.random.default_rng(2)
    aidc = AIDC(usm, AIDCGains.thesis(usm.n_joints))
    values = {
        "x": x,
        "x_d": x,
        "zeta_r": 0.1 * rng.normal(size=usm.nv),
        "zeta_r_dot": rng.normal(size=usm.nv),
        "zeta_d_dot": rng.normal(size=usm.nv),
        "theta": usm.theta,
        "current": np.array([0.1, 0.0, 0.0]),
        "theta_hat": 0.5 * np.ones(4),
        "u_T": rng.normal(size=usm.n_thrusters),
        "u_J": rng.normal(size=usm.n_joints),
        "h_ee": rng.normal(size=6),
        "gamma": 1.0,
        "dt": 1e-3,
        "u": rng.normal(size=usm.n_thrusters + usm.n_joints),
        **aidc.law_parameters(),
    }
    return [values[name] for name, _, _ in lib.function(short_name).inputs]


def function_section(number: int) -> list[dict]:
    """Section 4: rows of (group, function, instructions, in C, raw from Python, public from Python) [us]."""
    from usm_dyn.controllers.loop.closed_loop import ClosedLoop
    from usm_dyn.controllers.loop.reference import StepReference
    from usm_dyn.experiments.thesis_motion import THESIS_TARGET, make_controller
    from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints

    usm = usm_dyn.load("thesis", backend="compiled")
    states = random_states(usm, 64)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        exe = build_timer(folder)
        for group in ("model", "derivatives", "steps"):
            lib = usm.library_of(group)
            for sig in lib.manifest["functions"]:
                short = sig["name"][len(lib.manifest["prefix"]) :]
                args = _model_arguments(usm, states[0], short, lib)
                fn = lib.function(short)
                pool = [[x] + args[1:] for x in states]
                raw = per_call_us(lambda a: fn(*a), pool, number)
                public = None
                if short in PUBLIC:
                    method = getattr(usm, PUBLIC[short])
                    names = [n for n, _, _ in fn.inputs]
                    if short in ("forward_dynamics", "state_derivative", "fd_derivatives"):
                        extra = [args[names.index("u_T")], args[names.index("u_J")]]
                    elif short == "xdot_jacobian":
                        extra = [np.concatenate([args[names.index("u_T")], args[names.index("u_J")]])]
                    elif short in ("phi", "coriolis_matrix", "eom"):
                        extra = [args[1]] if short == "phi" else []
                    else:
                        extra = args[1:3]
                    public = per_call_us(lambda x: method(x, *extra), states, number)
                rows.append(
                    {
                        "group": group,
                        "function": short,
                        "instructions": sig["instructions"],
                        "c_us": in_c_us(exe, lib, short, args, folder, number * 5),
                        "raw_us": raw,
                        "public_us": public,
                        "public": PUBLIC.get(short),
                    }
                )
        for loop_name, ctrl in LOOPS.items():
            loop = ClosedLoop(usm, make_controller(ctrl, usm), StepReference(THESIS_TARGET, 0.0))
            lib = usm.library_of(loop_name)
            z = loop.initial_state(state_with_ee_at(usm, thesis_initial_joints(usm)))
            z = z + 1e-3 * np.random.default_rng(5).normal(size=z.size)
            r = np.array(THESIS_TARGET)
            constants = loop.compile()._constants
            for part in ("_rhs", "_signals"):
                fn = lib.function(loop_name + part)
                args = [z, r, *constants]
                # Raw: the function with its constants bound once, as the loop calls it.
                bound = lib.function(loop_name + part).bind(*constants)
                raw = per_call_us(lambda a: bound(z, r), [None], number)
                public = per_call_us(lambda t: loop.rhs(t, z), [1.0], number) if part == "_rhs" else None
                sig = next(s for s in lib.manifest["functions"] if s["name"].endswith(loop_name + part))
                rows.append(
                    {
                        "group": loop_name,
                        "function": loop_name + part,
                        "instructions": sig["instructions"],
                        "c_us": in_c_us(exe, lib, loop_name + part, args, folder, number * 5),
                        "raw_us": raw,
                        "public_us": public,
                        "public": "ClosedLoop.rhs" if public else None,
                    }
                )
    return rows


def batch_rollout_derivative_section(number: int) -> dict:
    """Section 5."""
    usm = usm_dyn.load("thesis", backend="compiled")
    out = {}
    N = 1000
    X = np.array(random_states(usm, N, seed=7))
    uT, uJ = np.zeros(usm.n_thrusters), np.zeros(usm.n_joints)
    out["batch_N"] = N
    out["batch_us_per_state"] = (
        min(timeit.repeat(lambda: usm.forward_dynamics(X, uT, uJ), number=20, repeat=5)) / 20 / N * 1e6
    )
    with tempfile.TemporaryDirectory() as tmp:
        exe = build_timer(Path(tmp))
        out["fd_c_us"] = in_c_us(
            exe,
            usm.library,
            "forward_dynamics",
            [X[0], uT, uJ, np.zeros(6), usm.theta, np.zeros(3)],
            Path(tmp),
            number * 5,
        )
    # Rollouts: N robots, T steps of 1 ms, inputs held.
    n_rob, T, dt = 64, 200, 1e-3
    x0 = np.array(random_states(usm, n_rob, seed=8))
    x0[:, usm.layout.zeta] *= 0.1
    u = np.zeros(usm.n_thrusters + usm.n_joints)
    for method in ("rk4", "euler"):
        best = min(timeit.repeat(lambda: usm_dyn.rollout(usm, x0, u, dt, steps=T, method=method), number=1, repeat=3))
        out[f"rollout_{method}_us"] = best / (n_rob * T) * 1e6
    out["mujoco_version"] = None
    if peers.available():
        import mujoco
        from mujoco import rollout as mj_rollout

        from usm_dyn.plant.mujoco_model import mujoco_model

        model, data = mujoco_model(usm, fluid=True)
        model.opt.timestep = dt
        spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        state0 = np.zeros((n_rob, mujoco.mj_stateSize(model, spec)))
        for k in range(n_rob):
            data.qvel[:] = 0.05 * np.random.default_rng(k).normal(size=model.nv)
            mujoco.mj_forward(model, data)
            mujoco.mj_getState(model, data, state0[k], spec)
        control = np.zeros((n_rob, T, model.nu))
        best = min(timeit.repeat(lambda: mj_rollout.rollout(model, data, state0, control), number=1, repeat=3))
        out["mujoco_rollout_us"] = best / (n_rob * T) * 1e6
        out["mujoco_version"] = mujoco.__version__
    # Rigid derivatives against Pinocchio.
    rigid = usm_dyn.load("thesis", backend="compiled", hydrodynamics=False)
    states = random_states(rigid, 64, seed=9)
    uT = 0.1 * np.ones(rigid.n_thrusters)
    out["derivatives_us"] = per_call_us(lambda x: rigid.forward_dynamics_derivatives(x, uT, uJ), states, number)
    model, data = rigid.pin_model, rigid.pin_model.createData()
    pin_pool = {id(x): rigid.layout.to_pinocchio(x) for x in states}
    tau = np.zeros(rigid.nv)
    out["pin_aba_derivatives_us"] = per_call_us(
        lambda x: pin.computeABADerivatives(model, data, *pin_pool[id(x)], tau), states, number
    )
    return out


def closed_loop_section() -> dict:
    """Section 6: 100 s thesis-motion per controller and backend, and the compiled motion report."""
    from usm_dyn.cli import main as usm_main
    from usm_dyn.experiments.thesis_motion import thesis_motion

    out = {}
    for name in CONTROLLERS:
        for backend in ("compiled", "numpy"):
            start = time.perf_counter()
            result = thesis_motion(name, backend=backend)
            out[name, backend] = {
                "wall_s": time.perf_counter() - start,
                "integration_s": result.meta["wall_time_s"],
                "method": result.meta["solver"]["method"],
                "nfev": result.meta["solver"]["nfev"],
                "compiled_loop": result.meta["compiled_loop"],
                "final_ee_error_m": float(np.linalg.norm(result.signals["eta_ee"][-1, :3] - [2.0, 0.0, 3.0])),
            }
    # The same generated AIDC loop stepped by scipy's BDF (its default options, atol_velocity included).
    from usm_dyn.controllers.loop.closed_loop import ClosedLoop
    from usm_dyn.controllers.loop.reference import StepReference
    from usm_dyn.controllers.registry import motion_controller
    from usm_dyn.experiments.thesis_motion import THESIS_STEP_TIME, THESIS_TARGET, make_controller
    from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints

    plant = usm_dyn.load("thesis", backend="compiled")
    loop = ClosedLoop(plant, make_controller("aidc", plant), StepReference(THESIS_TARGET, THESIS_STEP_TIME))
    s = motion_controller("aidc").solver
    start = time.perf_counter()
    result = loop.run(
        state_with_ee_at(plant, thesis_initial_joints(plant)),
        100.0,
        method=s.method,
        rtol=s.rtol,
        atol=s.atol,
        atol_velocity=s.atol_velocity,
    )
    out["aidc", "compiled, scipy BDF"] = {
        "wall_s": time.perf_counter() - start,
        "integration_s": result.meta["wall_time_s"],
        "method": "BDF",
        "nfev": result.meta["solver"]["nfev"],
        "compiled_loop": True,
        "final_ee_error_m": float(np.linalg.norm(result.signals["eta_ee"][-1, :3] - [2.0, 0.0, 3.0])),
    }
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        usm_main(["report", "thesis-motion", "--backend", "compiled", "--out", tmp])
        out["report_s"] = time.perf_counter() - start
    return out


#: The thesis-valve runs of section 7: (label, controller, stuck).
VALVE_RUNS = (("AIDC alone", "aidc", False), ("IC", "ic", False), ("FC", "fc", False), ("FC, stuck valve", "fc", True))


def valve_section() -> dict:
    """Section 7: 100 s thesis-valve per controller and backend (the numpy runs take minutes each)."""
    from usm_dyn.experiments.thesis_valve import thesis_valve, valve_loop

    out = {}
    for label, name, stuck in VALVE_RUNS:
        valve_loop(name, stuck=stuck, backend="compiled")  # builds the loop's library once, outside the timing
        for backend in ("compiled", "numpy"):
            print(f"   thesis-valve {label} on {backend} ...", flush=True)
            start = time.perf_counter()
            result = thesis_valve(name, stuck=stuck, backend=backend)
            out[label, backend] = {
                "wall_s": time.perf_counter() - start,
                "integration_s": result.meta["wall_time_s"],
                "method": result.meta["solver"]["method"],
                "nfev": result.meta["solver"]["nfev"],
                "compiled_loop": result.meta["compiled_loop"],
                "final_angle_rad": float(result.signals["valve_angle"][-1]),
                "peak_moment_Nm": float(np.max(np.abs(result.signals["h_ee"][:, 3]))),
            }
    return out


def render_valve(valve: dict | None) -> list[str]:
    lines = ["## 7. The 100 s thesis-valve runs", ""]
    if not valve:
        return lines + ["Skipped (`--quick`).", ""]
    lines += [
        "Wall time includes the loop's setup, not its first build (each library is built before its runs "
        "are timed); the targets are IC and FC at most "
        "10 s each on the compiled backend. The final angle and the peak valve moment show that both "
        "backends ran the same loop.",
        "",
        "| run | backend | method | compiled loop | wall [s] | integration [s] | RHS evaluations | "
        "speed-up over numpy | target [s] | verdict | final valve angle [rad] | peak moment [N m] |",
        "|---|---|---|---|---:|---:|---:|---:|---:|---|---:|---:|",
    ]
    for (label, backend), r in valve.items():
        speed = valve[label, "numpy"]["wall_s"] / r["wall_s"]
        target = 10.0 if backend == "compiled" and label.split(",")[0] in ("IC", "FC") else None
        verdict = ("**hit**" if r["wall_s"] <= target else "**missed**") if target else "-"
        lines.append(
            f"| {label} | {backend} | {r['method']} | {'yes' if r['compiled_loop'] else 'no'} | {r['wall_s']:.2f} | "
            f"{r['integration_s']:.2f} | {r['nfev']} | {speed:.1f}x | {target if target else '-'} | {verdict} | "
            f"{r['final_angle_rad']:.5f} | {r['peak_moment_Nm']:.3f} |"
        )
    return lines + [""]


def render(functions: list[dict], batch: dict, loops: dict | None) -> list[str]:
    def verdict(ok):
        return "**hit**" if ok else "**missed**"

    lines = [
        "## 4. Every generated function: in C and from Python (thesis variant)",
        "",
        "In C: a plain C loop over the cached library (`benchmarks/c_timer.c`), on one set of inputs. Raw: "
        "the binding's call from Python with every input given (for the loops: with the constants bound "
        "once, as the loop calls it), cycling through 64 states. Public: the `UsmModel` method (or "
        "`ClosedLoop.rhs`, which adds the reference r(t) and a finiteness check), which validates its "
        "inputs once. Target: from Python at most 3 x the in-C time + 1 us. The in-C and the from-Python "
        "columns are separate timings on a shared machine: where a raw call comes out faster than its "
        "in-C time, that is the noise between them.",
        "",
        "| function | instructions | in C [us] | raw from Python [us] | public [us] | public method | "
        "3 x C + 1 us | verdict |",
        "|---|---:|---:|---:|---:|---|---:|---|",
    ]
    for r in functions:
        bound = 3 * r["c_us"] + 1.0
        worst = max(r["raw_us"], r["public_us"] or 0.0)
        public = f"{r['public_us']:.2f}" if r["public_us"] is not None else "-"
        lines.append(
            f"| `{r['function']}` | {r['instructions']} | {r['c_us']:.2f} | {r['raw_us']:.2f} | {public} | "
            f"{r['public'] or '-'} | {bound:.2f} | {verdict(worst <= bound)} |"
        )
    b = batch
    lines += [
        "",
        "## 5. Batches, rollouts, derivatives",
        "",
        "| quantity | measured | reference | ratio | target | verdict |",
        "|---|---:|---:|---:|---|---|",
    ]
    ratio = b["batch_us_per_state"] / b["fd_c_us"]
    lines.append(
        f"| forward dynamics, batch of {b['batch_N']} through the public method, per state | "
        f"{b['batch_us_per_state']:.2f} us | {b['fd_c_us']:.2f} us (one call in C) | {ratio:.2f} | <= 1.5 | "
        f"{verdict(ratio <= 1.5)} |"
    )
    fd_public = next(r for r in functions if r["function"] == "forward_dynamics")["public_us"]
    lines.append(
        f"| forward dynamics, one call through the public method | {fd_public:.2f} us | 3 us | "
        f"{fd_public / 3:.2f} | <= 1 | {verdict(fd_public <= 3.0)} |"
    )
    if b["mujoco_version"]:
        m = b["mujoco_rollout_us"]
        for method, target in (("rk4", 1.0), ("euler", 1 / 3)):
            v = b[f"rollout_{method}_us"]
            lines.append(
                f"| `usm_dyn.rollout` {method}, per robot-step (64 robots x 200 steps) | {v:.2f} us | "
                f"{m:.2f} us (`mujoco.rollout`, fluid) | {v / m:.2f} | <= {target:.2f} | "
                f"{verdict(v / m <= target)} |"
            )
    d = b["derivatives_us"] / b["pin_aba_derivatives_us"]
    lines.append(
        f"| `forward_dynamics_derivatives`, rigid (hydrodynamics off), from Python | "
        f"{b['derivatives_us']:.2f} us | {b['pin_aba_derivatives_us']:.2f} us "
        f"(`pin.computeABADerivatives`) | {d:.2f} | <= 3 | {verdict(d <= 3.0)} |"
    )
    lines += ["", "## 6. The 100 s thesis-motion runs, every controller", ""]
    if not loops:
        return lines + ["Skipped (`--quick`).", ""]
    lines += [
        "| controller | backend | method | compiled loop | wall [s] | integration [s] | RHS evaluations | "
        "speed-up over numpy | target [s] | verdict | final ee error [m] |",
        "|---|---|---|---|---:|---:|---:|---:|---:|---|---:|",
    ]
    targets = {"id": 1.0, "aidc": 0.3, "sta": 1.0, "nrac": 1.0}
    for (name, backend), r in ((k, v) for k, v in loops.items() if isinstance(k, tuple)):
        speed = loops[name, "numpy"]["wall_s"] / r["wall_s"]
        target = targets[name] if backend == "compiled" else None
        lines.append(
            f"| {name} | {backend} | {r['method']} | {'yes' if r['compiled_loop'] else 'no'} | {r['wall_s']:.2f} | "
            f"{r['integration_s']:.2f} | {r['nfev']} | {speed:.1f}x | {target if target else '-'} | "
            f"{verdict(r['wall_s'] <= target) if target else '-'} | {r['final_ee_error_m']:.2e} |"
        )
    lines += [
        "",
        f"`usm report thesis-motion --backend compiled` (four 100 s runs, figures, tables): "
        f"{loops['report_s']:.1f} s; target under 60 s: {verdict(loops['report_s'] < 60)}.",
        "",
    ]
    return lines
