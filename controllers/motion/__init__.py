"""The motion controllers of thesis ch. 4.

ID (4.7), AIDC (4.10)-(4.11), the complete AIDC (spec §10), STA (4.33)-(4.44)
and NRAC (4.72)-(4.79).

Each writes its law once, in :meth:`~usm_dyn.controllers.base.Controller.law`,
against :mod:`usm_dyn.ops`: numpy runs it in the Python loop and casadi in
the generated code.

Layer: part of controllers; it may import the core, the plant and simulation.
"""
