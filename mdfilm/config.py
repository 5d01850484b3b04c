"""Run configuration: TOML into frozen, validated dataclasses.

A config file has nine tables. Four hold the physics, in SI, and their key names are fixed by
the project's interface (other tools depend on them)::

    [film]     radius, thickness, youngs_modulus, poisson_ratio (= 1/3 if omitted)
    [liquid]   surface_tension, density, gravity (= 9.81 if omitted)
    [domain]   half_width, spacing
    [indenter] radius, depth (the maximum depth), stiffness

The rest are numerical controls, all optional, in the engine's *reduced* units (lengths in the
lattice spacing ``a``, energies in ``gamma a^2``, forces in ``gamma a``, mass 1, time
``tau = 1``; see :mod:`mdfilm.units`): ``[physics]`` (which terms run and the contact
parameters), ``[protocol]``, ``[integrator]``, ``[output]`` and ``[run]``. Every key, its unit,
default and range is listed in ``docs/CONFIG.md``.

Everything is checked up front, before anything runs: the file, the table and key names
(with a did-you-mean), each value's type and range, and the contradictions between values
(a lattice too coarse for the capillary length, a domain too small for the film, ...). The
first problem raises :class:`ConfigError`, whose one-line message names the dotted key, the
value and what was expected. Problems that do not stop a run (a scene outside the theory's
validity, an unresolved wrinkle wavelength, ...) are collected in :attr:`Config.warnings`.

Values that a scene decides (``"auto"``) stay ``"auto"`` here: the scene resolves them and logs
what it chose. :meth:`Config.to_dict` is the full resolved config (every key, defaults filled
in) and round-trips through :func:`parse_config`.

Public API: :func:`load_config`, :func:`parse_config`, :class:`Config` (and one dataclass per
table: :class:`Film`, :class:`Liquid`, :class:`Domain`, :class:`IndenterCfg`, :class:`Physics`,
:class:`Protocol`, :class:`Integrator`, :class:`Output`, :class:`Run`), :class:`ConfigError`,
:data:`AUTO`, :data:`MAX_PARTICLES`.
"""
from __future__ import annotations

import dataclasses
import difflib
import json
import math
import numbers
import tomllib
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Callable, Mapping

__all__ = [
    "AUTO",
    "MAX_PARTICLES",
    "Config",
    "ConfigError",
    "Domain",
    "Film",
    "IndenterCfg",
    "Integrator",
    "Liquid",
    "Output",
    "Physics",
    "Protocol",
    "Run",
    "lattice_shape",
    "load_config",
    "parse_config",
]

from .units import SQRT3, film_moduli  # noqa: E402  (one definition each, in units)

AUTO = "auto"
"""Sentinel value of the keys whose value the scene chooses (and logs)."""

MAX_PARTICLES = 20_000_000
"""Largest lattice accepted (particles)."""

#: Bounds of the integer keys (what a run can allocate or represent): a record is a
#: force.csv row and ~1 kB of memory, a count is held in int64, the noise seed in uint64.
MAX_RECORDS = 1_000_000
MAX_COUNT = 2**62
MAX_SEED = 2**64 - 1
MAX_THREADS = 4096

BYTES_PER_PARTICLE = 1000
"""Rough memory per particle (state, force buffers, topology, neighbour list), for messages."""

CONTACT_CUTOFF_MIN = 1.0 / SQRT3
CONTACT_CUTOFF_MAX = SQRT3


# ---------------------------------------------------------------------------------------------
# The error
# ---------------------------------------------------------------------------------------------

class _Missing:
    def __repr__(self) -> str:  # pragma: no cover - cosmetic
        return "<missing>"


MISSING: Any = _Missing()
"""The ``value`` of a :class:`ConfigError` for a required key that is absent."""


def _fmt_value(v: Any, limit: int = 60) -> str:
    """A value as it would be written in TOML, shortened, on one line."""
    if v is MISSING:
        s = "<missing>"
    elif isinstance(v, bool):
        s = "true" if v else "false"
    elif isinstance(v, float):
        s = "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf
                                         else repr(v))
    elif isinstance(v, numbers.Integral):
        s = str(int(v))
    elif isinstance(v, numbers.Real):
        s = _fmt_value(float(v), limit)
    elif isinstance(v, str):
        s = json.dumps(v, ensure_ascii=False)
    elif isinstance(v, Mapping):
        s = "{" + ", ".join(f"{k} = {_fmt_value(x, limit)}" for k, x in v.items()) + "}"
    elif isinstance(v, (list, tuple)):
        s = "[" + ", ".join(_fmt_value(x, limit) for x in v) + "]"
    else:
        s = repr(v)
    s = " ".join(s.split())
    return s if len(s) <= limit else s[: limit - 3] + "..."


def _one_line(s: str) -> str:
    return " ".join(str(s).split())


class ConfigError(ValueError):
    """A bad config, found before anything runs.

    Attributes
    ----------
    key : str or None
        Dotted key, e.g. ``"film.radius"``; ``None`` for a problem with the file itself.
    value : object
        The offending value (:data:`MISSING` for an absent required key; the path for a
        file-level problem).
    expected : str
        What was expected, e.g. ``"a positive length in m"``.
    problem : str or None
        What is wrong when it is not just "not what was expected" (e.g. ``"unknown key"``).
    hint : str or None
        Extra help: a did-you-mean, the reason behind a limit.
    source : str or None
        The file the config came from, if any.

    ``str(err)`` is a single line, ``"<key> = <value>: expected <expected>[; <hint>]"``, e.g.
    ``film.radius = -0.01: expected a positive length in m``; for file-level problems it
    starts with the file name.
    """

    def __init__(self, key: str | None, value: Any, expected: str, *, problem: str | None = None,
                 hint: str | None = None, source: str | None = None):
        self.key = key
        self.value = value
        self.expected = _one_line(expected)
        self.problem = _one_line(problem) if problem else None
        self.hint = _one_line(hint) if hint else None
        self.source = source
        super().__init__(self.message)

    @property
    def message(self) -> str:
        if self.key is None:
            head = str(self.source if self.source is not None else self.value)
        elif self.value is MISSING:
            head = f"{self.key} is missing"
        else:
            head = f"{self.key} = {_fmt_value(self.value)}"
        if self.problem:
            body = f"{self.problem} (expected {self.expected})"
        else:
            body = f"expected {self.expected}"
        msg = f"{head}: {body}"
        if self.hint:
            msg += f"; {self.hint}"
        return _one_line(msg)

    def __str__(self) -> str:
        return self.message


# ---------------------------------------------------------------------------------------------
# The dataclasses (their defaults are the documented defaults; fields without one are required)
# ---------------------------------------------------------------------------------------------

#: A graded mesh's run deeper than this (l_curv) is warned about: no self-contact there; the
#: R/l_c = 8 film on the coarser graded mesh was clean at 0.65 l_curv (the deepest depth
#: checked clean) and had passed through itself at 0.95 (the finer mesh's force there agreed
#: with the lattice's to 0.25 %: docs/MESH.md)
GRADED_NO_CONTACT_DEPTH = 0.65

