"""The compiled backend: the same model, with its hydrodynamic terms in generated C.

:class:`CompiledUsmModel` is a :class:`~usm_dyn.model.UsmModel` whose
equations-of-motion terms, drag regressor, forward dynamics and state
derivative call the C library that :mod:`usm_dyn.codegen.build` generates from the
model and compiles on first use. Kinematics, Jacobians and energies stay on
Pinocchio, which is already compiled. Results agree with the numpy backend
to rounding (the tests hold them to 1e-9).

Load it with ``usm_dyn.load(variant, backend="compiled")``. It reaches the
code generator through one seam, :func:`codegen_library`.
"""

from __future__ import annotations

import numpy as np

from usm_dyn.errors import NonFiniteError
from usm_dyn.model import QUATERNION_GAIN, UsmModel
from usm_dyn.state import as_vector


def codegen_library(usm: UsmModel, cache_dir=None):
    """The compiled library of ``usm``: the one seam from the model layer to codegen.

    The model layer imports nothing from :mod:`usm_dyn.codegen`, which is
    built on top of it (it reads the Pinocchio model and evaluates the
    controllers' laws symbolically). The compiled backend needs the library
    codegen builds, so it imports codegen here, lazily, and nowhere else;
    ``tests/test_layers.py`` holds the project to that.

    Args:
        usm: The model whose functions to generate and compile.
        cache_dir: Codegen cache folder (default: :func:`usm_dyn.codegen.build.cache_root`).

    Returns:
        A :class:`usm_dyn.codegen.binding.Library`.
    """
    from usm_dyn.codegen.build import load_library  # the seam (see above)

    return load_library(usm, cache_dir)


class CompiledUsmModel(UsmModel):
    """A :class:`UsmModel` on the generated C functions.

    Args:
        cache_dir: Codegen cache folder (default: :func:`usm_dyn.codegen.build.cache_root`).
        Other arguments: as :class:`UsmModel`.

    Raises:
        CodegenError: no C compiler, or the build failed.
    """

    backend = "compiled"

    def __init__(self, *args, cache_dir=None, **kwargs):
        super().__init__(*args, **kwargs)
        self._cache_dir = cache_dir
        self.library = codegen_library(self, cache_dir)
        f = self.library.function
        self._phi, self._eom, self._C = f("phi"), f("eom"), f("coriolis_matrix")
        self._id, self._fd, self._xdot = f("inverse_dynamics"), f("forward_dynamics"), f("state_derivative")
        self._no_wrench = np.zeros(6)

    def _backend_options(self) -> dict:
        return {"cache_dir": self._cache_dir}

    def _eom_terms(self, x, zeta_r=None):
        x = self._check(x)
        zeta_r = x[self.layout.zeta] if zeta_r is None else as_vector(zeta_r, self.nv, "zeta_r")
        return self._eom(x, zeta_r, self._theta, self._current)

    # The docstrings are UsmModel's; only the evaluation differs.
    def mass_matrix(self, x, ee_inertia=None):
        M = self._eom_terms(x)[0]
        return M if ee_inertia is None else self._with_ee_load(self._terms(x), M, self._valid_ee_inertia(ee_inertia))

    def coriolis(self, x):
        return self._eom_terms(x)[1]

    def coriolis_matrix(self, x):
        return self._C(self._check(x))[0]

    def damping(self, x, zeta_r=None):
        return self._eom_terms(x, zeta_r)[2]

    def restoring(self, x):
        return self._eom_terms(x)[3]

    def thrust_matrix(self, x):
        return self._eom_terms(x)[4]

    def drag_regressor(self, x, zeta_r=None):
        x = self._check(x)
        zeta_r = x[self.layout.zeta] if zeta_r is None else as_vector(zeta_r, self.nv, "zeta_r")
        return self._phi(x, zeta_r, self._current)[0]

    def inverse_dynamics(self, x, zeta_r, zeta_r_dot):
        x = self._check(x)
        return self._id(x, as_vector(zeta_r, self.nv, "zeta_r"), as_vector(zeta_r_dot, self.nv, "zeta_r_dot"))[0]

    def _forward_dynamics(self, x, u_T, u_J, h_ee, t=None, ee_inertia=None):
        if ee_inertia is not None:
            # The generated articulated-body pass has no end-effector load:
            # the numpy assembly of UsmModel adds it to M.
            return super()._forward_dynamics(x, u_T, u_J, h_ee, t, ee_inertia)
        zeta_dot = self._fd(x, u_T, u_J, self._no_wrench if h_ee is None else h_ee, self._theta, self._current)[0]
        if not np.all(np.isfinite(zeta_dot)):
            super()._forward_dynamics(x, u_T, u_J, h_ee, t)  # names the term that went bad
            raise NonFiniteError(f"zeta_dot is not finite: {zeta_dot.tolist()}", t, "zeta_dot")
        return zeta_dot

    def state_derivative_unchecked(
        self, x, u_T, u_J, h_ee=None, gamma: float = QUATERNION_GAIN, t=None, ee_inertia=None
    ):
        if ee_inertia is not None:
            return super().state_derivative_unchecked(x, u_T, u_J, h_ee, gamma, t, ee_inertia)
        x_dot = self._xdot(x, u_T, u_J, self._no_wrench if h_ee is None else h_ee, self._theta, self._current, gamma)[0]
        if not np.all(np.isfinite(x_dot)):
            self._forward_dynamics(x, u_T, u_J, h_ee, t)
            raise NonFiniteError(f"x_dot is not finite: {x_dot.tolist()}", t, "x_dot")
        return x_dot

    def describe(self) -> dict:
        out = super().describe()
        out["codegen_cache_key"] = self.library.manifest["cache_key"]
        return out


for _name in ("mass_matrix", "coriolis", "coriolis_matrix", "damping", "restoring", "thrust_matrix", "drag_regressor",
              "inverse_dynamics", "state_derivative_unchecked"):
    getattr(CompiledUsmModel, _name).__doc__ = getattr(UsmModel, _name).__doc__
