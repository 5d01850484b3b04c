"""The indentation protocol: relax the flat film, then push the indenter down (and optionally
back up), recording the force, the energies and the geometry at every scheduled depth.

Two protocols, both displacement-controlled with the indenter's centre moving down:

``quasistatic`` (default)
    At each depth of the schedule, FIRE relaxes the film to mechanical equilibrium
    (max per-particle force below ``relax_ftol``), warm-started from the previous depth. A
    seeded, small z-imperfection is added once, after the flat relaxation, so that symmetric
    states can wrinkle. "time" is the cumulative relaxation count.
``dynamic``
    The paper's protocol: damped Langevin dynamics with the indenter moving down at a constant
    speed; a record is taken each time it passes a scheduled depth. "time" is reduced time.
    With ``protocol.speed_ramp`` the speed grows in proportion to the depth beyond the first
    recorded depth (the force grows with depth, so the relative lag stays roughly constant).

The protocols themselves are objects (:mod:`mdfilm.protocols`: :class:`QuasiStatic`,
:class:`Dynamic`); the :class:`Simulation` keeps the schedule, the guards and the records.
All quantities here are reduced (:mod:`mdfilm.units`); :mod:`mdfilm.run` converts to SI.
The full state needed to continue a run bit for bit is :meth:`Simulation.state`.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field

import numpy as np

from .forces import probe_of
from .forces._kernels import SQRT3
from .integrate import Langevin
from .protocols import (GUARD_EVERY, MAX_MOVE, MAX_PENETRATION, Dynamic,  # noqa: F401
                        QuasiStatic, Record, solver_class)
from .scene import Scene
from .system import System

# Guards (docs/STABILITY.md): checked every GUARD_EVERY force evaluations / steps.
#: Largest displacement of any particle in one step or relaxation iteration (units of a).
MAX_STEP = 0.25
#: Mean kinetic energy per particle (gamma a^2, above 1.5 kT) that signals a blow-up in damped
#: dynamics: a quasi-static probe keeps it many orders of magnitude lower.
KINETIC_JUMP = 1e-2


@dataclass
class StopRun(Exception):
    """Raised by a guard to stop the run with a diagnosis."""

    message: str
    state: dict = field(default_factory=dict)        # last good state (Simulation.state())
    diagnostic: object = None                         # positions (N, 3) when it stopped
    #: the motion guard's "the relaxation or integration blew up" (a relaxation strategy may
    #: retry the move another way); False for every other stop
    diverged: bool = False

    def __str__(self) -> str:
        return self.message


def _checked_time_step(scene: Scene, system: System, log) -> tuple[float, float]:
    """(dt, dt_limit) of the scene for this system; a configured ``dt`` at or above the
    stability limit ``2/omega_max`` (all active terms) is a config error unless
    ``integrator.allow_unstable_dt``."""
    from .config import time_step

    dt, limit, warning = time_step(scene.config.integrator, system.omega_max(),
                                   scene.config.source)
    if warning:
        log(warning)
    return dt, limit


class _Guards:
    """The run's guards (docs/STABILITY.md), a part of :class:`Simulation` kept apart:
    each stops the run with a :class:`StopRun` carrying the last good state."""

    def _guard_motion(self, pos, energy, force) -> None:
        """Stop on non-finite forces/energies or a particle that ran away."""
        if not (np.isfinite(energy) and np.isfinite(force).all()):
            raise self._stop("non-finite force or energy: the integration blew up; lower "
                             "the time step ([integrator] dt_safety), the probe speed "
                             "([protocol] speed) or refine the lattice ([domain] spacing)",
                             diverged=True)
        ref = self._guard_ref
        if ref is not None and ref.shape == pos.shape:
            d = float(np.abs(pos - ref).max())
            if d > GUARD_EVERY * MAX_STEP:
                raise self._stop(f"a particle moved {d:.3g} a in {GUARD_EVERY} steps "
                                 f"(limit {MAX_STEP} a per step): the dynamics is unstable; "
                                 "lower the time step ([integrator] dt_safety) or the probe "
                                 "speed ([protocol] speed)", diverged=True)
        self._guard_ref = pos.copy()

    def _stop(self, message: str, diverged: bool = False) -> "StopRun":
        """A StopRun carrying the last good state and the current (bad) positions."""
        return StopRun(message, state=self.last_good or self.state(),
                       diagnostic=self.system.pos.copy(), diverged=diverged)

    def restart_motion_guard(self) -> None:
        """Forget the motion guard's reference positions (a relaxation restarted from
        another state must not count the jump as motion)."""
        self._guard_ref = None

    #: Archimedes residual above which a dynamic run is flagged as not quasi-static
    QUASISTATIC_TOL = 1e-2

    def _check_quasistatic(self, rec: Record) -> None:
        """Warn (once) when the force is not the equilibrium one: at equilibrium F = rho g V
        exactly, so |F - rho g V|/F measures how far the probe is ahead of the film."""
        if np.isfinite(rec.archimedes) and rec.archimedes > self.QUASISTATIC_TOL and \
                rec.force > 0 and not any("not quasi-static" in w for w in self.warnings):
            msg = (f"warning: not quasi-static: |F - rho g V|/F = {rec.archimedes:.3g} at depth "
                   f"{rec.depth * self.scene.units.length:.4g} m (above "
                   f"{self.QUASISTATIC_TOL:g}); the force is not the equilibrium one: lower "
                   "[protocol] speed or use mode = \"quasistatic\"")
            self.warnings.append(msg)
            self.log(msg)

    def guard_dynamics(self, integ: Langevin) -> None:
        """Every :data:`GUARD_EVERY` steps of a dynamic run: stop on a particle moving more
        than :data:`MAX_STEP` a step, or on a kinetic-energy jump."""
        v = self.system.vel
        v2 = np.einsum("ij,ij->i", v, v)
        step = float(np.sqrt(v2.max())) * self.dt
        if not np.isfinite(step) or step > MAX_STEP:
            raise self._stop(f"a particle moved {step:.3g} a in one step (limit {MAX_STEP} a):"
                             " the dynamics is unstable; lower the time step ([integrator] "
                             "dt_safety) or the probe speed ([protocol] speed)")
        ke = 0.5 * self.system.mass * float(v2.mean())
        if ke > KINETIC_JUMP + 1.5 * integ.kT * 10:
            raise self._stop(f"energy jump: mean kinetic energy {ke:.3g} gamma a^2 per particle"
                             f" (limit {KINETIC_JUMP}): the probe is too fast or the step too "
                             "large; lower [protocol] speed or [integrator] dt_safety")

    def guard(self, rec: Record) -> None:
        """Checks on each new record; on success it becomes the last good state."""
        if not (np.isfinite(rec.force) and all(np.isfinite(v) for v in rec.energies.values())
                and np.isfinite(self.system.pos).all()):
            raise self._stop(f"non-finite force or energy at depth {rec.depth:.4g} a: lower "
                             "the time step ([integrator] dt_safety) or refine the lattice")
        for t in self.system.terms:  # the terms' own checks (a fold pressed through)
            stop, warning = t.check(self.system.pos, rec.depth)
            if stop:
                raise self._stop(stop)
            if warning and t.name not in self._warned_terms:
                self._warned_terms.add(t.name)
                self.log(warning)
        loading = [r.force for r in self.records if r.phase == "load"]
        if rec.phase == "load" and loading and max(loading) > 0 and \
                rec.force < 0.2 * max(loading):
            raise self._stop(f"the force fell from {max(loading):.4g} to {rec.force:.4g} (reduced) "
                          f"at depth {rec.depth:.4g} a: the film slipped off or through the "
                          "indenter; use a wider indenter ([indenter] radius >= 2 spacings), "
                          "smaller depth steps ([protocol] n_depths) or a slower probe")
        if self.records and rec.phase == "load" and self.records[-1].phase == "load":
            # at equilibrium dU = F d(delta): an energy rise far above the work done means the
            # state jumped (a blow-up, or the film caught on the probe)
            prev = self.records[-1]
            u0, u1 = sum(prev.energies.values()), sum(rec.energies.values())
            work = max(abs(prev.force), abs(rec.force)) * abs(rec.depth - prev.depth)
            if u1 - u0 > 10.0 * work + 1e-6 * abs(u0) + 1e-9:
                raise self._stop(f"energy jump at depth {rec.depth:.4g} a: the energy rose by "
                                 f"{u1 - u0:.4g} gamma a^2 for {work:.4g} of work; lower the "
                                 "time step ([integrator] dt_safety) or use smaller depth "
                                 "steps ([protocol] n_depths)")


class Simulation(_Guards):
    """Runs one scene's indentation.

    Parameters
    ----------
    scene : Scene
    system : System, optional
        Built from the scene when omitted.
    log : callable
        ``log(str)`` for progress and diagnostics.
    relax : class, optional
        The quasi-static relaxation strategy (``relax(sim)`` with ``relax(depth, prediction,
        ctx) -> RelaxResult`` and ``resume(mid) -> RelaxResult``, see
        :mod:`mdfilm.protocols`); by default the one ``[protocol] solver`` names
        (:data:`mdfilm.protocols.SOLVERS`).
    """

    def __init__(self, scene: Scene, system: System | None = None, log=None,
                 relax=None):
        self.scene = scene
        self.cfg = scene.config
        self.system = system if system is not None else scene.build_system()
        self.log = log or (lambda s: None)
        self.indenter = probe_of(self.system.terms)
        g = scene.gravity_term
        self.gravity = self.system.term(g) if g else None
        self.records: list[Record] = []
        self.warnings: list[str] = []
        # mid-depth checkpoints (mdfilm.run): on_progress(sim, mid) is offered every ~100
        # iterations/steps by the protocol (offer_mid); sim.state() | mid() is then a
        # resumable state (restore() keeps its mid_* entries in _mid until the interrupted
        # loop takes them back: take_mid)
        self.on_progress = None
        self._mid: dict = {}
        self.dt, self.dt_limit = _checked_time_step(scene, self.system, self.log)
        self.step = 0          # integration steps or relaxation iterations so far
        self.time = 0.0
        self.index = 0         # next entry of the schedule
        self.phase = "relax"   # relax -> load (-> unload) -> done
        self.relaxed = False
        self.wall = 0.0
        p = self.cfg.protocol
        load = scene.depth_schedule()
        self.schedule = np.concatenate([load, load[::-1][1:]]) if p.unload else load
        self.n_load = len(load)
        self.relax_class = solver_class(p.solver) if relax is None else relax
        self._relaxer = None
        self.protocol = Dynamic(self) if p.mode == "dynamic" else QuasiStatic(self)
        self.last_good: dict = {}   # the state after the last record that passed the guards
        self._n_eval = 0            # constrained force evaluations (guard cadence)
        self._guard_ref = None      # positions at the last motion guard
        self._warned_terms: set[str] = set()  # terms whose check() warning was logged

    # ------------------------------------------------------------------ measurement
    def volume(self) -> float:
        """Lifted volume (a^3), weighted as the active gravity term weights it."""
        pos = self.system.pos
        if self.gravity is not None:
            return self.gravity.volume(pos, self.system.box)
        mesh = self.scene.mesh
        if not mesh.uniform:  # each particle's lumped area
            return -float((mesh.vertex_area * pos[:, 2]).sum())
        return -SQRT3 / 2.0 * float(pos[:, 2].sum())

    def edge_radius(self) -> float:
        ring = self.scene.lattice.edge_ring
        if len(ring) == 0:
            return 0.0
        p = self.system.pos[ring]
        return float(np.hypot(p[:, 0], p[:, 1]).mean())

    def archimedes(self, force: float, volume: float) -> float:
        """``|F - rho g V| / F``: zero at equilibrium when gravity acts on the whole
        interface (a necessary condition of equilibrium). NaN when gravity is not on the
        whole interface or the force is zero."""
        if self.gravity is None or self.cfg.physics.gravity_on != "interface" or force == 0:
            return float("nan")
        return abs(force - self.scene.weight_density * volume) / abs(force)

    def measure(self, fmax: float, converged: bool, n_iter: int) -> Record:
        F = self.indenter.force
        V = self.volume()
        return Record(step=self.step, time=self.time, depth=self.indenter.depth, force=F,
                      energies=dict(self.system.energies), volume=V,
                      edge_radius=self.edge_radius(), archimedes=self.archimedes(F, V),
                      fmax=fmax, converged=converged, n_iter=n_iter,
                      phase="load" if self.index < self.n_load else "unload")

    def max_force(self) -> float:
        f = self.system.force
        return float(np.sqrt(np.einsum("ij,ij->i", f, f).max()))

    # ------------------------------------------------------------------ protocol
    def forces(self, pos, out) -> float:
        """The system's forces with the mean in-plane force of the sheet and of the bath removed.

        A periodic bath has a free uniform translation in x and y that nothing in the model
        restrains (in the experiment the bath is held at infinity); left free, the film drifts
        off the axis of a small indenter. And once the sheet is a steep cone round the probe,
        sliding the whole film sideways relative to the bath is a second soft mode: at 2-2.5
        l_curv the film slid off a 2a sphere (the force fell to 0) when only the total centre
        of mass was held. So the sheet's and the bath's centres of mass are each held fixed in
        x and y (constraints, not forces: at an axisymmetric state both removed means vanish;
        the indenter's reaction and all energies are untouched)."""
        e = self.system.constrained_forces(pos, out)
        self._n_eval += 1
        if self._n_eval % GUARD_EVERY == 0:
            self._guard_motion(pos, e, out)
        return e

    def offer_mid(self, mid) -> None:
        """A protocol's offer of a mid-depth checkpoint: ``mid()`` -> its ``mid_*`` entries."""
        if self.on_progress is not None:
            self.on_progress(self, mid)

    def take_mid(self, kind: str) -> dict | None:
        """The ``mid_*`` entries of a restored mid-depth checkpoint that interrupted the loop
        ``kind`` ("flat", "qs", "dyn"), once; None otherwise."""
        if self._mid.get("mid_kind") != kind:
            return None
        mid, self._mid = self._mid, {}
        return mid

    @property
    def relaxer(self):
        """The quasi-static relaxation strategy (an instance of :attr:`relax_class`), one for
        the flat start and every depth; built when first used."""
        if self._relaxer is None:
            self._relaxer = self.relax_class(self)
        return self._relaxer

    def relax_to_flat(self) -> None:
        """Relax the flat start (the liquid's tension stretches the sheet by ~(1-nu)gamma/Y)
        with the indenter just touching; marks the simulation relaxed."""
        mid = self.take_mid("flat")
        if mid is None:
            res = self.relaxer.relax(0.0, self.system.pos.copy(), ctx={"mid_kind": "flat"})
        else:  # a mid-depth checkpoint of the flat relaxation: finish it
            res = self.relaxer.resume(mid)
        self.step += res.n_iter
        self.time += res.n_iter
        self.log(f"flat relaxation: {res.n_iter} iterations, max force {res.fmax:.2e} "
                 f"(converged: {res.converged})")
        self.relaxed = True
        self.phase = "load"

    def relax_flat(self) -> None:
        """:meth:`relax_to_flat`, then seed the imperfection."""
        self.relax_to_flat()
        amp = self.cfg.protocol.imperfection
        if amp > 0:
            rng = np.random.default_rng(self.cfg.integrator.seed)
            sheet = self.scene.lattice.is_sheet
            self.system.pos[sheet, 2] += amp * rng.standard_normal(int(sheet.sum()))

    def run(self, on_record=None, on_checkpoint=None, checkpoint_every: float | None = None,
            stop_after: int | None = None) -> list[Record]:
        """Run (or continue) the protocol.

        ``on_record(sim, record)`` is called after every record, ``on_checkpoint(sim)`` at
        most every ``checkpoint_every`` seconds of wall time (after a record).
        ``stop_after`` stops after that many records in this call (tests).
        """
        t0 = _time.perf_counter()
        last_ck = t0
        if not self.relaxed:
            self.relax_flat()
        if not self.last_good:
            self.last_good = self.state()  # the relaxed start, until the first record
        n_done = 0
        self.protocol.start()
        while self.index < len(self.schedule):
            rec = self.protocol.advance(float(self.schedule[self.index]))
            self.guard(rec)
            self.index += 1
            self.records.append(rec)
            self.last_good = self.state()
            self._check_quasistatic(rec)
            if on_record is not None:
                on_record(self, rec)
            now = _time.perf_counter()
            if on_checkpoint is not None and checkpoint_every is not None and \
                    now - last_ck >= checkpoint_every:
                on_checkpoint(self)
                last_ck = now
            n_done += 1
            if stop_after is not None and n_done >= stop_after:
                break
        if self.index >= len(self.schedule):
            self.phase = "done"
        self.wall += _time.perf_counter() - t0
        return self.records

    # ------------------------------------------------------------------ geometry
    # ------------------------------------------------------------------ restart state
    def state(self) -> dict:
        """Everything needed to continue bit for bit: arrays and scalars."""
        st = {"pos": self.system.pos.copy(), "vel": self.system.vel.copy(),
              "step": self.step, "time": self.time, "index": self.index,
              "phase": self.phase, "relaxed": self.relaxed,
              "depth": self.indenter.depth, "wall": self.wall}
        for t in self.system.terms:
            st.update(t.save_state())
        st.update(self.protocol.state())
        # the indenter's last reaction: the block-Jacobi preconditioner reads it when the next
        # relaxation starts (mdfilm.precondition), so a restart needs it to continue bit for bit
        st["indenter_reaction"] = np.array(self.indenter.reaction, dtype=np.float64)
        return st

    def restore(self, st: dict, records: list[Record]) -> None:
        self.system.pos[:] = st["pos"]
        self.system.vel[:] = st["vel"]
        self.step = int(st["step"])
        self.time = float(st["time"])
        self.index = int(st["index"])
        self.phase = str(st["phase"])
        self.relaxed = bool(st["relaxed"])
        self.indenter.depth = float(st["depth"])
        self.wall = float(st.get("wall", 0.0))
        for t in self.system.terms:
            t.restore_state(st)
        self.protocol.restore(st)
        if "indenter_reaction" in st:
            self.indenter.reaction = np.array(st["indenter_reaction"], dtype=np.float64)
        self.records = list(records)
        self._mid = {k: v for k, v in st.items() if k.startswith("mid_")}
