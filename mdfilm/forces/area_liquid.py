"""The liquid surface as a true area: ``U = gamma sum_T w_T A_T`` (``[liquid] model = "area"``).

``A_T`` is the 3-D area of triangle ``T``; the sum runs over every triangle with a liquid
vertex. A liquid's surface energy is gamma times its area whatever the mesh does, so unlike the
zero-rest-length springs (:mod:`mdfilm.forces.liquid_springs`) it has no shear modulus and pulls
a hole of radius ``W`` open with ``2 pi gamma W`` however far the edge has retracted.

Weights, derived so that the flat lattice feels exactly the springs' forces, particle by
particle (``tests/test_new_terms.py`` checks it to 1e-12). On an equilateral triangle the area
gradient equals that of its three edges' half-springs vertex by vertex (both are
``(gamma a / 2)`` towards the opposite edge). So a triangle whose three edges are all liquid
bonds — no sheet vertex, *or one* — has ``w = 1``. A triangle with two sheet vertices has only
two liquid edges: its share of liquid bonds is 2/3, and its springs are its area *minus the
half-spring of its sheet edge* ``(k/4) |r_01|^2``, ``k = gamma/sqrt3``. So its energy is

    ``gamma [A_T - (sqrt3/12) |r_01|^2] = gamma [A_T - A_eq(r_01) / 3]``,

the area less the sheet bond's third measured on the sheet bond itself (``A_eq(r)`` the
equilateral triangle on ``r``): 2/3 of the area on the flat lattice, exactly the springs' forces
there, and a pure area term under dilation (the removed third scales as an area; the
nearly inextensible perimeter barely changes it). The plain weighting ``w = 2/3`` on the
triangle's own area has the springs' *mean* tension (virial trace) only: it pulls a straight
edge with ``5/6 gamma`` and pushes the first liquid row off the film with ``gamma a / 6``.
:meth:`AreaLiquid.triangle_weights` offers both; the first is the default.

Mesh regularisation. The area is stationary under any tangential motion of a flat mesh, so the
liquid nodes would drift freely and triangles could collapse. A conservative, scale-free shape
energy holds them:

    ``U_reg = kappa gamma A_ref (S / (4 sqrt3 A) - 1)``,  ``S = |e_1|^2 + |e_2|^2 + |e_3|^2``,

zero for an equilateral triangle of any size and orientation, positive otherwise, growing as
``1/A`` as a triangle degenerates. Its gradient vanishes at every equilateral triangle, so the
flat lattice's tension is exactly the area's (no tension into the sheet), and a dilated or
conformally mapped liquid mesh costs nothing; it resists only shear of the mesh (it is the
springs' Dirichlet energy minus the area, divided by the area: a springs share without its
tension). What it does cost — an extra edge pull ``~kappa x`` and a small change of shapes — is
measured in docs/CONFIG.md ("liquid.model").

Positions in ``a``, energies in ``gamma a^2`` (reduced units, :mod:`mdfilm.units`).
"""
from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange

from ._triangles import (BLOCK, TriangleTerm, box_lengths, chunk_blocks, cross, edge_vectors,
                         gather_edges, hessian_coo, scatter_block, unit_normal)
from .base import LammpsRefusal, ModelSwitch, present_and_enabled
from ..units import SQRT3

#: Reference (equilateral, a = 1) triangle area
A_REF = SQRT3 / 4.0
#: ``beta`` of ``-beta |r_01|^2``: the sheet edge's third of an equilateral triangle, sqrt3/12
EDGE_SHARE = SQRT3 / 12.0
#: Default shape-regulariser strength kappa (see docs/CONFIG.md for the measurements)
DEFAULT_REGULARIZATION = 0.01


def reference_shape(mesh, tris):
    """``(area0, cot, shape)`` of the triangles ``tris`` (nt, 3) of ``mesh`` in its reference
    state: areas (nt,) ``a^2``, the cotangents (nt, 3) of the angles at vertices 0, 1, 2, and
    the regulariser's edge weights ``q = 4 A_0 cot_0`` (3, nt) on edges 01, 02, 12."""
    from ..mesh import triangle_geometry

    area0, cot = triangle_geometry(mesh.positions, mesh.box, tris)
    return area0, cot, 4.0 * area0[None, :] * cot[:, [2, 1, 0]].T


