"""The interface every force term implements.

A term is one physical effect: its parameters (reduced units, see :mod:`mdfilm.units`), the
topology it acts on, and a numba kernel that returns its energy and adds its forces. A term
never knows the integrator. It also carries everything else about itself, so that adding a
term is one module and one registry line (:mod:`mdfilm.forces`):

* :meth:`Term.enabled` — what the config's own switches (``[physics] <name>``, a model key)
  force, the one statement of that rule: :meth:`Term.decide` returns it when it is not None,
  and a term it switches off adds nothing to ``omega_max`` (:meth:`Term.omega2_enabled`);
* :meth:`Term.decide` — whether a scene needs it, and why (logged in the run header);
* :meth:`Term.build` — the term for a scene (reduced units);
* :meth:`Term.omega2_bound` — its contribution to ``omega_max^2``, the only place such a bound
  is computed (:meth:`Term.omega2_of` is the same bound from the scene's numbers, before
  anything is built: for the config's check and the LAMMPS export);
* :meth:`Term.hessian_blocks` — its 3x3 diagonal Hessian blocks (the block-Jacobi
  preconditioner, :mod:`mdfilm.precondition`);
* :meth:`Term.hessian_sparse` — a sparse positive semi-definite approximation of its whole
  Hessian (the Newton solver's preconditioner, :mod:`mdfilm.hessian`);
* :meth:`Term.lammps` — its stock-LAMMPS translation (:class:`LammpsPart`: coefficients and
  its lines of the input script), or :class:`LammpsRefusal`;
* :attr:`Term.stencil` — how the fused lattice stencil evaluates it (:class:`StencilSlot`),
  or None; :attr:`Term.physics_switch` — a ``[physics]`` switch it declares for itself;
* optional hooks, with defaults that do nothing, so that no code outside ``mdfilm/forces``
  names a term: its restart state (:meth:`Term.save_state`/:meth:`Term.restore_state`), the
  particles it acts on (:meth:`Term.touched`), its checks after a record (:meth:`Term.check`)
  and on the predictor (:meth:`Term.accepts_prediction`), memory it will allocate
  (:meth:`Term.pending_bytes`), and the capabilities :attr:`Term.is_gravity`,
  :attr:`Term.is_probe` and :attr:`Term.bath_stiffness` the engine looks terms up by.

The base class raises :class:`NotImplementedError` for each of them: a term that lacks one is
never silently skipped. The :class:`~mdfilm.system.System` holds the list of active terms and
calls them in turn into shared per-chunk force buffers.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np


@dataclass
class Decision:
    """Whether a scene runs a term (``on``) and the one-line reason that is logged."""

    on: bool
    reason: str


def forced(value: str, name: str) -> Decision | None:
    """The decision a ``[physics] <name> = "on" | "off"`` switch forces, or None for auto."""
    if value == "on":
        return Decision(True, f"[physics] {name} = 'on'")
    if value == "off":
        return Decision(False, f"[physics] {name} = 'off'")
    return None


@dataclass(frozen=True)
class ModelSwitch:
    """A config model switch that chooses between terms (:attr:`Term.model_switch`): the term
    runs (as far as the switch is concerned) when the config's ``key`` (``"<table>.model"``,
    e.g. ``"film.model"``) is ``value``; any other model switches it off, the logged reason
    ``"<key> = '<model>'"`` followed by ``then`` (what the other model does instead)."""

    key: str
    value: str
    then: str

    def decision(self, config) -> Decision | None:
        """Off when ``config`` names another model, else None (the scene decides)."""
        table, name = self.key.split(".")
        model = getattr(getattr(config, table), name)
        if model == self.value:
            return None
        return Decision(False, f"{self.key} = {model!r}{self.then}")


def switch_value(config, key: str) -> str:
    """The value of the ``[physics] key`` switch in ``config``: the ``[physics]`` table's own
    field of that name, else its ``switches`` mapping (the switches terms declare,
    :attr:`Term.physics_switch`), else ``"auto"``."""
    phy = config.physics
    if hasattr(phy, key):
        return getattr(phy, key)
    return dict(getattr(phy, "switches", None) or {}).get(key, "auto")


def present_and_enabled(cls, scene, present: bool, on_reason: str, off_reason: str
                        ) -> Decision:
    """The usual decision: off (``off_reason``) when the scene lacks what the term acts on
    (``present``), else what :meth:`Term.enabled` forces, else on (``on_reason``)."""
    if not present:
        return Decision(False, off_reason)
    return cls.enabled(scene.config) or Decision(True, on_reason)


class LammpsRefusal(Exception):
    """Stock LAMMPS cannot run this term. ``reason`` is one line; ``key``/``value``/
    ``expected``/``hint`` name the config switch that avoids the term, when there is one."""

    def __init__(self, reason: str, key: str | None = None, value=None,
                 expected: str = "a scene without this term for a LAMMPS export",
                 hint: str | None = None):
        super().__init__(reason)
        self.reason = reason
        self.key, self.value, self.expected, self.hint = key, value, expected, hint


#: The sections of the LAMMPS force field a term's lines go to (:attr:`LammpsPart.section`),
#: in the order ``mdfilm.export_lammps`` writes them; ``"probe"`` is the moving probe's
#: (written by the protocol, with the depth it is at)
LAMMPS_SECTIONS = ("bond", "dihedral", "pair", "fix", "probe")


def lammps_number(x) -> str:
    """A float for a LAMMPS input script, exact (``repr`` round-trips)."""
    return repr(float(x))


def _no_lines(acting):
    return []


@dataclass
class LammpsPart:
    """A term's translation to stock LAMMPS (reduced units, ``units lj``).

    ``style``: the LAMMPS style that implements it (for the script's header); ``coeffs``: its
    coefficients; ``energy``: the thermo expression of its energy (a ``force.csv`` column), or
    None when LAMMPS cannot report it alone.

    Its lines of the force field: ``section`` (one of :data:`LAMMPS_SECTIONS`) and
    ``lines(acting)``, the term's lines there when it acts (``acting`` true) or is present
    but switched off to isolate another term (coefficients zero, or no lines). A section whose
    terms share one style writes, before their lines, ``# <labels joined by " and ">:
    <head[0]>`` then ``head[1:]`` (``label``, ``head`` of the parts that have a ``head``); a
    section where no term writes a line writes the first ``idle`` lines of its parts instead.
    ``present_only``: its lines are written only when the term is in the scene (else also for
    an absent term, with zero coefficients, as its bonds are in the data file anyway).
    ``comm``: the ghost cut-off its interactions need when it acts (``comm_modify``).
    ``dihedrals``: the (nd, 4) dihedrals it adds to the data file when in the scene.
    ``group``: the LAMMPS group it acts on (a gravity term's: the lifted volume's atoms).

    The probe (``section = "probe"``): ``lines(depth)`` its lines at the depth expression
    ``depth``; ``force`` the thermo expression of its force on the film (z), ``size`` its
    radius (the quasi-static sub-step's scale).
    """

    style: str
    coeffs: dict = field(default_factory=dict)
    energy: str | None = None
    section: str = "fix"
    lines: object = _no_lines
    label: str = ""
    head: tuple = ()
    idle: tuple = ()
    present_only: bool = False
    comm: float = 0.0
    dihedrals: object = None
    group: str | None = None
    force: str | None = None
    size: float = 0.0


@dataclass(frozen=True)
class StencilSlot:
    """How the fused lattice stencil (:mod:`mdfilm.forces.stencil`) evaluates a term: the
    term's class declares it as :attr:`Term.stencil`.

    ``kind``: the stencil pass that evaluates it, one of
    :data:`mdfilm.forces.stencil.kernels.KINDS` (each a formula the stencil gathers: a
    rest-length spring per lattice bond, a zero-rest-length spring, a hinge, a per-particle
    height spring, a sphere's push, a tilted triangle's weight; or ``"site"``, any
    per-particle function). ``params``: the names of the term's attributes that hold the
    pass's parameters, in the pass's order (read at every evaluation, so a term may change
    them between calls). ``topology``: the attribute holding what the term acts on (its
    bonds, hinges, members or triangles), checked against the lattice when the plan is built
    and watched for replacement. ``site`` (kind ``"site"`` only): an ``@njit`` function
    ``site(x, y, z, w, p) -> (e, fx, fy, fz)`` of one particle's position, its weight ``w``
    (how many times it is listed in ``topology``, never 0) and the parameter vector ``p``
    (``params``' values, float64), returning its energy and force.

    Only the class that declares the slot is fused: a subclass (which may change the physics)
    runs on its own scatter kernel unless it declares a slot of its own.
    """

    kind: str
    params: tuple = ()
    topology: str | None = None
    site: object = None


class Term:
    """Base class of the force terms.

    Subclasses set :attr:`name` (the physics name, used for ``e_<name>`` columns and the
    registry) and :attr:`internal` (True when the term is an interaction between particles, so
    that it exerts no net force and enters the membrane stress; False for external fields:
    gravity and the indenter); a gravity term sets :attr:`is_gravity`.
    """

    name: ClassVar[str] = "term"
    internal: ClassVar[bool] = True
    #: True for a gravity term: it weighs the lifted volume, ``volume(pos, box)`` (``a^3``)
    is_gravity: ClassVar[bool] = False
    #: True for the probe: its ``depth`` the protocols move, its ``reaction`` the measured force
    is_probe: ClassVar[bool] = False
    #: How the fused lattice stencil evaluates the term (:class:`StencilSlot`), or None: the
    #: term runs on its own scatter kernel (:meth:`compute`) only
    stencil: ClassVar[StencilSlot | None] = None
    #: The ``[physics]`` key of an ``"auto" | "on" | "off"`` switch the term declares for
    #: itself (read by :func:`switch_value`), or None
    physics_switch: ClassVar[str | None] = None
    #: Column label of the term in tables (the benchmark's), at most 7 characters; default the
    #: name
    label: ClassVar[str | None] = None
    #: The config model switch that chooses this term or another one (:class:`ModelSwitch`),
    #: read by the default :meth:`enabled`, or None
    model_switch: ClassVar[ModelSwitch | None] = None

    # -- the scene's questions (classmethods: asked before the term exists) ---------------
    @classmethod
    def enabled(cls, config) -> Decision | None:
        """The decision ``config`` (a :class:`~mdfilm.config.Config`) forces by its own
        switches (``[physics] <name> = "on" | "off"``, a model key that replaces the term),
        or None when the scene decides (:meth:`decide`). The default: what
        :attr:`model_switch` decides, if the term has one."""
        return None if cls.model_switch is None else cls.model_switch.decision(config)

    @classmethod
    def omega2_enabled(cls, params) -> float:
        """:meth:`omega2_of`, or 0 when :meth:`enabled` switches the term off for
        ``params.config``: the bound the config's check and the LAMMPS export sum."""
        d = cls.enabled(params.config)
        return 0.0 if d is not None and not d.on else cls.omega2_of(params)

    @classmethod
    def decide(cls, scene) -> Decision:
        """Whether ``scene`` (a :class:`~mdfilm.scene.Scene`) needs this term, and why."""
        raise NotImplementedError(f"{cls.__name__}.decide")

    @classmethod
    def build(cls, scene) -> "Term":
        """This term for ``scene`` (topology from its lattice, parameters reduced)."""
        raise NotImplementedError(f"{cls.__name__}.build")

    @classmethod
    def omega2_of(cls, params) -> float:
        """:meth:`omega2_bound` from a scene's reduced numbers (a
        :class:`~mdfilm.scene.SceneParameters`), before anything is built (whatever
        :meth:`enabled` says: :meth:`omega2_enabled` applies it)."""
        raise NotImplementedError(f"{cls.__name__}.omega2_of")

    @classmethod
    def lammps(cls, scene) -> LammpsPart:
        """This term in stock LAMMPS, or raise :class:`LammpsRefusal` with the reason."""
        raise LammpsRefusal(f"stock LAMMPS has no {cls.name!r} term")

    # -- the term's own numbers --------------------------------------------------------
    def compute(self, pos: np.ndarray, box: np.ndarray, fbuf: np.ndarray, ebuf: np.ndarray,
                vbuf: np.ndarray | None = None) -> float:
        """Add this term's forces into ``fbuf`` and return its energy.

        Parameters
        ----------
        pos : (N, 3) float64
            Positions, reduced units (unwrapped: min image is applied inside).
        box : (2,) float64
            Periodic lengths ``(Lx, Ly)``.
        fbuf : (nchunk, N, 3) float64
            Per-chunk force buffers (forces in ``gamma a``); added to, never cleared here.
        ebuf : (nchunk,) float64
            Scratch for per-chunk energies (overwritten).
        vbuf : (nchunk, N, 6) float64 or None
            Per-chunk per-particle virial buffers (``gamma a^2``), added to when given.
        """
        raise NotImplementedError(f"{type(self).__name__}.compute")

    def omega2_bound(self) -> float:
        """Upper bound of this term's contribution to ``omega_max^2`` (unit mass, reduced)."""
        raise NotImplementedError(f"{type(self).__name__}.omega2_bound")

    def hessian_blocks(self, pos: np.ndarray, box: np.ndarray, H: np.ndarray) -> None:
        """Add this term's 3x3 diagonal Hessian blocks ``d^2 U / dr_i dr_i`` (``gamma``) at
        ``pos`` into ``H`` (N, 3, 3). Exact or a positive estimate (a preconditioner only has
        to be close); never negative-definite."""
        raise NotImplementedError(f"{type(self).__name__}.hessian_blocks")

    def mass_blocks(self, pos: np.ndarray, box: np.ndarray, H: np.ndarray) -> None:
        """Add the 3x3 diagonal blocks FIRE's block-Jacobi masses are built from into ``H``
        (N, 3, 3), ``gamma``: by default :meth:`hessian_blocks`. A term whose stiffness can
        jump within one step (a slack membrane going taut) gives the stiffer side here."""
        self.hessian_blocks(pos, box, H)

    def hessian_sparse(self, pos: np.ndarray, box: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rows, cols, vals): COO triplets (int64, int64, float64) of a symmetric positive
        semi-definite approximation of this term's Hessian d^2U/dx dx at ``pos`` (N, 3),
        reduced units (gamma), dof index 3*i + c; duplicates allowed (they are summed).
        Exact where the term's true Hessian is PSD; indefinite parts clipped (documented per
        term). The preconditioner of the Newton solver (mdfilm/hessian.py, mdfilm/newton.py)."""
        raise NotImplementedError(f"{type(self).__name__}.hessian_sparse")

    def params(self) -> dict:
        """Parameters for logs, checkpoints and exports (reduced units)."""
        return {}

    # -- optional hooks: a term with state or checks of its own (the defaults do nothing) -----
    #: the bath's spring constant (reduced) when this term is the bath's zero-rest-length
    #: springs, else None: the scale the preconditioners' shifts are set from
    bath_stiffness: float | None = None

    def save_state(self) -> dict:
        """The term's own state a restart needs (arrays and scalars), keyed by names unique
        to the term; merged into :meth:`mdfilm.simulation.Simulation.state`."""
        return {}

    def restore_state(self, st: dict) -> None:
        """Restore what :meth:`save_state` saved (``st`` holds the whole simulation state)."""

    def stiffness_key(self, pos: np.ndarray, box: np.ndarray) -> int:
        """A number that changes when the set of particles whose diagonal Hessian blocks this
        term stiffens changes (a contact's pairs, the particles at the probe): the frozen
        masses of :mod:`mdfilm.relax` are rebuilt then. 0 for a fixed set."""
        return 0

    def touched(self) -> np.ndarray | None:
        """The particles whose forces this term can change (sorted int64), or None for "any":
        a term that acts on few lets the system clear and add only theirs."""
        return None

    def check(self, pos: np.ndarray, depth: float) -> tuple[str | None, str | None]:
        """(stop, warning): after each record at ``depth`` (a), a message that stops the run
        (the state is broken) and one that is warned once, or None each."""
        return None, None

    def accepts_prediction(self, pred: np.ndarray, pos: np.ndarray) -> bool:
        """Whether the quasi-static predictor may start from ``pred`` rather than the last
        equilibrium ``pos``."""
        return True

    def pending_bytes(self) -> int:
        """Memory the term will allocate once it runs (e.g. a neighbour list), not yet held."""
        return 0

    def __repr__(self) -> str:
        p = ", ".join(f"{k}={v!r}" for k, v in self.params().items() if np.isscalar(v))
        return f"{type(self).__name__}({p})"


def virial_args(vbuf):
    """(vbuf, want_virial) pair for a kernel call."""
    from ._kernels import DUMMY_VIRIAL

    if vbuf is None:
        return DUMMY_VIRIAL, False
    return vbuf, True
