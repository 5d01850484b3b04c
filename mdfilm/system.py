"""The simulated system: particles, box and the list of active force terms.

The system holds state (positions, velocities) and composes the terms. :meth:`System.compute`
evaluates the terms that declare a stencil slot (:attr:`~mdfilm.forces.base.Term.stencil`)
with the fused gather kernels of :mod:`mdfilm.forces.stencil` when the topology is the
periodic lattice's (it always is for scenes built from :mod:`mdfilm.lattice`): one pass per
particle, no scatter and no reduction. Any other term (one without a slot, or one the
stencil cannot represent) adds into per-chunk scatter buffers through its own
:meth:`~mdfilm.forces.base.Term.compute`, and the fused pass adds those buffers in as it
writes the forces. Each term's energy is recorded either way. Integrators and protocols only
see "a function that fills forces and returns the energy".
"""
from __future__ import annotations

import numba
import numpy as np
from numba import prange

from .forces._kernels import chunk_bounds, reduce_chunks, sum_chunk_pairs, zero3
from .forces.stencil import build_plan
from .forces.base import Term
from .threads import ThreadGovernor


#: Chunks of the mean in-plane force sum (fixed, so the sum's rounding is thread-independent)
MEAN_CHUNKS = 16


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _remove_mean_xy(out, sbuf):
    """``out[:, :2] -= mean(out[:, :2])`` in ``len(sbuf)`` static chunks (deterministic for a
    given chunk count, whatever the thread count)."""
    n = out.shape[0]
    nchunk = sbuf.shape[0]
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, n)
        sx = 0.0
        sy = 0.0
        for i in range(lo, hi):
            sx += out[i, 0]
            sy += out[i, 1]
        sbuf[c, 0] = sx
        sbuf[c, 1] = sy
    mx, my = sum_chunk_pairs(sbuf)
    mx /= n
    my /= n
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, n)
        for i in range(lo, hi):
            out[i, 0] -= mx
            out[i, 1] -= my
    return mx, my


@numba.njit(parallel=True, cache=True, error_model="numpy")
def _remove_group_mean_xy(out, group, inv_count, sbuf):
    """``out[g, :2] -= mean(out[g, :2])`` separately for each group ``g`` (``group`` (N,) int8
    labels, ``inv_count`` (G,) 1/size, 0 for an empty group) in ``len(sbuf)`` static chunks;
    ``sbuf`` is (chunks, G, 2)."""
    n = out.shape[0]
    nchunk = sbuf.shape[0]
    ng = sbuf.shape[1]
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, n)
        for g in range(ng):
            sbuf[c, g, 0] = 0.0
            sbuf[c, g, 1] = 0.0
        for i in range(lo, hi):
            g = group[i]
            sbuf[c, g, 0] += out[i, 0]
            sbuf[c, g, 1] += out[i, 1]
    m = np.zeros((ng, 2))
    for c in range(nchunk):
        for g in range(ng):
            m[g, 0] += sbuf[c, g, 0]
            m[g, 1] += sbuf[c, g, 1]
    for g in range(ng):
        m[g, 0] *= inv_count[g]
        m[g, 1] *= inv_count[g]
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, n)
        for i in range(lo, hi):
            g = group[i]
            out[i, 0] -= m[g, 0]
            out[i, 1] -= m[g, 1]
    return m


@numba.njit(parallel=True, cache=True)
def _zero_rows(buf, idx):
    """``buf[:, idx, :] = 0`` for a (nchunk, N, k) buffer."""
    nchunk, _, k = buf.shape
    for m in prange(idx.shape[0]):
        i = idx[m]
        for c in range(nchunk):
            for a in range(k):
                buf[c, i, a] = 0.0


def _touched(terms, n: int):
    """Sorted particles whose forces the scatter ``terms`` can change, or None when some term
    does not say (then its buffers are cleared and added in full). Worth it only when it is
    a small part of the system (:meth:`~mdfilm.forces.base.Term.touched`)."""
    parts = []
    for t in terms:
        idx = t.touched()
        if idx is None:
            return None
        parts.append(idx)
    idx = np.unique(np.concatenate(parts)) if parts else np.zeros(0, np.int64)
    return idx if len(idx) < 0.5 * n else None


