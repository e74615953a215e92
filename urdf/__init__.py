"""The robot description as package data: ``usm_params.toml`` and the generated URDF files.

This folder is installed as ``usm_dyn.data``; :func:`usm_dyn.plant.parameters.data_dir`
finds it with :mod:`importlib.resources`. Edit ``usm_params.toml`` or
:mod:`usm_dyn.plant.urdf`, then run ``make urdf``.
"""
