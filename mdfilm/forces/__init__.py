"""Force terms, one module each; the registry maps physics names to classes.

Adding a term is one module and one registry line: write ``forces/<name>.py`` with a
:class:`~mdfilm.forces.base.Term` subclass that implements the whole interface (``enabled``
when a config switch rules it, ``decide``, ``build``, ``compute``,
``omega2_bound``/``omega2_of``, ``hessian_blocks``, ``hessian_sparse``, ``lammps``, and the
optional hooks: ``save_state``/``restore_state``, ``touched``, ``check``,
``accepts_prediction``, ``pending_bytes``; the capabilities ``is_gravity``, ``is_probe``,
``bath_stiffness``; the declarations ``stencil``, ``physics_switch``, ``label``) and add it to
the ``register`` loop below. Nothing else changes: the scene decides and builds the
registered terms in the registry's order (the evaluation order and the order of the
``e_<term>`` columns), the system sums their ``omega^2`` bounds and fuses those that declare
a stencil slot into the lattice pass, the block-Jacobi preconditioner sums their diagonal
Hessian blocks, the Newton solver's preconditioner (:func:`mdfilm.hessian.stiff_hessian`)
their sparse Hessians, and the LAMMPS export asks each one for its lines or its refusal.
``tests/test_toy_term.py`` proves it with terms registered from the test file alone, and
``docs/TERMS.md`` describes each declaration.
"""
from ._kernels import SQRT3
from .area_liquid import AreaLiquid
from .base import (Decision, LammpsPart, LammpsRefusal, ModelSwitch, StencilSlot, Term,
                   switch_value)
from .bending import Bending
from .contact import Contact
from .gravity_linear import GravityLinear
from .indenter import Indenter
from .liquid_springs import LiquidSprings
from .sheet_shape import SheetShape
from .stretch import Stretch
from .tension_field import TensionField
from .tilted_gravity import TiltedGravity

#: name -> term class, in evaluation order
TERMS: dict[str, type[Term]] = {}


def register(cls: type[Term]) -> type[Term]:
    """Add a term class to the registry (at the end of the evaluation order); returns it, so
    it can decorate the class. A name already registered is an error."""
    if not (isinstance(cls, type) and issubclass(cls, Term)):
        raise TypeError(f"{cls!r} is not a Term subclass")
    if cls.name in TERMS and TERMS[cls.name] is not cls:
        raise ValueError(f"a term named {cls.name!r} is already registered")
    TERMS[cls.name] = cls
    return cls


def gravity_of(terms):
    """The gravity term (:attr:`Term.is_gravity`) among ``terms`` (instances or classes), or
    None: the one that weighs the lifted volume (a scene runs at most one)."""
    return next((t for t in terms if t.is_gravity), None)


def probe_of(terms):
    """The probe (:attr:`Term.is_probe`) among ``terms``, or None."""
    return next((t for t in terms if t.is_probe), None)


def bath_stiffness(terms) -> float:
    """The bath's spring constant (reduced) of the first of ``terms`` that is the bath's
    springs (:attr:`Term.bath_stiffness`), else ``gamma/sqrt(3)`` (gamma = 1): the scale the
    preconditioners' regularisations are set from."""
    for t in terms:
        if t.bath_stiffness is not None:
            return t.bath_stiffness
    return 1.0 / SQRT3


def physics_switches() -> dict[str, type[Term]]:
    """``[physics]`` key -> term class of the switches the registered terms declare for
    themselves (:attr:`Term.physics_switch`: ``"auto" | "on" | "off"``, read with
    :func:`~mdfilm.forces.base.switch_value`), for the config's validation."""
    return {cls.physics_switch: cls for cls in TERMS.values() if cls.physics_switch}


def unregister(name: str) -> None:
    """Remove a term class from the registry (tests that register a toy term)."""
    TERMS.pop(name, None)


for _cls in (Stretch, Bending, LiquidSprings, GravityLinear, TiltedGravity, Contact, Indenter,
             TensionField, AreaLiquid, SheetShape):
    register(_cls)

__all__ = ["TERMS", "register", "unregister", "gravity_of", "probe_of", "bath_stiffness",
           "physics_switches", "switch_value", "Term", "Decision", "LammpsPart", "StencilSlot",
           "ModelSwitch", "LammpsRefusal", "Stretch", "Bending", "LiquidSprings", "GravityLinear",
           "TiltedGravity", "Contact", "Indenter", "TensionField", "AreaLiquid", "SheetShape"]
