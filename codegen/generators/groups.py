"""The generated functions by group: what each builder makes, and the sources it is made from.

:func:`build_functions` builds the casadi Functions of a model (the
equations-of-motion terms, the AIDC step, the derivatives, the regressor,
the closed loops); :data:`GROUPS` names the groups that are compiled into a
library each; :func:`generator_sources` lists every module the generated
expressions are built from (the import closure of the generators), whose
bytes enter the cache key.
"""

from __future__ import annotations

import ast
import functools
import importlib.util
import re
from pathlib import Path

import casadi as ca

from usm_dyn.codegen.generators.symbolic import SymbolicUsm
from usm_dyn.controllers.loop.allocation import ALLOCATION_METHODS
from usm_dyn.controllers.loop.compiled import compose_loop_name, generated_actuators
from usm_dyn.controllers.registry import (
    CONTACTS,
    GENERATED_LOOPS,
    MOTION_CONTROLLERS,
    OUTER_LOOPS,
    outer_fits_contact,
)
from usm_dyn.errors import CodegenError
from usm_dyn.plant.model import UsmModel


def prefix_of(usm: UsmModel) -> str:
    """C symbol prefix, e.g. ``usm_thesis_``."""
    return "usm_" + re.sub(r"[^0-9a-zA-Z]", "_", usm.variant) + "_"


def build_functions(usm: UsmModel, only: tuple[str, ...] | None = None) -> list[ca.Function]:
    """The casadi Functions of ``usm``, with named inputs and outputs.

    - ``phi(x, zeta_r, current) -> phi``: AIDC drag regressor (nv, 4), thesis (4.18)-(4.21);
    - ``eom(x, zeta_r, theta, current) -> M, C_zeta_r, D_zeta_r, g, B``: the
      terms of thesis (2.27) with ``zeta_r`` in place of the second ``zeta``;
    - ``coriolis_matrix(x) -> C``;
    - ``inverse_dynamics(x, zeta_r, zeta_r_dot) -> tau``: ``M zeta_r_dot + C zeta_r + g``;
    - ``forward_dynamics(x, u_T, u_J, h_ee, theta, current) -> zeta_dot``: thesis (2.48);
    - ``state_derivative(x, u_T, u_J, h_ee, gamma, theta, current) -> x_dot``: with (2.19);
    - ``aidc_step(...)``: one AIDC controller step, see :mod:`usm_dyn.codegen.generators.aidc_step`;
    - ``dynamics_regressor(x, zeta_r, zeta_r_dot, current) -> Y`` (group ``"regressor"``):
      the regressor of every dynamic parameter, see :mod:`usm_dyn.plant.dynamic_parameters`;
    - ``<loop>_rhs`` and ``<loop>_signals`` (builder and group ``<loop>``)
      and ``<loop>_jacobian`` (``<loop>_jacobian``) for each of :data:`LOOPS`:
      a whole closed loop, see :mod:`usm_dyn.codegen.generators.closed_loop`;
    - ``fd_derivatives``, ``xdot_jacobian`` (``"derivatives"`` builds both) and
      ``rk4_step``, ``euler_step`` (``"steps"``): see :mod:`usm_dyn.codegen.generators.derivatives`.

    Args:
        usm: The model.
        only: Builder names to build (default those of the ``"model"`` group,
            :data:`GROUPS`), e.g. ``("forward_dynamics",)``; ``"aidc_loop"``
            builds the AIDC loop's functions.
    """
    from usm_dyn.codegen.generators.aidc_step import aidc_step_function
    from usm_dyn.codegen.generators.derivatives import derivative_functions, step_functions

    sym = SymbolicUsm(usm)
    s = sym.symbols()
    x, zr, zrd, theta, cur, uT, uJ, h = (
        s[k] for k in ("x", "zeta_r", "zeta_r_dot", "theta", "current", "u_T", "u_J", "h_ee")
    )
    gamma = ca.SX.sym("gamma")
    pre = prefix_of(usm)

    # Expressions shared by several functions, built once and only when asked for.
    tau = functools.cache(lambda: sym.inverse_dynamics(x, zr, zrd))
    g = functools.cache(lambda: ca.substitute(tau(), ca.vertcat(zr, zrd), ca.SX.zeros(2 * sym.nv)))
    phi = functools.cache(lambda: sym.drag_regressor(x, zr, cur))
    zeta_dot = functools.cache(lambda: sym.forward_dynamics(x, uT, uJ, h, theta, cur))

    def fn(name, inputs, outputs):
        return [
            ca.Function(
                pre + name,
                list(inputs.values()),
                [ca.densify(v) for v in outputs.values()],
                list(inputs),
                list(outputs),
            )
        ]

    builders = {
        "phi": lambda: fn("phi", {"x": x, "zeta_r": zr, "current": cur}, {"phi": phi()}),
        "eom": lambda: fn(
            "eom",
            {"x": x, "zeta_r": zr, "theta": theta, "current": cur},
            {
                "M": ca.jacobian(tau(), zrd),
                "C_zeta_r": ca.substitute(tau(), zrd, ca.SX.zeros(sym.nv)) - g(),
                "D_zeta_r": phi() @ theta,
                "g": g(),
                "B": sym.thrust_matrix(x),
            },
        ),
        "coriolis_matrix": lambda: fn("coriolis_matrix", {"x": x}, {"C": ca.jacobian(tau(), zr)}),
        "inverse_dynamics": lambda: fn("inverse_dynamics", {"x": x, "zeta_r": zr, "zeta_r_dot": zrd}, {"tau": tau()}),
        "forward_dynamics": lambda: fn(
            "forward_dynamics",
            {"x": x, "u_T": uT, "u_J": uJ, "h_ee": h, "theta": theta, "current": cur},
            {"zeta_dot": zeta_dot()},
        ),
        "state_derivative": lambda: fn(
            "state_derivative",
            {"x": x, "u_T": uT, "u_J": uJ, "h_ee": h, "gamma": gamma, "theta": theta, "current": cur},
            {"x_dot": ca.vertcat(sym.configuration_rate(x, gamma), zeta_dot())},
        ),
        "aidc_step": lambda: [aidc_step_function(usm, sym, pre + "aidc_step")],
        "dynamics_regressor": lambda: fn(
            "dynamics_regressor",
            {"x": x, "zeta_r": zr, "zeta_r_dot": zrd, "current": cur},
            {"Y": sym.dynamics_regressor(x, zr, zrd, cur)},
        ),
        **{loop: functools.partial(_loop, usm, sym, pre, loop, "loop") for loop in ALL_LOOPS},
        **{loop + "_jacobian": functools.partial(_loop, usm, sym, pre, loop, "jacobian") for loop in JACOBIAN_LOOPS},
        "derivatives": lambda: derivative_functions(sym, pre),  # fd_derivatives and xdot_jacobian
        "steps": lambda: step_functions(sym, pre),  # rk4_step and euler_step
    }
    only = GROUPS["model"] if only is None else tuple(only)
    unknown = set(only) - set(builders)
    if unknown:
        raise CodegenError(f"unknown generated functions {sorted(unknown)}; expected some of {list(builders)}")
    return [f for name, build in builders.items() if name in only for f in build()]


