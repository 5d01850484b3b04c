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

All quantities here are reduced (:mod:`mdfilm.units`); :mod:`mdfilm.run` converts to SI.
The full state needed to continue a run bit for bit is :meth:`Simulation.state`.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field

import numpy as np

from .integrate import FIRE, Langevin
from .neighbors import build_pairs
from .relax import PreconditionedFIRE
from .scene import Scene
from .system import System

#: Largest penetration of a particle into the probe (in units of max(R_i, a)) accepted for a
#: predicted quasi-static move; beyond it the move is split in halves.
MAX_PENETRATION = 0.2
#: Longest single move of the probe in the quasi-static protocol, in units of its contact
#: radius: a longer depth step is split (unrecorded intermediate relaxations). A sphere moved
#: by more than its radius can land with film particles in its upper half, which the penalty
#: then pushes up and out: the film passes over the probe (seen at 12.2 -> 15.9 a on a 2a
#: sphere, a late log-spaced step).
MAX_MOVE = 0.5

#: A record with two non-bonded sheet particles closer than this fraction of the contact
#: cut-off stops the run (self-penetration); below half the cut-off it is warned about.
SELF_CONTACT_STOP = 0.25

# Guards (docs/STABILITY.md): checked every GUARD_EVERY force evaluations / steps.
GUARD_EVERY = 50
#: Largest displacement of any particle in one step or relaxation iteration (units of a).
MAX_STEP = 0.25
#: Mean kinetic energy per particle (gamma a^2, above 1.5 kT) that signals a blow-up in damped
#: dynamics: a quasi-static probe keeps it many orders of magnitude lower.
KINETIC_JUMP = 1e-2


@dataclass
class Record:
    """One recorded point of the force curve (reduced units)."""

    step: int
    time: float
    depth: float
    force: float
    energies: dict
    volume: float
    edge_radius: float
    archimedes: float
    fmax: float
    converged: bool
    n_iter: int
    phase: str


@dataclass
class StopRun(Exception):
    """Raised by a guard to stop the run with a diagnosis."""

    message: str
    state: dict = field(default_factory=dict)        # last good state (Simulation.state())
    diagnostic: object = None                         # positions (N, 3) when it stopped

    def __str__(self) -> str:
        return self.message


