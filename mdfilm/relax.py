"""Preconditioned FIRE for quasi-static relaxation.

FIRE 2.0 (see :mod:`mdfilm.integrate`) in which the velocity is driven by the preconditioned
force ``d = P^-1 F`` (block-Jacobi masses, :mod:`mdfilm.precondition`) instead of ``F``: the
same algorithm with per-particle 3x3 masses. The relaxed state is the same (only the path
changes); convergence is still judged on the true largest force. The preconditioned
dynamics has ``omega_max ~ sqrt(2)`` whatever the film's stiffness, so its time steps are of
order one.
"""
from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange

from .integrate import PROGRESS_EVERY, FireSchedule, Minimizer, _axpy
from .precondition import block_jacobi


@nb.njit(parallel=True, cache=True)
def _stats(vel, f, pinv):
    """P = F.v, |d|^2 with d = P^-1 F, max_i |F_i|^2."""
    n = vel.shape[0]
    p = 0.0
    d2 = 0.0
    fmax2 = 0.0
    for i in prange(n):
        fx, fy, fz = f[i, 0], f[i, 1], f[i, 2]
        dx = pinv[i, 0] * fx + pinv[i, 3] * fy + pinv[i, 4] * fz
        dy = pinv[i, 3] * fx + pinv[i, 1] * fy + pinv[i, 5] * fz
        dz = pinv[i, 4] * fx + pinv[i, 5] * fy + pinv[i, 2] * fz
        p += fx * vel[i, 0] + fy * vel[i, 1] + fz * vel[i, 2]
        d2 += dx * dx + dy * dy + dz * dz
        fmax2 = max(fmax2, fx * fx + fy * fy + fz * fz)
    return p, d2, fmax2


@nb.njit(parallel=True, cache=True)
def _md(pos, vel, f, pinv, dt, alpha, dnorm):
    n = pos.shape[0]
    v2 = 0.0
    for i in prange(n):
        fx, fy, fz = f[i, 0], f[i, 1], f[i, 2]
        vel[i, 0] += dt * (pinv[i, 0] * fx + pinv[i, 3] * fy + pinv[i, 4] * fz)
        vel[i, 1] += dt * (pinv[i, 3] * fx + pinv[i, 1] * fy + pinv[i, 5] * fz)
        vel[i, 2] += dt * (pinv[i, 4] * fx + pinv[i, 5] * fy + pinv[i, 2] * fz)
        v2 += vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1] + vel[i, 2] * vel[i, 2]
    mix = alpha * np.sqrt(v2) / dnorm if dnorm > 0.0 else 0.0
    for i in prange(n):
        fx, fy, fz = f[i, 0], f[i, 1], f[i, 2]
        dx = pinv[i, 0] * fx + pinv[i, 3] * fy + pinv[i, 4] * fz
        dy = pinv[i, 3] * fx + pinv[i, 1] * fy + pinv[i, 5] * fz
        dz = pinv[i, 4] * fx + pinv[i, 5] * fy + pinv[i, 2] * fz
        vel[i, 0] = (1.0 - alpha) * vel[i, 0] + mix * dx
        vel[i, 1] = (1.0 - alpha) * vel[i, 1] + mix * dy
        vel[i, 2] = (1.0 - alpha) * vel[i, 2] + mix * dz
        pos[i, 0] += dt * vel[i, 0]
        pos[i, 1] += dt * vel[i, 1]
        pos[i, 2] += dt * vel[i, 2]


