"""The compiled backend: the same model, with its hydrodynamic terms in generated C.

:class:`CompiledUsmModel` is a :class:`~usm_dyn.plant.model.UsmModel` whose
equations-of-motion terms, drag regressor, forward dynamics and state
derivative call the C library that :mod:`usm_dyn.codegen.build` generates from the
model and compiles on first use. Kinematics, Jacobians and energies stay on
Pinocchio, which is already compiled. Results agree with the numpy backend
to rounding (the tests hold them to 1e-9).

Load it with ``usm_dyn.load(variant, backend="compiled")``, which hands it
the code generator (:class:`usm_dyn.codegen.generator.Generator`): the backends
sit below codegen and never import it.
"""

from __future__ import annotations

import inspect
import threading

import numpy as np

from usm_dyn.errors import CodegenError, InputCheckError, NonFiniteError, summarize
from usm_dyn.plant.model import QUATERNION_GAIN, DynamicsDerivatives, StateJacobian, UsmModel
from usm_dyn.plant.state import QUATERNION_TOL, STATE_BOUNDS, as_vector

#: What :meth:`CompiledUsmModel._bind` sets on first use.
_BOUND = frozenset({"library", "_phi", "_eom", "_C", "_id", "_fd", "_xdot", "_xdot_raw", "_fd_raw"})


