"""The simulated system: particles, box and the list of active force terms.

The system holds state (positions, velocities) and composes the terms: :meth:`System.compute`
clears the per-chunk force buffers, lets every active term add into them, reduces them once,
and records each term's energy. Integrators and protocols only see "a function that fills
forces and returns the energy".
"""
from __future__ import annotations

import numba
import numpy as np

from .forces._kernels import reduce_chunks, zero3
from .forces.base import Term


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
    """

    def __init__(self, positions, box, terms: list[Term], mass: float = 1.0,
                 threads: int | None = None, is_sheet=None):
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
        self.set_threads(threads)
        self.energies: dict[str, float] = {t.name: 0.0 for t in self.terms}
        self.n_force_calls = 0

    # -- configuration -------------------------------------------------------------------
    def set_threads(self, threads: int | None) -> None:
        if threads is None or threads <= 0:
            threads = numba.get_num_threads()
        threads = int(min(threads, numba.config.NUMBA_NUM_THREADS))
        numba.set_num_threads(threads)
        self.threads = threads
        n = len(self.pos)
        self._fbuf = np.zeros((threads, n, 3))
        self._ebuf = np.zeros(threads)
        self._vbuf = None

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
        numba.set_num_threads(self.threads)  # this system's thread count (1 = serial path)
        zero3(self._fbuf)
        total = 0.0
        for t in (self.terms if terms is None else terms):
            e = t.compute(pos, self.box, self._fbuf, self._ebuf)
            self.energies[t.name] = e
            total += e
        reduce_chunks(self._fbuf, out)
        self.n_force_calls += 1
        return total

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
