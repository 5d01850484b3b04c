"""Force terms, one module each; the registry maps physics names to classes.

Adding a term: write ``forces/<name>.py`` with a :class:`~mdfilm.forces.base.Term` subclass
and add one line here.
"""
from .area_liquid import AreaLiquid
from .base import LammpsRefusal, Term
from .bending import Bending
from .contact import Contact
from .gravity_linear import GravityLinear
from .indenter import Indenter
from .liquid_springs import LiquidSprings
from .stretch import Stretch
from .tension_field import TensionField
from .tilted_gravity import TiltedGravity

TERMS: dict[str, type[Term]] = {
    cls.name: cls
    for cls in (Stretch, Bending, LiquidSprings, GravityLinear, TiltedGravity, Contact, Indenter,
                TensionField, AreaLiquid)
}

__all__ = ["TERMS", "Term", "Stretch", "Bending", "LiquidSprings", "GravityLinear",
           "TiltedGravity", "Contact", "Indenter", "TensionField", "AreaLiquid", "LammpsRefusal"]
