"""Small-depth (regime I) stiffness of the *discrete* model: its linear response about the
relaxed flat state.

What it computes
----------------
About a flat equilibrium every term is even in the heights ``z`` (a reflection z -> -z maps the
state onto itself), so the mixed derivatives ``d^2U / dx dz`` vanish there and, at linear
order, the out-of-plane displacements decouple from the in-plane ones. The small-depth
response is then fixed by the out-of-plane Hessian ``H_ij = d^2 U / dz_i dz_j`` of the total
energy (every active term except the indenter, which is the boundary condition).

``H`` is **measured from the engine's own forces** (:func:`z_hessian`), not re-derived from the
term formulas: central finite differences of :meth:`mdfilm.system.System.compute` with a
distance-2 colouring of its sparsity graph (two particles share a colour only if no particle
couples to both, so one pair of force evaluations per colour recovers every column of that
colour: ~40 colours, ~80 force evaluations for any lattice size). The sparsity pattern is
taken from the flat geometry -- every pair closer than :data:`PATTERN_RADIUS` (covers bonds,
triangles and hinge wings, the widest coupling of the lattice terms, at sqrt(3) a) -- and
checked: the force change a colour causes outside the rows it should reach (``leak``) and the
in-plane force change (the decoupling claim) are both reported. The in-plane change cancels
exactly in the central differences (``xy_coupling_central``); one-sided it is second order
(``xy_coupling``, of order the step: it halves with the step, where a linear coupling would
not change).

The indenter as a boundary condition
------------------------------------
The probe is the engine's penalty sphere, ``|f| = K (R_i - r)^2`` on every particle inside it.
At small depth the sphere (contact radius >= 2 a, centred over the centre particle) touches
only the particle on its axis: its nearest neighbours, a away, sit
``R_i - sqrt(R_i^2 - a^2)`` (0.27 a for R_i = 2 a) above the sphere's lowest point and stay
clear until the depth is of order a. The penalty is *not* a prescribed height: the touched
particle sits ``p = sqrt(F/K)`` inside the sphere, which at small depth is not small against
the depth (p / delta = sqrt(k / (K delta)) grows as delta -> 0: a few % at delta ~ 0.01 a for
the auto stiffness). So :func:`indent` solves the linearised film **with the full nonlinear
penalty** on every particle the sphere could reach (the candidate set ``C``: flat horizontal
distance below R_i): the film is condensed onto ``C`` exactly (Schur complement of ``H``,
one sparse LU factorisation), and the small problem
``min_u  1/2 u^T K_CC u + sum_i K/3 max(0, R_i - r_i(u))^3`` is solved by Newton's method.
Only the penalty's z part enters (its in-plane push on off-axis particles moves them
in-plane, which feeds back on z at second order). The film's point stiffness
``k_film = 1 / (K_CC^-1)_00`` (prescribed height of the axis particle, everything else free) is
reported too: ``F = k_film (delta - p)`` exactly while one particle touches.

Everything is in the engine's reduced units (lengths ``a``, forces ``gamma a``, stiffnesses
``gamma``), see :mod:`mdfilm.units`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree

__all__ = [
    "PATTERN_RADIUS",
    "HessianZ",
    "LinearResponse",
    "relaxed_flat",
    "sparsity_pattern",
    "distance2_colouring",
    "z_hessian",
    "linear_response",
    "continuum_table",
]

#: Pairs closer than this (units of a) in the flat state may couple in the Hessian: bonds (a),
#: hinge wings (sqrt(3) a) and triangles; the next lattice shell is at 2 a.
PATTERN_RADIUS = 1.85


@dataclass
class HessianZ:
    """The out-of-plane Hessian and the checks of its construction."""

    H: sp.csr_matrix        #: (N, N) symmetric, gamma (energy / a^2)
    n_colours: int          #: colours of the distance-2 colouring = force-evaluation pairs
    step: float             #: finite-difference step (a)
    asymmetry: float        #: max |H - H^T| / max |H| before symmetrisation
    leak: float             #: max force change outside the pattern / max |H|
    xy_coupling: float      #: one-sided: max |df_xy| / max |df_z| for a step h (O(h) if decoupled)
    xy_coupling_central: float  #: the same from the central differences (0 if decoupled)
    terms: list = field(default_factory=list)  #: names of the terms it includes


def relaxed_flat(scene, threads: int = 1, log=None):
    """``(system, positions)`` of the relaxed flat state of ``scene``.

    The engine's own flat relaxation (:meth:`mdfilm.simulation.Simulation.relax_flat`, FIRE with
    the indenter just touching); the imperfection it seeds afterwards is removed (z = 0): the
    flat relaxation leaves z exactly zero, no term exerts a z force on a flat state."""
    from ..simulation import Simulation

    sim = Simulation(scene, scene.build_system(threads=threads), log=log)
    sim.relax_flat()
    pos = sim.system.pos.copy()
    pos[:, 2] = 0.0
    return sim.system, pos


def _min_image_tree(pos, box):
    xy = pos[:, :2] - np.floor(pos[:, :2] / box) * box  # wrap into [0, L)
    xy = np.minimum(xy, np.nextafter(box, 0))
    return cKDTree(xy, boxsize=box)


def sparsity_pattern(pos, box, radius: float = PATTERN_RADIUS) -> sp.csr_matrix:
    """Boolean (N, N) pattern: pairs closer than ``radius`` in xy (min image), diagonal
    included."""
    tree = _min_image_tree(pos, box)
    pairs = tree.query_pairs(radius, output_type="ndarray")
    n = len(pos)
    i = np.concatenate([pairs[:, 0], pairs[:, 1], np.arange(n)])
    j = np.concatenate([pairs[:, 1], pairs[:, 0], np.arange(n)])
    return sp.csr_matrix((np.ones(len(i), bool), (i, j)), shape=(n, n))


def distance2_colouring(pattern: sp.csr_matrix) -> np.ndarray:
    """Greedy distance-2 colouring of the graph of ``pattern``: two vertices get different
    colours when they are adjacent or share a neighbour, so no row of the matrix has two
    nonzeros in columns of one colour. Returns the colour of each vertex."""
    S = pattern.astype(np.int32)
    C = (S @ S).tocsr()  # nonzero where the graph distance is <= 2
    n = C.shape[0]
    colour = -np.ones(n, np.int64)
    indptr, indices = C.indptr, C.indices
    for v in range(n):
        used = colour[indices[indptr[v]:indptr[v + 1]]]
        used = set(used[used >= 0].tolist())
        c = 0
        while c in used:
            c += 1
        colour[v] = c
    return colour


def z_hessian(system, pos, terms=None, step: float = 1e-4, pattern=None) -> HessianZ:
    """Out-of-plane Hessian of the energy of ``terms`` (default: every term of ``system`` but
    the indenter) at ``pos``, from central differences of the engine's forces.

    ``H[:, j] = -(f(z + h e_J) - f(z - h e_J)) / 2h`` for all the columns ``J`` of one colour at
    once; each row's entry is attributed to the unique column of that colour the pattern links
    it to. Returns a :class:`HessianZ` with the construction checks."""
    if terms is None:
        terms = [t for t in system.terms if not t.is_probe]
    pos = np.array(pos, dtype=np.float64, order="C")
    n = len(pos)
    if pattern is None:
        pattern = sparsity_pattern(pos, system.box)
    colour = distance2_colouring(pattern)
    ncol = int(colour.max()) + 1
    P = pattern.tocsc()
    fp = np.zeros_like(pos)
    fm = np.zeros_like(pos)
    f0 = np.zeros_like(pos)
    saved = dict(system.energies)
    system.compute(pos, f0, terms)
    one_z = one_xy = 0.0
    rows_all, cols_all, vals_all = [], [], []
    leak = 0.0
    dz_max = 0.0
    dxy_max = 0.0
    for c in range(ncol):
        J = np.flatnonzero(colour == c)
        p = pos.copy()
        p[J, 2] += step
        system.compute(p, fp, terms)
        one_z = max(one_z, float(np.abs(fp[:, 2] - f0[:, 2]).max()))
        one_xy = max(one_xy, float(np.abs(fp[:, :2] - f0[:, :2]).max()))
        p[J, 2] -= 2.0 * step
        system.compute(p, fm, terms)
        df = -(fp - fm) / (2.0 * step)  # d f / d z_J -> -H[:, J] per row
        # the rows each column reaches, and which column that is
        owner = -np.ones(n, np.int64)
        for j in J:
            r = P.indices[P.indptr[j]:P.indptr[j + 1]]
            owner[r] = j
        reached = owner >= 0
        rows = np.flatnonzero(reached)
        rows_all.append(rows)
        cols_all.append(owner[rows])
        vals_all.append(df[rows, 2])
        if (~reached).any():
            leak = max(leak, float(np.abs(df[~reached, 2]).max()))
        dz_max = max(dz_max, float(np.abs(df[:, 2]).max()))
        dxy_max = max(dxy_max, float(np.abs(df[:, :2]).max()))
    system.energies = saved
    rows = np.concatenate(rows_all)
    cols = np.concatenate(cols_all)
    vals = np.concatenate(vals_all)
    H = sp.csr_matrix((vals, (rows, cols)), shape=(n, n))
    H.eliminate_zeros()
    hmax = float(np.abs(H.data).max())
    asym = float(np.abs((H - H.T).data).max()) / hmax if (H - H.T).nnz else 0.0
    Hs = ((H + H.T) * 0.5).tocsr()
    return HessianZ(H=Hs, n_colours=ncol, step=step, asymmetry=asym, leak=leak / hmax,
                    xy_coupling=one_xy / one_z if one_z > 0 else 0.0,
                    xy_coupling_central=dxy_max / dz_max if dz_max > 0 else 0.0,
                    terms=[t.name for t in terms])


@dataclass
class LinearResponse:
    """The discrete model's small-depth response to the penalty sphere (reduced units)."""

    k_film: float                 #: point stiffness of the film at the axis particle (gamma)
    contact: np.ndarray           #: candidate particles C (flat horizontal distance < R_i)
    K_CC: np.ndarray              #: film stiffness condensed onto C (gamma)
    xy_C: np.ndarray              #: (|C|, 2) flat xy of C relative to the axis
    z0_C: np.ndarray              #: flat heights of C (0)
    radius: float                 #: R_i (a)
    stiffness: float              #: K (gamma / a)
    hessian: HessianZ | None = None

    def solve(self, depth: float):
        """``(F, u_C, n_touching)`` at ``depth``: the linearised film with the full penalty.

        Newton's method on ``1/2 u^T K_CC u + sum K/3 p^3`` from the single-contact solution
        (a damped step keeps it inside the basin; converges in a handful of iterations)."""
        Ri, K = self.radius, self.stiffness
        cz = Ri - depth
        rho2 = np.einsum("ij,ij->i", self.xy_C, self.xy_C)
        # start: only the axis particle touching, F = k (delta - sqrt(F/K))
        F0 = single_contact_force(self.k_film, K, depth)
        Kinv = np.linalg.inv(self.K_CC)
        u = -Kinv[:, 0] * F0

        def parts(u):
            d = (self.z0_C + u) - cz
            r = np.sqrt(rho2 + d * d)
            p = np.maximum(0.0, Ri - r)
            g = self.K_CC @ u - K * p * p * d / np.where(r > 0, r, 1.0)
            e = 0.5 * u @ self.K_CC @ u + K / 3.0 * float((p ** 3).sum())
            return d, r, p, g, e

        for _ in range(100):
            d, r, p, g, e = parts(u)
            rr = np.where(r > 0, r, 1.0)
            hdiag = np.where(p > 0, K * (2.0 * p * d * d / rr**2 - p * p * rho2 / rr**3), 0.0)
            Hn = self.K_CC + np.diag(hdiag)
            try:
                du = -np.linalg.solve(Hn, g)
            except np.linalg.LinAlgError:
                du = -g / np.diag(Hn).max()
            t = 1.0
            while t > 1e-8:
                if parts(u + t * du)[4] <= e + 1e-4 * t * float(g @ du):
                    break
                t *= 0.5
            u = u + t * du
            if np.abs(t * du).max() < 1e-14 * max(1.0, depth):
                break
        d, r, p, g, e = parts(u)
        rr = np.where(r > 0, r, 1.0)
        F = float(np.sum(K * p * p * (-d) / rr))
        return F, u, int((p > 0).sum())

    def force(self, depth):
        """F(delta) of the linear film with the penalty, for one depth or an array."""
        d = np.atleast_1d(np.asarray(depth, float))
        out = np.array([self.solve(x)[0] for x in d])
        return out if np.ndim(depth) else float(out[0])


