"""Tension-field sheet: Pipkin's relaxed St Venant-Kirchhoff energy on the sheet's triangles
(``[film] model = "tension_field"``).

Each all-sheet triangle is a constant-strain element with its flat-lattice shape as reference:
``F = G D^-1`` (``G`` the current edge vectors, 3x2; ``D`` the reference ones, 2x2), Green
strain ``E = (F^T F - I)/2`` with principal values ``e1 >= e2``. With ``lambda = mu = 3Y/8``
(the lattice's own 2-D Young's modulus ``Y`` and Poisson ratio ``nu = lambda/(lambda + 2 mu)
= 1/3``) the energy per reference area is

* taut (``e2 >= -nu e1``: both principal stresses >= 0): ``lambda/2 (tr E)^2 + mu tr E^2``;
* wrinkled (``e1 > 0``, ``e2 < -nu e1``: the minor stress would be compressive):
  ``Y e1^2 / 2`` — uniaxial tension, the minor direction free to wrinkle;
* slack (``e1 <= 0``): 0.

This is the relaxation (quasi-convexification) of StVK for a membrane that cannot carry
compression: the ``epsilon -> 0`` limit of a finely wrinkled film, which is what the geometric
model assumes (Pipkin 1986; Steigmann 1990). It is C^1: at ``e2 = -nu e1`` the taut stress is
uniaxial ``S = Y e1 v1 v1`` as the wrinkled one, at ``e1 = 0`` both vanish. The second
Piola-Kirchhoff stress is ``S = lambda tr E I + 2 mu E`` (taut), ``Y e1 P1`` with
``P1 = (E - e2 I)/(e1 - e2)`` the projector on the major direction (wrinkled: ``e1 > e2``
strictly there, so it is well defined), 0 (slack); forces ``f = -A0 F S D^-T`` on the edge
vectors. It replaces the bond ``stretch``; the hinges' bending is unchanged.

Positions in ``a``, ``Y`` in ``gamma``, energies in ``gamma a^2`` (:mod:`mdfilm.units`).
"""
from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange

from ._triangles import (BLOCK, TriangleTerm, add_diagonal_blocks, box_lengths, chunk_blocks,
                         edge_vectors, gather_edges, hessian_coo, scatter_block, times_2x2)
from .base import LammpsRefusal, ModelSwitch, present_and_enabled

#: The lattice's own in-plane Poisson ratio (Seung & Nelson), hence lambda = mu = 3Y/8
NU = 1.0 / 3.0


@nb.njit(inline="always", cache=True, fastmath=True)
def _relaxed_stress(a, b, c, lam, mu, Y, nu):
    """(W, S00, S01, S11) of the relaxed StVK energy for Green strain ``[[a, b], [b, c]]``.

    Branch-free (both candidates computed, then selected) so that the blocked kernel's loop
    vectorises."""
    m = 0.5 * (a + c)
    h = 0.5 * (a - c)
    d = np.sqrt(h * h + b * b)
    e1 = m + d
    e2 = m - d
    taut = e2 >= -nu * e1
    wrinkled = (e1 > 0.0) & (e2 < -nu * e1)
    on = 1.0 if e1 > 0.0 else 0.0  # slack (e1 <= 0): no energy, no stress
    tr = a + c
    # wrinkled: Y e1 P1, P1 = (E - e2 I)/(e1 - e2), e1 - e2 > 0 there (e2 < -nu e1 < 0 < e1);
    # elsewhere the unused quotient is kept finite (e1 = e2 < 0, isotropic compression, is
    # neither taut nor wrinkled)
    s = Y * e1 / (e1 - e2 if wrinkled else 1.0)
    W = 0.5 * lam * tr * tr + mu * (a * a + 2.0 * b * b + c * c) if taut else 0.5 * Y * e1 * e1
    s00 = lam * tr + 2.0 * mu * a if taut else s * (a - e2)
    s01 = 2.0 * mu * b if taut else s * b
    s11 = lam * tr + 2.0 * mu * c if taut else s * (c - e2)
    return on * W, on * s00, on * s01, on * s11