@dataclass(frozen=True)
class Film:
    """``[film]``, SI."""

    radius: float  #: film radius R [m]
    thickness: float  #: thickness t [m]
    youngs_modulus: float  #: Young's modulus E [Pa]
    poisson_ratio: float = 1.0 / 3.0  #: enters only B; the lattice's own is 1/3
    model: str = "lattice"  #: "lattice" (Seung-Nelson bonds) | "tension_field" (relaxed StVK)
    #: kappa of the tension-field sheet's shape regulariser [-] (0: none, the default)
    shape_regularization: float = 0.0


@dataclass(frozen=True)
class Liquid:
    """``[liquid]``, SI."""

    surface_tension: float  #: gamma [N/m]
    density: float  #: rho [kg/m^3]
    gravity: float = 9.81  #: g [m/s^2]
    model: str = "springs"  #: "springs" (the paper's) | "area" (gamma x triangle area)
    area_regularization: float = 0.01  #: kappa of the area liquid's shape regulariser [-]


@dataclass(frozen=True)
class Domain:
    """``[domain]``, SI."""

    half_width: float  #: half the periodic box width in x [m]
    spacing: float  #: lattice spacing a [m]; on a graded mesh the far-field (bath) size
    mesh: str = "lattice"  #: "lattice" (uniform, the paper's) | "graded" (fine at the probe)
    min_spacing: float | str = AUTO  #: graded: element size at the probe [m]
    film_spacing: float | str = AUTO  #: graded: largest element size in the film [m]
    grading: float = 1.2  #: graded: growth of the element size per ring [-]
    edge_band: float | str = AUTO  #: graded: width inside the film edge kept at one size [m]


#: ``[domain]`` keys that only a graded mesh reads (``mesh`` itself included)
GRADED_ONLY_KEYS = ("mesh", "min_spacing", "film_spacing", "grading", "edge_band")


@dataclass(frozen=True)
class IndenterCfg:
    """``[indenter]``: radius and depth in m; stiffness reduced (gamma/a) or ``"auto"``."""

    radius: float  #: indenter radius R_i [m]
    depth: float  #: maximum depth [m]
    stiffness: float | str = AUTO  #: K of F = K (R_i - r)^2 [gamma/a], or "auto"


@dataclass(frozen=True)
class Physics:
    """``[physics]``: which terms run, and the contact parameters (reduced units)."""

    gravity: str = AUTO  #: "auto" | "linear" | "tilted" | "off"
    gravity_on: str = "interface"  #: "interface" (every particle) | "sheet" (the paper)
    contact: str = AUTO  #: "auto" | "on" | "off"
    bending: str = AUTO  #: "auto" | "on" | "off"
    contact_cutoff: float = 1.0  #: r_c [a], in (1/sqrt3, sqrt3)
    contact_strength: float = 20.0  #: K_c [gamma a]
    contact_skin: float = 0.3  #: Verlet skin [a]
    #: the "auto" | "on" | "off" switches registered terms declare for themselves
    #: (``Term.physics_switch``), as sorted ``(key, value)`` pairs; read with
    #: :func:`mdfilm.forces.switch_value`, written flat by :meth:`Config.to_dict`
    switches: tuple = ()


@dataclass(frozen=True)
class Protocol:
    """``[protocol]``: how the indenter is driven and what is recorded."""

    mode: str = "quasistatic"  #: "quasistatic" | "dynamic"
    min_depth: float | str = AUTO  #: first recorded depth [m], or "auto"
    n_depths: int = 60  #: recorded depths, >= 2
    spacing_rule: str = "log"  #: "log" | "linear"
    unload: bool = False  #: also record the way back up
    speed: float | str = AUTO  #: indenter speed [a/tau] (dynamic mode), or "auto"
    speed_ramp: bool = False  #: dynamic mode: beyond the first recorded depth, speed ~ depth
    relax_ftol: float = 1e-5  #: FIRE tolerance on the largest force [gamma a]
    relax_max_iter: int = 200_000  #: FIRE iteration cap per depth
    archimedes_tol: float = 1e-4  #: FIRE also requires |F - rho g V|/F below this
    #: longest single probe move of the quasi-static protocol [probe radii]; a longer depth
    #: step is split into unrecorded intermediate relaxations (mdfilm.protocols.MAX_MOVE)
    max_move: float = 0.5
    #: quasi-static FIRE masses: "none" | "block_jacobi" (3x3 blocks of the stiffness, rebuilt
    #: every 100 iterations) | "frozen" (the same, built once per relaxation and kept)
    preconditioner: str = "none"
    #: quasi-static relaxation: "fire" | "newton" (mdfilm.newton) | "sequenced" (FIRE, each
    #: relaxation started from coarser lattices' equilibria: mdfilm.sequencing)
    solver: str = "fire"
    #: solver = "sequenced": coarse lattices (spacing 2a, 4a, ...), or "auto" (as many as keep
    #: the probe >= 2 and the film >= 5 of the coarsest spacings, at most 3)
    levels: int | str = AUTO
    #: the Newton solver's preconditioner: "amg" (a V-cycle on the stiff Hessian) | "jacobi"
    #: (its 3x3 diagonal blocks) | "direct" (its sparse factorisation, rebuilt after 200
    #: Hessian-vector products or 50 trial steps)
    newton_preconditioner: str = "amg"
    record_every: int | str = AUTO  #: steps between records (dynamic mode), or "auto"
    imperfection: float = 1e-3  #: amplitude of the seeded z noise [a]


@dataclass(frozen=True)
class Integrator:
    """``[integrator]``: numerical controls, reduced units."""

    dt: float | str = AUTO  #: time step [tau], or "auto" (= dt_safety / omega_max)
    dt_safety: float = 0.5  #: omega_max dt of the auto step, in (0, 2)
    damping: float | str = AUTO  #: Langevin friction [1/tau], or "auto"
    temperature: float = 0.0  #: kT [gamma a^2]
    seed: int = 0  #: seed of the noise and of the imperfection
    mass: float = 1.0  #: particle mass [reduced]
    allow_unstable_dt: bool = False  #: accept dt >= 2/omega_max (with a warning)


@dataclass(frozen=True)
class Output:
    """``[output]``."""

    trajectory_every: int = 1  #: a trajectory frame every N records
    checkpoint_every: float = 60.0  #: wall-time seconds between checkpoints


@dataclass(frozen=True)
class Run:
    """``[run]``."""

    threads: int = 0  #: 0 = all cores
    preset: str = "standard"  #: "standard" | "draft" | "publication"
    dtype: str = "float64"  #: floating-point precision; only "float64" (float32 is refused)


TABLES: dict[str, type] = {
    "film": Film,
    "liquid": Liquid,
    "domain": Domain,
    "indenter": IndenterCfg,
    "physics": Physics,
    "protocol": Protocol,
    "integrator": Integrator,
    "output": Output,
    "run": Run,
}
"""Table name -> dataclass, in file order."""


