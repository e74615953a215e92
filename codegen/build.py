"""casadi Functions of a USM, their C code, its manifest and the compiled library.

Generated code is **not committed**: it is generated into a cache on first
use (``$USM_DYN_CACHE``, else ``$XDG_CACHE_HOME/usm-dyn``, else
``~/.cache/usm-dyn``), in a folder named by the SHA-256 of the manifest's
identity (everything in it but the derived function signatures): the
usm-dyn, casadi and Pinocchio versions, the sha256 of the URDF, of the parameter file's
values and of the generator's own sources, and the compiler command. Any
change to one of them gives a new key, so a stale library is never loaded, and
an entry whose files do not match the checksums recorded at build time is
rebuilt, not loaded.
``usm codegen --variant thesis --out DIR`` writes the same sources for an
embedded project.

Drag coefficients ``theta``, the current and every gain are inputs of the
generated functions, not constants, so one library serves every run of a
variant.
"""

from __future__ import annotations

import contextlib
import fcntl
import functools
import hashlib
import importlib.util
import json
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import pinocchio as pin

from usm_dyn.codegen.symbolic import SymbolicUsm
from usm_dyn.codegen.toolchain import cache_root, compiler
from usm_dyn.controllers.closed_loop import compose_loop_name
from usm_dyn.errors import CodegenError
from usm_dyn.model import UsmModel
from usm_dyn.storage import write_text_atomic
from usm_dyn.version import __version__

#: Flags every generated file must compile with (issue 4: embedded C99, libm only).
CFLAGS = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror", "-pedantic")
#: Compiled at -O1 instead: long straight-line Jacobians, where -O2 took
#: four times as long to compile and bought nothing (thesis ``derivatives``:
#: 125 s at -O2, 30 s at -O1; fd_derivatives 60 against 65 us, xdot_jacobian 66
#: against 44 us, one run each, in C).


def cflags(group: str) -> tuple[str, ...]:
    """The compiler flags of a function group's library (:data:`CFLAGS`; -O1 for
    ``derivatives`` and every loop's Jacobian, see above)."""
    o1 = group == "derivatives" or group.endswith("_loop_jacobian")
    return tuple("-O1" if f == "-O2" and o1 else f for f in CFLAGS)