@nb.njit(inline="always", cache=True, fastmath=True)
def _tf_element(G, F, j, d00, d01, d10, d11, A0, lam, mu, Y, nu):
    """One triangle's relaxed StVK energy ``A0 W`` from its edge vectors ``G[:, j]`` (``G``
    the 3x2 matrix of them) and ``D^-1 = [[d00, d01], [d10, d11]]``; writes the forces on
    vertices 1 and 2 into ``F[:, j]`` (zero when slack)."""
    g1x, g1y, g1z, g2x, g2y, g2z = G[0, j], G[1, j], G[2, j], G[3, j], G[4, j], G[5, j]
    # F = G D^-1: columns f0, f1
    f0x, f0y, f0z, f1x, f1y, f1z = times_2x2(g1x, g1y, g1z, g2x, g2y, g2z, d00, d01, d10, d11)
    ea = 0.5 * (f0x * f0x + f0y * f0y + f0z * f0z - 1.0)
    eb = 0.5 * (f0x * f1x + f0y * f1y + f0z * f1z)
    ec = 0.5 * (f1x * f1x + f1y * f1y + f1z * f1z - 1.0)
    W, s00, s01, s11 = _relaxed_stress(ea, eb, ec, lam, mu, Y, nu)
    # P = F S (3x2), dU/dG = A0 P D^-T: the forces on vertices 1 and 2 are -A0 (P D^-T)
    q0x, q0y, q0z, q1x, q1y, q1z = times_2x2(f0x, f0y, f0z, f1x, f1y, f1z, s00, s01, s01, s11)
    fax, fay, faz, fbx, fby, fbz = times_2x2(q0x, q0y, q0z, q1x, q1y, q1z, d00, d10, d01, d11)
    F[0, j] = -A0 * fax
    F[1, j] = -A0 * fay
    F[2, j] = -A0 * faz
    F[3, j] = -A0 * fbx
    F[4, j] = -A0 * fby
    F[5, j] = -A0 * fbz
    return A0 * W


@nb.njit(parallel=True, cache=True, fastmath=True, error_model="numpy")
def tension_field_kernel(pos, box, tris, ref, lam, mu, Y, nu, fbuf, ebuf, vbuf, want_virial):
    """Relaxed StVK per triangle, blocked (:mod:`._triangles`). ``ref`` (5, nt): the rows
    ``D^-1_00, D^-1_01, D^-1_10, D^-1_11, A0`` (structure of arrays: the SIMD loop reads them
    with unit stride). ``error_model="numpy"``: numba's ZeroDivisionError check would keep
    the element loop scalar (no quotient here can divide by zero)."""
    nchunk = fbuf.shape[0]
    nt = tris.shape[0]
    Lx, Ly, iLx, iLy = box_lengths(box)
    for c in prange(nchunk):
        lo, hi, G, F = chunk_blocks(c, nchunk, nt)
        e = 0.0
        for t0 in range(lo, hi, BLOCK):
            n = gather_edges(pos, tris, t0, hi, G, Lx, Ly, iLx, iLy)
            # 1-D views (unit stride known to numba, no negative-index check: SIMD loads)
            d00, d01 = ref[0][t0:t0 + n], ref[1][t0:t0 + n]
            d10, d11, a0 = ref[2][t0:t0 + n], ref[3][t0:t0 + n], ref[4][t0:t0 + n]
            for j in range(n):  # SIMD across the block's triangles
                e += _tf_element(G, F, j, d00[j], d01[j], d10[j], d11[j], a0[j], lam, mu, Y, nu)
            scatter_block(fbuf, vbuf, c, tris, t0, n, G, F, want_virial)
        ebuf[c] = e