def _required(cls: type) -> list[str]:
    return [f.name for f in dataclasses.fields(cls)
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]


def lattice_shape(half_width: float, spacing: float) -> tuple[int, int]:
    """``(nx, ny)`` of the lattice for a domain, as :func:`mdfilm.lattice.lattice_for_domain`.

    ``nx = round(2 half_width / a)``, made even so the origin is a column; ``ny`` is the even
    row count whose periodic height ``ny sqrt(3)/2 a`` is nearest to ``nx a``.
    """
    nx = int(round(2.0 * half_width / spacing))
    nx += nx % 2
    ny = 2 * max(1, int(round(nx / SQRT3)))
    return nx, ny


# ---------------------------------------------------------------------------------------------
# Per-key checks
# ---------------------------------------------------------------------------------------------

class _Bad(Exception):
    """Raised by a checker; turned into a ConfigError naming the key."""

    def __init__(self, expected: str, problem: str | None = None, hint: str | None = None):
        super().__init__(expected)
        self.expected = expected
        self.problem = problem
        self.hint = hint


def _looks_numeric(s: str) -> bool:
    try:
        float(s.replace("_", ""))
    except ValueError:
        return False
    return True


def _type_problem(v: Any) -> tuple[str, str | None]:
    """(problem, hint) for a value of the wrong type where a number was expected."""
    if isinstance(v, bool):
        return "got a boolean", "true/false is not a number"
    if isinstance(v, str):
        if _looks_numeric(v):
            return "got a string", "write numbers without quotes in TOML"
        return "got a string", None
    if isinstance(v, Mapping):
        return "got a table", None
    if isinstance(v, (list, tuple)):
        return "got an array", None
    return f"got a {type(v).__name__}", None


def _is_number(v: Any) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool) and type(v).__name__ != "bool_"


def _choice_hint(v: Any, choices: tuple[str, ...]) -> str | None:
    if isinstance(v, str):
        close = difflib.get_close_matches(v, choices, n=1, cutoff=0.5)
        if not close:
            close = [c for c in choices if c.lower() == v.lower()]
        if close:
            return f'did you mean "{close[0]}"?'
    return None


def _number(what: str, *, lo: float | None = None, lo_open: bool = True,
            hi: float | None = None, hi_open: bool = True, auto: bool = False,
            range_text: str | None = None, hint: str | None = None) -> Callable[[Any], Any]:
    """A checker for a finite real in an interval (ints accepted), optionally "auto"."""
    if range_text is None:
        if lo == 0 and lo_open and hi is None:
            range_text = f"a positive {what}"
        elif lo == 0 and not lo_open and hi is None:
            range_text = f"a non-negative {what}"
        elif lo is None and hi is None:
            range_text = f"a {what}"
        else:
            left = "(" if lo_open else "["
            right = ")" if hi_open else "]"
            range_text = (f"a {what} in {left}{'-inf' if lo is None else _g(lo)}, "
                          f"{'inf' if hi is None else _g(hi)}{right}")
    expected = f'"auto" or {range_text}' if auto else range_text

    def check(v: Any) -> Any:
        if auto and isinstance(v, str):
            if v == AUTO:
                return AUTO
            if v.strip().lower() == AUTO:
                raise _Bad(expected, hint='write it as "auto" (lower case)')
            if not _looks_numeric(v):
                raise _Bad(expected, "got a string")
        if not _is_number(v):
            problem, h = _type_problem(v)
            raise _Bad(expected, problem, h)
        x = float(v)
        if math.isnan(x):
            raise _Bad(expected, "got NaN")
        if math.isinf(x):
            raise _Bad(expected, "got infinity")
        if lo is not None and (x < lo or (lo_open and x == lo)):
            raise _Bad(expected, "got zero" if x == 0 else None, hint)
        if hi is not None and (x > hi or (hi_open and x == hi)):
            raise _Bad(expected, None, hint)
        return x

    check.expected = expected
    return check


def _integer(what: str, *, lo: int, hi: int, auto: bool = False) -> Callable[[Any], Any]:
    """An integer in ``[lo, hi]``: ``hi`` bounds what the run can allocate or represent (a
    huge ``n_depths`` would otherwise die in the allocator with a raw MemoryError)."""
    expected = f"an integer >= {lo} and <= {hi:,}" + (f" ({what})" if what else "")
    if auto:
        expected = f'"auto" or {expected}'

    def check(v: Any) -> Any:
        if auto and v == AUTO:
            return AUTO
        if isinstance(v, numbers.Integral) and not isinstance(v, bool) \
                and type(v).__name__ != "bool_":
            n = int(v)
            if n < lo:
                raise _Bad(expected)
            if n > hi:
                raise _Bad(expected, "too large")
            return n
        if _is_number(v):
            x = float(v)
            if math.isnan(x):
                raise _Bad(expected, "got NaN")
            if math.isinf(x):
                raise _Bad(expected, "got infinity")
            if x.is_integer():
                raise _Bad(expected, "got a float", f"write it as {int(x)}, without a decimal point")
            raise _Bad(expected, "got a non-integer")
        problem, h = _type_problem(v)
        raise _Bad(expected, problem, h)

    check.expected = expected
    return check


def _boolean() -> Callable[[Any], Any]:
    expected = "true or false"

    def check(v: Any) -> Any:
        if isinstance(v, bool) or type(v).__name__ == "bool_":
            return bool(v)
        if _is_number(v):
            raise _Bad(expected, "got a number", "write true or false")
        problem, _ = _type_problem(v)
        hint = None
        if isinstance(v, str) and v.lower() in ("true", "false", "yes", "no", "on", "off"):
            hint = "write true or false without quotes"
        raise _Bad(expected, problem, hint)

    check.expected = expected
    return check


def _choice(*choices: str) -> Callable[[Any], Any]:
    expected = "one of " + ", ".join(f'"{c}"' for c in choices)

    def check(v: Any) -> Any:
        if isinstance(v, str) and v in choices:
            return v
        if isinstance(v, str):
            raise _Bad(expected, None, _choice_hint(v, choices))
        problem, _ = _type_problem(v)
        if _is_number(v):
            problem = "got a number"
        raise _Bad(expected, problem)

    check.expected = expected
    return check


def _dtype() -> Callable[[Any], Any]:
    """Only float64. float32 is refused with the reason (docs/PERFORMANCE.md, "float32"): its
    bond lengths resolve strains of ~6e-8 only, against the (1 - nu) gamma / Y ~ 1e-4..1e-5
    pre-strain of a stiff sheet, so the stretch forces would carry 1e-4..1e-3 relative errors,
    most of all in the stiff films where they matter."""
    base = _choice("float64")

    def check(v: Any) -> Any:
        if v == "float32":
            raise _Bad('"float64"', "float32 is not offered",
                       "a float32 bond length resolves strains of ~6e-8 only, against the "
                       "1e-4..1e-5 pre-strain of a stiff sheet: its stretch forces would be "
                       "1e-4..1e-3 off (docs/PERFORMANCE.md)")
        return base(v)

    check.expected = base.expected
    return check


