"""The indentation protocols as objects: how the probe is driven from one recorded depth to the
next. :class:`~mdfilm.simulation.Simulation` keeps the schedule, the guards and the records;
a protocol only advances.

One interface (:class:`ProbeProtocol`): ``start()`` before the first ``advance`` of a run call,
``advance(target) -> Record`` (move the probe to the target depth, return the record there),
and the restart state ``state() -> dict`` / ``restore(dict)`` (what a checkpoint needs to
continue it bit for bit, beyond the simulation's own positions and counters).

Mid-depth checkpoints (issue #14): while a protocol advances, it offers the simulation's
``on_progress`` hook (:meth:`~mdfilm.simulation.Simulation.offer_mid`) a ``mid()`` callable
every ~100 relaxation iterations / :data:`GUARD_EVERY` dynamic steps; ``sim.state() | mid()``
is a resumable state. Its ``mid_kind`` says which loop it interrupted ("flat", "qs", "dyn");
on resumption that loop takes the entries back (:meth:`~mdfilm.simulation.Simulation.take_mid`)
and finishes where it stopped, bit for bit.

* :class:`QuasiStatic`: at each depth, relax the film to mechanical equilibrium, warm-started
  by a secant predictor. The relaxation itself is a replaceable strategy (``relax(depth,
  prediction, ctx) -> RelaxResult``, ``resume(mid)``): :class:`FireRelax` (FIRE, or block-Jacobi preconditioned
  FIRE) by default; a Newton solver plugs in by passing its class as ``relax``.
* :class:`Dynamic`: damped Langevin dynamics with the probe moving at a constant speed (or a
  speed proportional to the depth, ``protocol.speed_ramp``).

Everything is reduced units (:mod:`mdfilm.units`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import Protocol
from .integrate import FIRE, Langevin, Minimizer
from .relax import PreconditionedFIRE

#: Largest penetration of a particle into the probe (in units of max(R_i, a)) accepted for a
#: predicted quasi-static move; beyond it the move is split in halves.
MAX_PENETRATION = 0.2
#: Longest single move of the probe in the quasi-static protocol, in units of its contact
#: radius: a longer depth step is split (unrecorded intermediate relaxations). A sphere moved
#: by more than its radius can land with film particles in its upper half, which the penalty
#: then pushes up and out: the film passes over the probe (seen at 12.2 -> 15.9 a on a 2a
#: sphere, a late log-spaced step). The default of ``[protocol] max_move``.
MAX_MOVE = Protocol.max_move
#: :func:`penetration`: the column above the sphere that a film must not be in is this
#: fraction narrower than the sphere
THROUGH_MARGIN = 0.1
#: Dynamic runs: the velocity and energy guards run every GUARD_EVERY steps
GUARD_EVERY = 50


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
class RelaxResult:
    """What a relaxation strategy reports: iterations, final largest force, converged."""

    n_iter: int
    fmax: float
    converged: bool


def penetration(indenter, pos: np.ndarray) -> float:
    """How deep the deepest particle of ``pos`` (N, 3) sits inside the probe (a) at its
    current depth; infinite when a particle above its centre is inside it (the sphere has
    passed it, and the penalty would push it up and out through the top) or right above it
    (closer to its axis than 0.9 of its radius: the sphere has gone through the film in one
    move; seen with a 0.22 a probe on a graded mesh moved 0.77 a while the predictor moved
    the film 0.23 a, no particle inside). No minimum image: the probe sits at the box's
    centre."""
    d = pos - np.array([indenter.cx, indenter.cy, indenter.cz])
    r = np.sqrt(np.einsum("ij,ij->i", d, d))
    inside = r < indenter.radius
    # the column over the sphere, 10 % narrower than it: a film that wraps the sphere to its
    # equator and rises beside it is not refused
    column = np.hypot(d[:, 0], d[:, 1]) < (1.0 - THROUGH_MARGIN) * indenter.radius
    if ((inside | column) & (d[:, 2] > 0.0)).any():
        return float("inf")
    return float(max(0.0, indenter.radius - r.min()))


#: ``[protocol] solver`` -> ``"module:class"`` of its relaxation strategy (``cls(sim)`` with
#: ``relax``/``resume``, see :class:`FireRelax`), imported when first used (Newton's pulls in
#: pyamg)
SOLVERS = {"fire": "mdfilm.protocols:FireRelax",
           "newton": "mdfilm.newton:NewtonStrategy",
           "sequenced": "mdfilm.sequencing:SequencedRelax"}


def solver_class(name: str):
    """The relaxation strategy class of ``[protocol] solver = name``."""
    import importlib

    module, cls = SOLVERS[name].split(":")
    return getattr(importlib.import_module(module), cls)


class ProbeProtocol:
    """Drives the probe of a :class:`~mdfilm.simulation.Simulation` (``sim``) between depths."""

    def __init__(self, sim):
        self.sim = sim

    def start(self) -> None:
        """Prepare a run call (integrators, solvers); the state is kept across calls."""

    def advance(self, target: float) -> Record:
        raise NotImplementedError

    def state(self) -> dict:
        return {}

    def restore(self, st: dict) -> None:
        pass


# ---------------------------------------------------------------------------------- relaxing
class FireRelax:
    """Relaxation strategy: FIRE on the simulation's constrained forces, stopping on the
    largest force and on Archimedes' balance. ``[protocol] preconditioner``: "none" (one mass
    for every particle), "block_jacobi" (3x3 masses from the stiffness, rebuilt every 100
    iterations) or "frozen" (the same masses built once per relaxation and kept).

    Mid-depth checkpoints: the minimiser's ``progress`` calls are offered to the simulation
    with ``ctx`` (the caller's ``mid_*`` entries, where in the protocol this relaxation is)
    and the minimiser's snapshot as ``mid_fire_*``; :meth:`resume` finishes such a relaxation.
    """

    def __init__(self, sim):
        self.sim = sim
        self.ctx: dict = {}
        system, p = sim.system, sim.cfg.protocol
        #: unit-mass FIRE that relaxes a move again from its start when FIRE with masses
        #: blew up there (None without masses)
        self.fallback = None
        if p.preconditioner in ("block_jacobi", "frozen"):
            every = None if p.preconditioner == "frozen" else 100
            self.fire = PreconditionedFIRE(sim.forces, system, system.pos, ftol=p.relax_ftol,
                                           max_iter=p.relax_max_iter, rebuild_every=every,
                                           extra_stop=self._archimedes_ok,
                                           progress=self._offer)
            # no mid-depth checkpoints from the fallback: a resume is FIRE with masses
            self.fallback = self._unit_fire(progress=None)
        else:
            self.fire = self._unit_fire(progress=self._offer)

    def _unit_fire(self, progress) -> FIRE:
        system, p = self.sim.system, self.sim.cfg.protocol
        w = system.omega_max()
        return FIRE(self.sim.forces, system.pos, mass=system.mass, dt=0.5 / w, dt_max=1.0 / w,
                    dt_min=1e-3 / w, ftol=p.relax_ftol, max_iter=p.relax_max_iter,
                    extra_stop=self._archimedes_ok, progress=progress)

    @property
    def mid_depth(self) -> bool:
        """Whether the minimiser offers and resumes mid-depth checkpoints: FIRE and the
        preconditioned FIRE do (every :class:`~mdfilm.integrate.Minimizer`); a minimiser put
        in their place (the Newton strategy's :class:`~mdfilm.newton.NewtonRelax`) does not,
        and then none is offered, not even from its FIRE fallback (its iteration count would
        not resume)."""
        return isinstance(self.fire, Minimizer)

    def _offer(self, snapshot) -> None:
        """The minimiser's progress call: offer a mid-depth checkpoint."""
        if self.mid_depth:
            ctx = dict(self.ctx)
            self.sim.offer_mid(lambda: {**ctx, **{f"mid_fire_{k}": v
                                                  for k, v in snapshot().items()}})

    def _archimedes_ok(self) -> bool:
        # necessary condition of equilibrium, cheap: |F - rho g V| / F (NaN when gravity is
        # not on the whole interface: then only the force criterion applies)
        sim = self.sim
        F = sim.indenter.force
        if abs(F) < 1e-12:
            return True
        return not (sim.archimedes(F, sim.volume()) > sim.cfg.protocol.archimedes_tol)

    def relax(self, depth: float, prediction: np.ndarray, ctx: dict | None = None
              ) -> RelaxResult:
        """Relax the film with the probe at ``depth``, starting from ``prediction``;
        ``ctx``: the ``mid_*`` entries of a mid-depth checkpoint offered meanwhile."""
        sim = self.sim
        sim.system.pos[:] = prediction
        sim.indenter.depth = depth
        self.ctx = dict(ctx or {})
        if self.fallback is None:
            res = self.fire.minimize()
            return RelaxResult(res.n_iter, res.fmax, res.converged)
        return self._with_fallback(depth, prediction)

    def _with_fallback(self, depth: float, prediction: np.ndarray) -> RelaxResult:
        """FIRE with masses; where it blows up (the motion guard, or a non-finite result),
        the move again from ``prediction`` with unit masses, logged. Masses built from one
        state can be too light for a stiffness that appears later in the relaxation (a
        slack region going taut); unit-mass FIRE's time step is bounded for every state."""
        from .simulation import StopRun  # (simulation imports this module)

        sim = self.sim
        calls = sim.system.n_force_calls
        try:
            res = self.fire.minimize()
            if np.isfinite(res.fmax) and np.isfinite(sim.system.pos).all():
                return RelaxResult(res.n_iter, res.fmax, res.converged)
            why = "non-finite forces"
        except StopRun as e:
            if not e.diverged:
                raise
            why = str(e).split(":")[0]
        spent = sim.system.n_force_calls - calls
        sim.log(f"fire fallback: FIRE with {sim.cfg.protocol.preconditioner} masses blew up at "
                f"depth {depth:.6g} a ({why}) after {spent} evaluations; this move again "
                "with unit masses")
        sim.system.pos[:] = prediction
        sim.restart_motion_guard()
        res = self.fallback.minimize()
        return RelaxResult(spent + res.n_iter, res.fmax, res.converged)

    def resume(self, mid: dict) -> RelaxResult:
        """Finish the relaxation a mid-depth checkpoint ``mid`` interrupted (the simulation
        restored: positions and depth as they were then). ``n_iter`` counts the iterations
        before the checkpoint too. A minimiser without resumption (see :attr:`mid_depth`)
        relaxes afresh from the restored positions."""
        self.ctx = {k: v for k, v in mid.items() if not k.startswith("mid_fire_")}
        if not self.mid_depth:
            res = self.fire.minimize()
        else:
            snap = {k[9:]: v for k, v in mid.items() if k.startswith("mid_fire_")}
            res = self.fire.minimize(resume=snap)
        return RelaxResult(res.n_iter, res.fmax, res.converged)


# ---------------------------------------------------------------------------------- quasi-static
class QuasiStatic(ProbeProtocol):
    """At each depth, relax to equilibrium, warm-started by a secant predictor.

    The relaxation is the simulation's strategy (:attr:`Simulation.relaxer
    <mdfilm.simulation.Simulation.relaxer>`: ``relax(depth, prediction, ctx) -> RelaxResult``
    and ``resume(mid) -> RelaxResult``, ``ctx`` and ``mid`` the ``mid_*`` entries of a
    mid-depth checkpoint), :class:`FireRelax` unless ``[protocol] solver`` names another."""

    def __init__(self, sim):
        super().__init__(sim)
        self.prev_eq: tuple[np.ndarray, float] | None = None  # last equilibrium, its depth
        self.last: RelaxResult | None = None

    @property
    def solver(self):
        """The simulation's relaxation strategy (one for the flat start and every depth)."""
        return self.sim.relaxer

    def advance(self, target: float) -> Record:
        """Move the probe to ``target`` and relax.

        The predictor extrapolates the last two equilibria linearly in depth (the particles
        under the probe move down with it, so the probe never jumps into the film). A move is
        at most ``[protocol] max_move`` probe radii (default :data:`MAX_MOVE`); a longer one
        is split into unrecorded intermediate relaxations. Every move, intermediate ones
        included, is halved until its predicted state has no particle deeper than
        :data:`MAX_PENETRATION` inside the sphere and none in the column right above it (the
        sphere went through the film: :func:`penetration`; the first move from the flat
        film has no predictor)."""
        ind = self.sim.indenter
        n_iter = 0
        max_move = self.sim.cfg.protocol.max_move * ind.radius
        mid = self.sim.take_mid("qs")
        if mid is not None:  # a mid-depth checkpoint: finish its relaxation, then go on
            n_iter = int(mid["mid_n_iter"]) + self._account(self.solver.resume(mid))
            if bool(mid["mid_final"]):
                return self.sim.measure(self.last.fmax, self.last.converged, n_iter)
        while True:
            step = target - ind.depth
            move, pred = self._safe_move(float(np.clip(step, -max_move, max_move)), step)
            final = move == step
            n_iter += self._relax_to(ind.depth + move, pred, n_iter, final=final)
            if final:
                return self.sim.measure(self.last.fmax, self.last.converged, n_iter)

    def _safe_move(self, move: float, step: float) -> tuple[float, np.ndarray]:
        """``(move, prediction)``: ``move`` halved until the predicted state fits the probe
        (see :meth:`advance`). If none down to 1e-3 a fits (the state at the current depth
        already penetrates, e.g. a film that slipped over the probe), half of the first
        ``move`` unchecked, as before this check, or the whole remaining ``step`` when that
        is below 1e-3 a: the probe moves on in a bounded number of relaxations."""
        ind = self.sim.indenter
        d0 = ind.depth
        limit = MAX_PENETRATION * max(ind.radius, 1.0)
        first = move
        while abs(move) >= 1e-3:
            pred = self.predict(move)
            ind.depth = d0 + move
            ok = self._penetration(pred) <= limit
            ind.depth = d0
            if ok:
                return move, pred
            move *= 0.5
        move = step if abs(step) < 1e-3 else 0.5 * first
        return move, self.predict(move)

    def predict(self, step: float) -> np.ndarray:
        """The state expected after moving the probe by ``step`` (secant extrapolation)."""
        sim = self.sim
        system, depth = sim.system, sim.indenter.depth
        prev = self.prev_eq
        if prev is None or prev[1] == depth:
            return system.pos.copy()
        last = depth - prev[1]
        rate = (system.pos - prev[0]) / last
        # extrapolate no further than the last step: the response is nonlinear (a tent,
        # wrinkles), and a long linear extrapolation lands far from the new equilibrium
        pred = system.pos + rate * float(np.clip(step, -abs(last), abs(last)))
        if not all(t.accepts_prediction(pred, system.pos) for t in system.terms):
            return system.pos.copy()  # a term refuses it (a fold's layers): the last state
        return pred

    def _relax_to(self, depth: float, pred: np.ndarray, n_before: int = 0,
                  final: bool = False) -> int:
        """Relax at ``depth`` from the predicted state ``pred``; the state before (an
        equilibrium at the probe's current depth) is kept for the next prediction.
        ``n_before`` iterations of this record came before; ``final``: the record's last
        relaxation (both for a mid-depth checkpoint taken meanwhile)."""
        sim = self.sim
        self.prev_eq = (sim.system.pos.copy(), sim.indenter.depth)
        ctx = {"mid_kind": "qs", "mid_n_iter": int(n_before), "mid_final": bool(final)}
        return self._account(self.solver.relax(depth, pred, ctx=ctx))

    def _account(self, res: RelaxResult) -> int:
        """Count a finished relaxation in the simulation's step and time."""
        sim = self.sim
        self.last = res
        sim.step += res.n_iter
        sim.time += res.n_iter
        return res.n_iter

    def _penetration(self, pos: np.ndarray) -> float:
        """:func:`penetration` of ``pos`` at the probe's current depth."""
        return penetration(self.sim.indenter, pos)

    def state(self) -> dict:
        # the relaxation strategy's own state (a sequenced solver's coarse levels), and the
        # predictor's previous equilibrium
        st = dict(self.solver.state()) if hasattr(self.solver, "state") else {}
        if self.prev_eq is not None:
            st.update({"prev_eq_pos": self.prev_eq[0].copy(),
                       "prev_eq_depth": float(self.prev_eq[1])})
        return st

    def restore(self, st: dict) -> None:
        if hasattr(self.solver, "restore"):
            self.solver.restore(st)
        if "prev_eq_pos" in st:
            self.prev_eq = (np.array(st["prev_eq_pos"], dtype=np.float64),
                            float(st["prev_eq_depth"]))


# ---------------------------------------------------------------------------------- dynamics
class Dynamic(ProbeProtocol):
    """Damped Langevin dynamics, the probe moving at ``speed`` from the last turning point
    (``turn = (step, depth, sign)``: down while loading, up while unloading)."""

    def __init__(self, sim):
        super().__init__(sim)
        self.speed = sim.scene.speed()
        self.turn: tuple[int, float, float] | None = None
        self.integrator: Langevin | None = None

    def start(self) -> None:
        sim = self.sim
        ic = sim.cfg.integrator
        self.speed = sim.scene.speed()
        if self.turn is None:
            self.turn = (sim.step, sim.indenter.depth, 1.0)
        self.integrator = Langevin(sim.forces, sim.system.pos, sim.system.vel,
                                   mass=sim.system.mass, dt=sim.dt, damping=sim.scene.damping(),
                                   kT=ic.temperature, seed=ic.seed, step=sim.step,
                                   force=sim.system.force, pre_force=self.move_probe)

    def move_probe(self, step: int) -> None:
        """The probe's depth at integration step ``step``."""
        sim = self.sim
        s0, d0, sign = self.turn
        if not sim.cfg.protocol.speed_ramp:
            sim.indenter.depth = d0 + sign * self.speed * sim.dt * (step - s0)
            return
        # speed_ramp: v(depth) = speed * max(1, depth/d_r), d_r the first recorded depth. In
        # the coordinate u(d) = d (d <= d_r), d_r (1 + ln(d/d_r)) (d > d_r), du/dd = speed/v,
        # the probe moves at the constant speed: closed form in the step, as without the ramp
        d_r = float(sim.schedule[0])
        u0 = d0 if d0 <= d_r else d_r * (1.0 + np.log(d0 / d_r))
        u = u0 + sign * self.speed * sim.dt * (step - s0)
        sim.indenter.depth = u if u <= d_r else d_r * float(np.exp(u / d_r - 1.0))

    def advance(self, target: float) -> Record:
        sim, integ = self.sim, self.integrator
        down = sim.index < sim.n_load
        if not down and self.turn[2] > 0:  # turn the probe around
            self.turn = (integ.step_count, sim.indenter.depth, -1.0)
        mid = sim.take_mid("dyn")
        n = 0 if mid is None else int(mid["mid_n"])
        while (sim.indenter.depth < target) if down else (sim.indenter.depth > target):
            integ.step()
            n += 1
            if n % GUARD_EVERY == 0:
                sim.guard_dynamics(integ)
                if sim.on_progress is not None:  # offer a mid-depth checkpoint
                    sim.step, sim.time = integ.step_count, integ.step_count * sim.dt
                    sim.offer_mid(lambda: {"mid_kind": "dyn", "mid_n": n})
        sim.step = integ.step_count
        sim.time = sim.step * sim.dt
        return sim.measure(sim.max_force(), False, n)

    def state(self) -> dict:
        return {} if self.turn is None else {"dyn_start": np.array(self.turn, dtype=np.float64)}

    def restore(self, st: dict) -> None:
        if "dyn_start" in st:
            s0, d0, sign = np.asarray(st["dyn_start"], dtype=np.float64)
            self.turn = (int(s0), float(d0), float(sign))