class PreconditionedFIRE(Minimizer):
    """FIRE 2.0 with block-Jacobi masses, built at every :meth:`minimize` call and rebuilt
    every ``rebuild_every`` iterations as the geometry changes, or, with ``rebuild_every =
    None``, frozen for the call (built after its first force evaluation, so that they know
    the probe's contact; rebuilt only when a term's stiffness key changes: new contact pairs,
    a particle entering or leaving the probe).

    Parameters
    ----------
    force_fn : callable
        ``force_fn(pos, out) -> energy``.
    system : System
        Supplies the terms for the preconditioner.
    pos : (N, 3) float64
        Relaxed in place (normally ``system.pos``).
    ftol : float
        Converged when the largest per-particle (true) force is below this.
    """

    def __init__(self, force_fn, system, pos, ftol=1e-6, max_iter=100000, dt=0.1,
                 dt_max=0.7, dt_min=1e-4, n_delay=20, f_inc=1.1, f_dec=0.5, alpha0=0.25,
                 f_alpha=0.99, n_neg_max=5000, rebuild_every=100, extra_stop=None,
                 progress=None):
        self.force_fn = force_fn
        self.progress = progress  # progress(snapshot) at each periodic rebuild
        self.system = system
        self.pos = pos
        self.vel = np.zeros_like(pos)
        self.f = np.zeros_like(pos)
        self.ftol = float(ftol)
        self.max_iter = int(max_iter)
        self.dt0, self.dt_max, self.dt_min = float(dt), float(dt_max), float(dt_min)
        self.n_delay, self.f_inc, self.f_dec = int(n_delay), float(f_inc), float(f_dec)
        self.alpha0, self.f_alpha = float(alpha0), float(f_alpha)
        self.n_neg_max = int(n_neg_max)
        self.rebuild_every = None if rebuild_every is None else int(rebuild_every)
        self.extra_stop = extra_stop
        self.total_iter = 0

    def _n_builds(self) -> tuple:
        """The terms' stiffness keys (:meth:`~mdfilm.forces.base.Term.stiffness_key`): the
        masses are rebuilt when one changes. With periodic rebuilds only the neighbour lists'
        (new contact pairs) count; frozen masses also follow the particles at the probe."""
        if self.rebuild_every is not None:
            return tuple(t.nlist.n_builds for t in self.system.terms if hasattr(t, "nlist"))
        return tuple(t.stiffness_key(self.pos, self.system.box) for t in self.system.terms)

    def initialize(self, resume: dict | None) -> None:
        pos, vel, f = self.pos, self.vel, self.f
        vel[:] = 0.0
        self.sched = FireSchedule(self)
        if resume is not None:  # the snapshot was taken right after a rebuild
            vel[:] = resume["vel"]
            self.sched.restore(resume)
        if resume is None and self.rebuild_every is not None:
            self.pinv = block_jacobi(self.system, pos)
            self._builds = self._n_builds()
            self.energy = self.force_fn(pos, f)
        else:  # forces first: the masses then know the probe's contact (its reaction)
            self.energy = self.force_fn(pos, f)
            frozen = resume is not None and "pinv" in resume
            self.pinv = np.array(resume["pinv"]) if frozen else block_jacobi(self.system, pos)
            self._builds = self._n_builds()
        self._p, self._d2, self.fmax2 = _stats(vel, f, self.pinv)

    def step(self, it: int) -> bool:
        pos, vel, f, sched = self.pos, self.vel, self.f, self.sched
        if sched.update(self._p, it):
            if sched.stalled:
                return False
            _axpy(pos, vel, -0.5 * sched.dt)  # inertia correction
            vel[:] = 0.0
        _md(pos, vel, f, self.pinv, sched.dt, sched.alpha, np.sqrt(self._d2))
        self.energy = self.force_fn(pos, f)
        nb = self._n_builds()
        if self._periodic(it + 1) or nb != self._builds:
            # geometry changed, or new contact pairs appeared: a pair meeting a particle
            # whose mass does not know its stiffness would be integrated unstably
            self.pinv = block_jacobi(self.system, pos)
            self._builds = nb
        self._p, self._d2, self.fmax2 = _stats(vel, f, self.pinv)
        return True

    def _periodic(self, it: int) -> bool:
        return self.rebuild_every is not None and it % self.rebuild_every == 0

    def snapshot_due(self, it: int) -> bool:
        # right after a periodic rebuild (the masses are then a function of pos), or with
        # frozen masses every PROGRESS_EVERY iterations (the masses are in the snapshot)
        return self._periodic(it) or (self.rebuild_every is None and it % PROGRESS_EVERY == 0)

    def snapshot(self, it: int) -> dict:
        snap = {"vel": self.vel.copy(), "it": it, **self.sched.state()}
        if self.rebuild_every is None:
            snap["pinv"] = self.pinv.copy()
        return snap
