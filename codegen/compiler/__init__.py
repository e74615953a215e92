"""The compiler side of codegen: the C compiler and the cache folder, the cache's entries and locks, the binding.

Nothing here knows what the functions compute: :mod:`usm_dyn.codegen.build`
hands the cache a folder-building callable, and the binding calls any
casadi-generated function.

Layer: part of codegen; it may import the core, the plant, simulation and the controllers.
"""