#: The generated closed loops (:mod:`usm_dyn.codegen.generators.closed_loop`), each by
#: its name with its controller's command-line name: those the registry marks
#: ``generated`` (:data:`usm_dyn.controllers.registry.GENERATED_LOOPS`).
#: Each loop is a group of its own, its exact Jacobian another (``<loop>_jacobian``):
#: that one is 20 times the right-hand side's code (12.9 MB of C for AIDC on
#: thesis, 3 min at -O1), so it is built only when a run asks for it.
LOOPS: dict[str, str] = GENERATED_LOOPS


#: The generated interaction loops (thesis ch. 5): every motion loop inside
#: every outer loop (or none), on spec §6's valve and wall, spec §12's grasp or in free motion
#: (a supervised outer loop on the grasp only),
#: by name -> ``(motion loop, outer loop key or None, contact key)``
#: (:func:`usm_dyn.controllers.loop.compiled.compose_loop_name`). Built on first use only.
INTERACTION_LOOPS: dict[str, tuple[str, str | None, str]] = {
    compose_loop_name(loop, outer, contact): (loop, outer, contact)
    for loop in LOOPS
    for outer in (None, *OUTER_LOOPS)
    for contact in CONTACTS
    if (outer is not None or contact) and outer_fits_contact(outer, contact)
}


#: Each of them with spec §9's lagged, limited actuators (continuous control), with the
#: allocation of (4.3) (``pinv``) or spec §9's QP (``qp``, DAQP's C through casadi), by name ->
#: ``(motion loop, outer loop key or None, contact key or None, allocation)``.
ACTUATED_LOOPS: dict[str, tuple[str, str | None, str | None, str]] = {
    compose_loop_name(loop, outer, contact, method): (loop, outer, contact, method)
    for method in ALLOCATION_METHODS
    for loop, outer, contact in [*((loop, None, None) for loop in LOOPS), *INTERACTION_LOOPS.values()]
}