@nb.njit(inline="always", cache=True, fastmath=True)
def _area_element(G, F, j, w, beta, k8, qa, qb, qc):
    """One triangle's ``w A + (kappa/8) S/|m| - beta |r_01|^2`` (gamma = 1; the constant
    ``-kappa A_0`` is left to the caller) from its edge vectors ``G[:, j]``, with
    ``S = q_a |e01|^2 + q_b |e02|^2 + q_c |e12|^2`` (``q = 4 A_0 cot`` of the reference
    angle opposite each edge: 1 on the equilateral reference): returns the energy and writes
    the forces on vertices 1 and 2 into ``F[:, j]``."""
    # e01 = a, e02 = b, e12 = c
    ax, ay, az, bx, by, bz = G[0, j], G[1, j], G[2, j], G[3, j], G[4, j], G[5, j]
    cx, cy, cz = bx - ax, by - ay, bz - az
    # m = e01 x e02, |m| = 2 A; in |m|: U = w |m|/2 + (kappa/8) S/|m| (- kappa A_0)
    mx, my, mz = cross(ax, ay, az, bx, by, bz)
    m2 = mx * mx + my * my + mz * mz
    im = 1.0 / np.sqrt(m2)
    a2 = ax * ax + ay * ay + az * az
    S = qa * a2 + qb * (bx * bx + by * by + bz * bz) + qc * (cx * cx + cy * cy + cz * cz)
    # dU/dm = q = (w/2 - (kappa/8) S/|m|^2) m/|m|; d|m| . dr0 = q . (e12 x dr0) etc.
    um = (0.5 * w - k8 * S * im * im) * im
    qx, qy, qz = um * mx, um * my, um * mz
    uS = 2.0 * k8 * im  # dU/dS times 2 (dS/dr carries a factor 2)
    # -beta |e01|^2, the sheet edge's third measured on the sheet edge 0-1: 2 beta e01 on 1
    s = 2.0 * beta
    # grad_1 = e02 x q, grad_2 = q x e01 (and grad_0 = -grad_1 - grad_2)
    F[0, j] = s * ax - (by * qz - bz * qy + uS * (qa * ax - qc * cx))
    F[1, j] = s * ay - (bz * qx - bx * qz + uS * (qa * ay - qc * cy))
    F[2, j] = s * az - (bx * qy - by * qx + uS * (qa * az - qc * cz))
    F[3, j] = -(qy * az - qz * ay + uS * (qc * cx + qb * bx))
    F[4, j] = -(qz * ax - qx * az + uS * (qc * cy + qb * by))
    F[5, j] = -(qx * ay - qy * ax + uS * (qc * cz + qb * bz))
    return (0.5 * w * m2 + k8 * S) * im - beta * a2


@nb.njit(parallel=True, cache=True, fastmath=True, error_model="numpy")
def area_liquid_kernel(pos, box, tris, weight, edge_share, kappa, shape, area0, fbuf, ebuf,
                       vbuf, want_virial):
    """``U = sum_T [w_T A_T + kappa (S_T/(16 A_T) - A_0,T) - beta_T |r_1 - r_0|^2]``
    (gamma = 1), blocked (:mod:`._triangles`); ``shape`` (3, nt) the edges' ``q`` of
    :func:`_area_element`, ``area0`` (nt,) the reference areas.

    ``kappa (S/(16 A) - A_0)`` is ``kappa A_0 (D/A - 1)``, ``D = (1/4) sum cot_0 |e|^2`` the
    Dirichlet energy of the map from the reference triangle (``D >= A``, equality for a
    similarity); on the equilateral reference ``kappa A_REF (S/(4 sqrt3 A) - 1)``.
    ``error_model="numpy"``: no ZeroDivisionError check in the SIMD loop (a degenerate
    triangle gives inf, as before).
    """
    nchunk = fbuf.shape[0]
    nt = tris.shape[0]
    Lx, Ly, iLx, iLy = box_lengths(box)
    k8 = kappa / 8.0
    for c in prange(nchunk):
        lo, hi, G, F = chunk_blocks(c, nchunk, nt)
        e = 0.0
        for t0 in range(lo, hi, BLOCK):
            n = gather_edges(pos, tris, t0, hi, G, Lx, Ly, iLx, iLy)
            w = weight[t0:t0 + n]  # views: no negative-index check in the SIMD loop
            beta = edge_share[t0:t0 + n]
            qa = shape[0, t0:t0 + n]
            qb = shape[1, t0:t0 + n]
            qc = shape[2, t0:t0 + n]
            for j in range(n):  # SIMD across the block's triangles
                e += _area_element(G, F, j, w[j], beta[j], k8, qa[j], qb[j], qc[j])
            scatter_block(fbuf, vbuf, c, tris, t0, n, G, F, want_virial)
        a0 = 0.0
        for t in range(lo, hi):
            a0 += area0[t]
        ebuf[c] = e - kappa * a0


