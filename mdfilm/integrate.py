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
``(seed, step)`` only, for any thread count. It is uniform of unit variance by default (as LAMMPS
``fix langevin``; ``noise="gaussian"`` restores exact normal deviates): the OU step's
stationary variance, hence the temperature, does not depend on the distribution.

Performance. The kernels run over the flat ``(3N,)`` views of C-contiguous arrays in static
chunks (one per thread; vectorised, deterministic for a given thread count). Within one
:meth:`Langevin.step` call of ``n`` steps the closing half kick of a step and the opening half
kick of the next (same forces) are applied in the same pass, in the same order and arithmetic
as two separate passes (bitwise the same result): two passes over the particles per step plus
the force evaluation, instead of three. Prefer ``step(n)`` with ``n > 1`` on the hot path.

Temperature estimator: the kinetic energy of the velocities right after the O step. For a
harmonic system their variance is exactly ``kT/m`` at any stable ``dt`` (Maxwell distributed
with the Gaussian noise); the full-step velocities after the last kick carry a
``1 - (omega dt)^2/4`` bias instead.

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

from .forces._kernels import chunk_bounds, sum_chunk_pairs
from .rng import NOISE_KINDS, normal, step_key, uniform_pm

# Vectorisation needs reassociation (for the sums) and allows contraction (FMA); no flag that
# assumes finite values, so a blow-up still shows as NaN/inf for the run's guards.
FASTMATH = {"reassoc", "contract", "nsz"}


#: Chunks of every reduction (kinetic energy, FIRE's P, |v|, |F|): fixed, so that sums round
#: the same way for any thread count and runs are reproducible serial and parallel
REDUCE_CHUNKS = 16

#: Iterations between the minimisers' ``progress`` calls (a chance to checkpoint mid-depth).
PROGRESS_EVERY = 100


# The BAOA pass has no reduction, so it vectorises without reassociation; and neither it nor
# the kick contracts ``v + hm f`` into an FMA (which LLVM may or may not do depending on how
# often ``hm f`` is used): the two half kicks of a merged pass are then two roundings each,
# bitwise those of two separate passes.
FASTMATH_EXACT = {"nsz"}
FASTMATH_KICK = {"reassoc", "nsz"}


@nb.njit(inline="always", cache=True)
def _bao_a_body(x, v, f, q0, h, hm, c1, sigma, key, noise, kick_first):
    """B (twice when ``kick_first``: the previous step's closing kick), A, O, A on the flat
    views ``x, v, f`` that start at element ``q0``. ``noise``: -1 none, 0 uniform, 1 gaussian
    (constants after inlining, so each variant is its own loop). The flat index
    ``q = 3 i + k`` is the RNG counter of particle i, component k. (Loops run from 0 over
    views: numba's negative-index check would otherwise stop the vectoriser.)"""
    for k in range(x.shape[0]):
        vq = v[k] + hm * f[k]
        if kick_first:
            vq = vq + hm * f[k]
        xq = x[k] + h * vq
        vq = c1 * vq
        if noise == 0:
            vq += sigma * uniform_pm(key, q0 + k)
        elif noise == 1:
            vq += sigma * normal(key, q0 + k)
        x[k] = xq + h * vq
        v[k] = vq


@nb.njit(cache=True, fastmath=FASTMATH_EXACT, error_model="numpy")
def _bao_a_range(x, v, f, lo, hi, h, hm, c1, sigma, key, noise, kick_first):
    xs = x[lo:hi]
    vs = v[lo:hi]
    fs = f[lo:hi]
    q0 = lo
    if noise == 0:
        if kick_first:
            _bao_a_body(xs, vs, fs, q0, h, hm, c1, sigma, key, 0, True)
        else:
            _bao_a_body(xs, vs, fs, q0, h, hm, c1, sigma, key, 0, False)
    elif noise == 1:
        if kick_first:
            _bao_a_body(xs, vs, fs, q0, h, hm, c1, sigma, key, 1, True)
        else:
            _bao_a_body(xs, vs, fs, q0, h, hm, c1, sigma, key, 1, False)
    elif kick_first:
        _bao_a_body(xs, vs, fs, q0, h, hm, c1, sigma, key, -1, True)
    else:
        _bao_a_body(xs, vs, fs, q0, h, hm, c1, sigma, key, -1, False)


