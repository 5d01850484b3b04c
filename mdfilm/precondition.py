"""Block-Jacobi preconditioner for quasi-static relaxation.

Only equilibria are physical, so the relaxation may use any positive-definite "mass". FIRE
with unit masses is throttled by the stiffest mode (the sheet bonds, ``omega^2 ~ 6 k_s`` with
``k_s = sqrt(3)/2 Y`` up to 1e5 gamma) while the slowest (gravity, ``k_g ~ (a/l_c)^2``) sets
how many steps are needed: the iteration count grows like ``sqrt(k_s/k_g)``. Giving each
particle the 3x3 mass ``P_i = H_ii + lambda I``, with ``H_ii`` its own diagonal block of the
Hessian, makes every particle's local stiffness of order one in every direction (heavy along
stiff bonds, light across them), so the time step no longer depends on ``Y/gamma``.

``H_ii`` is the sum of the terms' own blocks (:meth:`~mdfilm.forces.base.Term.hessian_blocks`:
exact for bonds, the indenter and linear gravity; the hinge's out-of-plane block and the
contact pair's normal stiffness as estimates: a preconditioner only has to be close). A term
without blocks raises instead of being skipped. Non-convex parts (compressed bonds' negative
transverse stiffness) are clipped at zero, so ``P_i`` is symmetric positive definite. Storage
``(N, 6)``: the inverse blocks in the order xx, yy, zz, xy, xz, yz.

:class:`StiffPreconditioner` is the Newton solver's (:mod:`mdfilm.newton`): the sparse stiff
Hessian and an algebraic-multigrid V-cycle on it.
"""
from __future__ import annotations

from contextlib import contextmanager

import numba as nb
import numpy as np



@nb.njit(cache=True)
def _packed(H3, H):
    """(N, 3, 3) symmetric blocks -> (N, 6) xx, yy, zz, xy, xz, yz."""
    for i in range(H3.shape[0]):
        H[i, 0] = H3[i, 0, 0]
        H[i, 1] = H3[i, 1, 1]
        H[i, 2] = H3[i, 2, 2]
        H[i, 3] = H3[i, 0, 1]
        H[i, 4] = H3[i, 0, 2]
        H[i, 5] = H3[i, 1, 2]


@nb.njit(cache=True)
def _invert(H, lam):
    """In place: H_i + lam I -> its inverse (symmetric 3x3, (N, 6) storage)."""
    for i in range(H.shape[0]):
        a = H[i, 0] + lam
        b = H[i, 1] + lam
        c = H[i, 2] + lam
        d = H[i, 3]
        e = H[i, 4]
        f = H[i, 5]
        # [[a d e], [d b f], [e f c]]
        A = b * c - f * f
        B = e * f - d * c
        Cc = d * f - b * e
        det = a * A + d * B + e * Cc
        inv = 1.0 / det
        H[i, 0] = A * inv
        H[i, 1] = (a * c - e * e) * inv
        H[i, 2] = (a * b - d * d) * inv
        H[i, 3] = B * inv
        H[i, 4] = Cc * inv
        H[i, 5] = (d * e - a * f) * inv


@nb.njit(cache=True)
def _sym_apply(H, v):
    """``H_i v_i`` for symmetric 3x3 blocks ``H`` ((N, 6) storage, see :func:`_packed`) and
    ``v`` (N, 3); returns (N, 3)."""
    out = np.empty_like(v)
    for i in range(H.shape[0]):
        x, y, z = v[i, 0], v[i, 1], v[i, 2]
        out[i, 0] = H[i, 0] * x + H[i, 3] * y + H[i, 4] * z
        out[i, 1] = H[i, 3] * x + H[i, 1] * y + H[i, 5] * z
        out[i, 2] = H[i, 4] * x + H[i, 5] * y + H[i, 2] * z
    return out


def diagonal_blocks(system, pos: np.ndarray, masses: bool = False) -> np.ndarray:
    """The terms' 3x3 diagonal Hessian blocks ``H_ii`` at ``pos`` (N, 3), as an (N, 6) array
    (:func:`_packed` storage); ``masses``: the blocks FIRE's masses are built from
    (:meth:`~mdfilm.forces.base.Term.mass_blocks`: a slack membrane counted as taut)."""
    H3 = np.zeros((len(pos), 3, 3))
    for t in system.terms:
        (t.mass_blocks if masses else t.hessian_blocks)(pos, system.box, H3)
    H = np.zeros((len(pos), 6))
    _packed(H3, H)
    return H


