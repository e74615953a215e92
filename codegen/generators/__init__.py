"""The generators: casadi expressions of the model, its derivatives, the AIDC step and the closed loops.

They evaluate the laws of :mod:`usm_dyn.controllers` and the model terms of
:mod:`usm_dyn.plant` on casadi symbols (:data:`~usm_dyn.codegen.generators.symbolic.CASADI`),
the same methods numpy runs. :mod:`~usm_dyn.codegen.generators.groups`
names the groups; its import closure is what the cache key hashes.

Layer: part of codegen; it may import the core, the plant, simulation and the controllers.
"""