def _g(x: float) -> str:
    return f"{x:.4g}"


_LEN = "length in m"

CHECKS: dict[str, dict[str, Callable[[Any], Any]]] = {
    "film": {
        "radius": _number(_LEN, lo=0),
        "thickness": _number(_LEN, lo=0),
        "youngs_modulus": _number("Young's modulus in Pa", lo=0),
        "poisson_ratio": _number(
            "Poisson ratio", lo=-1.0, hi=0.5,
            range_text="a Poisson ratio in (-1, 0.5)",
            hint="an isotropic elastic solid has -1 < nu < 1/2"),
        "model": _choice("lattice", "tension_field"),
        "shape_regularization": _number(
            "dimensionless shape-regulariser strength kappa", lo=0, lo_open=False, hi=1.0,
            hi_open=False, range_text="a number in [0, 1]",
            hint="0 (the default) leaves the slack sheet's triangles free to collapse; "
                 "0.01 holds them (docs/CONFIG.md)"),
    },
    "liquid": {
        "surface_tension": _number("surface tension in N/m", lo=0),
        "density": _number("density in kg/m^3", lo=0),
        "gravity": _number("acceleration in m/s^2", lo=0,
                           hint='to run without gravity set physics.gravity = "off" instead'),
        "model": _choice("springs", "area"),
        "area_regularization": _number(
            "dimensionless shape-regulariser strength kappa", lo=0, hi=1.0, hi_open=False,
            range_text="a number in (0, 1]",
            hint="kappa = 0 leaves the area liquid's mesh free to collapse; kappa ~ 1 "
                 "shears like the springs (docs/CONFIG.md)"),
    },
    "domain": {
        "half_width": _number(_LEN, lo=0),
        "spacing": _number(_LEN, lo=0),
        "mesh": _choice("lattice", "graded"),
        "min_spacing": _number(_LEN, lo=0, auto=True),
        "film_spacing": _number(_LEN, lo=0, auto=True),
        "grading": _number("growth factor per ring", lo=1.0, hi=2.0, lo_open=False,
                           hint="1.1-1.3 keeps neighbouring elements alike"),
        "edge_band": _number(_LEN, lo=0, lo_open=False, auto=True),
    },
    "indenter": {
        "radius": _number(_LEN, lo=0, hint="a point indenter (radius 0) is not supported"),
        "depth": _number(_LEN + " (the maximum depth)", lo=0),
        "stiffness": _number("stiffness in reduced units gamma/a", lo=0, auto=True),
    },
    "physics": {
        "gravity": _choice("auto", "linear", "tilted", "off"),
        "gravity_on": _choice("interface", "sheet"),
        "contact": _choice("auto", "on", "off"),
        "bending": _choice("auto", "on", "off"),
        "contact_cutoff": _number(
            "cut-off", lo=CONTACT_CUTOFF_MIN, hi=CONTACT_CUTOFF_MAX,
            range_text="a cut-off strictly between 1/sqrt(3) = 0.5774 and sqrt(3) = 1.732 "
                       "(reduced, units of a)",
            hint="below a/sqrt(3) a particle can slip through a sheet triangle (its vertices "
                 "are a/sqrt(3) from its centre); at or above sqrt(3) a the second neighbours "
                 "of a flat sheet repel"),
        "contact_strength": _number("strength K_c in reduced units gamma a", lo=0),
        "contact_skin": _number("skin in reduced units of a", lo=0),
    },
    "protocol": {
        "mode": _choice("quasistatic", "dynamic"),
        "min_depth": _number(_LEN, lo=0, auto=True),
        "n_depths": _integer("number of recorded depths", lo=2, hi=MAX_RECORDS),
        "spacing_rule": _choice("log", "linear"),
        "unload": _boolean(),
        "speed": _number("speed in reduced units a/tau", lo=0, auto=True),
        "speed_ramp": _boolean(),
        "relax_ftol": _number("force tolerance in reduced units gamma a", lo=0),
        "relax_max_iter": _integer("iterations", lo=1, hi=MAX_COUNT),
        "archimedes_tol": _number("relative residual", lo=0),
        "max_move": _number("length in probe radii", lo=0),
        "preconditioner": _choice("block_jacobi", "frozen", "none"),
        "solver": _choice("fire", "newton", "sequenced"),
        "levels": _integer("coarse levels", lo=0, hi=8, auto=True),
        "newton_preconditioner": _choice("amg", "jacobi", "direct"),
        "record_every": _integer("steps", lo=1, hi=MAX_COUNT, auto=True),
        "imperfection": _number("amplitude in reduced units of a", lo=0, lo_open=False),
    },
    "integrator": {
        "dt": _number("time step in reduced units tau", lo=0, auto=True),
        "dt_safety": _number("number", lo=0.0, hi=2.0,
                             range_text="a number in (0, 2) (omega_max dt of the auto step)",
                             hint="velocity Verlet is unstable for omega_max dt >= 2"),
        "damping": _number("damping in reduced units 1/tau", lo=0, lo_open=False, auto=True),
        "temperature": _number("temperature kT in reduced units gamma a^2", lo=0, lo_open=False),
        "seed": _integer("", lo=0, hi=MAX_SEED),
        "mass": _number("mass in reduced units", lo=0),
        "allow_unstable_dt": _boolean(),
    },
    "output": {
        "trajectory_every": _integer("records between trajectory frames", lo=1, hi=MAX_RECORDS),
        "checkpoint_every": _number("wall time in s", lo=0),
    },
    "run": {
        "threads": _integer("0 = all cores", lo=0, hi=MAX_THREADS),
        "preset": _choice("standard", "draft", "publication"),
        "dtype": _dtype(),
    },
}


def _term_switches() -> dict:
    """``[physics]`` key -> class of the switches registered terms declare."""
    from .forces import physics_switches

    return physics_switches()


_SWITCH = _choice("auto", "on", "off")


def _check_tables_match() -> None:  # import-time sanity: checks and dataclasses agree
    for t, cls in TABLES.items():
        # Physics.switches is not a key: the term-declared switches' values
        names = [f.name for f in dataclasses.fields(cls) if f.name != "switches"]
        assert names == list(CHECKS[t]), (t, names, list(CHECKS[t]))


_check_tables_match()