#: Modules whose source the generated code depends on; their bytes enter the cache key.
_SOURCES = ("usm_dyn.codegen.symbolic", "usm_dyn.codegen.build", "usm_dyn.codegen.aidc_step",
            "usm_dyn.codegen.closed_loop", "usm_dyn.codegen.derivatives", "usm_dyn.hydrodynamics", "usm_dyn.ops",
            "usm_dyn.dynamic_parameters",
            "usm_dyn.controllers.base", "usm_dyn.controllers.tracking", "usm_dyn.controllers.inverse_dynamics",
            "usm_dyn.controllers.aidc", "usm_dyn.controllers.sta", "usm_dyn.controllers.nrac",
            "usm_dyn.controllers.projection", "usm_dyn.controllers.closed_loop", "usm_dyn.controllers.scenario",
            "usm_dyn.controllers.allocation", "usm_dyn.controllers.outer_loop", "usm_dyn.controllers.impedance",
            "usm_dyn.controllers.force", "usm_dyn.controllers.registry", "usm_dyn.controllers.kinematics",
            "usm_dyn.contact", "usm_dyn.sensor")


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
    - ``aidc_step(...)``: one AIDC controller step, see :mod:`usm_dyn.codegen.aidc_step`;
    - ``dynamics_regressor(x, zeta_r, zeta_r_dot, current) -> Y`` (group ``"regressor"``):
      the regressor of every dynamic parameter, see :mod:`usm_dyn.dynamic_parameters`;
    - ``<loop>_rhs`` and ``<loop>_signals`` (builder and group ``<loop>``)
      and ``<loop>_jacobian`` (``<loop>_jacobian``) for each of :data:`LOOPS`:
      a whole closed loop, see :mod:`usm_dyn.codegen.closed_loop`;
    - ``fd_derivatives``, ``xdot_jacobian`` (``"derivatives"`` builds both) and
      ``rk4_step``, ``euler_step`` (``"steps"``): see :mod:`usm_dyn.codegen.derivatives`.

    Args:
        usm: The model.
        only: Builder names to build (default those of the ``"model"`` group,
            :data:`GROUPS`), e.g. ``("forward_dynamics",)``; ``"aidc_loop"``
            builds the AIDC loop's functions.
    """
    from usm_dyn.codegen.aidc_step import aidc_step_function
    from usm_dyn.codegen.derivatives import derivative_functions, step_functions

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
        return [ca.Function(pre + name, list(inputs.values()), [ca.densify(v) for v in outputs.values()],
                            list(inputs), list(outputs))]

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
        "dynamics_regressor": lambda: fn("dynamics_regressor",
                                         {"x": x, "zeta_r": zr, "zeta_r_dot": zrd, "current": cur},
                                         {"Y": sym.dynamics_regressor(x, zr, zrd, cur)}),
        **{loop: functools.partial(_loop, usm, sym, pre, loop, "loop") for loop in ALL_LOOPS},
        **{loop + "_jacobian": functools.partial(_loop, usm, sym, pre, loop, "jacobian") for loop in ALL_LOOPS},
        "derivatives": lambda: derivative_functions(sym, pre),  # fd_derivatives and xdot_jacobian
        "steps": lambda: step_functions(sym, pre),  # rk4_step and euler_step
    }
    only = GROUPS["model"] if only is None else tuple(only)
    unknown = set(only) - set(builders)
    if unknown:
        raise CodegenError(f"unknown generated functions {sorted(unknown)}; expected some of {list(builders)}")
    return [f for name, build in builders.items() if name in only for f in build()]


#: The generated closed loops (:mod:`usm_dyn.codegen.closed_loop`), each by
#: its controller's command-line name (the class's ``name``; its ``loop`` is the key).
#: Each loop is a group of its own, its exact Jacobian another (``<loop>_jacobian``):
#: that one is 20 times the right-hand side's code (12.9 MB of C for AIDC on
#: thesis, 3 min at -O1), so it is built only when a run asks for it.
LOOPS: dict[str, str] = {"id_loop": "id", "aidc_loop": "aidc", "sta_loop": "sta", "nrac_loop": "nrac",
                         "aidc_full_loop": "aidc-full"}

#: The generated interaction loops (thesis ch. 5): every motion loop inside
#: every outer loop (or none), on spec §6's valve and wall or in free motion,
#: by name -> ``(motion loop, outer loop key or None, contact key)``
#: (:func:`usm_dyn.codegen.closed_loop.compose_loop_name`). Built on first use only.
INTERACTION_LOOPS: dict[str, tuple[str, str | None, str]] = {
    compose_loop_name(loop, outer, contact): (loop, outer, contact)
    for loop in LOOPS for outer in (None, "ic", "fc_rate", "fc_position") for contact in ("valve_wall", "")
    if outer is not None or contact
}


#: Every generated loop: the motion loops, then the interaction loops.
ALL_LOOPS: tuple[str, ...] = (*LOOPS, *INTERACTION_LOOPS)


def _loop(usm: UsmModel, sym: SymbolicUsm, prefix: str, loop: str, part: str) -> list[ca.Function]:
    from usm_dyn.codegen.closed_loop import loop_functions
    from usm_dyn.controllers.registry import CONTACTS, MOTION_CONTROLLERS, OUTER_LOOPS

    motion, outer, contact = INTERACTION_LOOPS.get(loop, (loop, None, None))
    cls = MOTION_CONTROLLERS[LOOPS[motion]]
    # The default gains and parameters give the inputs' shapes; their values are inputs.
    outer_loop = None if outer is None else OUTER_LOOPS[outer]()
    return loop_functions(sym, cls.with_thesis_gains(usm), prefix, part, outer_loop,
                          None if contact is None else CONTACTS[contact]())


#: The generated functions in groups, each compiled into a library of its own
#: when first needed (the compiled backend loads ``model`` at once, the others
#: on first use), so that a build compiles only what is used.
GROUPS: dict[str, tuple[str, ...]] = {
    "model": ("phi", "eom", "coriolis_matrix", "inverse_dynamics", "forward_dynamics", "state_derivative",
              "aidc_step"),
    "derivatives": ("derivatives",),
    "regressor": ("dynamics_regressor",),
    "steps": ("steps",),
    **{loop: (loop,) for loop in ALL_LOOPS},
    **{loop + "_jacobian": (loop + "_jacobian",) for loop in ALL_LOOPS},
}


def _group(group: str) -> str:
    if group not in GROUPS:
        raise CodegenError(f"unknown function group {group!r}; expected one of {list(GROUPS)}")
    return group


def signature(f: ca.Function) -> dict:
    """Inputs, outputs (name, rows, cols; dense, column-major) and work sizes of ``f``."""
    def io(names, sparsity):
        return [{"name": n, "rows": sparsity(i).size1(), "cols": sparsity(i).size2()} for i, n in enumerate(names)]

    return {
        "name": f.name(),
        "inputs": io(f.name_in(), f.sparsity_in),
        "outputs": io(f.name_out(), f.sparsity_out),
        "work": {"sz_arg": f.sz_arg(), "sz_res": f.sz_res(), "sz_iw": f.sz_iw(), "sz_w": f.sz_w()},
        "instructions": f.n_instructions(),
    }


def generator_sources() -> list[Path]:
    """The source files of :data:`_SOURCES`, wherever the package is installed."""
    return [Path(importlib.util.find_spec(module).origin) for module in _SOURCES]


def identity(usm: UsmModel, group: str = "model") -> dict:
    """What the generated code of a function group depends on; its hash is the cache key."""
    sources = hashlib.sha256()
    for path in generator_sources():
        sources.update(path.read_bytes())
    return {
        "generator": "usm-dyn codegen",
        "usm_dyn_version": __version__,
        "casadi_version": ca.__version__,
        "pinocchio_version": pin.__version__,  # it parses the URDF into the model the code is built from
        "variant": usm.variant,
        "group": _group(group),
        "builders": list(GROUPS[group]),
        "chain": {"links": usm.chain.links, "joint_axes": usm.chain.joint_axes},
        "urdf_sha256": hashlib.sha256(usm.urdf_text.encode()).hexdigest(),
        "params_sha256": usm.params.digest(),
        "inertial_sha256": None if usm.inertial is None else usm.inertial.digest(),
        "hydrodynamics": usm.hydrodynamics,
        "generator_sources_sha256": sources.hexdigest(),
        "cflags": list(cflags(group)),
    }


def cache_key(usm: UsmModel, group: str = "model") -> str:
    """The cache key of ``usm``'s library of ``group`` (:data:`GROUPS`)."""
    return hashlib.sha256(json.dumps(identity(usm, group), sort_keys=True).encode()).hexdigest()[:20]