def block_jacobi(system, pos=None, regularisation: float | None = None) -> np.ndarray:
    """Inverse preconditioner blocks ``(H_ii + lambda I)^-1`` as an (N, 6) array.

    ``lambda`` defaults to a twentieth of a liquid particle's own stiffness
    (``6 k_l / 20``), which keeps free directions (a sheet particle's out-of-plane motion
    in the flat state) from taking huge steps.
    """
    pos = system.pos if pos is None else pos
    H = diagonal_blocks(system, pos, masses=True)
    from .forces import bath_stiffness

    k_liquid = bath_stiffness(system.terms)
    lam = 6.0 * k_liquid / 20.0 if regularisation is None else float(regularisation)
    _invert(H, lam)
    return H


@contextmanager
def _seeded_global_rng(seed: int):
    """NumPy's global random state seeded for the block, then restored. pyamg starts its
    spectral-radius estimates (the smoother's and the prolongation smoother's weights) from
    ``np.random.rand``: unseeded, two builds on the same matrix differ and the Newton
    solver's runs are not reproducible. The caller's random stream is left as it was."""
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


#: the Newton solver's preconditioners (``[protocol] newton_preconditioner``)
KINDS = ("amg", "ilu", "jacobi", "direct")


def direct_backend() -> str:
    """Which sparse direct solver ``preconditioner = "direct"`` uses here: ``"cholmod"``
    (CHOLMOD's sparse Cholesky through ``cholespy``, a dependency where it has wheels:
    x86_64) or ``"superlu"`` (``scipy.sparse.linalg.splu`` with symmetric pivoting: another
    factorisation of the same matrix, the same solve to rounding, slower: 8.2 s against 4.7 s
    for the paper film's 68k x 68k matrix, docs/MESH.md)."""
    try:
        import cholespy  # noqa: F401
    except ImportError:
        return "superlu"
    return "cholmod"


def _direct_solve(M):
    """``r -> M^-1 r`` for the SPD matrix ``M`` (CSR, 3N x 3N) by a sparse factorisation with
    a fill-reducing ordering (:func:`direct_backend`)."""
    A = M.tocsr()
    A.sort_indices()
    n = A.shape[0]
    if direct_backend() == "superlu":
        import scipy.sparse.linalg as spla

        lu = spla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                       options={"SymmetricMode": True})
        return lambda r: lu.solve(np.asarray(r, dtype=np.float64))
    import cholespy

    solver = cholespy.CholeskySolverD(n, A.indptr.astype(np.int32), A.indices.astype(np.int32),
                                      np.ascontiguousarray(A.data, dtype=np.float64),
                                      cholespy.MatrixType.CSR)

    def solve(r: np.ndarray) -> np.ndarray:
        out = np.empty(n)
        solver.solve(np.ascontiguousarray(r, dtype=np.float64), out)
        return out

    return solve