def single_contact_force(k: float, K: float, depth: float) -> float:
    """Root of ``F = k (delta - sqrt(F/K))`` (one particle touching; ``sqrt(F) = s``):
    ``s^2 + (k / sqrt(K)) s - k delta = 0``."""
    b = k / math.sqrt(K)
    s = 0.5 * (-b + math.sqrt(b * b + 4.0 * k * depth))
    return s * s


def linear_response(scene=None, system=None, pos=None, hessian: HessianZ | None = None,
                    radius: float | None = None, stiffness: float | None = None,
                    threads: int = 1, step: float = 1e-4) -> LinearResponse:
    """The discrete small-depth response of ``scene`` (or of ``system`` at ``pos``, its relaxed
    flat state). ``radius`` and ``stiffness`` default to the system's indenter."""
    if system is None:
        system, pos = relaxed_flat(scene, threads=threads)
    if hessian is None:
        hessian = z_hessian(system, pos, step=step)
    from ..forces import probe_of

    ind = probe_of(system.terms)
    Ri = float(radius if radius is not None else ind.radius)
    K = float(stiffness if stiffness is not None else ind.stiffness)
    cx, cy = (ind.cx, ind.cy) if ind is not None else (0.0, 0.0)
    dxy = pos[:, :2] - np.array([cx, cy])
    dxy -= np.round(dxy / system.box) * system.box
    rho = np.hypot(dxy[:, 0], dxy[:, 1])
    C = np.flatnonzero(rho < Ri - 1e-9)
    C = C[np.argsort(rho[C], kind="stable")]  # the axis particle first
    if rho[C[0]] > 1e-6:
        raise ValueError("no particle on the indenter's axis: the flat state is not centred")
    H = hessian.H.tocsc()
    n = H.shape[0]
    free = np.setdiff1d(np.arange(n), C)
    Hff = H[free][:, free].tocsc()
    HfC = H[free][:, C].toarray()
    HCC = H[C][:, C].toarray()
    lu = spla.splu(Hff)
    K_CC = HCC - HfC.T @ lu.solve(HfC)
    K_CC = 0.5 * (K_CC + K_CC.T)
    k_film = 1.0 / np.linalg.inv(K_CC)[0, 0]
    return LinearResponse(k_film=float(k_film), contact=C, K_CC=K_CC, xy_C=dxy[C],
                          z0_C=pos[C, 2].copy(), radius=Ri, stiffness=K, hessian=hessian)


