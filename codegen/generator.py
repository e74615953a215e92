"""The code generator the backends are given (:func:`usm_dyn.load` hands it over): the one door from
a model to its generated code, so that the backends never import codegen.

It reaches the function groups (:mod:`usm_dyn.codegen.build`) and the compiled sampled loop
(:mod:`usm_dyn.codegen.sil`).
"""

from __future__ import annotations

from pathlib import Path

from usm_dyn.codegen.build import build_functions, cache_key, load_library
from usm_dyn.codegen.compiler.cache import valid_entry
from usm_dyn.codegen.compiler.toolchain import cache_root, compiler
from usm_dyn.codegen.generators.groups import GROUPS, group_name, prefix_of
from usm_dyn.plant.model import UsmModel


class Generator:
    """What the backends are given to reach the generated code (:func:`usm_dyn.load` hands it over):
    the groups, each group's casadi Functions for casadi's virtual machine, and
    each group's compiled library."""

    @property
    def groups(self) -> tuple[str, ...]:
        """Every function group (:data:`~usm_dyn.codegen.generators.groups.GROUPS`)."""
        return tuple(GROUPS)

    def functions(self, usm: UsmModel, group: str) -> dict:
        """The casadi Functions of ``usm``'s ``group``, by short name (no compiler needed)."""
        prefix = prefix_of(usm)
        return {f.name()[len(prefix) :]: f for f in build_functions(usm, GROUPS[group_name(group)])}

    def built(self, usm: UsmModel, cache_dir, group: str) -> bool:
        """Whether ``usm``'s ``group`` is in the cache already (no build needed)."""
        root = Path(cache_dir) if cache_dir is not None else cache_root()
        key = cache_key(usm, group)
        return valid_entry(root / key, key) is not None

    def require_compiler(self) -> None:
        """Raise the CodegenError of a missing C compiler now (what a build would need)."""
        compiler()

    def cache_key(self, usm: UsmModel, group: str) -> str:
        """The cache key of ``usm``'s ``group`` (nothing is built)."""
        return cache_key(usm, group)

    def sampled_run(self, loop, x0, t_final, fixed_step, dt_out, cache_dir, progress: bool = False):
        """A sampled run of ``loop`` in C (:func:`usm_dyn.codegen.sil.native_run`)."""
        from usm_dyn.codegen.sil import native_run

        return native_run(loop, x0, t_final, fixed_step, dt_out, cache_dir, progress)

    def library(self, usm: UsmModel, cache_dir, group: str):
        """The compiled :class:`~usm_dyn.codegen.compiler.binding.Library` of ``usm``'s ``group``."""
        return load_library(usm, cache_dir, group)


#: The generator the backends are given.
GENERATOR = Generator()