@nb.njit(parallel=True, cache=True, error_model="numpy")
def _baoab_bao_a_flat(x, v, f, h, hm, c1, sigma, seed, step, noise, kick_first, nchunk):
    """BAOA of one BAOAB step on flat ``(3N,)`` arrays, in ``nchunk`` static chunks."""
    n = x.shape[0]
    key = step_key(seed, step)
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, n)
        _bao_a_range(x, v, f, lo, hi, h, hm, c1, sigma, key, noise, kick_first)


@nb.njit(cache=True, fastmath=FASTMATH_KICK, error_model="numpy")
def _kick_range(v, f, lo, hi, hm):
    """``v += hm f`` on ``[lo, hi)``; returns (sum v^2 before, sum v^2 after)."""
    vs = v[lo:hi]
    fs = f[lo:hi]
    s0 = 0.0
    s1 = 0.0
    for k in range(vs.shape[0]):
        v0 = vs[k]
        vq = v0 + hm * fs[k]
        vs[k] = vq
        s0 += v0 * v0
        s1 += vq * vq
    return s0, s1


@nb.njit(parallel=True, cache=True, error_model="numpy")
def _kick_flat(v, f, hm, sbuf):
    """``v += hm f`` on flat arrays; returns (sum v^2 before, sum v^2 after)."""
    nchunk = sbuf.shape[0]
    n = v.shape[0]
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, n)
        a, b = _kick_range(v, f, lo, hi, hm)
        sbuf[c, 0] = a
        sbuf[c, 1] = b
    return sum_chunk_pairs(sbuf)


def _flat(a: np.ndarray) -> np.ndarray | None:
    """The (3N,) view of a C-contiguous float64 array, or None (no copy is ever made)."""
    if a.dtype == np.float64 and a.flags.c_contiguous:
        return a.reshape(-1)
    return None


def _baoab_bao_a(pos, vel, f, dt, inv_m, c1, sigma, seed, step, noise, kick_first=False,
                 nchunk=None, noise_kind="gaussian"):
    """B, A, O, A of one BAOAB step (any layout), in ``nchunk`` static chunks (default: the
    thread count).

    ``noise`` (bool) switches the thermostat noise on; ``noise_kind`` picks its distribution.
    ``kick_first`` applies the previous step's closing half kick first (same forces).
    """
    code = NOISE_KINDS[noise_kind] if noise else -1
    if nchunk is None:
        nchunk = nb.get_num_threads()
    h = 0.5 * dt
    hm = h * inv_m
    xf, vf, ff = _flat(pos), _flat(vel), _flat(f)
    if xf is None or vf is None or ff is None:  # not C-contiguous: work on flat copies
        xf, vf, ff = (np.ascontiguousarray(a, dtype=np.float64).reshape(-1)
                      for a in (pos, vel, f))
        _baoab_bao_a_flat(xf, vf, ff, h, hm, c1, sigma, seed, step, code, kick_first, nchunk)
        pos[...] = xf.reshape(pos.shape)
        vel[...] = vf.reshape(vel.shape)
        return
    _baoab_bao_a_flat(xf, vf, ff, h, hm, c1, sigma, seed, step, code, kick_first, nchunk)