def reference_geometry(positions, box, triangles):
    """(dinv (nt, 4), area0 (nt,)) of the flat reference triangles (minimum image)."""
    X = np.asarray(positions, float)[:, :2]
    box = np.asarray(box, float)
    d1 = X[triangles[:, 1]] - X[triangles[:, 0]]
    d2 = X[triangles[:, 2]] - X[triangles[:, 0]]
    d1 -= box * np.round(d1 / box)
    d2 -= box * np.round(d2 / box)
    D = np.stack([d1, d2], axis=2)  # (nt, 2, 2), columns the reference edges
    area0 = 0.5 * (d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
    if len(area0) and area0.min() <= 0:
        raise ValueError("tension_field: a reference triangle is degenerate or clockwise")
    return np.ascontiguousarray(np.linalg.inv(D).reshape(-1, 4)), area0


def reference_stiffness(youngs_2d: float, dinv=None, area0=None) -> np.ndarray:
    """The 6x6 in-plane stiffness matrix ``A0 B^T C B`` of a reference triangle (linear,
    taut StVK with lambda = mu = 3Y/8) — for the omega bound: the equilateral one by
    default, or the triangle of ``dinv`` (4,) (its row of :func:`reference_geometry`) and
    ``area0``."""
    lam = mu = 3.0 * youngs_2d / 8.0
    if dinv is None:
        X = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, np.sqrt(3.0) / 2.0]])
        A0 = np.sqrt(3.0) / 4.0
        Dinv = np.linalg.inv(np.stack([X[1] - X[0], X[2] - X[0]], axis=1))
    else:
        A0, Dinv = float(area0), np.asarray(dinv, float).reshape(2, 2)
    # shape-function gradients: grad N_1,2 = rows of D^-T, grad N_0 = -(sum)
    gN = np.vstack([-(Dinv[0] + Dinv[1]), Dinv[0], Dinv[1]])  # (3, 2)
    Bm = np.zeros((3, 6))
    for v in range(3):
        Bm[0, 2 * v] = gN[v, 0]
        Bm[1, 2 * v + 1] = gN[v, 1]
        Bm[2, 2 * v] = gN[v, 1]
        Bm[2, 2 * v + 1] = gN[v, 0]
    C = np.array([[lam + 2 * mu, lam, 0.0], [lam, lam + 2 * mu, 0.0], [0.0, 0.0, mu]])
    return A0 * Bm.T @ C @ Bm


@nb.njit(inline="always", cache=True)
def _stvk_tangent(C, lam, mu):
    """``C`` (3, 3), zero on entry: StVK's tangent in Voigt form (``E00, E11, 2 E01``)."""
    C[0, 0] = C[1, 1] = lam + 2.0 * mu
    C[0, 1] = C[1, 0] = lam
    C[2, 2] = mu