# ---------------------------------------------------------------------------------------------
# The config
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Config:
    """A validated run configuration (build it with :func:`load_config`/:func:`parse_config`).

    ``source`` (the file it came from), ``warnings`` (computed at parse time) and
    ``preset_filled`` (the keys ``run.preset`` filled, :mod:`mdfilm.presets`) do not take part
    in equality.
    """

    film: Film
    liquid: Liquid
    domain: Domain
    indenter: IndenterCfg
    physics: Physics = field(default_factory=Physics)
    protocol: Protocol = field(default_factory=Protocol)
    integrator: Integrator = field(default_factory=Integrator)
    output: Output = field(default_factory=Output)
    run: Run = field(default_factory=Run)
    source: str | None = field(default=None, compare=False)
    warnings: tuple[str, ...] = field(default=(), compare=False)
    #: ``((dotted key, value), ...)`` that ``run.preset`` filled (keys the config did not write)
    preset_filled: tuple = field(default=(), compare=False)

    # -- serialisation --------------------------------------------------------------------
    def to_dict(self) -> dict[str, dict[str, Any]]:
        """The full resolved config: every table and key, defaults filled in.

        Values are plain ``float``/``int``/``bool``/``str`` (``"auto"`` where the scene
        decides), so the dict can be written as TOML, JSON or HDF5 attributes, and
        ``parse_config(cfg.to_dict()) == cfg``.
        """
        d = {t: dataclasses.asdict(getattr(self, t)) for t in TABLES}
        d["physics"].update(dict(d["physics"].pop("switches")))
        return d

    def identity(self) -> dict[str, dict[str, Any]]:
        """:meth:`to_dict` less the keys that cannot change this config's run: on the uniform
        lattice, the graded mesh's own ``[domain]`` keys (so a lattice scene's identity, e.g.
        a sweep's config hash, is what it was before the mesh layer); ``protocol.levels``
        unless ``solver = "sequenced"`` reads it; ``protocol.max_move`` at its default (so
        a config that does not write it keeps the identity it had before the key existed) or
        in dynamic mode (which does not read it); ``film.shape_regularization`` at its
        default (the same reason)."""
        d = self.to_dict()
        if self.domain.mesh == "lattice":
            for k in GRADED_ONLY_KEYS:
                d["domain"].pop(k, None)
        if self.protocol.solver != "sequenced":
            d["protocol"].pop("levels", None)
        if self.protocol.max_move == Protocol.max_move or self.protocol.mode == "dynamic":
            d["protocol"].pop("max_move", None)
        if self.film.shape_regularization == Film.shape_regularization:
            d["film"].pop("shape_regularization", None)
        return d

    def to_toml(self) -> str:
        """:meth:`to_dict` as TOML text (loads back with :func:`load_config`)."""
        lines: list[str] = []
        if self.source:
            lines.append(f"# resolved from {self.source}")
        for t, d in self.to_dict().items():
            if lines:
                lines.append("")
            lines.append(f"[{t}]")
            for k, v in d.items():
                lines.append(f"{k} = {_fmt_value(v, limit=10_000)}")
        return "\n".join(lines) + "\n"

    def with_overrides(self, overrides: Mapping[str, Any]) -> "Config":
        """A new, re-validated config with dotted keys replaced, e.g. ``{"film.radius": 0.022}``."""
        d = self.to_dict()
        for dotted, _ in self.preset_filled:  # left to the (possibly overridden) preset again
            t, _, k = dotted.partition(".")
            d[t].pop(k, None)
        for dotted, v in overrides.items():
            t, _, k = dotted.partition(".")
            if not k:
                raise ConfigError(dotted, v, "a dotted key such as film.radius",
                                  problem="not a dotted key", source=self.source)
            d.setdefault(t, {})[k] = v
        return parse_config(d, source=self.source)

    # -- derived numbers (SI unless said otherwise) ---------------------------------------
    @property
    def stretching_modulus(self) -> float:
        """Y = E t [N/m] (:func:`mdfilm.units.film_moduli`)."""
        f = self.film
        return film_moduli(f.youngs_modulus, f.thickness, f.poisson_ratio)[0]

    @property
    def bending_modulus(self) -> float:
        """B = E t^3 / (12 (1 - nu^2)) [J] (:func:`mdfilm.units.film_moduli`)."""
        f = self.film
        return film_moduli(f.youngs_modulus, f.thickness, f.poisson_ratio)[1]

    @property
    def capillary_length(self) -> float:
        """l_c = sqrt(gamma / (rho g)) [m]."""
        q = self.liquid
        return math.sqrt(q.surface_tension / (q.density * q.gravity))

    @property
    def curvature_length(self) -> float:
        """l_curv = l_c^(2/3) R^(1/3) [m]."""
        return self.capillary_length ** (2.0 / 3.0) * self.film.radius ** (1.0 / 3.0)

    @property
    def bendability(self) -> float:
        """eps = B rho g / gamma^2 (dimensionless)."""
        q = self.liquid
        return self.bending_modulus * q.density * q.gravity / q.surface_tension**2

    @property
    def wrinkle_wavelength(self) -> float:
        """lambda = 2 pi (B / (rho g))^(1/4) [m]."""
        q = self.liquid
        return 2.0 * math.pi * (self.bending_modulus / (q.density * q.gravity)) ** 0.25

    @property
    def lattice_shape(self) -> tuple[int, int]:
        """``(nx, ny)`` columns and rows of the lattice (see :func:`lattice_shape`)."""
        return lattice_shape(self.domain.half_width, self.domain.spacing)

    @property
    def n_particles(self) -> int:
        """Particles of the scene's mesh: the lattice's exactly, a graded mesh's estimated
        from its size field (:func:`mdfilm.mesh.graded_node_estimate`, within ~10 %)."""
        if self.domain.mesh == "graded":
            from .mesh import graded_node_estimate

            return graded_node_estimate(self)
        nx, ny = self.lattice_shape
        return nx * ny

    @property
    def omega_max(self) -> float:
        """Upper estimate of the highest angular frequency [1/tau] of the interaction terms.

        The terms' own bounds (:meth:`mdfilm.forces.base.Term.omega2_enabled`, the ones
        :meth:`mdfilm.system.System.omega_max` sums) for every internal term the config does
        not switch off, from the reduced numbers of the scene (no lattice is built), over the
        mass. External fields (the indenter, gravity) are not included: the scene adds them
        once it has built them, and :class:`mdfilm.simulation.Simulation` checks ``dt``
        against the full bound.
        """
        from .forces import TERMS
        from .scene import SceneParameters

        p = SceneParameters.from_config(self)
        w2 = sum(cls.omega2_enabled(p) for cls in TERMS.values() if cls.internal)
        return math.sqrt(w2 / self.integrator.mass)

    @property
    def auto_dt(self) -> float:
        """``dt_safety / omega_max`` [tau]: the step used when ``integrator.dt = "auto"``."""
        return time_step(dataclasses.replace(self.integrator, dt=AUTO), self.omega_max)[0]

    @property
    def units(self):
        """:class:`mdfilm.units.ReducedUnits` of this config."""
        from .units import ReducedUnits

        return ReducedUnits(spacing=self.domain.spacing,
                            surface_tension=self.liquid.surface_tension)

    @cached_property
    def scales(self):
        """The theory's scales for this film (:func:`mdfilm.theory.scales`), computed once."""
        from .theory import scales

        f, q = self.film, self.liquid
        return scales(f.radius, f.thickness, f.youngs_modulus, f.poisson_ratio,
                      q.surface_tension, q.density, q.gravity,
                      indenter_radius=self.indenter.radius)


# ---------------------------------------------------------------------------------------------
# Parsing
# ---------------------------------------------------------------------------------------------