_THREADS = [None]  # the thread count the systems last set


def _use_threads(n: int) -> None:
    """``numba.set_num_threads(n)`` unless a system already set it (``get_num_threads`` costs
    a microsecond and a half). Someone else calling numba directly in between only changes how
    the work is spread: every kernel splits its work into the system's own static chunks, so
    the results do not depend on the number of threads that run them."""
    if _THREADS[0] != n:
        numba.set_num_threads(n)
        _THREADS[0] = n


class System:
    """Particles in a periodic box acted on by a list of terms.

    Parameters
    ----------
    positions : (N, 3) float64
        Initial positions, reduced units (copied).
    box : (2,) float64
        Periodic lengths ``(Lx, Ly)``.
    terms : list of Term
        Active terms (order is the order of evaluation and of the ``e_<term>`` columns).
    mass : float
        Particle mass (reduced; a numerical control).
    threads : int, optional
        Number of force chunks = threads used; default ``numba.get_num_threads()``. ``1`` is
        the serial path.
    is_sheet : (N,) bool, optional
        Sheet flag, kept for writers and analysis.
    fused : bool
        Use the fused lattice kernels where they apply (default). ``False`` runs every term
        through its own scatter kernel (the reference path; tests compare the two).
    adaptive_threads : bool
        Let a :class:`~mdfilm.threads.ThreadGovernor` choose, evaluation by evaluation, whether
        1 thread or ``threads`` threads run the chunks (the faster, measured; forces do not
        depend on it). Off: always ``threads`` threads.
    """

    def __init__(self, positions, box, terms: list[Term], mass: float = 1.0,
                 threads: int | None = None, is_sheet=None, fused: bool = True,
                 adaptive_threads: bool = False):
        self.pos = np.array(positions, dtype=np.float64, order="C")
        self.vel = np.zeros_like(self.pos)
        self.force = np.zeros_like(self.pos)
        self.box = np.asarray(box, dtype=np.float64).copy()
        self.terms = list(terms)
        names = [t.name for t in self.terms]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate terms: {names}")
        self.mass = float(mass)
        self.is_sheet = (np.zeros(len(self.pos), bool) if is_sheet is None
                         else np.asarray(is_sheet, bool))
        self.fused = bool(fused)
        self.adaptive_threads = bool(adaptive_threads)
        self.set_threads(threads)
        self.energies: dict[str, float] = {t.name: 0.0 for t in self.terms}
        self.n_force_calls = 0

    # -- configuration -------------------------------------------------------------------
    def set_threads(self, threads: int | None) -> None:
        if threads is None or threads <= 0:
            threads = numba.get_num_threads()
        threads = int(min(threads, numba.config.NUMBA_NUM_THREADS))
        numba.set_num_threads(threads)
        _THREADS[0] = threads
        self.threads = threads
        self.governor = (ThreadGovernor(threads, apply=_use_threads)
                         if self.adaptive_threads and threads > 1 else None)
        self._fbuf_arr = None  # per-chunk scatter buffers, allocated when a term needs them
        self._ebuf = np.zeros(threads)
        self._vbuf = None
        self._plans: dict = {}  # tuple of term ids -> (StencilPlan or None, fused, rest)
        self._msbuf = None
        self._n_sheet = None  # sheet particles (remove_held_means), counted once

    @property
    def _fbuf(self) -> np.ndarray:
        """(threads, N, 3) per-chunk force buffers of the scatter path (allocated lazily)."""
        if self._fbuf_arr is None:
            self._fbuf_arr = np.zeros((self.threads, len(self.pos), 3))
        return self._fbuf_arr

    @property
    def run_threads(self) -> int:
        """Threads running the chunks now (the governor's current pick, or ``threads``)."""
        return self.governor.current if self.governor else self.threads

    @property
    def n(self) -> int:
        return len(self.pos)

    def term(self, name: str) -> Term:
        for t in self.terms:
            if t.name == name:
                return t
        raise KeyError(name)

    def has(self, name: str) -> bool:
        return any(t.name == name for t in self.terms)

    # -- forces --------------------------------------------------------------------------
    def compute(self, pos: np.ndarray | None = None, out: np.ndarray | None = None,
                terms: list[Term] | None = None) -> float:
        """Fill ``out`` (default ``self.force``) with the total force at ``pos`` (default
        ``self.pos``); return the total energy and store per-term energies in
        :attr:`energies`. ``terms`` restricts the evaluation (tests, analysis)."""
        pos = self.pos if pos is None else pos
        out = self.force if out is None else out
        # this system's thread count (1 = serial), or the governor's pick for this cycle
        _use_threads(self.governor.before_evaluation() if self.governor else self.threads)
        terms = self.terms if terms is None else terms
        plan, fused, rest, _, touched, frow = self._plan_entry(terms)
        en = self.energies
        if plan is None:
            fbuf = self._fbuf
            zero3(fbuf)
            for t in rest:
                en[t.name] = t.compute(pos, self.box, fbuf, self._ebuf)
            reduce_chunks(fbuf, out)
        else:
            fbuf = None
            if rest:
                fbuf = self._fbuf
                if touched is None:
                    zero3(fbuf)
                else:  # the scatter terms write only these particles' rows
                    _zero_rows(fbuf, touched)
                for t in rest:
                    en[t.name] = t.compute(pos, self.box, fbuf, self._ebuf)
            plan.run(pos, out, fbuf, en, frow)
        total = 0.0
        for t in terms:
            total += en[t.name]
        self.n_force_calls += 1
        return total

    def plan(self, terms: list[Term] | None = None):
        """``(plan, fused, rest)`` for ``terms``: the fused-kernel plan (or None), the terms it
        evaluates and the terms left to their own scatter kernels. Cached; rebuilt when a
        term's topology array is replaced."""
        terms = self.terms if terms is None else terms
        hit = self._plan_entry(terms)
        return hit[0], hit[1], hit[2]

    def _plan_entry(self, terms):
        key = tuple(map(id, terms))
        hit = self._plans.get(key)
        if hit is not None and (hit[0] is None or not hit[0].stale()):
            return hit
        plan, fused = (build_plan(terms, len(self.pos), self.box, self.threads)
                       if self.fused else (None, []))
        ids = {id(t) for t in fused}
        rest = [t for t in terms if id(t) not in ids]
        touched = frow = None
        if plan is not None and rest:
            touched = _touched(rest, len(self.pos))
            if touched is not None:
                frow = np.zeros(plan.ny, np.uint8)
                frow[np.unique(touched // plan.nx)] = 1
        hit = (plan, fused, rest, list(terms), touched, frow)
        self._plans[key] = hit
        return hit

    def memory_bytes(self) -> int:
        """Bytes held by the system's arrays, its terms' arrays (topology, neighbour list) and
        the fused plan of the full term list (plans cached for other subsets of the terms,
        made by tests and benchmarks, are not counted)."""
        seen: set[int] = set()
        total = 0

        def add(a):
            nonlocal total
            if isinstance(a, np.ndarray) and id(a) not in seen:
                seen.add(id(a))
                total += a.nbytes

        for a in (self.pos, self.vel, self.force, self._fbuf_arr, self.is_sheet, self._ebuf):
            add(a)
        for t in self.terms:
            for v in vars(t).values():
                add(v)
            nl = getattr(t, "nlist", None)
            if nl is not None:
                for v in vars(nl).values():
                    add(v)
        plan = self.plan()[0]
        if plan is not None:
            for v in vars(plan).values():
                add(v)
        return total

    def remove_mean_xy(self, out: np.ndarray) -> tuple[float, float]:
        """Subtract the mean in-plane force from ``out`` (N, 3) in place; returns the mean
        removed. The same as ``out[:, :2] -= out[:, :2].mean(axis=0)`` (to rounding) at ~0.5
        ns per particle instead of ~28 (NumPy's mean over the strided columns is slow): it
        holds a periodic film's centre of mass in x and y.

        Summed in :data:`MEAN_CHUNKS` fixed chunks whatever the thread count, so a run gives
        bitwise the same trajectory serial and parallel (the fused forces already do)."""
        _use_threads(self.run_threads)
        sb = self._msbuf
        if sb is None:
            sb = self._msbuf = np.zeros((MEAN_CHUNKS, 2))
        if len(out) == 0:
            return 0.0, 0.0
        return _remove_mean_xy(out, sb)

    def remove_sheet_and_bath_mean_xy(self, out: np.ndarray) -> np.ndarray:
        """Subtract the mean in-plane force of the sheet from the sheet's particles and that
        of the bath from the bath's, in place; returns the (2, 2) means removed (bath, sheet).

        Holds both centres of mass fixed in x and y: the film cannot slide sideways off the
        probe's axis (a rigid-body mode that nothing restrains once the sheet is a steep cone
        round a small sphere), and the bath cannot drift. A constraint, as
        :meth:`remove_mean_xy`: at an axisymmetric state both means vanish."""
        _use_threads(self.run_threads)
        g = getattr(self, "_groups", None)
        if g is None:
            labels = self.is_sheet.astype(np.int8)
            counts = np.bincount(labels, minlength=2).astype(float)
            inv = np.where(counts > 0, 1.0 / np.maximum(counts, 1.0), 0.0)
            g = self._groups = (labels, inv, np.zeros((MEAN_CHUNKS, 2, 2)))
        return _remove_group_mean_xy(out, g[0], g[1], g[2])

    def remove_held_means(self, out: np.ndarray) -> None:
        """The quasi-static constraints, in place on ``out`` (N, 3): the sheet's and the bath's
        mean in-plane parts removed (:meth:`remove_sheet_and_bath_mean_xy`) when the system
        has both, else the whole system's (:meth:`remove_mean_xy`). Applied to forces by
        :meth:`constrained_forces` and to search directions by the Newton solver."""
        if self._n_sheet is None:
            self._n_sheet = int(np.count_nonzero(self.is_sheet))
        if 0 < self._n_sheet < len(out):
            self.remove_sheet_and_bath_mean_xy(out)
        else:
            self.remove_mean_xy(out)

    def constrained_forces(self, pos: np.ndarray, out: np.ndarray) -> float:
        """Forces at ``pos`` into ``out`` with :meth:`remove_held_means` applied; returns the
        energy. What every quasi-static minimiser relaxes."""
        e = self.compute(pos, out)
        self.remove_held_means(out)
        return e

    def virial(self, pos: np.ndarray | None = None, terms: list[Term] | None = None,
               internal_only: bool = True) -> np.ndarray:
        """Per-particle virial ``(N, 6)`` (``gamma a^2``; xx, yy, zz, xy, xz, yz) of the
        internal terms (or of ``terms``). Not on the hot path: allocates its buffers."""
        pos = self.pos if pos is None else pos
        if terms is None:
            terms = [t for t in self.terms if t.internal or not internal_only]
        n = len(pos)
        vbuf = np.zeros((self.threads, n, 6))
        fbuf = np.zeros((self.threads, n, 3))
        for t in terms:
            t.compute(pos, self.box, fbuf, self._ebuf, vbuf)
        out = np.zeros((n, 6))
        reduce_chunks(vbuf, out)
        return out

    def energy_of(self, pos: np.ndarray, terms: list[Term] | None = None) -> float:
        """Energy at ``pos`` without touching ``self.force`` (finite differences, line
        searches)."""
        tmp = np.zeros_like(pos)
        saved = dict(self.energies)
        e = self.compute(pos, tmp, terms)
        self.energies = saved
        return e

    # -- numerical stability ------------------------------------------------------------
    def omega_max(self) -> float:
        """Upper estimate of the fastest angular frequency (reduced): the terms' bounds on
        ``omega^2`` added (a Gershgorin-style bound on the Hessian) over the mass."""
        return float(np.sqrt(sum(t.omega2_bound() for t in self.terms) / self.mass))

    def kinetic_energy(self) -> float:
        return 0.5 * self.mass * float(np.einsum("ij,ij->", self.vel, self.vel))