@nb.njit(cache=True)
def _tf_tangent(a, b, c, lam, mu, Y, nu, C, S):
    """Fill ``C`` (3, 3), the tangent ``d^2 W / dE^2`` in Voigt form (``E00, E11, 2 E01``),
    and ``S`` (2, 2), the stress ``dW/dE``, of the relaxed StVK energy at Green strain
    ``[[a, b], [b, c]]`` (units of ``Y``); return False (both zero) when slack.

    Taut: StVK's ``C``. Wrinkled (``W = Y e1^2 / 2``, ``e1`` the major eigenvalue, ``v1, v2``
    the eigenvectors): ``d^2 W = Y (v1.dE.v1)^2 + Y e1 d^2 e1`` with ``d^2 e1 = v1.d^2E.v1 +
    2 (v1.dE.v2)^2 / (e1 - e2)``; the first two terms are ``C``, the third goes with ``S``.
    Both are positive semi-definite (in the taut regime ``S`` is too: both principal
    stresses >= 0), so the element Hessian below is exact and PSD in every regime."""
    m = 0.5 * (a + c)
    h = 0.5 * (a - c)
    d = np.sqrt(h * h + b * b)
    e1 = m + d
    e2 = m - d
    C[:] = 0.0
    S[:] = 0.0
    if e1 <= 0.0:
        return False
    if e2 >= -nu * e1:
        tr = a + c
        _stvk_tangent(C, lam, mu)
        S[0, 0] = lam * tr + 2.0 * mu * a
        S[0, 1] = S[1, 0] = 2.0 * mu * b
        S[1, 1] = lam * tr + 2.0 * mu * c
        return True
    g = 1.0 / (e1 - e2)  # > 0: e2 < -nu e1 < 0 < e1
    p00, p01, p11 = (a - e2) * g, b * g, (c - e2) * g  # P1 = v1 v1^T
    S[0, 0], S[0, 1], S[1, 0], S[1, 1] = Y * e1 * p00, Y * e1 * p01, Y * e1 * p01, Y * e1 * p11
    va = (p00, p11, p01)  # v1.dE.v1 = va . eps
    vb = (-p01, p01, 0.5 * (p00 - p11))  # v1.dE.v2 = vb . eps
    k2 = 2.0 * Y * e1 * g
    for i in range(3):
        for j in range(3):
            C[i, j] = Y * va[i] * va[j] + k2 * vb[i] * vb[j]
    return True


@nb.njit(cache=True)
def _tf_blocks(pos, box, tris, ref, lam, mu, Y, nu, taut, lo, hi, H):
    """(hi - lo, 9, 9): the Hessian blocks ``A0 [B^T C B + (gN S gN^T) (x) I_3]`` of triangles
    ``lo..hi-1`` (gamma; vertex-major dofs) — material and geometric stiffness of the
    constant-strain element, ``B`` (3, 9) = ``d(E00, E11, 2 E01)/dx`` at the current ``F``,
    ``gN`` (3, 2) the reference shape-function gradients. Zero for slack triangles.
    ``taut`` (for masses): the material part with StVK's ``C`` in every regime (slack and
    wrinkled triangles as if taut) and the geometric part with the relaxed stress plus an
    isotropic ``gamma`` (the tension the bath's edge pull puts into a floating film: a flat
    sheet at its reference shape has none, and gains it, with its out-of-plane stiffness,
    within the first steps).
    With ``H`` (N, 3, 3) not empty: only the diagonal 3x3 blocks, added into ``H`` (the
    returned array is then empty)."""
    only = H.shape[0] > 0
    K = np.zeros((0 if only else hi - lo, 9, 9))
    Kt = np.empty((9, 9))
    Lx, Ly, iLx, iLy = box_lengths(box)
    C = np.empty((3, 3))
    S = np.empty((2, 2))
    gN = np.empty((3, 2))
    B = np.empty((3, 9))
    for t in range(lo, hi):
        g1x, g1y, g1z, g2x, g2y, g2z = edge_vectors(pos, tris[t, 0], tris[t, 1], tris[t, 2],
                                                    Lx, Ly, iLx, iLy)
        d00, d01, d10, d11, A0 = ref[0, t], ref[1, t], ref[2, t], ref[3, t], ref[4, t]
        f0 = times_2x2(g1x, g1y, g1z, g2x, g2y, g2z, d00, d01, d10, d11)  # F's two columns
        ea = 0.5 * (f0[0] * f0[0] + f0[1] * f0[1] + f0[2] * f0[2] - 1.0)
        eb = 0.5 * (f0[0] * f0[3] + f0[1] * f0[4] + f0[2] * f0[5])
        ec = 0.5 * (f0[3] * f0[3] + f0[4] * f0[4] + f0[5] * f0[5] - 1.0)
        if not _tf_tangent(ea, eb, ec, lam, mu, Y, nu, C, S) and not taut:
            continue
        if taut:
            C[:] = 0.0
            _stvk_tangent(C, lam, mu)
            S[0, 0] += 1.0  # gamma = 1 in reduced units
            S[1, 1] += 1.0
        gN[1, 0], gN[1, 1], gN[2, 0], gN[2, 1] = d00, d01, d10, d11
        gN[0, 0], gN[0, 1] = -d00 - d10, -d01 - d11
        for v in range(3):
            for k in range(3):
                B[0, 3 * v + k] = gN[v, 0] * f0[k]
                B[1, 3 * v + k] = gN[v, 1] * f0[3 + k]
                B[2, 3 * v + k] = gN[v, 1] * f0[k] + gN[v, 0] * f0[3 + k]
        for i in range(9):
            for j in range(9):
                if only and i // 3 != j // 3:
                    continue
                acc = 0.0
                for p in range(3):
                    acc += B[p, i] * (C[p, 0] * B[0, j] + C[p, 1] * B[1, j] + C[p, 2] * B[2, j])
                Kt[i, j] = A0 * acc
        for v in range(3):
            for w in range(3):
                geo = A0 * (gN[v, 0] * (S[0, 0] * gN[w, 0] + S[0, 1] * gN[w, 1])
                            + gN[v, 1] * (S[1, 0] * gN[w, 0] + S[1, 1] * gN[w, 1]))
                for k in range(3):
                    Kt[3 * v + k, 3 * w + k] += geo
        if only:
            add_diagonal_blocks(H, tris[t, 0], tris[t, 1], tris[t, 2], Kt)
        else:
            K[t - lo] = Kt
    return K