@nb.njit(cache=True)
def _area_blocks(pos, box, tris, weight, kappa, lo, hi, H):
    """(hi - lo, 9, 9): positive semi-definite Hessian blocks of triangles ``lo..hi-1``
    (gamma; vertex-major dofs), ``n`` the unit normal, ``P = I - n n``, ``e_v`` the edge
    opposite vertex ``v`` (``r_2 - r_1, r_0 - r_2, r_1 - r_0``):

    * area: ``(w / 4A) (e_u . e_v) n n^T`` = ``w A (grad N_u . grad N_v) n n^T``, the exact
      normal-normal part of ``w d^2A``. The rest of ``d^2A`` is the in-plane form
      ``2 A det(grad u)`` (indefinite, zero diagonal blocks): left out;
    * regulariser ``(kappa/16) Q / A`` with ``Q = S - 4 sqrt3 A >= 0`` (Weitzenboeck; zero
      exactly for equilateral triangles): ``(kappa / 16A) (2 L (x) P - 4 sqrt3 R_uv)``, the
      Hessian of the in-plane quadratic ``Q`` (PSD: ``Q >= 0``), ``L`` the triangle's graph
      Laplacian and ``R_uv`` the in-plane area's ``+-R/2``, ``R x = x cross n``, on the pairs
      ``(0,1), (1,2), (2,0)``. Exact at any equilateral triangle (there ``Q``, ``dQ`` and the
      out-of-plane part of ``d^2 Q`` vanish); the terms in ``Q`` and ``dQ`` are left out.
    The sheet edge's ``-beta |r_01|^2`` (negative semi-definite) is left out.
    With ``H`` (N, 3, 3) not empty: only the diagonal 3x3 blocks, added into ``H`` (the
    returned array is then empty)."""
    only = H.shape[0] > 0
    K = np.zeros((0 if only else hi - lo, 9, 9))
    Lx, Ly, iLx, iLy = box_lengths(box)
    s3 = np.sqrt(3.0)
    for t in range(lo, hi):
        ax, ay, az, bx, by, bz = edge_vectors(pos, tris[t, 0], tris[t, 1], tris[t, 2],
                                              Lx, Ly, iLx, iLy)
        nx, ny, nz, mm = unit_normal(ax, ay, az, bx, by, bz)
        n = (nx, ny, nz)
        R = ((0.0, nz, -ny), (-nz, 0.0, nx), (ny, -nx, 0.0))
        opp = ((bx - ax, by - ay, bz - az), (-bx, -by, -bz), (ax, ay, az))
        kw = weight[t] / (2.0 * mm)  # w / (4 A)
        kr = kappa / (8.0 * mm)  # kappa / (16 A)
        for u in range(3):
            for v in range(3):
                if only and u != v:
                    continue
                gram = opp[u][0] * opp[v][0] + opp[u][1] * opp[v][1] + opp[u][2] * opp[v][2]
                lap = 2.0 if u == v else -1.0
                rot = 0.5 if v == (u + 1) % 3 else (-0.5 if u == (v + 1) % 3 else 0.0)
                for i in range(3):
                    for j in range(3):
                        nn = n[i] * n[j]
                        proj = (1.0 if i == j else 0.0) - nn
                        val = kw * gram * nn + kr * (2.0 * lap * proj - 4.0 * s3 * rot * R[i][j])
                        if only:
                            H[tris[t, u], i, j] += val
                        else:
                            K[t - lo, 3 * u + i, 3 * v + j] = val
    return K


