"""The fused lattice stencil: the engine of :meth:`mdfilm.system.System.compute`.

:mod:`.plan` (NumPy) recognises the periodic lattice and checks the terms' topology against
it; :mod:`.kernels` (numba) holds the gather loops. A term takes part by the pass its class
declares (:attr:`~mdfilm.forces.base.Term.stencil`, a
:class:`~mdfilm.forces.base.StencilSlot`: one of :data:`.kernels.KINDS`, or ``"site"``, any
per-particle function); neither module names a term. The physics is not here: every formula the
kernels evaluate (bond coefficients, the hinge term, the tilted-triangle gradient, the
indenter's push, linear gravity) is a small ``@njit(inline="always")`` function of
precomputed geometry in its own term module, called by that term's scatter kernel and by the
stencil alike.
"""
from .kernels import fused_forces
from .plan import StencilPlan, build_plan, grid_shape, neighbour_table

__all__ = ["StencilPlan", "build_plan", "fused_forces", "grid_shape", "neighbour_table"]
