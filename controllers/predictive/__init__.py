"""Predictive control (thesis 6.2, ``docs/nmpc.md``): a controller that plans the thrusts and torques
over a horizon on the whole model, within the actuators' limits, instead of a law followed by an
allocation. Multiple shooting and its solvers (:mod:`.shooting`), the NMPC on the USM (:mod:`.nmpc`).

The model's exact derivatives and symbolic step reach it through the model's own methods
(:meth:`~usm_dyn.plant.model.UsmModel.state_derivative_jacobian_unchecked`,
:meth:`~usm_dyn.plant.model.UsmModel.generated_functions`), never through codegen.

Layer: part of controllers; it may import the core, the plant and simulation.
"""