class AreaLiquid(TriangleTerm):
    """The liquid surface's area energy with a shape regulariser.

    Parameters
    ----------
    triangles : (nt, 3) int64
        Every triangle with a liquid vertex, counter-clockwise, rotated so that a triangle
        with two sheet vertices lists them first (see :meth:`from_lattice`).
    weight : (nt,) float64
        ``w_T`` (units of gamma).
    edge_share : (nt,) float64
        ``beta_T`` of ``-beta_T |r_01|^2`` (gamma); sqrt3/12 on two-sheet-vertex triangles,
        0 elsewhere.
    regularization : float
        ``kappa`` (dimensionless, in units of ``gamma A_ref``).
    surface_tension : float
        gamma (1 in reduced units); scales ``weight``, ``edge_share`` and ``kappa``.
    """

    name = "area_liquid"
    internal = True
    model_switch = ModelSwitch("liquid.model", "area", ": the springs carry the bath")
    kernel = staticmethod(area_liquid_kernel)
    block_kernel = staticmethod(_area_blocks)

    def __init__(self, triangles, weight, edge_share, regularization=DEFAULT_REGULARIZATION,
                 surface_tension: float = 1.0, shape=None, area0=None):
        self.triangles = np.ascontiguousarray(triangles, dtype=np.int64)
        self.surface_tension = float(surface_tension)
        self.weight = np.ascontiguousarray(weight, dtype=np.float64) * self.surface_tension
        self.edge_share = (np.ascontiguousarray(edge_share, dtype=np.float64)
                           * self.surface_tension)
        self.regularization = float(regularization)
        self.kappa = self.regularization * self.surface_tension
        nt = len(self.triangles)
        #: (3, nt) the regulariser's edge weights q = 4 A_0 cot_0 (edges 01, 02, 12); 1 on
        #: the equilateral reference. (nt,) the reference areas A_0.
        self.shape = np.ascontiguousarray(np.ones((3, nt)) if shape is None else shape, float)
        self.area0 = np.ascontiguousarray(np.full(nt, A_REF) if area0 is None else area0, float)
        self.uniform = shape is None

    # ------------------------------------------------------------------ construction
    @staticmethod
    def triangle_weights(lattice, weighting: str = "springs_match"):
        """(triangles, weight, edge_share) for a lattice.

        ``"springs_match"`` (default): ``w = 1`` on every triangle with a liquid vertex, less
        ``(sqrt3/12) |r_01|^2`` on the sheet edge of two-sheet-vertex triangles: the flat
        lattice's forces equal the springs', particle by particle. ``"bond_share"``: ``w`` = the
        triangle's share of liquid bonds (1, 1, 2/3 for 0, 1, 2 sheet vertices) on its own area
        (same mean tension only; kept for comparison).
        """
        tris = np.asarray(lattice.triangles, np.int64)
        sheet = np.asarray(lattice.is_sheet, bool)
        ns = sheet[tris].sum(axis=1)
        keep = ns < 3
        tris, ns = tris[keep].copy(), ns[keep]
        # rotate two-sheet triangles (cyclically: orientation kept) so the sheet edge is 0-1
        two = np.flatnonzero(ns == 2)
        liq = np.argmin(sheet[tris[two]], axis=1)  # position of the liquid vertex
        shift = (liq + 1) % 3  # roll left by this many to put it last
        for sh in (1, 2):
            rows = two[shift == sh]
            tris[rows] = np.roll(tris[rows], -sh, axis=1)
        assert not sheet[tris[two, 2]].any()
        if weighting == "springs_match":
            w = np.ones(len(tris))
            beta = np.where(ns == 2, EDGE_SHARE, 0.0)
        elif weighting == "bond_share":
            w = np.where(ns == 2, 2.0 / 3.0, 1.0)
            beta = np.zeros(len(tris))
        else:
            raise ValueError(f"weighting {weighting!r}: expected 'springs_match' or 'bond_share'")
        return tris, w, beta

    @classmethod
    def from_lattice(cls, lattice, regularization=DEFAULT_REGULARIZATION,
                     weighting: str = "springs_match", surface_tension: float = 1.0):
        """The term on a mesh (the lattice, or any :class:`~mdfilm.mesh.Mesh`: there the
        sheet edge's share and the regulariser come from each triangle's reference shape)."""
        tris, w, beta = cls.triangle_weights(lattice, weighting)
        if getattr(lattice, "uniform", True):
            return cls(tris, w, beta, regularization, surface_tension)
        area0, cot, shape = reference_shape(lattice, tris)
        # the springs' share of the sheet edge 0-1: (1/4) cot of the angle at vertex 2
        if weighting == "springs_match":
            beta = np.where(beta != 0.0, 0.25 * cot[:, 2], 0.0)
        return cls(tris, w, beta, regularization, surface_tension, shape, area0)

    @classmethod
    def decide(cls, scene):
        return present_and_enabled(
            cls, scene, scene.lattice.n_sheet < scene.lattice.n,
            "liquid.model = 'area': the bath's surface energy is gamma x its area (no shear "
            f"modulus); shape regulariser kappa = {scene.config.liquid.area_regularization:g}",
            "no liquid particle")

    @classmethod
    def build(cls, scene):
        return cls.from_lattice(scene.lattice, scene.config.liquid.area_regularization)

    @classmethod
    def lammps(cls, scene=None):
        raise LammpsRefusal("stock LAMMPS has no triangle-area surface energy "
                            "(liquid.model = 'area'); export with liquid.model = 'springs'",
                            key="liquid.model", value="area",
                            expected='"springs" for a LAMMPS export')

    # ------------------------------------------------------------------ numbers
    def _kernel_args(self):
        return (self.weight, self.edge_share, self.kappa, self.shape, self.area0)

    def _block_args(self):
        return (self.weight, self.kappa)

    def hessian_sparse(self, pos, box) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rows, cols, vals): COO triplets (int64, int64, float64) of a symmetric positive
        semi-definite approximation of this term's Hessian at ``pos`` (N, 3), in gamma, dof
        ``3 i + c``, duplicates summed by the caller (:func:`_area_blocks`): per triangle the
        area's normal-normal stiffness ``gamma w A grad N_u . grad N_v n n^T`` and the
        regulariser's in-plane ``(kappa/16A) d^2 Q``.

        Where it is exact. The dropped in-plane part of the area's Hessian is a null
        Lagrangian: on a flat mesh the liquid's area does not change when a particle all of
        whose triangles carry the same weight moves in the plane, so these parts cancel in
        that particle's row and column. Hence on any flat configuration, with ``kappa = 0``,
        the rows of all liquid particles are exact (the dropped ``-beta |r_01|^2`` acts on
        sheet particles only); with ``kappa > 0`` they are exact on the flat equilateral
        lattice (any scale). On a curved film the error is of order gamma times the
        curvature's angle per triangle. The preconditioner of the Newton solver; not on the
        force path."""
        return hessian_coo(self.triangles, self._blocks(pos, box))

    def omega2_bound(self):
        """Gershgorin on the equilateral reference: per vertex the area's out-of-plane block is
        ``gamma/sqrt3`` per triangle, as the springs' ``k`` per bond, and its in-plane coupling
        is of the same size; with six triangles per particle, three vertices each, the springs'
        ``6 k`` bound with a factor 2 for triangles sheared or compressed to half their
        equilateral area (the stiffness scales as ``|b|^2/A``) and the regulariser's
        ``~kappa/A``."""
        if len(self.triangles) == 0:
            return 0.0
        if self.uniform:
            return self.bound(float(self.weight.max()), self.kappa / self.surface_tension)
        # any other mesh: the same per-triangle terms, each scaled by its shape factor
        # sum|cot_0| / sqrt3 (1 on the equilateral reference: the stiffness scales as |b|^2/A),
        # summed over the triangles at each vertex
        cot = self.shape / (4.0 * self.area0[None, :])
        f = np.abs(cot).sum(axis=0) / SQRT3
        per = f * (self.weight / self.surface_tension / SQRT3
                   + self.kappa / self.surface_tension / A_REF)
        rows = np.bincount(self.triangles.ravel(), weights=np.repeat(per, 3))
        return 2.0 * float(rows.max())

    @staticmethod
    def bound(weight_max: float, kappa: float) -> float:
        """:meth:`omega2_bound` for the largest triangle weight and ``kappa`` (gamma = 1)."""
        return 2.0 * (6.0 * weight_max / SQRT3 + 6.0 * kappa / A_REF)

    @classmethod
    def omega2_of(cls, params):
        return cls.bound(1.0, params.config.liquid.area_regularization)

    def params(self):
        return {"surface_tension": self.surface_tension, "regularization": self.regularization,
                "n_triangles": len(self.triangles),
                "n_edge_triangles": int((self.edge_share != 0).sum())}