class Simulation:
    """Runs one scene's indentation.

    Parameters
    ----------
    scene : Scene
    system : System, optional
        Built from the scene when omitted.
    log : callable
        ``log(str)`` for progress and diagnostics.
    """

    def __init__(self, scene: Scene, system: System | None = None, log=None):
        self.scene = scene
        self.cfg = scene.config
        self.system = system if system is not None else scene.build_system()
        self.log = log or (lambda s: None)
        self.indenter = self.system.term("indenter")
        n_sheet = int(self.system.is_sheet.sum())
        self._hold_groups = 0 < n_sheet < len(self.system.pos)
        g = scene.gravity_term
        self.gravity = self.system.term(g) if g else None
        self.records: list[Record] = []
        self.warnings: list[str] = []
        # mid-depth checkpoints (mdfilm.run): on_progress(sim, mid) is offered every ~100
        # iterations/steps; sim.state() | mid() is then a resumable state (restore() keeps
        # its mid_* entries in _mid until the interrupted loop picks them up)
        self.on_progress = None
        self._mid_ctx: dict = {}
        self._mid: dict = {}
        self.dt, self.dt_limit = scene.time_step(self.system)
        ic = self.cfg.integrator
        if ic.dt != "auto" and self.dt >= self.dt_limit:
            from .config import ConfigError

            if not ic.allow_unstable_dt:
                raise ConfigError(
                    "integrator.dt", ic.dt,
                    f"a time step below the stability limit 2/omega_max = {self.dt_limit:.4g} "
                    f"tau of this scene (omega_max = {self.system.omega_max():.4g}, all active "
                    "terms)", hint="use dt = \"auto\" or set allow_unstable_dt = true to "
                    "run it anyway")
            self.log(f"warning: integrator.dt = {self.dt:.4g} tau is above the stability limit "
                     f"{self.dt_limit:.4g} tau (allow_unstable_dt = true)")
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

    # ------------------------------------------------------------------ measurement
    def volume(self) -> float:
        """Lifted volume (a^3), weighted as the active gravity term weights it."""
        pos = self.system.pos
        if self.gravity is not None:
            return self.gravity.volume(pos, self.system.box)
        return -np.sqrt(3.0) / 2.0 * float(pos[:, 2].sum())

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
        e = self.system.compute(pos, out)
        if self._hold_groups:
            self.system.remove_sheet_and_bath_mean_xy(out)
        else:
            self.system.remove_mean_xy(out)
        self._n_eval = getattr(self, "_n_eval", 0) + 1
        if self._n_eval % GUARD_EVERY == 0:
            self._guard_motion(pos, e, out)
        return e

    def _guard_motion(self, pos, energy, force) -> None:
        """Stop on non-finite forces/energies or a particle that ran away."""
        if not (np.isfinite(energy) and np.isfinite(force).all()):
            raise self._stop("non-finite force or energy: the integration blew up; lower "
                             "the time step ([integrator] dt_safety), the probe speed "
                             "([protocol] speed) or refine the lattice ([domain] spacing)")
        ref = getattr(self, "_guard_ref", None)
        if ref is not None and ref.shape == pos.shape:
            d = float(np.abs(pos - ref).max())
            if d > GUARD_EVERY * MAX_STEP:
                raise self._stop(f"a particle moved {d:.3g} a in {GUARD_EVERY} steps "
                                 f"(limit {MAX_STEP} a per step): the dynamics is unstable; "
                                 "lower the time step ([integrator] dt_safety) or the probe "
                                 "speed ([protocol] speed)")
        self._guard_ref = pos.copy()

    def _stop(self, message: str) -> "StopRun":
        """A StopRun carrying the last good state and the current (bad) positions."""
        return StopRun(message, state=getattr(self, "last_good", {}) or self.state(),
                       diagnostic=self.system.pos.copy())

    def _fire(self) -> FIRE:
        w = self.system.omega_max()
        p = self.cfg.protocol
        tol = p.archimedes_tol

        def archimedes_ok() -> bool:
            # necessary condition of equilibrium, cheap: |F - rho g V| / F (NaN when gravity
            # is not on the whole interface: then only the force criterion applies)
            F = self.indenter.force
            if abs(F) < 1e-12:
                return True
            r = self.archimedes(F, self.volume())
            return not (r > tol)

        if p.preconditioner == "block_jacobi":
            return PreconditionedFIRE(self.forces, self.system, self.system.pos,
                                      ftol=p.relax_ftol, max_iter=p.relax_max_iter,
                                      extra_stop=archimedes_ok, progress=self._offer_fire)
        return FIRE(self.forces, self.system.pos, mass=self.system.mass,
                    dt=0.5 / w, dt_max=1.0 / w, dt_min=1e-3 / w, ftol=p.relax_ftol,
                    max_iter=p.relax_max_iter, extra_stop=archimedes_ok,
                    progress=self._offer_fire)

    def _offer_fire(self, snapshot) -> None:
        """A minimiser's progress call: offer a mid-depth checkpoint."""
        if self.on_progress is not None:
            self.on_progress(self, lambda: {**self._mid_ctx, **{
                f"mid_fire_{k}": v for k, v in snapshot().items()}})

    def _take_mid(self, kind: str) -> dict | None:
        """The interrupted loop's state of a restored mid-depth checkpoint, once."""
        if self._mid.get("mid_kind") != kind:
            return None
        mid, self._mid = self._mid, {}
        return mid

    def _resume_fire(self, fire, mid: dict):
        """Finish the minimisation a mid-depth checkpoint interrupted."""
        snap = {k[9:]: v for k, v in mid.items() if k.startswith("mid_fire_")}
        return fire.minimize(resume=snap)

    def relax_flat(self) -> None:
        """Relax the flat start (the liquid's tension stretches the sheet by ~(1-nu)gamma/Y)
        with the indenter just touching, then seed the imperfection."""
        mid = self._take_mid("flat")
        if mid is None:
            self.indenter.depth = 0.0
        self._mid_ctx = {"mid_kind": "flat"}
        fire = self._fire()
        res = fire.minimize() if mid is None else self._resume_fire(fire, mid)
        self.step += res.n_iter
        self.time += res.n_iter
        self.log(f"flat relaxation: {res.n_iter} iterations, max force {res.fmax:.2e} "
                 f"(converged: {res.converged})")
        amp = self.cfg.protocol.imperfection
        if amp > 0:
            rng = np.random.default_rng(self.cfg.integrator.seed)
            sheet = self.scene.lattice.is_sheet
            self.system.pos[sheet, 2] += amp * rng.standard_normal(int(sheet.sum()))
        self.relaxed = True
        self.phase = "load"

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
        if not getattr(self, "last_good", None):
            self.last_good = self.state()  # the relaxed start, until the first record
        mode = self.cfg.protocol.mode
        n_done = 0
        dyn = self._dynamics() if mode == "dynamic" else None
        fire = self._fire() if mode != "dynamic" else None
        while self.index < len(self.schedule):
            target = float(self.schedule[self.index])
            if mode == "dynamic":
                rec = self._advance_dynamic(dyn, target)
            else:
                rec = self._advance_quasistatic(fire, target)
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

    # ------------------------------------------------------------------ quasi-static
    def _advance_quasistatic(self, fire: FIRE, target: float) -> Record:
        """Move the probe to ``target`` and relax, warm-started by a secant predictor.

        The predictor extrapolates the last two equilibria linearly in depth (the particles
        under the probe move down with it, so the probe never jumps into the film). If the
        predicted state still has a particle deeper than :data:`MAX_PENETRATION` inside the
        sphere, the move is split in halves, each relaxed (unrecorded)."""
        n_iter = 0
        max_move = MAX_MOVE * self.indenter.radius
        mid = self._take_mid("qs")
        if mid is not None:  # a mid-depth checkpoint: finish its relaxation, then go on
            n_iter = int(mid["mid_n_iter"]) + self._minimize(fire, mid)
            if mid["mid_final"]:
                res = self._last_fire
                return self.measure(res.fmax, res.converged, n_iter)
        while True:
            d0 = self.indenter.depth
            step = target - d0
            if abs(step) > max_move:
                # too far for one move: relax at an intermediate depth first (unrecorded)
                part = max_move * np.sign(step)
                n_iter += self._relax_to(fire, d0 + part, self._predict(part), n_iter)
                continue
            pred = self._predict(step)
            self.indenter.depth = target
            ok = self._penetration(pred) <= MAX_PENETRATION * max(self.indenter.radius, 1.0)
            self.indenter.depth = d0
            if ok or abs(step) < 1e-3:
                break
            n_iter += self._relax_to(fire, d0 + 0.5 * step, self._predict(0.5 * step), n_iter)
        n_iter += self._relax_to(fire, target, pred, n_iter, final=True)
        res = self._last_fire
        return self.measure(res.fmax, res.converged, n_iter)

    def _predict(self, step: float) -> np.ndarray:
        prev = getattr(self, "_prev_eq", None)
        if prev is None or prev[1] == self.indenter.depth:
            return self.system.pos.copy()
        last = self.indenter.depth - prev[1]
        rate = (self.system.pos - prev[0]) / last
        # extrapolate no further than the last step: the response is nonlinear (a tent,
        # wrinkles), and a long linear extrapolation lands far from the new equilibrium
        pred = self.system.pos + rate * float(np.clip(step, -abs(last), abs(last)))
        if self.system.has("contact"):
            # folds: extrapolating two layers of a fold can carry them through each other, and
            # the contact repulsion K sin(pi r / r_c) vanishes at r = 0, so a pair predicted
            # closer than r_c / 2 may never be pushed back. Then start from the last state.
            rc = self.system.term("contact").cutoff
            d_pred = self._closest_sheet_pair(pred)
            if d_pred < 0.5 * rc and d_pred < self._closest_sheet_pair(self.system.pos):
                return self.system.pos.copy()
        return pred

    def _closest_sheet_pair(self, pos: np.ndarray) -> float:
        """Distance of the closest non-bonded pair of sheet particles within the contact
        cut-off (a); inf when there is none."""
        nl = self.system.term("contact").nlist
        pairs = build_pairs(pos, nl.members, nl.excl_ptr, nl.excl_idx, nl.box, nl.cutoff)
        if len(pairs) == 0:
            return float("inf")
        d = pos[pairs[:, 1]] - pos[pairs[:, 0]]
        d[:, :2] -= nl.box * np.round(d[:, :2] / nl.box)
        return float(np.sqrt(np.einsum("ij,ij->i", d, d).min()))

    def _relax_to(self, fire: FIRE, depth: float, pred: np.ndarray, n_before: int = 0,
                  final: bool = False) -> int:
        """Relax at ``depth`` from the predicted state ``pred``; the state before (an
        equilibrium at the probe's current depth) is kept for the next prediction.
        ``n_before`` iterations of this record came before; ``final``: the record's last."""
        self._prev_eq = (self.system.pos.copy(), self.indenter.depth)
        self.system.pos[:] = pred
        self.indenter.depth = depth
        self._mid_ctx = {"mid_kind": "qs", "mid_n_iter": int(n_before), "mid_final": final}
        return self._minimize(fire)

    def _minimize(self, fire: FIRE, mid: dict | None = None) -> int:
        res = fire.minimize() if mid is None else self._resume_fire(fire, mid)
        self._last_fire = res
        self.step += res.n_iter
        self.time += res.n_iter
        return res.n_iter

    def _penetration(self, pos: np.ndarray) -> float:
        """How deep the deepest particle sits inside the probe (a); infinite when a particle
        inside it is above its centre: the sphere has passed it, and the penalty would push
        it up and out through the top."""
        ind = self.indenter
        d = pos - np.array([ind.cx, ind.cy, ind.cz])
        r = np.sqrt(np.einsum("ij,ij->i", d, d))
        inside = r < ind.radius
        if (inside & (d[:, 2] > 0.0)).any():
            return float("inf")
        return float(max(0.0, ind.radius - r.min()))

    # ------------------------------------------------------------------ dynamics
    def _dynamics(self) -> Langevin:
        ic = self.cfg.integrator
        sc = self.scene
        self.speed = sc.speed()
        if not hasattr(self, "_dyn_start"):
            self._dyn_start = (self.step, self.indenter.depth, 1.0)
        return Langevin(self.forces, self.system.pos, self.system.vel,
                        mass=self.system.mass, dt=self.dt, damping=sc.damping(),
                        kT=ic.temperature, seed=ic.seed, step=self.step,
                        force=self.system.force, pre_force=self._move_probe)

    def _move_probe(self, step: int) -> None:
        # constant speed from the last turning point (down while loading, up while unloading)
        s0, d0, sign = self._dyn_start
        if not self.cfg.protocol.speed_ramp:
            self.indenter.depth = d0 + sign * self.speed * self.dt * (step - s0)
            return
        # speed_ramp: v(depth) = speed * max(1, depth/d_r), d_r the first recorded depth. In
        # the coordinate u(d) = d (d <= d_r), d_r (1 + ln(d/d_r)) (d > d_r), du/dd = speed/v,
        # the probe moves at the constant speed: closed form in the step, as without the ramp
        d_r = float(self.schedule[0])
        u0 = d0 if d0 <= d_r else d_r * (1.0 + np.log(d0 / d_r))
        u = u0 + sign * self.speed * self.dt * (step - s0)
        self.indenter.depth = u if u <= d_r else d_r * float(np.exp(u / d_r - 1.0))

    def _advance_dynamic(self, integ: Langevin, target: float) -> Record:
        down = self.index < self.n_load
        if not down and self._dyn_start[2] > 0:  # turn the probe around
            self._dyn_start = (integ.step_count, self.indenter.depth, -1.0)
        mid = self._take_mid("dyn")
        n = 0 if mid is None else int(mid["mid_n"])
        while (self.indenter.depth < target) if down else (self.indenter.depth > target):
            integ.step()
            n += 1
            if n % GUARD_EVERY == 0:
                self._guard_dynamics(integ)
                if self.on_progress is not None:  # offer a mid-depth checkpoint
                    self.step, self.time = integ.step_count, integ.step_count * self.dt
                    self.on_progress(self, lambda: {"mid_kind": "dyn", "mid_n": n})
        self.step = integ.step_count
        self.time = self.step * self.dt
        return self.measure(self.max_force(), False, n)

    # ------------------------------------------------------------------ guards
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

    def _guard_dynamics(self, integ: Langevin) -> None:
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
        if self.system.has("contact"):
            # the sine repulsion K_c sin(pi r / r_c) has a finite barrier (K_c at r_c / 2) and
            # vanishes at r = 0: layers of a fold pressed harder than K_c pass through it
            rc = self.system.term("contact").cutoff
            kc = self.system.term("contact").strength
            d = self._closest_sheet_pair(self.system.pos)
            if d < SELF_CONTACT_STOP * rc:
                raise self._stop(
                    f"self-penetration at depth {rec.depth:.4g} a: two sheet particles of a fold "
                    f"are {d:.3g} a apart (contact cut-off {rc:g} a): the layers were pressed "
                    f"through the contact barrier; raise [physics] contact_strength "
                    f"(now {kc:g} gamma a)")
            if d < 0.5 * rc and not getattr(self, "_warned_contact", False):
                self._warned_contact = True
                self.log(f"warning: at depth {rec.depth:.4g} a two sheet particles of a fold are "
                         f"{d:.3g} a apart, inside half the contact cut-off ({rc:g} a): the "
                         f"fold is pressed against the contact barrier; consider a larger "
                         f"[physics] contact_strength (now {kc:g} gamma a)")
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

    # ------------------------------------------------------------------ restart state
    def state(self) -> dict:
        """Everything needed to continue bit for bit: arrays and scalars."""
        st = {"pos": self.system.pos.copy(), "vel": self.system.vel.copy(),
              "step": self.step, "time": self.time, "index": self.index,
              "phase": self.phase, "relaxed": self.relaxed,
              "depth": self.indenter.depth, "wall": self.wall}
        if self.system.has("contact"):
            nl = self.system.term("contact").nlist.state()
            st.update({f"nlist_{k}": v for k, v in nl.items()})
        if hasattr(self, "_dyn_start"):
            st["dyn_start"] = np.array(self._dyn_start, dtype=np.float64)
        prev = getattr(self, "_prev_eq", None)
        if prev is not None:  # the quasi-static predictor's previous equilibrium
            st["prev_eq_pos"], st["prev_eq_depth"] = prev[0].copy(), float(prev[1])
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
        if self.system.has("contact"):
            self.system.term("contact").nlist.restore(
                {k[6:]: v for k, v in st.items() if k.startswith("nlist_")})
        if "prev_eq_pos" in st:
            self._prev_eq = (np.array(st["prev_eq_pos"], dtype=np.float64),
                             float(st["prev_eq_depth"]))
        if "indenter_reaction" in st:
            self.indenter.reaction = np.array(st["indenter_reaction"], dtype=np.float64)
        if "dyn_start" in st:
            s0, d0, sign = np.asarray(st["dyn_start"], dtype=np.float64)
            self._dyn_start = (int(s0), float(d0), float(sign))
        self.records = list(records)
        self._mid = {k: v for k, v in st.items() if k.startswith("mid_")}