class StiffPreconditioner:
    """The Newton solver's preconditioner: ``M = H_stiff + shift I`` (3N x 3N,
    :func:`mdfilm.hessian.stiff_hessian`) and an approximate inverse of it.

    ``kind = "amg"``: one V-cycle of ``pyamg`` smoothed aggregation with the rigid modes as
    near-null space (sparse-LU coarse solve); ``"ilu"``: ``scipy.sparse.linalg.spilu``;
    ``"direct"``: ``M``'s sparse factorisation (:func:`direct_backend`), an exact inverse of
    ``M``: on a graded mesh's tension-field sheet a V-cycle misses the slack and
    wrinkled directions' near-zero stiffness (a CG that did not reach rtol 0.1 in 500
    products) where the factor takes 2 (docs/MESH.md, "A direct factorisation").
    ``M`` can also define the trust-region norm (:meth:`mnorm2`), so the two change together.

    :meth:`build` at positions ``x`` ((N, 3), a); :attr:`stale` once ``rebuild_every`` trial
    steps were taken with it (the caller counts them in :attr:`age`), or, with
    ``pay_back``, once the caller's Hessian-vector products since the build reached
    ``pay_back`` (the caller adds them to :attr:`spent`): a factorisation costs as much
    as ~10^2 preconditioned products, and a stale one only costs more products, so it is
    rebuilt when the products since its build could have paid for a new one (the
    ski-rental rule: rent until the rent paid equals the price). Counted in
    products, not seconds, so that a run and its resumed checkpoint take the same steps.
    ``n_builds`` and ``t_builds`` [s] count the builds.
    """

    def __init__(self, system, kind: str = "amg", shift: float = 0.0, rebuild_every: int = 5,
                 max_coarse: int = 500, cycle: str = "own", pay_back: int | None = None):
        if kind not in KINDS:
            raise ValueError(f"unknown preconditioner {kind!r}")
        if cycle not in ("own", "pyamg"):
            raise ValueError(f"unknown cycle {cycle!r}")
        self.system = system
        self.kind = kind
        self.shift = float(shift)
        self.rebuild_every = int(rebuild_every)
        #: the hierarchy stops coarsening at this many unknowns (then a sparse LU). 2500 (two
        #: levels at 5e3 particles) took 9 CG iterations on the quickstart's M (rtol 1e-6)
        #: against 14 with 500, for a similar cycle, but moved a fold state (see newton.py)
        self.max_coarse = int(max_coarse)
        #: "pyamg": ``aspreconditioner().matvec``; "own": :meth:`_vcycle`, the same V-cycle
        #: (bitwise) without the residual norms and checks pyamg's ``solve`` adds around it:
        #: 0.82x its CPU time (median of 15 interleaved rounds, quickstart and a 5e3 scene)
        self.cycle = cycle
        self._ml = None
        self.M = None
        self._apply = None
        self.age = 0
        self.pay_back = pay_back
        self.spent = 0  #: the caller's Hessian-vector products since the last build
        self.n_builds = 0
        self.t_builds = 0.0

    @property
    def built(self) -> bool:
        return self._apply is not None

    @property
    def stale(self) -> bool:
        return (self._apply is None or self.age >= self.rebuild_every
                or (self.pay_back is not None and self.spent >= self.pay_back))

    def discard(self) -> None:
        self._apply = None
        self.M = None

    def build(self, x: np.ndarray) -> None:
        import time

        from .hessian import rigid_modes, stiff_hessian

        t0 = time.perf_counter()
        if self.kind == "jacobi":
            # M = the stiff Hessian's 3x3 diagonal blocks + shift: no assembly, no hierarchy
            Mb = diagonal_blocks(self.system, x)
            Mb[:, :3] += self.shift
            inv = Mb.copy()
            _invert(inv, 0.0)
            self._blocks = Mb
            self._apply = lambda r: _sym_apply(inv, r.reshape(-1, 3))
            M = None
        else:
            M = stiff_hessian(self.system, x, shift=self.shift)
        if self.kind == "amg":
            import pyamg

            # coarse solve by sparse LU (the default dense pseudo-inverse is far slower)
            with _seeded_global_rng(0):
                ml = pyamg.smoothed_aggregation_solver(M, B=rigid_modes(x),
                                                       symmetry="symmetric",
                                                       max_coarse=self.max_coarse,
                                                       coarse_solver="splu")
            self._ml = ml
            self._apply = self._vcycle if self.cycle == "own" else \
                ml.aspreconditioner(cycle="V").matvec
        elif self.kind == "ilu":
            import scipy.sparse.linalg as spla

            self._apply = spla.spilu(M.tocsc(), drop_tol=1e-4, fill_factor=10).solve
        elif self.kind == "direct":
            self._apply = _direct_solve(M)
        self.M = M
        self.age = 0
        self.spent = 0
        self.n_builds += 1
        self.t_builds += time.perf_counter() - t0

    def _vcycle(self, b: np.ndarray, lvl: int = 0) -> np.ndarray:
        """One V-cycle from a zero guess on ``levels[lvl]`` (what pyamg's ``__solve`` does:
        presmooth, coarse-grid correction, postsmooth; sparse LU on the coarsest level)."""
        levels = self._ml.levels
        L = levels[lvl]
        x = np.zeros_like(b)
        L.presmoother(L.A, x, b)
        coarse_b = L.R @ (b - L.A @ x)
        if lvl == len(levels) - 2:
            coarse_x = self._ml.coarse_solver(levels[-1].A, coarse_b)
        else:
            coarse_x = self._vcycle(coarse_b, lvl + 1)
        x += L.P @ coarse_x
        L.postsmoother(L.A, x, b)
        return x

    def apply(self, r: np.ndarray) -> np.ndarray:
        """``M^-1 r`` approximately; ``r`` flat (3N,), returns (N, 3) float64."""
        return np.asarray(self._apply(r), dtype=np.float64).reshape(-1, 3)

    def mnorm2(self, a: np.ndarray, b: np.ndarray) -> float:
        """``a . M b`` for flat (3N,) vectors."""
        if self.kind == "jacobi":
            return float(a @ _sym_apply(self._blocks, b.reshape(-1, 3)).reshape(-1))
        return float(a @ (self.M @ b))