def _header(name: str, key: str, variant: str, group: str) -> str:
    return (
        f"/* {name}: GENERATED by usm-dyn codegen - DO NOT EDIT.\n"
        f" * Regenerate: usm codegen --variant {variant} --group {group} --out <dir>   (cache key {key})\n"
        " * Inputs and outputs: manifest.json beside this file; usage: codegen/README.md. */\n"
    )


_DEFINITION = re.compile(r"^(?:static |CASADI_SYMBOL_EXPORT )[^;=]*\(([^()]*)\) \{$")


def _mark_parameters_used(c_source: str) -> str:
    """Add ``(void)p;`` for every parameter of every function definition.

    casadi's generated functions share one signature, so many ignore some
    parameters; the casts keep ``-Wextra -Werror`` (unused-parameter) clean
    without a pragma that would hide real warnings.
    """
    out = []
    for line in c_source.splitlines():
        out.append(line)
        m = _DEFINITION.match(line)
        if m and m.group(1).strip() not in ("", "void"):
            names = [re.findall(r"\w+", decl)[-1] for decl in m.group(1).split(",")]
            out.append("  " + " ".join(f"(void){n};" for n in names))
    return "\n".join(out) + "\n"


def generate(usm: UsmModel, out_dir: str | os.PathLike, group: str = "model", only: tuple[str, ...] | None = None
             ) -> dict:
    """Write ``<prefix><group>.c``, ``<prefix><group>.h`` and ``manifest.json`` into ``out_dir``.

    Args:
        usm: The model.
        out_dir: Output folder (created if missing).
        group: The function group (:data:`GROUPS`); ``"model"`` gives
            ``usm_<variant>_model.c``, the embedded library.
        only: Builders to generate instead of the group's (a benchmark's
            subset; the manifest then lists only those).

    Returns:
        The manifest: :func:`identity` plus the key, the file names and every
        function's :func:`signature`.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CodegenError(f"cannot write the generated sources into {out}: {exc.strerror or exc}") from exc
    funcs = build_functions(usm, GROUPS[_group(group)] if only is None else only)
    base = prefix_of(usm) + group
    key = cache_key(usm, group)
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(base + ".c", {"with_header": True, "casadi_int": "long long int"})
        for f in funcs:
            cg.add(f)
        cg.generate(tmp + os.sep)
        for ext in (".c", ".h"):
            text = (Path(tmp) / (base + ext)).read_text()
            if ext == ".c":
                text = _mark_parameters_used(text)
            write_text_atomic(out / (base + ext), _header(base + ext, key, usm.variant, group) + text)
    manifest = {
        **identity(usm, group),
        "cache_key": key,
        "prefix": prefix_of(usm),
        "source": base + ".c",
        "header": base + ".h",
        "casadi_int": "long long int",
        "casadi_real": "double",
        "functions": [signature(f) for f in funcs],
    }
    write_text_atomic(out / "manifest.json", json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    return manifest


def compile_shared(src: Path, lib: Path, flags: tuple[str, ...] = CFLAGS) -> None:
    """Compile ``src`` into the shared library ``lib`` with ``flags`` (default :data:`CFLAGS`)."""
    cmd = compiler() + list(flags) + ["-fPIC", "-shared", str(src), "-o", str(lib), "-lm"]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise CodegenError(f"compiling {src} failed: {exc}") from exc
    if proc.returncode != 0:
        raise CodegenError(f"compiling {src} failed ({' '.join(cmd)}):\n{proc.stderr[-2000:]}")


@dataclass(frozen=True)
class BuiltLibrary:
    """A generated and compiled library in the cache."""

    path: Path  # the shared object
    manifest: dict
    built: bool = False  # whether this call generated and compiled it (False: found in the cache)


#: The cache's folder of build locks, one file per entry (:func:`_entry_lock`).
LOCKS = ".locks"

#: The file of a cache entry that records the SHA-256 of its manifest and library.
CHECKSUMS = "checksums.json"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _valid_entry(entry: Path, key: str) -> dict | None:
    """The manifest of a complete, unaltered cache entry, else None.

    An entry is trusted only if its checksums file matches the manifest and the
    library byte for byte: a truncated library would crash the process when
    loaded (SIGBUS), and altered work sizes in the manifest would make the
    binding's buffers too small.
    """
    try:
        sums = json.loads((entry / CHECKSUMS).read_text())
        manifest_text = (entry / "manifest.json").read_text()
        manifest_sum = hashlib.sha256(manifest_text.encode()).hexdigest()
        if not isinstance(sums, dict) or sums.get("manifest.json") != manifest_sum \
                or sums.get("libusm.so") != _sha256(entry / "libusm.so"):
            return None
        manifest = json.loads(manifest_text)
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or manifest.get("cache_key") != key \
            or not isinstance(manifest.get("functions"), list):
        return None
    return manifest


def _build_entry(usm: UsmModel, root: Path, key: str, group: str) -> None:
    """Generate, compile and checksum into a temporary folder, then rename it to the entry."""
    compiler()  # fail early, before the symbolic build
    try:
        root.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{key}.", dir=root))
    except OSError as exc:
        raise CodegenError(f"cannot write the codegen cache {root}: {exc}") from exc
    try:
        manifest = generate(usm, tmp, group)
        compile_shared(tmp / manifest["source"], tmp / "libusm.so", cflags(group))
        write_text_atomic(tmp / CHECKSUMS, json.dumps({"manifest.json": _sha256(tmp / "manifest.json"),
                                                       "libusm.so": _sha256(tmp / "libusm.so")}, indent=2) + "\n")
        try:
            os.rename(tmp, root / key)
        except OSError:  # another process finished first; its entry is checked by the caller
            if not (root / key).exists():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def ensure_library(usm: UsmModel, cache_dir: str | os.PathLike | None = None, group: str = "model") -> BuiltLibrary:
    """The compiled library of ``usm``'s function ``group``, generated and compiled on a cache miss.

    A miss takes the entry's lock (:func:`_entry_lock`), so that processes
    that need the same entry at once (Dask workers, parallel studies) compile
    it once: the first builds, the others wait and then find it. The build
    happens in a temporary folder that is renamed into place, so an
    interrupted build never leaves a partial entry. An entry that is
    incomplete or altered (its checksums do not match) is moved aside and
    rebuilt.
    """
    root = Path(cache_dir) if cache_dir is not None else cache_root()
    key = cache_key(usm, group)
    entry = root / key
    manifest = _valid_entry(entry, key) if entry.exists() else None
    if manifest is not None:  # the usual case: no lock needed to read a finished entry
        return BuiltLibrary(entry / "libusm.so", manifest)
    compiler()  # fail early, before anything is written to the cache
    with _entry_lock(root, key):
        if entry.exists():
            manifest = _valid_entry(entry, key)
            if manifest is not None:  # another process built it while this one waited
                return BuiltLibrary(entry / "libusm.so", manifest)
            # Corrupt: move it out of the way atomically, then build a fresh one.
            aside = root / f".{key}.corrupt.{os.getpid()}"
            try:
                os.rename(entry, aside)
            except OSError:
                pass
            shutil.rmtree(aside, ignore_errors=True)
        _build_entry(usm, root, key, group)
        manifest = _valid_entry(entry, key)
    if manifest is None:
        raise CodegenError(f"codegen cache entry {entry} is still incomplete after a rebuild")
    return BuiltLibrary(entry / "libusm.so", manifest, built=True)


@contextlib.contextmanager
def _entry_lock(root: Path, key: str):
    """An exclusive lock on building the cache entry ``key``, across processes
    (``flock`` on ``<root>/.locks/<key>``; released when the process exits,
    however it exits)."""
    try:
        (root / LOCKS).mkdir(parents=True, exist_ok=True)
        handle = open(root / LOCKS / key, "a+")
    except OSError as exc:
        raise CodegenError(f"cannot write the codegen cache {root}: {exc}") from exc
    with handle:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(handle.fileno(), fcntl.LOCK_UN)


@functools.lru_cache(maxsize=None)
def _load(path: str):
    from usm_dyn.codegen.binding import Library

    # The binding's extension lives in the same cache as the library.
    return Library(path, cache_dir=str(Path(path).parent.parent))


def load_library(usm: UsmModel, cache_dir=None, group: str = "model"):
    """The :class:`usm_dyn.codegen.binding.Library` of ``usm``'s ``group`` (one per process and key)."""
    built = ensure_library(usm, cache_dir, group)
    lib = _load(str(built.path))
    lib.attach_manifest(built.manifest)
    return lib