def _kick(vel, f, hm, sbuf=None):
    """``v += hm f`` (any layout); returns (sum v^2 before, sum v^2 after)."""
    if sbuf is None:
        sbuf = np.zeros((nb.get_num_threads(), 2))
    vf, ff = _flat(vel), _flat(f)
    if vf is None or ff is None:
        vf = np.ascontiguousarray(vel, dtype=np.float64).reshape(-1)
        ff = np.ascontiguousarray(f, dtype=np.float64).reshape(-1)
        s = _kick_flat(vf, ff, hm, sbuf)
        vel[...] = vf.reshape(vel.shape)
        return s
    return _kick_flat(vf, ff, hm, sbuf)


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
    noise : {"uniform", "gaussian"}
        Distribution of the thermostat's unit-variance deviates (:mod:`mdfilm.rng`); uniform
        (the default, as LAMMPS ``fix langevin``) is several times cheaper.
    """

    def __init__(self, force_fn, pos, vel, mass=1.0, dt=0.01, damping=0.0, kT=0.0, seed=0,
                 step=0, force=None, pre_force=None, noise: str = "uniform"):
        if noise not in NOISE_KINDS:
            raise ValueError(f"noise must be one of {sorted(NOISE_KINDS)}, got {noise!r}")
        self.force_fn = force_fn
        self.pos = pos
        self.vel = vel
        self.mass = float(mass)
        self.dt = float(dt)
        self.damping = float(damping)
        self.kT = float(kT)
        self.seed = int(seed)
        self.noise = noise
        self.step_count = int(step)
        self.f = np.zeros_like(pos) if force is None else force
        self.pre_force = pre_force
        self._sbuf = np.zeros((1, 2))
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
        hm = 0.5 * self.dt * inv_m
        pending = False  # the closing half kick of the previous step, not yet applied
        nthr = nb.get_num_threads()  # set by the force function (the system's thread count)
        # (the BAOA pass is elementwise: its result does not depend on the chunking)
        for _ in range(n):
            _baoab_bao_a(self.pos, self.vel, self.f, self.dt, inv_m, c1, sigma, self.seed,
                         self.step_count, noise, pending, nthr, self.noise)
            if self.pre_force is not None:
                self.pre_force(self.step_count + 1)
            self.energy = self.force_fn(self.pos, self.f)
            pending = True
            self.step_count += 1
        if pending:
            # the closing kick also sums v^2 before it (= right after O: A leaves v alone)
            if self._sbuf.shape[0] != REDUCE_CHUNKS:
                self._sbuf = np.zeros((REDUCE_CHUNKS, 2))
            self.sum_v2_mid, self.sum_v2_full = _kick(self.vel, self.f, hm, self._sbuf)
        return self.energy

    def kinetic_temperature(self, mid: bool = True) -> float:
        """``m <v^2> / 3`` per degree of freedom from the mid-step (default) or full-step
        velocities of the last step."""
        s = self.sum_v2_mid if mid else self.sum_v2_full
        return self.mass * s / self.pos.size

    def kinetic_energy(self) -> float:
        return 0.5 * self.mass * self.sum_v2_full


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _fire_stats_range(v, f, lo, hi):
    """P = F.v, |v|^2, |F|^2 (flat, vectorised) and max_i |F_i|^2 over particles [lo, hi)."""
    p = 0.0
    v2 = 0.0
    f2 = 0.0
    vs = v[3 * lo:3 * hi]
    fs = f[3 * lo:3 * hi]
    for q in range(vs.shape[0]):
        fq = fs[q]
        vq = vs[q]
        p += fq * vq
        v2 += vq * vq
        f2 += fq * fq
    fmax2 = 0.0
    for i in range(hi - lo):
        q = 3 * i
        fi2 = fs[q] * fs[q] + fs[q + 1] * fs[q + 1] + fs[q + 2] * fs[q + 2]
        fmax2 = max(fmax2, fi2)
    return p, v2, f2, fmax2


@nb.njit(parallel=True, cache=True, error_model="numpy")
def _fire_stats_flat(v, f, sbuf):
    nchunk = sbuf.shape[0]
    n = v.shape[0] // 3
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, n)
        p, v2, f2, m2 = _fire_stats_range(v, f, lo, hi)
        sbuf[c, 0] = p
        sbuf[c, 1] = v2
        sbuf[c, 2] = f2
        sbuf[c, 3] = m2
    p = 0.0
    v2 = 0.0
    f2 = 0.0
    fmax2 = 0.0
    for c in range(nchunk):
        p += sbuf[c, 0]
        v2 += sbuf[c, 1]
        f2 += sbuf[c, 2]
        fmax2 = max(fmax2, sbuf[c, 3])
    return p, v2, f2, fmax2


def _fire_stats(vel, f, sbuf=None):
    """P = F.v, |v|^2, |F|^2, max_i |F_i|^2."""
    if sbuf is None:
        sbuf = np.zeros((nb.get_num_threads(), 4))
    vf, ff = _flat(vel), _flat(f)
    if vf is None or ff is None:
        vf = np.ascontiguousarray(vel, dtype=np.float64).reshape(-1)
        ff = np.ascontiguousarray(f, dtype=np.float64).reshape(-1)
    return _fire_stats_flat(vf, ff, sbuf)


@nb.njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _axpy_range(x, v, a, lo, hi):
    xs = x[lo:hi]
    vs = v[lo:hi]
    for k in range(xs.shape[0]):
        xs[k] += a * vs[k]


@nb.njit(parallel=True, cache=True, error_model="numpy")
def _axpy_flat(x, v, a, nchunk):
    n = x.shape[0]
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, n)
        _axpy_range(x, v, a, lo, hi)


def _axpy(pos, vel, a):
    """``pos += a vel``."""
    xf, vf = _flat(pos), _flat(vel)
    if xf is None or vf is None:
        pos += a * vel
        return
    _axpy_flat(xf, vf, a, nb.get_num_threads())


@nb.njit(cache=True, fastmath=FASTMATH_EXACT, error_model="numpy")
def _fire_step_range(x, v, f, lo, hi, dt_over_m, dt, one_minus_alpha, mix):
    xs = x[lo:hi]
    vs = v[lo:hi]
    fs = f[lo:hi]
    for k in range(xs.shape[0]):
        fk = fs[k]
        vk = one_minus_alpha * (vs[k] + dt_over_m * fk) + mix * fk
        vs[k] = vk
        xs[k] += dt * vk


@nb.njit(parallel=True, cache=True, error_model="numpy")
def _fire_step_flat(x, v, f, dt_over_m, dt, alpha, mix, nchunk):
    n = x.shape[0]
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, n)
        _fire_step_range(x, v, f, lo, hi, dt_over_m, dt, 1.0 - alpha, mix)


def _fire_step(pos, vel, f, dt_over_m, dt, alpha, mix, nchunk):
    """Semi-implicit Euler kick, FIRE mixing with the given ``mix = alpha |v| / |F|``, drift:
    one pass (``|v|`` after the kick is known beforehand: :meth:`FIRE.minimize`)."""
    xf, vf, ff = _flat(pos), _flat(vel), _flat(f)
    if xf is None or vf is None or ff is None:
        xf, vf, ff = (np.ascontiguousarray(a, dtype=np.float64).reshape(-1)
                      for a in (pos, vel, f))
        _fire_step_flat(xf, vf, ff, dt_over_m, dt, alpha, mix, nchunk)
        pos[...] = xf.reshape(pos.shape)
        vel[...] = vf.reshape(vel.shape)
        return
    _fire_step_flat(xf, vf, ff, dt_over_m, dt, alpha, mix, nchunk)


@dataclass
class FireResult:
    converged: bool
    n_iter: int
    fmax: float
    energy: float


class FireSchedule:
    """FIRE 2.0's adaptive step and mixing (Guenole et al., Comput. Mater. Sci. 175, 109584,
    2020), shared by :class:`FIRE` and :class:`mdfilm.relax.PreconditionedFIRE`: they differ
    only in the direction that drives the velocity.

    After each step the minimiser calls :meth:`update` with the power ``P = F.v``; downhill
    (P > 0) the step grows and the mixing fades after ``n_delay`` downhill steps; uphill the
    step shrinks, the mixing resets, and the caller must apply the inertia correction (half a
    step back) and zero the velocities. ``stalled`` is set after ``n_neg_max`` uphill steps in
    a row: the caller gives up.
    """

    def __init__(self, m):
        self.m = m  # the minimiser: dt0, dt_max, dt_min, n_delay, f_inc, f_dec, alpha0, ...
        self.dt = m.dt0
        self.alpha = m.alpha0
        self.n_pos = 0
        self.n_neg = 0
        self.stalled = False

    def state(self) -> dict:
        return {"dt": self.dt, "alpha": self.alpha, "n_pos": self.n_pos, "n_neg": self.n_neg}

    def restore(self, st: dict) -> None:
        self.dt, self.alpha = float(st["dt"]), float(st["alpha"])
        self.n_pos, self.n_neg = int(st["n_pos"]), int(st["n_neg"])

    def update(self, p: float, it: int) -> bool:
        """Adapt to the power ``p`` at iteration ``it``; True when the step went uphill."""
        m = self.m
        if p > 0.0:
            self.n_pos += 1
            self.n_neg = 0
            if self.n_pos > m.n_delay:
                self.dt = min(self.dt * m.f_inc, m.dt_max)
                self.alpha *= m.f_alpha
            return False
        self.n_pos = 0
        self.n_neg += 1
        if self.n_neg > m.n_neg_max:
            self.stalled = True
        if it >= m.n_delay:
            self.dt = max(self.dt * m.f_dec, m.dt_min)
            self.alpha = m.alpha0
        return True


class Minimizer:
    """The run loop of a quasi-static minimiser, in the shape of ASE's ``Optimizer``: it owns
    the iteration count, the convergence test (the largest per-particle force below ``ftol``
    and ``extra_stop()``, e.g. Archimedes' balance), the progress snapshots that a mid-depth
    checkpoint resumes from, and the result; a subclass supplies the state and the step.

    Subclass interface:

    * ``initialize(resume)``: reset (or, from a ``snapshot``, restore) the iteration state and
      evaluate the forces; sets ``energy`` and ``fmax2`` (the largest squared force).
    * ``step(it) -> bool``: one iteration from iteration ``it`` (one force evaluation),
      updating ``energy`` and ``fmax2``; False when the minimiser gives up (stalled).
    * ``snapshot_due(it) -> bool`` and ``snapshot(it) -> dict``: when, after iteration ``it``,
      to offer ``progress`` a snapshot, and what it holds besides ``pos`` (``it`` included).
    """

    energy: float = 0.0
    fmax2: float = np.inf

    def initialize(self, resume: dict | None) -> None:
        raise NotImplementedError

    def step(self, it: int) -> bool:
        raise NotImplementedError

    def snapshot_due(self, it: int) -> bool:
        return it % PROGRESS_EVERY == 0

    def snapshot(self, it: int) -> dict:
        raise NotImplementedError

    def converged(self) -> bool:
        return self.fmax2 < self.ftol**2 and (self.extra_stop is None or self.extra_stop())

    def minimize(self, max_iter: int | None = None, resume: dict | None = None) -> FireResult:
        """Relax ``pos`` in place. ``resume``: a snapshot passed to ``progress`` (with ``pos``
        as it was then) continues that minimisation bit for bit."""
        max_iter = self.max_iter if max_iter is None else int(max_iter)
        self.initialize(resume)
        it = 0 if resume is None else int(resume["it"])
        while it < max_iter:
            if self.converged():
                self.total_iter += it
                return FireResult(True, it, float(np.sqrt(self.fmax2)), self.energy)
            if not self.step(it):
                break
            it += 1
            if self.progress is not None and self.snapshot_due(it):
                self.progress(lambda it=it: self.snapshot(it))
        self.total_iter += it
        return FireResult(bool(self.fmax2 < self.ftol**2), it, float(np.sqrt(self.fmax2)),
                          self.energy)


class FIRE(Minimizer):
    """FIRE 2.0 minimiser (unit or scalar masses).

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
                 f_alpha=0.99, n_neg_max=5000, extra_stop=None, progress=None):
        self.force_fn = force_fn
        self.progress = progress  # progress(snapshot) every PROGRESS_EVERY iterations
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

    def initialize(self, resume: dict | None) -> None:
        self.vel[:] = 0.0  # state reset: the indenter moved (DESIGN: reset after each move)
        self.sched = FireSchedule(self)
        if resume is not None:
            self.vel[:] = resume["vel"]
            self.sched.restore(resume)
        self.energy = self.force_fn(self.pos, self.f)
        # the reductions (P, |v|, |F|) sum in a fixed number of chunks, whatever the thread
        # count, so a minimisation is bitwise the same serial and parallel
        self._sb4 = np.zeros((REDUCE_CHUNKS, 4))
        self._nthr = nb.get_num_threads()  # the elementwise passes: set by the force function
        self._p, self._v2, self._f2, self.fmax2 = _fire_stats(self.vel, self.f, self._sb4)

    def step(self, it: int) -> bool:
        pos, vel, f, sched = self.pos, self.vel, self.f, self.sched
        p, v2, f2 = self._p, self._v2, self._f2
        if sched.update(p, it):
            if sched.stalled:
                return False
            _axpy(pos, vel, -0.5 * sched.dt)  # inertia correction
            vel[:] = 0.0
            p = v2 = 0.0
        dt, alpha = sched.dt, sched.alpha
        # |v + dt/m F|^2 from the sums of the last stats pass: kick, mix and drift are then
        # one pass over the particles
        dtm = dt / self.mass
        vnorm = np.sqrt(max(v2 + 2.0 * dtm * p + dtm * dtm * f2, 0.0))
        fnorm = np.sqrt(f2)
        mix = alpha * vnorm / fnorm if fnorm > 0.0 else 0.0
        _fire_step(pos, vel, f, dtm, dt, alpha, mix, self._nthr)
        self.energy = self.force_fn(pos, f)
        self._p, self._v2, self._f2, self.fmax2 = _fire_stats(vel, f, self._sb4)
        return True

    def snapshot(self, it: int) -> dict:
        # (pos, vel, the schedule, it) is all of the loop's state: f and the sums are
        # recomputed from pos and vel on resumption, to the same bits
        return {"vel": self.vel.copy(), "it": it, **self.sched.state()}