def continuum_table(scene, k_discrete: float) -> dict:
    """The discrete stiffness beside the continuum laws (reduced units: stiffness in gamma).

    ``coeff_I = 4 pi gamma / ln(1/eps)`` and the cut-off form
    ``4 pi gamma / ln(l_c^2 / r_cut^2)``, ``r_cut = max(sqrt(B/gamma), R_i, a)``
    (:func:`mdfilm.theory.coeff_I_cutoff`, with the contact sphere's radius the engine uses).
    Also the cut-off radius the discrete stiffness implies, ``l_c exp(-2 pi gamma / k)``."""
    from .. import theory

    cfg = scene.config
    s = cfg.scales
    a = cfg.domain.spacing
    gamma = cfg.liquid.surface_tension
    s_ind = theory.scales(cfg.film.radius, cfg.film.thickness, cfg.film.youngs_modulus,
                          cfg.film.poisson_ratio, gamma, cfg.liquid.density, cfg.liquid.gravity,
                          indenter_radius=scene.indenter_radius * a)
    c1 = s.coeff_I / gamma
    cut = theory.coeff_I_cutoff(s_ind, a) / gamma
    lc = s.capillary_length / a
    return {
        "k_discrete": k_discrete,
        "coeff_I": c1,
        "coeff_I_cutoff": cut,
        "ratio_to_coeff_I": k_discrete / c1,
        "ratio_to_cutoff": k_discrete / cut,
        "r_cut_used": max(s.bending_length / a, scene.indenter_radius, 1.0),
        "r_cut_implied": lc * math.exp(-2.0 * math.pi / k_discrete),
        "l_c": lc,
        "l_b": s.bending_length / a,
    }
