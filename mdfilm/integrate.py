"""Integrators: Langevin BAOAB (damped dynamics, NVE when undamped) and FIRE 2.0.

Both take ``force_fn(pos, out) -> energy``: a function that fills ``out`` with the forces at
``pos`` and returns the total energy (:meth:`mdfilm.system.System.compute`).

Langevin: BAOAB splitting (Leimkuhler & Matthews 2013) — half kick (B), half drift (A), the
exact Ornstein-Uhlenbeck velocity update ``v <- c1 v + sqrt(kT/m (1 - c1^2)) xi`` with
``c1 = exp(-damping dt)`` (O), half drift, new forces, half kick. Chosen over the LAMMPS
``fix langevin`` + ``fix nve`` scheme because it needs one force call per step like it, but its
configurational sampling is second-order accurate and the noise enters through an exact OU
step, so a stiff film at a finite temperature is not heated by the discretisation. With
``damping = 0`` it is exactly velocity Verlet (NVE). With ``kT = 0`` it is damped dynamics and
draws no random numbers. The noise is counter-based (:mod:`mdfilm.rng`): a run is a function of
``(seed, step)`` only, for any thread count.

Temperature estimator: the kinetic energy of the velocities right after the O step. For a
harmonic system these are exactly Maxwell distributed at any stable ``dt`` (the full-step
velocities after the last kick carry a ``1 - (omega dt)^2/4`` bias instead).

FIRE 2.0 (Guenole et al., Comput. Mater. Sci. 175, 109584, 2020) with the semi-implicit Euler
step and the "inertia correction" (half step back on ``P <= 0``), converging on the largest
per-particle force norm. Its state is reset at every :meth:`FIRE.minimize` call, i.e. after
every indenter move.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np
from numba import prange

from .rng import normal, step_key


@nb.njit(parallel=True, cache=True)
def _baoab_bao_a(pos, vel, f, dt, inv_m, c1, sigma, seed, step, noise):
    """B, A, O, A of one BAOAB step; returns sum(v^2) right after O."""
    n = pos.shape[0]
    h = 0.5 * dt
    s = 0.0
    key = step_key(seed, step)
    for i in prange(n):
        for a in range(3):
            v = vel[i, a] + h * f[i, a] * inv_m
            x = pos[i, a] + h * v
            v = c1 * v
            if noise:
                v += sigma * normal(key, 3 * i + a)
            s += v * v
            pos[i, a] = x + h * v
            vel[i, a] = v
    return s


@nb.njit(parallel=True, cache=True)
def _kick(vel, f, h):
    """``v += h f``; returns sum(v^2) afterwards."""
    n = vel.shape[0]
    s = 0.0
    for i in prange(n):
        for a in range(3):
            v = vel[i, a] + h * f[i, a]
            vel[i, a] = v
            s += v * v
    return s


class Langevin:
    """BAOAB Langevin dynamics.

    Parameters
    ----------
    force_fn : callable
        ``force_fn(pos, out) -> energy``.
    pos, vel : (N, 3) float64
        Updated in place.
    mass : float
        Particle mass (reduced).
    dt : float
        Time step (reduced).
    damping : float
        Friction rate ``1/tau_damp`` (reduced); 0 gives NVE.
    kT : float
        Temperature in ``gamma a^2``; 0 gives pure damping.
    seed : int
        Noise seed.
    step : int
        Step counter to start from (restarts).
    force : (N, 3) float64, optional
        Array to hold the forces (default: a new one).
    pre_force : callable, optional
        ``pre_force(step)`` is called before each force evaluation with the index of the step
        whose forces are computed (a moving indenter sets its position there).
    """

    def __init__(self, force_fn, pos, vel, mass=1.0, dt=0.01, damping=0.0, kT=0.0, seed=0,
                 step=0, force=None, pre_force=None):
        self.force_fn = force_fn
        self.pos = pos
        self.vel = vel
        self.mass = float(mass)
        self.dt = float(dt)
        self.damping = float(damping)
        self.kT = float(kT)
        self.seed = int(seed)
        self.step_count = int(step)
        self.f = np.zeros_like(pos) if force is None else force
        self.pre_force = pre_force
        self.energy = self.refresh_forces()
        self.sum_v2_mid = 0.0
        self.sum_v2_full = float(np.einsum("ij,ij->", vel, vel))

    @property
    def c1(self) -> float:
        return float(np.exp(-self.damping * self.dt))

    def refresh_forces(self) -> float:
        """Recompute forces after an external change (indenter moved, positions edited)."""
        if self.pre_force is not None:
            self.pre_force(self.step_count)
        self.energy = self.force_fn(self.pos, self.f)
        return self.energy

    def step(self, n: int = 1) -> float:
        """Advance ``n`` steps; return the potential energy at the end."""
        inv_m = 1.0 / self.mass
        c1 = self.c1
        sigma = float(np.sqrt(self.kT * inv_m * (1.0 - c1 * c1))) if self.kT > 0 else 0.0
        noise = sigma > 0.0
        h = 0.5 * self.dt * inv_m
        for _ in range(n):
            self.sum_v2_mid = _baoab_bao_a(self.pos, self.vel, self.f, self.dt, inv_m, c1,
                                           sigma, self.seed, self.step_count, noise)
            if self.pre_force is not None:
                self.pre_force(self.step_count + 1)
            self.energy = self.force_fn(self.pos, self.f)
            self.sum_v2_full = _kick(self.vel, self.f, h)
            self.step_count += 1
        return self.energy

    def kinetic_temperature(self, mid: bool = True) -> float:
        """``m <v^2> / 3`` per degree of freedom from the mid-step (default) or full-step
        velocities of the last step."""
        s = self.sum_v2_mid if mid else self.sum_v2_full
        return self.mass * s / self.pos.size

    def kinetic_energy(self) -> float:
        return 0.5 * self.mass * self.sum_v2_full


@nb.njit(parallel=True, cache=True)
def _fire_stats(vel, f):
    """P = F.v, |v|^2, |F|^2, max_i |F_i|^2."""
    n = vel.shape[0]
    p = 0.0
    v2 = 0.0
    f2 = 0.0
    fmax2 = 0.0
    for i in prange(n):
        fi2 = f[i, 0] * f[i, 0] + f[i, 1] * f[i, 1] + f[i, 2] * f[i, 2]
        p += f[i, 0] * vel[i, 0] + f[i, 1] * vel[i, 1] + f[i, 2] * vel[i, 2]
        v2 += vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1] + vel[i, 2] * vel[i, 2]
        f2 += fi2
        fmax2 = max(fmax2, fi2)
    return p, v2, f2, fmax2


@nb.njit(parallel=True, cache=True)
def _axpy(pos, vel, a):
    n = pos.shape[0]
    for i in prange(n):
        for k in range(3):
            pos[i, k] += a * vel[i, k]


@nb.njit(parallel=True, cache=True)
def _fire_md(pos, vel, f, dt_over_m, dt, alpha, fnorm):
    """Semi-implicit Euler kick, FIRE mixing with |v| after the kick, then drift."""
    n = pos.shape[0]
    v2 = 0.0
    for i in prange(n):
        for k in range(3):
            v = vel[i, k] + dt_over_m * f[i, k]
            vel[i, k] = v
            v2 += v * v
    vnorm = np.sqrt(v2)
    mix = alpha * vnorm / fnorm if fnorm > 0.0 else 0.0
    for i in prange(n):
        for k in range(3):
            v = (1.0 - alpha) * vel[i, k] + mix * f[i, k]
            vel[i, k] = v
            pos[i, k] += dt * v


@dataclass
class FireResult:
    converged: bool
    n_iter: int
    fmax: float
    energy: float


class FIRE:
    """FIRE 2.0 minimiser.

    Parameters
    ----------
    force_fn : callable
        ``force_fn(pos, out) -> energy``.
    pos : (N, 3) float64
        Relaxed in place.
    ftol : float
        Converged when the largest per-particle force norm is below this (``gamma a``).
    dt : float
        Initial step; ``dt_max`` and ``dt_min`` bound it (reduced time).
    max_iter : int
        Iteration cap per :meth:`minimize` call.
    """

    def __init__(self, force_fn, pos, mass=1.0, dt=0.05, dt_max=0.2, dt_min=1e-4,
                 ftol=1e-6, max_iter=100000, n_delay=20, f_inc=1.1, f_dec=0.5, alpha0=0.25,
                 f_alpha=0.99, n_neg_max=5000, extra_stop=None):
        self.force_fn = force_fn
        self.pos = pos
        self.vel = np.zeros_like(pos)
        self.f = np.zeros_like(pos)
        self.mass = float(mass)
        self.dt0 = float(dt)
        self.dt_max = float(dt_max)
        self.dt_min = float(dt_min)
        self.ftol = float(ftol)
        self.max_iter = int(max_iter)
        self.n_delay = int(n_delay)
        self.f_inc = float(f_inc)
        self.f_dec = float(f_dec)
        self.alpha0 = float(alpha0)
        self.f_alpha = float(f_alpha)
        self.n_neg_max = int(n_neg_max)
        self.extra_stop = extra_stop
        self.total_iter = 0

    def minimize(self, max_iter: int | None = None) -> FireResult:
        max_iter = self.max_iter if max_iter is None else int(max_iter)
        pos, vel, f = self.pos, self.vel, self.f
        vel[:] = 0.0  # state reset: the indenter moved (DESIGN: reset after each move)
        dt = self.dt0
        alpha = self.alpha0
        n_pos = 0
        n_neg = 0
        energy = self.force_fn(pos, f)
        p, v2, f2, fmax2 = _fire_stats(vel, f)
        it = 0
        while it < max_iter:
            if fmax2 < self.ftol**2 and (self.extra_stop is None or self.extra_stop()):
                self.total_iter += it
                return FireResult(True, it, float(np.sqrt(fmax2)), energy)
            if p > 0.0:
                n_pos += 1
                n_neg = 0
                if n_pos > self.n_delay:
                    dt = min(dt * self.f_inc, self.dt_max)
                    alpha *= self.f_alpha
            else:
                n_pos = 0
                n_neg += 1
                if n_neg > self.n_neg_max:
                    break
                if it >= self.n_delay:
                    dt = max(dt * self.f_dec, self.dt_min)
                    alpha = self.alpha0
                _axpy(pos, vel, -0.5 * dt)  # inertia correction
                vel[:] = 0.0
            _fire_md(pos, vel, f, dt / self.mass, dt, alpha, np.sqrt(f2))
            energy = self.force_fn(pos, f)
            p, v2, f2, fmax2 = _fire_stats(vel, f)
            it += 1
        self.total_iter += it
        return FireResult(bool(fmax2 < self.ftol**2), it, float(np.sqrt(fmax2)), energy)