def _owners(key: str, table: str | None = None) -> list[str]:
    """The tables (other than ``table``) that have a key of this name."""
    return [t for t, keys in CHECKS.items() if key in keys and t != table]


def _owner_hint(key: str, owners: list[str]) -> str:
    where = " or ".join(f"[{t}]" for t in owners)
    dotted = " or ".join(f"{t}.{key}" for t in owners)
    return f"did you mean {dotted}? it belongs in the {where} table"


def _check_names(data: Mapping[str, Any], source: str | None) -> None:
    """Unknown tables and keys (with a did-you-mean); tables that are not tables."""
    for t, body in data.items():
        if t not in TABLES:
            if not isinstance(body, Mapping):
                owners = _owners(str(t))
                hint = _owner_hint(str(t), owners) if owners else None
                close = difflib.get_close_matches(str(t), list(TABLES), n=1, cutoff=0.6)
                if hint is None and close:
                    hint = f"did you mean [{close[0]}]?"
                raise ConfigError(str(t), body, "one of the tables "
                                  + ", ".join(f"[{x}]" for x in TABLES),
                                  problem="unknown top-level key", hint=hint, source=source)
            close = difflib.get_close_matches(str(t), list(TABLES), n=1, cutoff=0.6)
            raise ConfigError(str(t), body, "one of the tables "
                              + ", ".join(f"[{x}]" for x in TABLES),
                              problem="unknown table",
                              hint=f"did you mean [{close[0]}]?" if close else None,
                              source=source)
        if not isinstance(body, Mapping):
            raise ConfigError(t, body, f"a table [{t}] with keys "
                              + ", ".join(CHECKS[t]), problem="not a table", source=source)
        for k, v in body.items():
            if k in CHECKS[t]:
                continue
            if t == "physics" and k in _term_switches():
                continue
            close = difflib.get_close_matches(str(k), list(CHECKS[t]), n=1, cutoff=0.6)
            owners = _owners(str(k), t)
            if close:
                hint = f'did you mean "{close[0]}" ({t}.{close[0]})?'
            elif owners:
                hint = _owner_hint(str(k), owners)
            else:
                hint = None
            raise ConfigError(f"{t}.{k}", v, f"one of the [{t}] keys " + ", ".join(CHECKS[t]),
                              problem="unknown key", hint=hint, source=source)


def parse_config(data: Mapping[str, Any], source: str | None = None) -> Config:
    """Validate a config given as nested mappings (as from ``tomllib``) into a :class:`Config`.

    Raises :class:`ConfigError` on the first problem found: names first (unknown tables and
    keys), then missing required keys, then each value's type and range, then contradictions
    between values.
    """
    if not isinstance(data, Mapping):
        raise ConfigError(None, data, "a mapping of tables",
                          problem=f"got a {type(data).__name__}", source=source or "<config>")
    _check_names(data, source)
    data, filled = _fill_preset(data)

    missing = [f"{t}.{k}" for t, cls in TABLES.items() for k in _required(cls)
               if k not in data.get(t, {})]
    if missing:
        t, k = missing[0].split(".")
        hint = "also missing: " + ", ".join(missing[1:]) if len(missing) > 1 else None
        expected = CHECKS[t][k].expected
        raise ConfigError(missing[0], MISSING, f"{expected} (a required key)", hint=hint,
                          source=source)

    tables = {}
    for t, cls in TABLES.items():
        body = data.get(t, {})
        values = {}
        for k, check in CHECKS[t].items():
            if k not in body:
                continue
            try:
                values[k] = check(body[k])
            except _Bad as b:
                raise ConfigError(f"{t}.{k}", body[k], b.expected, problem=b.problem,
                                  hint=b.hint, source=source) from None
        if t == "physics":
            sw = {}
            for k in sorted(set(body) & set(_term_switches())):
                try:
                    sw[k] = _SWITCH(body[k])
                except _Bad as b:
                    raise ConfigError(f"{t}.{k}", body[k], b.expected, problem=b.problem,
                                      hint=b.hint, source=source) from None
            values["switches"] = tuple(sw.items())
        tables[t] = cls(**values)

    cfg = Config(**tables, source=source, preset_filled=filled)
    warnings = _check_consistency(cfg)
    return dataclasses.replace(cfg, warnings=tuple(warnings))


def _fill_preset(data: Mapping[str, Any]) -> tuple[Mapping[str, Any], tuple]:
    """``run.preset`` fills the keys of its preset the config does not write
    (:mod:`mdfilm.presets`); a bad preset value is left for its own check to report."""
    from . import presets

    run = data.get("run", {})
    name = run.get("preset", presets.DEFAULT) if isinstance(run, Mapping) else presets.DEFAULT
    if not isinstance(name, str) or name not in presets.PRESETS:
        return data, ()
    return presets.fill(data, name)


def _duplicate_key(text: str, line_no: int) -> str | None:
    """The dotted name of the key set on line ``line_no`` (1-based) and the line that set
    it first, for tomllib's "Cannot overwrite a value" (which names neither)."""
    lines = text.splitlines()
    if not 1 <= line_no <= len(lines):
        return None
    table, first = "", None
    key = lines[line_no - 1].split("=", 1)[0].strip().strip('"')
    for i, ln in enumerate(lines[:line_no - 1], 1):
        st = ln.strip()
        if st.startswith("[") and not st.startswith("[["):
            table = st.strip("[] ")
        elif st.split("=", 1)[0].strip().strip('"') == key and "=" in st and first is None:
            first = (i, table)
    cur = table
    name = f"{cur}.{key}" if cur else key
    if first is not None and first[1] == cur:
        return f"{name} is set twice (lines {first[0]} and {line_no})"
    return f"{name} is set twice (line {line_no})"