#: Every generated loop: the motion loops, the interaction loops, then the actuated ones.
ALL_LOOPS: tuple[str, ...] = (*LOOPS, *INTERACTION_LOOPS, *ACTUATED_LOOPS)


def needs_daqp(group: str) -> bool:
    """Whether a group's generated C calls DAQP (a loop that solves spec §9's QP)."""
    return ACTUATED_LOOPS.get(group, ("",))[-1] == "qp"


#: The loops with an exact Jacobian (``<loop>_jacobian``): not those that solve the QP, whose DAQP
#: call has no derivative.
JACOBIAN_LOOPS: tuple[str, ...] = tuple(loop for loop in ALL_LOOPS if not needs_daqp(loop))


def _loop(usm: UsmModel, sym: SymbolicUsm, prefix: str, loop: str, part: str) -> list[ca.Function]:
    from usm_dyn.codegen.generators.closed_loop import loop_functions

    motion, outer, contact, method = ACTUATED_LOOPS.get(loop, (*INTERACTION_LOOPS.get(loop, (loop, None, None)), None))
    cls = MOTION_CONTROLLERS[LOOPS[motion]]
    # The default gains and parameters give the inputs' shapes; their values are inputs.
    outer_loop = None if outer is None else OUTER_LOOPS[outer]()  # with_default_gains
    return loop_functions(
        sym,
        cls.with_thesis_gains(usm),
        prefix,
        part,
        outer_loop,
        None if contact is None else CONTACTS[contact](),
        None if method is None else generated_actuators(usm.n_thrusters, usm.n_joints),
        method or "pinv",
    )


#: The generated functions in groups, each compiled into a library of its own
#: when first needed (the compiled backend loads ``model`` at once, the others
#: on first use), so that a build compiles only what is used.
GROUPS: dict[str, tuple[str, ...]] = {
    "model": ("phi", "eom", "coriolis_matrix", "inverse_dynamics", "forward_dynamics", "state_derivative", "aidc_step"),
    "derivatives": ("derivatives",),
    "regressor": ("dynamics_regressor",),
    "steps": ("steps",),
    **{loop: (loop,) for loop in ALL_LOOPS},
    **{loop + "_jacobian": (loop + "_jacobian",) for loop in JACOBIAN_LOOPS},
}


def group_name(group: str) -> str:
    """``group``, or a CodegenError listing the groups."""
    if group not in GROUPS:
        raise CodegenError(f"unknown function group {group!r}; expected one of {list(GROUPS)}")
    return group


#: The modules the generated expressions are built from start here; every
#: project module they import (lazily too) is in :func:`generator_modules`.
GENERATOR_ROOTS = ("usm_dyn.codegen.build", "usm_dyn.codegen.generators")


def _module_path(name: str) -> Path | None:
    """The source file of the module ``name`` (None: not a module, e.g. a class imported from one)."""
    try:
        spec = importlib.util.find_spec(name)
    except (ImportError, ValueError):  # the parent is a module, not a package
        return None
    return None if spec is None or spec.origin in (None, "built-in", "frozen") else Path(spec.origin)


def _imports(name: str, path: Path) -> set[str]:
    """The ``usm_dyn`` modules that the module ``name`` (file ``path``) imports,
    anywhere in it (inside functions too), ``from pkg import sub`` as the submodule."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([node.module] if node.module else []))
            for alias in node.names:  # ``from pkg import sub`` imports the submodule, not the package's face
                sub = f"{base}.{alias.name}"
                found.add(sub if base.split(".")[0] == "usm_dyn" and _module_path(sub) is not None else base)
    return {m for m in found if m.split(".")[0] == "usm_dyn"}


@functools.cache
def generator_modules() -> tuple[str, ...]:
    """Every project module reachable by imports from :data:`GENERATOR_ROOTS`,
    sorted: the modules a change to which can change the generated code. Read
    from the sources with :mod:`ast`, lazy imports included (only the packages
    are imported, to find their files); a root package brings every module
    in it."""
    todo, seen = list(GENERATOR_ROOTS), {}
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        path = _module_path(name)
        if path is None:  # a name imported from a module, not a module
            seen[name] = None
            continue
        seen[name] = path
        todo.extend(_imports(name, path))
        if path.name == "__init__.py" and name in GENERATOR_ROOTS:
            todo.extend(f"{name}.{p.stem}" for p in path.parent.glob("*.py") if p.stem != "__init__")
    return tuple(sorted(n for n, p in seen.items() if p is not None))


def generator_sources() -> list[Path]:
    """The source files of :func:`generator_modules`, wherever the package is installed."""
    return [_module_path(name) for name in generator_modules()]