class CompiledUsmModel(UsmModel):
    """A :class:`UsmModel` on the generated C functions.

    Every public method first tries the generated function directly: the
    binding checks in C that the state is a float64 array of the right size,
    finite, within :data:`~usm_dyn.plant.state.STATE_BOUNDS` and with a unit
    quaternion, and that the other inputs are finite arrays of their sizes.
    Anything else (a list, a bad value) falls back to the numpy backend's
    validation, so the errors are the same on both backends.

    Args:
        generator: What builds and loads the generated libraries
            (:class:`usm_dyn.codegen.generator.Generator`; :func:`usm_dyn.load` gives it).
        cache_dir: Codegen cache folder (default: :func:`usm_dyn.codegen.compiler.toolchain.cache_root`).
        Other arguments: as :class:`UsmModel`.

    Raises:
        CodegenError: no C compiler, or the build failed.
    """

    backend = "compiled"

    def __init__(self, *args, generator=None, cache_dir=None, **kwargs):
        super().__init__(*args, **kwargs)
        if generator is None:
            raise CodegenError(
                "the compiled backend needs the code generator: load the model with "
                "usm_dyn.load(..., backend='compiled') or usm_dyn.from_chain(..., backend='compiled')"
            )
        self._generator = generator
        self._cache_dir = cache_dir
        L = self.layout
        self._state_check = {
            "bounds": [(getattr(L, part).start, getattr(L, part).stop, bound) for part, bound in STATE_BOUNDS.items()],
            "unit": (L.p.start, L.p.stop, QUATERNION_TOL),
        }
        self._zeta = L.zeta
        self._libraries, self._generated = {}, {}
        self._zero_T, self._zero_J, self._no_wrench = np.zeros(self.n_thrusters), np.zeros(self.n_joints), np.zeros(6)
        self._bind_lock = threading.Lock()
        if not generator.built(self, cache_dir, "model"):
            generator.require_compiler()  # a missing compiler is said at load, not at the first call

    def __getattr__(self, name):
        # The model library is built (or loaded from the cache) on the first call
        # that needs it, not in the constructor: a controller's model that only
        # feeds a generated loop's inputs (spec §10) is never compiled.
        if name in _BOUND:
            self._bind()
            return self.__dict__[name]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def _bind(self) -> None:
        """Load the model library and bind its checked functions (once)."""
        with self.__dict__["_bind_lock"]:
            if "library" in self.__dict__:
                return
            lib = self._generator.library(self, self._cache_dir, "model")
            f, state = lib.function, self._state_check

            def checked(name, *constants, vectors=()):
                fn = f(name).bind(*constants).check("x", **state).check_outputs()
                for v in vectors:
                    fn.check(v)
                return fn

            bound = {
                "_phi": checked("phi", self._current, vectors=("zeta_r",)),
                "_eom": checked("eom", self._theta, self._current, vectors=("zeta_r",)),
                "_C": checked("coriolis_matrix"),
                "_id": checked("inverse_dynamics", vectors=("zeta_r", "zeta_r_dot")),
                "_fd": checked("forward_dynamics", self._theta, self._current, vectors=("u_T", "u_J", "h_ee")),
                "_xdot": checked("state_derivative", self._theta, self._current, vectors=("u_T", "u_J", "h_ee")),
                # The integrators' path: their iterates may have |p| != 1; outputs are checked by the caller.
                "_xdot_raw": f("state_derivative").bind(self._theta, self._current),
                "_fd_raw": f("forward_dynamics").bind(self._theta, self._current),
            }
            self.__dict__.update(bound)
            self.__dict__["library"] = lib  # last: its presence says the rest is bound

    def compile(self) -> "CompiledUsmModel":
        """Build (or load from the cache) the model library now, with a progress
        line on a first build, instead of on the first call that needs it."""
        self._bind()
        return self

    def _backend_options(self) -> dict:
        return {"generator": self._generator, "cache_dir": self._cache_dir}

    def library_of(self, group: str):
        """The compiled library of a function group (:data:`usm_dyn.codegen.generators.groups.GROUPS`),
        built on first use: ``"model"`` is :attr:`library`."""
        if group == "model":
            return self.library
        if group not in self._libraries:
            self._libraries[group] = self._generator.library(self, self._cache_dir, group)
        return self._libraries[group]

    def sampled_run(self, loop, x0, t_final: float, fixed_step: float, dt_out: float, progress: bool = False):
        """A sampled closed loop of this plant run in C, the whole run stepped natively
        (:func:`usm_dyn.codegen.sil.native_run`; built on first use, then from the cache)."""
        return self._generator.sampled_run(loop, x0, t_final, fixed_step, dt_out, self._cache_dir, progress)

    def library_built(self, group: str) -> bool:
        """Whether the library of ``group`` is loaded or in the cache (no compilation needed)."""
        return group == "model" or group in self._libraries or self._generator.built(self, self._cache_dir, group)

    def function_groups(self) -> tuple[str, ...]:
        """The names of every generated function group (:data:`usm_dyn.codegen.generators.groups.GROUPS`)."""
        return self._generator.groups

    def generated_functions(self, group: str) -> dict:
        cache = self.__dict__.setdefault("_vm_functions", {})
        if group not in cache:
            cache[group] = self._generator.functions(self, group)
        return cache[group]

    def _generated_function(self, group, name, *constants):
        # The constants are the model's own (theta, current): fixed per model, so the name is the key.
        key = (group, name)
        if key not in self._generated:
            self._generated[key] = self.library_of(group).function(name).bind(*constants)
        return self._generated[key]

    # The docstrings are UsmModel's; only the evaluation differs. Each method
    # tries the generated function on the arguments as given, and on anything
    # it refuses runs the numpy backend's validation (which raises the error,
    # or converts the arguments and calls the generated function again).
    def _eom_terms(self, x, zeta_r=None):
        try:
            return self._eom(x, x[self._zeta] if zeta_r is None else zeta_r)
        except (InputCheckError, TypeError, IndexError):
            x = self._check(x)
            zeta_r = x[self._zeta] if zeta_r is None else as_vector(zeta_r, self.nv, "zeta_r")
            return self._call(self._eom, x, zeta_r)

    def _call(self, fn, *args):
        """``fn(*args)`` on validated arguments: a refusal now is a non-finite result."""
        try:
            return fn(*args)
        except InputCheckError as exc:
            raise NonFiniteError(f"{exc.function}: {exc.name} is {exc.reason}", None, exc.name) from None

    def mass_matrix(self, x, ee_inertia=None):
        M = self._eom_terms(x)[0]
        return (
            M
            if ee_inertia is None
            else self._with_ee_load(self._terms(self._check(x)), M, self._valid_ee_inertia(ee_inertia))
        )

    def coriolis(self, x):
        return self._eom_terms(x)[1]

    def coriolis_matrix(self, x):
        try:
            return self._C(x)[0]
        except (InputCheckError, TypeError):
            return self._call(self._C, self._check(x))[0]

    def damping(self, x, zeta_r=None):
        return self._eom_terms(x, zeta_r)[2]

    def restoring(self, x):
        return self._eom_terms(x)[3]

    def thrust_matrix(self, x):
        return self._eom_terms(x)[4]

    def drag_regressor(self, x, zeta_r=None):
        try:
            return self._phi(x, x[self._zeta] if zeta_r is None else zeta_r)[0]
        except (InputCheckError, TypeError, IndexError):
            x = self._check(x)
            zeta_r = x[self._zeta] if zeta_r is None else as_vector(zeta_r, self.nv, "zeta_r")
            return self._call(self._phi, x, zeta_r)[0]

    def dynamics_regressor(self, x, zeta_r, zeta_r_dot):
        fn = self._generated.get(("checked", "dynamics_regressor"))
        if fn is None:  # the regressor's library is built on first use
            fn = self.library_of("regressor").function("dynamics_regressor").bind(self._current)
            fn.check("x", **self._state_check).check_outputs().check("zeta_r").check("zeta_r_dot")
            self._generated[("checked", "dynamics_regressor")] = fn
        try:
            return fn(x, zeta_r, zeta_r_dot)[0], self.parameter_layout.names
        except (InputCheckError, TypeError):
            x = self._check(x)
            return self._call(
                fn, x, as_vector(zeta_r, self.nv, "zeta_r"), as_vector(zeta_r_dot, self.nv, "zeta_r_dot")
            )[0], self.parameter_layout.names

    def inverse_dynamics(self, x, zeta_r, zeta_r_dot):
        try:
            return self._id(x, zeta_r, zeta_r_dot)[0]
        except (InputCheckError, TypeError):
            x = self._check(x)
            return self._call(
                self._id, x, as_vector(zeta_r, self.nv, "zeta_r"), as_vector(zeta_r_dot, self.nv, "zeta_r_dot")
            )[0]

    def forward_dynamics(self, x, u_T=None, u_J=None, h_ee=None, ee_inertia=None):
        if ee_inertia is None:
            try:
                return self._fd(
                    x,
                    self._zero_T if u_T is None else u_T,
                    self._zero_J if u_J is None else u_J,
                    self._no_wrench if h_ee is None else h_ee,
                )[0]
            except (InputCheckError, TypeError):
                pass  # validate as the numpy backend does
        return super().forward_dynamics(x, u_T, u_J, h_ee, ee_inertia)

    def state_derivative(self, x, u_T=None, u_J=None, h_ee=None, ee_inertia=None, *, gamma: float = QUATERNION_GAIN):
        if ee_inertia is None and type(gamma) is float and gamma >= 0.0 and gamma != float("inf"):
            try:
                return self._xdot(
                    x,
                    self._zero_T if u_T is None else u_T,
                    self._zero_J if u_J is None else u_J,
                    self._no_wrench if h_ee is None else h_ee,
                    gamma,
                )[0]
            except (InputCheckError, TypeError):
                pass
        return super().state_derivative(x, u_T, u_J, h_ee, ee_inertia, gamma=gamma)

    def _forward_dynamics(self, x, u_T, u_J, h_ee, t=None, ee_inertia=None):
        if ee_inertia is not None:
            # The generated articulated-body pass has no end-effector load:
            # the numpy assembly of UsmModel adds it to M.
            return super()._forward_dynamics(x, u_T, u_J, h_ee, t, ee_inertia)
        zeta_dot = self._fd_raw(x, u_T, u_J, self._no_wrench if h_ee is None else h_ee)[0]
        if not np.all(np.isfinite(zeta_dot)):
            super()._forward_dynamics(x, u_T, u_J, h_ee, t)  # names the term that went bad
            raise NonFiniteError(f"zeta_dot is not finite: {summarize(zeta_dot)}", t, "zeta_dot")
        return zeta_dot

    def state_derivative_unchecked(
        self, x, u_T, u_J, h_ee=None, gamma: float = QUATERNION_GAIN, t=None, ee_inertia=None
    ):
        if ee_inertia is not None:
            return super().state_derivative_unchecked(x, u_T, u_J, h_ee, gamma, t, ee_inertia)
        x_dot = self._xdot_raw(x, u_T, u_J, self._no_wrench if h_ee is None else h_ee, gamma)[0]
        if not np.all(np.isfinite(x_dot)):
            self._forward_dynamics(x, u_T, u_J, h_ee, t)
            raise NonFiniteError(f"x_dot is not finite: {summarize(x_dot)}", t, "x_dot")
        return x_dot

    # ------------------------------------------------------------ batches
    def _batch(self, name, X, args, kwargs):
        """One call in C for the whole batch; on a refusal (a bad row, an odd
        argument) the numpy backend's loop validates row by row and names it."""
        plan = self._batch_plan(name, X, args, kwargs)
        if plan is not None:
            fn, call_args, pick = plan
            try:
                return pick(fn.batch(*call_args))
            except (InputCheckError, TypeError, ValueError):
                pass
        return super()._batch(name, X, args, kwargs)

    def _batch_plan(self, name, X, args, kwargs):
        """``(function, inputs, output picker)`` of a batch, or None to loop."""
        a = inspect.signature(getattr(UsmModel, name).__wrapped__).bind(self, X, *args, **kwargs).arguments
        if a.get("ee_inertia") is not None:
            return None
        zeta = X[:, self._zeta]
        zr = a.get("zeta_r")
        zr = zeta if zr is None else zr
        eom = {"mass_matrix": 0, "coriolis": 1, "damping": 2, "restoring": 3, "thrust_matrix": 4}
        if name in eom:
            return self._eom, (X, zr), lambda out, k=eom[name]: out[k]
        if name == "coriolis_matrix":
            return self._C, (X,), lambda out: out[0]
        if name == "drag_regressor":
            return self._phi, (X, zr), lambda out: out[0]
        if name == "inverse_dynamics":
            return self._id, (X, a["zeta_r"], a["zeta_r_dot"]), lambda out: out[0]
        u_T, u_J, h_ee = (
            self._zero_T if a.get("u_T") is None else a["u_T"],
            self._zero_J if a.get("u_J") is None else a["u_J"],
            self._no_wrench if a.get("h_ee") is None else a["h_ee"],
        )
        if name == "forward_dynamics":
            return self._fd, (X, u_T, u_J, h_ee), lambda out: out[0]
        gamma = a.get("gamma", QUATERNION_GAIN)
        if name == "state_derivative" and type(gamma) is float and 0 <= gamma < float("inf"):
            return self._xdot, (X, u_T, u_J, h_ee, gamma), lambda out: out[0]
        if name == "forward_dynamics_derivatives":
            return (
                self._checked_derivative("fd_derivatives"),
                (X, u_T, u_J, h_ee),
                lambda out: DynamicsDerivatives(*out),
            )
        if name == "state_derivative_jacobian" and type(gamma) is float and 0 <= gamma < float("inf"):
            u = a.get("u")
            m = self.n_thrusters
            if u is None:
                u_T, u_J = self._zero_T, self._zero_J
            else:
                u = np.asarray(u, dtype=float)
                u_T, u_J = u[..., :m], u[..., m:]
            return (
                self._checked_derivative("xdot_jacobian"),
                (X, u_T, u_J, h_ee, gamma),
                lambda out: StateJacobian(*out),
            )
        return None

    def forward_dynamics_derivatives(self, x, u_T=None, u_J=None, h_ee=None):
        try:
            return DynamicsDerivatives(
                *self._checked_derivative("fd_derivatives")(
                    x,
                    self._zero_T if u_T is None else u_T,
                    self._zero_J if u_J is None else u_J,
                    self._no_wrench if h_ee is None else h_ee,
                )
            )
        except (InputCheckError, TypeError):
            return super().forward_dynamics_derivatives(x, u_T, u_J, h_ee)

    def state_derivative_jacobian(self, x, u=None, h_ee=None, *, gamma: float = QUATERNION_GAIN):
        m = self.n_thrusters
        if (
            type(gamma) is float
            and 0.0 <= gamma < float("inf")
            and (u is None or (type(u) is np.ndarray and u.shape == (m + self.n_joints,)))
        ):
            try:
                u_T, u_J = (self._zero_T, self._zero_J) if u is None else (u[:m], u[m:])
                return StateJacobian(
                    *self._checked_derivative("xdot_jacobian")(
                        x, u_T, u_J, self._no_wrench if h_ee is None else h_ee, gamma
                    )
                )
            except (InputCheckError, TypeError):
                pass
        return super().state_derivative_jacobian(x, u, h_ee, gamma=gamma)

    def _checked_derivative(self, name):
        """The derivative function with the public methods' state and input checks (for batches)."""
        key = ("checked", name)
        if key not in self._generated:
            fn = self.library_of("derivatives").function(name).bind(self._theta, self._current)
            fn.check("x", **self._state_check).check_outputs()
            for v in ("u_T", "u_J", "h_ee"):
                fn.check(v)
            self._generated[key] = fn
        return self._generated[key]

    def describe(self) -> dict:
        out = super().describe()
        out["codegen_cache_key"] = self._generator.cache_key(self, "model")
        return out


for _name in (
    "mass_matrix",
    "coriolis",
    "coriolis_matrix",
    "damping",
    "restoring",
    "thrust_matrix",
    "drag_regressor",
    "inverse_dynamics",
    "forward_dynamics",
    "state_derivative",
    "state_derivative_unchecked",
    "forward_dynamics_derivatives",
    "state_derivative_jacobian",
):
    getattr(CompiledUsmModel, _name).__doc__ = getattr(UsmModel, _name).__doc__