def _toml_problem(text: str, e: Exception) -> str:
    """tomllib's message, with the key named when it is a duplicate."""
    import re

    msg = str(e)
    m = re.match(r"Cannot overwrite a value \(at line (\d+), column \d+\)", msg)
    if m:
        dup = _duplicate_key(text, int(m.group(1)))
        if dup:
            return f"{dup}: {msg}"
    if msg.startswith("Cannot overwrite a value"):
        return f"a key is set twice (a dotted key or an inline table): {msg}"
    return msg


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML config file.

    Raises :class:`ConfigError` (a ``ValueError``) for an unreadable file, a file that is not
    TOML (the message names the file and the TOML error's line), an empty file, and every
    problem :func:`parse_config` finds.
    """
    p = Path(path)
    src = str(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        reason = e.strerror or type(e).__name__
        raise ConfigError(None, src, "a readable TOML file",
                          problem=f"cannot read the config file ({reason})", source=src) from None
    try:
        # "utf-8-sig": a byte-order mark (as some Windows editors write) is not TOML, but it
        # is not the user's mistake either: it is dropped
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise ConfigError(None, src, "a UTF-8 encoded TOML file",
                          problem=f"not UTF-8 text (byte {e.start})", source=src) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(None, src, "a TOML file",
                          problem=f"not valid TOML: {_toml_problem(text, e)}",
                          source=src) from None
    if not data:
        raise ConfigError(None, src, "at least the tables [film], [liquid], [domain] and "
                          "[indenter]", problem="the config file is empty" if not text.strip()
                          else "the config file holds no settings", source=src)
    return parse_config(data, source=src)


# ---------------------------------------------------------------------------------------------
# Contradictions (errors) and warnings
# ---------------------------------------------------------------------------------------------

def _mm(x: float) -> str:
    return f"{x:.4g} m"


def _check_consistency(cfg: Config) -> list[str]:
    """Raise on contradictions between values; return the warnings."""
    _check_lattice(cfg)
    _check_film_model(cfg)
    _check_depths_and_dt(cfg)
    _check_solver(cfg)
    warn: list[str] = []
    _warn_resolution(cfg, warn)
    _warn_validity(cfg, warn)
    return warn


def _err(cfg: Config):
    def err(key: str, value: Any, expected: str, hint: str | None = None) -> ConfigError:
        return ConfigError(key, value, expected, hint=hint, source=cfg.source)

    return err


def _check_lattice(cfg: Config) -> None:
    """The lattice against the physical lengths."""
    err, d, a, R, lc = _err(cfg), cfg.domain, cfg.domain.spacing, cfg.film.radius, \
        cfg.capillary_length
    if lc / a < 2.0:
        raise err("domain.spacing", a,
                  f"at most l_c/2 = {_mm(lc / 2)} (l_c = sqrt(gamma/(rho g)) = {_mm(lc)})",
                  f"l_c/a = {lc / a:.3g} < 2: the capillary length must span at least 2 "
                  "lattice spacings (4 or more recommended)")
    if R / a < 10.0 and d.mesh != "graded":  # graded: checked on film_spacing
        raise err("domain.spacing", a,
                  f"at most film.radius/10 = {_mm(R / 10)}",
                  f"the film must span at least 10 lattice spacings across its radius "
                  f"(film.radius = {_mm(R)}, R/a = {R / a:.3g})")
    if d.half_width < R + 2.0 * lc:
        raise err("domain.half_width", d.half_width,
                  f"at least film.radius + 2 l_c = {_mm(R + 2 * lc)} (film.radius = {_mm(R)}, "
                  f"l_c = {_mm(lc)})",
                  "the liquid must extend a few capillary lengths beyond the film's edge "
                  "(R + 4 l_c recommended)")
    if d.mesh == "graded":
        _check_graded(cfg)
        return
    nx, ny = cfg.lattice_shape
    n = nx * ny
    if n > MAX_PARTICLES:
        gb = n * BYTES_PER_PARTICLE / 1e9
        raise err("domain.spacing", a,
                  f"a lattice of at most {MAX_PARTICLES:,} particles",
                  f"this domain needs nx x ny = {nx} x {ny} = {n:,} particles, roughly "
                  f"{gb:.3g} GB of memory; coarsen domain.spacing or shrink domain.half_width")


def _check_graded(cfg: Config) -> None:
    """A graded mesh's sizes and the terms it can carry."""
    from .mesh import graded_sizes

    err, d = _err(cfg), cfg.domain
    h = graded_sizes(cfg)
    if d.min_spacing != AUTO and h["min_spacing"] > d.spacing:
        raise err("domain.min_spacing", d.min_spacing,
                  f"at most domain.spacing = {_mm(d.spacing)} (the far-field size)",
                  "the mesh is finest at the probe and coarsens away from it")
    if d.film_spacing != AUTO and not (h["min_spacing"] <= h["film_spacing"] <= d.spacing):
        raise err("domain.film_spacing", d.film_spacing,
                  f"between domain.min_spacing = {_mm(h['min_spacing'])} and domain.spacing = "
                  f"{_mm(d.spacing)}")
    if cfg.film.radius / h["film_spacing"] < 10.0:
        raise err("domain.film_spacing", d.film_spacing,
                  f"at most film.radius/10 = {_mm(cfg.film.radius / 10)}",
                  "the film must span at least 10 elements across its radius"
                  + (f" (auto: domain.spacing/2 = {_mm(h['film_spacing'])})"
                     if d.film_spacing == AUTO else ""))
    if cfg.film.model == "lattice":
        raise err("film.model", "lattice",
                  '"tension_field" on domain.mesh = "graded"',
                  "the Seung-Nelson bond sheet is isotropic only on equilateral triangles; a "
                  "graded mesh's sheet needs per-triangle elasticity (tension_field)")
    if cfg.physics.contact == "on":
        raise err("physics.contact", "on", '"auto" or "off" on domain.mesh = "graded"',
                  "self-contact with a cut-off from the local element size is not "
                  "implemented on graded meshes")
    n = cfg.n_particles
    if n > MAX_PARTICLES:
        raise err("domain.min_spacing", d.min_spacing,
                  f"a mesh of at most {MAX_PARTICLES:,} particles",
                  f"this graded mesh needs about {n:,} nodes; coarsen domain.spacing, "
                  "domain.film_spacing or domain.min_spacing, or raise domain.grading")


def time_step(integrator: Integrator, omega_max: float, source=None
              ) -> tuple[float, float, str | None]:
    """(dt, dt_limit, warning) of ``integrator`` for terms whose frequencies ``omega_max``
    [1/tau] bounds: the step used (``dt_safety / omega_max`` for ``dt = "auto"``), velocity
    Verlet's stability limit ``2/omega_max`` and, for an explicit step at or above it with
    ``allow_unstable_dt``, the warning to log (else None). Without ``allow_unstable_dt`` such a
    step is a :class:`ConfigError`. The one time-step check: the config's (internal terms, from
    the config's numbers) and the simulation's (every active term, once built)."""
    limit = 2.0 / omega_max
    if integrator.dt == AUTO:
        return integrator.dt_safety / omega_max, limit, None
    dt = float(integrator.dt)
    if omega_max * dt < 2.0:
        return dt, limit, None
    if not integrator.allow_unstable_dt:
        raise ConfigError("integrator.dt", integrator.dt,
                          f"a time step below the stability limit 2/omega_max = {limit:.4g} "
                          f"tau (velocity Verlet's; omega_max = {omega_max:.4g}, omega_max "
                          f"dt = {omega_max * dt:.3g})",
                          hint='use dt = "auto" or set integrator.allow_unstable_dt = true to '
                               "run anyway", source=source)
    return dt, limit, (f"warning: integrator.dt = {dt:.4g} tau: omega_max dt = "
                       f"{omega_max * dt:.3g} >= 2, beyond velocity Verlet's stability limit "
                       f"{limit:.4g} tau (allowed by integrator.allow_unstable_dt)")


def _check_film_model(cfg: Config) -> None:
    """``film.shape_regularization`` holds the tension-field sheet's triangles: the bond
    sheet has its own shear stiffness and no triangles to hold."""
    f = cfg.film
    if f.shape_regularization > 0 and f.model == "lattice":
        raise _err(cfg)("film.shape_regularization", f.shape_regularization,
                        '0 with film.model = "lattice"',
                        'the regulariser holds the tension-field sheet\'s triangles; set '
                        'film.model = "tension_field" or remove the key')


def _check_solver(cfg: Config) -> None:
    """``solver = "sequenced"``: a uniform lattice, and levels that keep the probe and the film
    resolved on the coarsest (:func:`mdfilm.sequencing.feasible_levels`)."""
    err, p = _err(cfg), cfg.protocol
    if p.solver != "sequenced":
        return
    if cfg.domain.mesh != "lattice":
        raise err("protocol.solver", p.solver, 'a uniform lattice (domain.mesh = "lattice")',
                  "grid sequencing coarsens the lattice; a graded mesh is already coarse far "
                  'from the probe: use solver = "fire"')
    from .sequencing import feasible_levels

    n = feasible_levels(cfg)
    if p.levels != AUTO and int(p.levels) > n:
        raise err("protocol.levels", p.levels,
                  f"at most {n} for this scene (a coarse level keeps indenter.radius >= 2 and "
                  "film.radius >= 5 of its spacings)", 'use levels = "auto"')


def _check_depths_and_dt(cfg: Config) -> None:
    """The indenter, the depth range and the time step."""
    err, d, ind, pr, ig = _err(cfg), cfg.domain, cfg.indenter, cfg.protocol, cfg.integrator
    if ind.depth > d.half_width:
        raise err("indenter.depth", ind.depth,
                  f"at most domain.half_width = {_mm(d.half_width)}",
                  "the indented region must fit in the domain")
    if ind.radius >= d.half_width:
        raise err("indenter.radius", ind.radius,
                  f"less than domain.half_width = {_mm(d.half_width)}")
    if pr.min_depth != AUTO and pr.min_depth >= ind.depth:
        raise err("protocol.min_depth", pr.min_depth,
                  f"less than indenter.depth = {_mm(ind.depth)}",
                  "depths are recorded from protocol.min_depth to indenter.depth")
    # the time step (beyond the limit with allow_unstable_dt: a warning, _warn_resolution)
    if ig.dt != AUTO:
        time_step(ig, cfg.omega_max, cfg.source)


def _warn_resolution(cfg: Config, warn: list[str]) -> None:
    """Warnings: the explicit unstable time step, the resolution, the domain size."""
    d, ind, ig = cfg.domain, cfg.indenter, cfg.integrator
    a, R, lc = d.spacing, cfg.film.radius, cfg.capillary_length
    a_key, a_probe, probe_key = "domain.spacing", a, "domain.spacing"
    if d.mesh == "graded":  # the film's and the probe's element sizes, not the bath's
        from .mesh import graded_sizes

        h = graded_sizes(cfg)
        a, a_key = h["film_spacing"], "domain.film_spacing"
        a_probe, probe_key = h["min_spacing"], "domain.min_spacing"
    dt_warning = time_step(ig, cfg.omega_max)[2] if ig.dt != AUTO else None
    if dt_warning:
        warn.append(dt_warning.removeprefix("warning: "))
    if lc / a < 4.0:
        warn.append(f"{a_key} = {_mm(a)}: l_c/a = {lc / a:.3g} < 4, the capillary "
                    f"length (l_c = {_mm(lc)}) is coarsely resolved")
    if d.half_width < R + 4.0 * lc:
        warn.append(f"domain.half_width = {_mm(d.half_width)}: less than film.radius + 4 l_c "
                    f"= {_mm(R + 4 * lc)}, the periodic images may feel each other")
    lam = cfg.wrinkle_wavelength
    if lam < 4.0 * a:
        warn.append(f"{a_key} = {_mm(a)}: the wrinkle wavelength lambda = "
                    f"2 pi (B/(rho g))^(1/4) = {_mm(lam)} is below 4 lattice spacings "
                    f"(lambda/a = {lam / a:.3g}): wrinkles are not resolved and form at the "
                    "lattice scale")
    if ind.radius < a_probe:
        what = "lattice spacing" if d.mesh == "lattice" else "element size at the probe"
        warn.append(f"indenter.radius = {_mm(ind.radius)}: narrower than the {what} "
                    f"{probe_key} = {_mm(a_probe)}, the indenter can slip between particles")
    if ind.radius > R:
        warn.append(f"indenter.radius = {_mm(ind.radius)}: wider than the film "
                    f"(film.radius = {_mm(R)})")


def _warn_validity(cfg: Config, warn: list[str]) -> None:
    """Warnings: the theory's validity, and keys the chosen mode ignores."""
    f, q, pr, ph = cfg.film, cfg.liquid, cfg.protocol, cfg.physics
    R, lc = f.radius, cfg.capillary_length
    eps = cfg.bendability
    if eps >= 1e-3:
        warn.append(f"film.thickness = {_mm(f.thickness)}: bendability eps = B rho g/gamma^2 "
                    f"= {eps:.3g} >= 1e-3, outside the theory's validity (eps << 1)")
    goy = q.surface_tension / cfg.stretching_modulus
    if goy >= 1e-2:
        warn.append(f"film.youngs_modulus = {f.youngs_modulus:.4g} Pa: gamma/Y = {goy:.3g} "
                    ">= 1e-2 (Y = E t), outside the theory's validity (gamma/Y << 1)")
    if R / lc < 3.0:
        warn.append(f"film.radius = {_mm(R)}: R/l_c = {R / lc:.3g} < 3, outside the theory's "
                    "validity (R >> l_c)")
    if abs(f.poisson_ratio - 1.0 / 3.0) > 1e-9:
        warn.append(f"film.poisson_ratio = {f.poisson_ratio:.4g}: it enters only the bending "
                    "stiffness B; the lattice's own in-plane Poisson ratio is 1/3 whatever "
                    "this value")
    if ph.gravity == "off":
        warn.append('physics.gravity = "off": the liquid has no capillary length, so the '
                    "theory's comparisons do not apply")
    depth_ratio = cfg.indenter.depth / cfg.curvature_length
    if cfg.domain.mesh == "graded" and depth_ratio >= GRADED_NO_CONTACT_DEPTH:
        warn.append(f"indenter.depth = {_mm(cfg.indenter.depth)} ({depth_ratio:.2g} l_curv) on "
                    'domain.mesh = "graded": a graded mesh has no self-contact, and the '
                    "R/l_c = 8 test film on the coarser of two graded meshes passed through "
                    'itself at 0.95 l_curv (docs/MESH.md, "Collapsed slack triangles"); check '
                    f"depths beyond {GRADED_NO_CONTACT_DEPTH:g} l_curv on a finer mesh")

    # -- warnings: keys that the chosen mode ignores ------------------------------------
    if pr.mode == "quasistatic":
        for k in ("speed", "speed_ramp", "record_every"):
            v = getattr(pr, k)
            if v != AUTO and v is not False:
                warn.append(f"protocol.{k} = {_fmt_value(v)}: ignored in quasistatic mode "
                            '(set protocol.mode = "dynamic" to use it)')