class TensionField(TriangleTerm):
    """Relaxed (tension-field) StVK membrane on the sheet's triangles.

    Parameters
    ----------
    triangles : (nt, 3) int64
        The all-sheet triangles, counter-clockwise in the reference.
    dinv : (nt, 4) float64
        Inverse reference edge matrices ``D^-1`` (row-major), ``a^-1``.
    area0 : (nt,) float64
        Reference areas (``a^2``).
    youngs_2d : float
        ``Y = E t`` in units of gamma; ``lambda = mu = 3Y/8``.
    """

    name = "tension_field"
    internal = True
    model_switch = ModelSwitch("film.model", "tension_field", ": the sheet bonds carry the film")
    kernel = staticmethod(tension_field_kernel)
    block_kernel = staticmethod(_tf_blocks)

    def __init__(self, triangles, dinv, area0, youngs_2d: float):
        self.triangles = np.ascontiguousarray(triangles, dtype=np.int64)
        self.dinv = np.ascontiguousarray(dinv, dtype=np.float64)
        self.area0 = np.ascontiguousarray(area0, dtype=np.float64)
        #: (5, nt): dinv's four columns and area0 as rows, for the kernel
        self._ref = np.ascontiguousarray(np.vstack([self.dinv.T, self.area0[None]]))
        self.youngs_2d = float(youngs_2d)
        self.lam = self.mu = 3.0 * self.youngs_2d / 8.0

    @classmethod
    def from_lattice(cls, lattice, youngs_2d: float):
        """The term on a mesh's sheet triangles (any :class:`~mdfilm.mesh.Mesh`: the
        reference shapes are each triangle's own)."""
        tris = np.asarray(lattice.sheet_triangles, np.int64)
        dinv, area0 = reference_geometry(lattice.positions, lattice.box, tris)
        term = cls(tris, dinv, area0, youngs_2d)
        term.uniform = bool(getattr(lattice, "uniform", False))
        return term

    @classmethod
    def decide(cls, scene):
        return present_and_enabled(
            cls, scene, scene.lattice.n_sheet > 0,
            "film.model = 'tension_field': relaxed StVK triangles (no compression: the "
            "epsilon -> 0 limit of a wrinkled film), replacing the sheet bonds",
            "no sheet particle")

    @classmethod
    def build(cls, scene):
        return cls.from_lattice(scene.lattice, scene.youngs_2d)

    @classmethod
    def lammps(cls, scene=None):
        raise LammpsRefusal("stock LAMMPS has no tension-field (relaxed membrane) triangle "
                            "energy (film.model = 'tension_field'); export with "
                            "film.model = 'lattice'", key="film.model", value="tension_field",
                            expected='"lattice" for a LAMMPS export')

    def _kernel_args(self):
        return (self._ref, self.lam, self.mu, self.youngs_2d, NU)

    def _block_args(self, taut: bool = False):
        return (self._ref, self.lam, self.mu, self.youngs_2d, NU, taut)

    def mass_blocks(self, pos, box, H):
        """The taut sheet's diagonal blocks, added into ``H`` (N, 3, 3): StVK's material
        stiffness in every triangle, slack or wrinkled ones included, and the geometric
        stiffness of the relaxed stress plus an isotropic gamma. A slack triangle has no
        stiffness until it is stretched, and then ~Y/gamma times the bath's; a flat sheet at
        its reference shape has no out-of-plane stiffness until the bath's pull puts it under
        tension ~gamma. Masses from the relaxed blocks let such nodes move as if free, and
        the next steps overshoot: FIRE with frozen masses blew up at the first depth of
        examples/graded_quickstart.toml (an edge node's force 4 -> 5e5 gamma a in two steps,
        in-plane) and in the flat start of examples/paper_R44_graded.toml (z growing 5x per
        step at the film's edge once the sheet went taut)."""
        self._blocks(pos, box, H, self._block_args(taut=True))(0, len(self.triangles))

    def hessian_sparse(self, pos, box) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rows, cols, vals): COO triplets (int64, int64, float64) of this term's Hessian
        ``d^2U/dx dx`` at ``pos`` (N, 3), in gamma (``gamma a^2 / a^2``), dof ``3 i + c``,
        duplicates summed by the caller. Exact (not an approximation) and positive
        semi-definite in every regime: per triangle the material stiffness ``A0 B^T C B`` at
        the current deformation gradient plus the geometric stiffness ``A0 (gN S gN^T) I_3``,
        whose stress is never compressive (the relaxed energy is convex in ``F``); slack
        triangles contribute nothing (:func:`_tf_tangent`). Only on a regime boundary (the
        energy is C^1, not C^2 there) is it one of the two one-sided Hessians.
        The preconditioner of the Newton solver; not on the force path."""
        return hessian_coo(self.triangles, self._blocks(pos, box))

    @classmethod
    def omega2_of(cls, params):
        return cls.bound(params.youngs_2d)

    @staticmethod
    def bound(youngs_2d: float) -> float:
        """See :meth:`omega2_bound`."""
        K = reference_stiffness(youngs_2d)
        return 1.2 * 6.0 * float(np.abs(K).sum(axis=1).max())

    def omega2_bound(self):
        """Gershgorin: six triangles per particle times the largest absolute row sum of the
        reference element's stiffness, with a factor 1.2 for the StVK stiffening at strains up
        to ~5 % (the sheet's strains are ~gamma/Y << 1)."""
        if len(self.triangles) == 0:
            return 0.0
        if getattr(self, "uniform", True):
            return self.bound(self.youngs_2d)
        # any other mesh: each triangle's own reference stiffness (its largest absolute row
        # sum), summed over the triangles at each vertex: 6 x the element's on the lattice
        per = np.array([np.abs(reference_stiffness(self.youngs_2d, self.dinv[t],
                                                   self.area0[t])).sum(axis=1).max()
                        for t in range(len(self.triangles))])
        rows = np.bincount(self.triangles.ravel(), weights=np.repeat(per, 3))
        return 1.2 * float(rows.max())

    def params(self):
        return {"youngs_2d": self.youngs_2d, "lambda": self.lam, "mu": self.mu,
                "n_triangles": len(self.triangles)}
