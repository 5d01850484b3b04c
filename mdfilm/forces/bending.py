"""Sheet bending: ``U = (2/sqrt(3)) B sum_<ab> (1 - n_a . n_b)``.

One term per hinge: a pair of sheet triangles sharing an edge. For hinge ``(i, j, k, l)`` the
triangles are ``(i, j, k)`` and ``(l, k, j)``, both counter-clockwise in the flat state, so their
unit normals are equal there and the energy is zero whatever the triangles' orientation in the
plane. With ``m = (r_j - r_i) x (r_k - r_i)`` and ``n = m/|m|``, the exact gradient of
``c = n_a . n_b`` follows from ``dn = (1 - n n) dm / |m|``.
"""
from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange

from ._hessian import EMPTY
from ._kernels import SQRT3, add_block, chunk_bounds, cross, pair_vector
from .base import Decision, LammpsPart, StencilSlot, Term, forced, lammps_number, virial_args


@nb.njit(inline="always", cache=True)
def hinge_term(n1x, n1y, n1z, n2x, n2y, n2z):
    """One side of a hinge ``C (1 - n_1 . n_2)``, from the unit normals: (``g``, ``1 - c``)
    with ``c = n_1 . n_2`` and ``g = n_2 - c n_1``, so that ``C g / |m_1|`` is the energy's
    gradient with respect to ``m_1`` (``dn = (1 - n n) dm / |m|``). Shared by
    :func:`bending_kernel` and the fused stencil's G kernels."""
    c = n1x * n2x + n1y * n2y + n1z * n2z
    return n2x - c * n1x, n2y - c * n1y, n2z - c * n1z, 1.0 - c


@nb.njit(inline="always", cache=True)
def _unit(mx, my, mz):
    im = 1.0 / np.sqrt(mx * mx + my * my + mz * mz)
    return mx * im, my * im, mz * im, im


@nb.njit(parallel=True, cache=True)
def bending_kernel(pos, box, hinges, C, hw, fbuf, ebuf, vbuf, want_virial):
    """``U = C hw_h (1 - n_a . n_b)`` per hinge (``hw`` (nh,) relative hinge weights, 1 on
    the lattice)."""
    nchunk = fbuf.shape[0]
    nh = hinges.shape[0]
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, nh)
        e = 0.0
        for h in range(lo, hi):
            i, j, k, l = hinges[h, 0], hinges[h, 1], hinges[h, 2], hinges[h, 3]
            # triangle a = (i, j, k): a1 = r_j - r_i, b1 = r_k - r_i
            a1x, a1y, a1z = pair_vector(pos, i, j, Lx, Ly, iLx, iLy)
            b1x, b1y, b1z = pair_vector(pos, i, k, Lx, Ly, iLx, iLy)
            # triangle b = (l, k, j): a2 = r_k - r_l, b2 = r_j - r_l
            a2x, a2y, a2z = pair_vector(pos, l, k, Lx, Ly, iLx, iLy)
            b2x, b2y, b2z = pair_vector(pos, l, j, Lx, Ly, iLx, iLy)
            m1x, m1y, m1z = cross(a1x, a1y, a1z, b1x, b1y, b1z)
            m2x, m2y, m2z = cross(a2x, a2y, a2z, b2x, b2y, b2z)
            n1x, n1y, n1z, im1 = _unit(m1x, m1y, m1z)
            n2x, n2y, n2z, im2 = _unit(m2x, m2y, m2z)
            # g1 = C (n2 - c n1)/|m1|, g2 = C (n1 - c n2)/|m2|: forces are C grad(c)
            g1x, g1y, g1z, ec = hinge_term(n1x, n1y, n1z, n2x, n2y, n2z)
            g2x, g2y, g2z, _ = hinge_term(n2x, n2y, n2z, n1x, n1y, n1z)
            Ch = C * hw[h]
            e += Ch * ec
            s1 = Ch * im1
            s2 = Ch * im2
            g1x, g1y, g1z = s1 * g1x, s1 * g1y, s1 * g1z
            g2x, g2y, g2z = s2 * g2x, s2 * g2y, s2 * g2z
            # from triangle a: f_j = b1 x g1, f_k = g1 x a1; from b: f_k += b2 x g2,
            # f_j += g2 x a2; f_i and f_l balance their triangle's two
            fjx, fjy, fjz = cross(b1x, b1y, b1z, g1x, g1y, g1z)
            fkx, fky, fkz = cross(g1x, g1y, g1z, a1x, a1y, a1z)
            fix, fiy, fiz = -fjx - fkx, -fjy - fky, -fjz - fkz
            gkx, gky, gkz = cross(b2x, b2y, b2z, g2x, g2y, g2z)
            gjx, gjy, gjz = cross(g2x, g2y, g2z, a2x, a2y, a2z)
            flx, fly, flz = -gkx - gjx, -gky - gjy, -gkz - gjz
            fjx, fjy, fjz = fjx + gjx, fjy + gjy, fjz + gjz
            fkx, fky, fkz = fkx + gkx, fky + gky, fkz + gkz
            for p, fx, fy, fz in ((i, fix, fiy, fiz), (j, fjx, fjy, fjz), (k, fkx, fky, fkz),
                                  (l, flx, fly, flz)):
                fbuf[c, p, 0] += fx
                fbuf[c, p, 1] += fy
                fbuf[c, p, 2] += fz
            if want_virial:
                # positions relative to r_i: r_j = a1, r_k = b1, r_l = b1 - a2
                rlx, rly, rlz = b1x - a2x, b1y - a2y, b1z - a2z
                w = (a1x * fjx + b1x * fkx + rlx * flx, a1y * fjy + b1y * fky + rly * fly,
                     a1z * fjz + b1z * fkz + rlz * flz, a1x * fjy + b1x * fky + rlx * fly,
                     a1x * fjz + b1x * fkz + rlx * flz, a1y * fjz + b1y * fkz + rly * flz)
                for p in (i, j, k, l):
                    for q in range(6):
                        vbuf[c, p, q] += 0.25 * w[q]
        ebuf[c] = e


@nb.njit(inline="always", cache=True)
def _hinge_block(pos, hinges, h, C, w, Lx, Ly, iLx, iLy):
    """(c, n) of hinge ``h``'s out-of-plane stiffness estimate ``c n n^T``: ``theta ~ g . dz``
    with ``|g_p| ~ 1/h``, ``h = sqrt(3)/2``, so ``c = C w_h (4/3)``; ``n`` the unit normal
    of its first triangle ``(r_j - r_i) x (r_k - r_i)`` (``c = 0`` for a degenerate one).
    Each particle's diagonal block and the sparse Hessian's blocks are ``+-c n n^T``."""
    i = hinges[h, 0]
    ax, ay, az = pair_vector(pos, i, hinges[h, 1], Lx, Ly, iLx, iLy)
    bx, by, bz = pair_vector(pos, i, hinges[h, 2], Lx, Ly, iLx, iLy)
    mx, my, mz = cross(ax, ay, az, bx, by, bz)
    mm = np.sqrt(mx * mx + my * my + mz * mz)
    if mm == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    return C * w[h] * 4.0 / 3.0, mx / mm, my / mm, mz / mm


@nb.njit(cache=True)
def bending_hessian(H, pos, box, hinges, C, w):
    """Out-of-plane estimate of each hinge's diagonal blocks: :func:`_hinge_block`'s
    ``c n n^T`` on each of its four particles."""
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    for h in range(hinges.shape[0]):
        c, nx, ny, nz = _hinge_block(pos, hinges, h, C, w, Lx, Ly, iLx, iLy)
        if c == 0.0:
            continue
        for q in range(4):
            add_block(H, hinges[h, q], c * nx * nx, c * ny * ny, c * nz * nz, c * nx * ny,
                      c * nx * nz, c * ny * nz)


@nb.njit(inline="always", cache=True)
def _flat_hinge_gradient(pos, hinges, h, Lx, Ly, iLx, iLy):
    """``g`` of a flat hinge ``h`` on any mesh: ``theta ~ g . dz`` for out-of-plane
    displacements ``dz`` of ``(i, j, k, l)``. Each wing ``p`` (i, l) rises above the line of
    the shared edge ``j-k`` by ``dz_p - ((1 - t_p) dz_j + t_p dz_k)`` over its distance ``h_p``
    from that line (``t_p`` its foot's position along the edge): ``g = (1/h_i,
    -(1-t_i)/h_i - (1-t_l)/h_l, -t_i/h_i - t_l/h_l, 1/h_l)``, which sums to zero and
    vanishes on a tilt. On an equilateral hinge of unit side, (2/sqrt 3)(1, -1, -1, 1).
    Zeros for a degenerate hinge."""
    i, j, k, l = hinges[h, 0], hinges[h, 1], hinges[h, 2], hinges[h, 3]
    ex, ey, ez = pair_vector(pos, j, k, Lx, Ly, iLx, iLy)
    ee = ex * ex + ey * ey + ez * ez
    out = np.zeros(4)
    if ee == 0.0:
        return out
    for p, q in ((i, 0), (l, 3)):
        ux, uy, uz = pair_vector(pos, j, p, Lx, Ly, iLx, iLy)
        t = (ux * ex + uy * ey + uz * ez) / ee
        dx, dy, dz = ux - t * ex, uy - t * ey, uz - t * ez
        hp = np.sqrt(dx * dx + dy * dy + dz * dz)
        if hp == 0.0:
            return np.zeros(4)
        out[q] = 1.0 / hp
        out[1] -= (1.0 - t) / hp
        out[2] -= t / hp
    return out


@nb.njit(cache=True)
def bending_sparse(pos, box, hinges, C, w, geometric=False, ref=None):
    """(rows, cols, vals), 144 a hinge: the flat hinge's rank-one stiffness
    ``c g g^T (x) n n^T``; ``n`` from :func:`_hinge_block`. On the uniform lattice
    (``geometric`` False) ``g = (1, -1, -1, 1)`` on ``(i, j, k, l)`` and ``c`` from
    :func:`_hinge_block` (``theta ~ g . dz (2/sqrt(3))``), whose diagonal blocks
    :func:`bending_hessian` adds; on any other mesh (``geometric``) ``g`` is each hinge's own
    (:func:`_flat_hinge_gradient`) and ``c = C w``: the lattice's constants would make a
    hinge of side ``s`` a factor ``s^2`` too soft (~10^-3 at a graded mesh's probe). That
    ``g`` is taken at ``ref`` ((N, 3), the mesh's reference positions; ``pos`` when None):
    ``g ~ 1/h`` of the current wing heights would be unbounded where the tension-field
    sheet's slack lets a triangle collapse (measured on the R/l_c = 8 graded film: two
    nodes 0.49 a apart in the reference at 9.4e-4 a, a diagonal of 5.8e18 gamma that no
    Cholesky factorises). Exact for a flat hinge at its reference shape (rotated or not),
    positive semi-definite everywhere."""
    nh = hinges.shape[0]
    rows = np.empty(144 * nh, np.int64)
    cols = np.empty(144 * nh, np.int64)
    vals = np.empty(144 * nh)
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    sign = np.array([1.0, -1.0, -1.0, 1.0])
    at = 0
    for h in range(nh):
        c, nx, ny, nz = _hinge_block(pos, hinges, h, C, w, Lx, Ly, iLx, iLy)
        g = sign
        if geometric:
            g = _flat_hinge_gradient(pos if ref is None else ref, hinges, h, Lx, Ly, iLx, iLy)
            c = C * w[h] if c != 0.0 else 0.0
        n = (nx, ny, nz)
        for p in range(4):
            for q in range(4):
                s = c * g[p] * g[q]
                for a in range(3):
                    for b in range(3):
                        rows[at] = 3 * hinges[h, p] + a
                        cols[at] = 3 * hinges[h, q] + b
                        vals[at] = s * n[a] * n[b]
                        at += 1
    return rows, cols, vals


class Bending(Term):
    """Dihedral bending of the sheet.

    Parameters
    ----------
    hinges : (nh, 4) int64
        ``(i, j, k, l)`` per shared edge ``j-k`` (see :mod:`mdfilm.lattice`).
    bending_modulus : float
        ``B = E t^3 / (12 (1 - nu^2))`` in units of ``gamma a^2``.
    weight : (nh,) float64, optional
        Each hinge's weight relative to Seung–Nelson's ``C = (2/sqrt 3) B``:
        ``(sqrt 3 / 2) |e|^2 / (A_1 + A_2)`` (Grinspun et al. 2003,
        :attr:`mdfilm.mesh.Mesh.hinge_weight`), 1 on the lattice (the default).
    height : (nh,) float64, optional
        Each hinge's mean reference triangle height (a, :func:`hinge_height`): the
        omega bound on a non-uniform mesh.
    reference : (N, 3) float64, optional
        The mesh's flat reference positions (a): where :meth:`hessian_sparse` takes each
        hinge's flat gradient on a non-uniform mesh (the current positions without it).
    """

    name = "bending"
    #: fused by the lattice stencil's 'hinge' pass
    stencil = StencilSlot("hinge", params=("C",), topology="hinges")
    label = "bend"
    internal = True

    def __init__(self, hinges: np.ndarray, bending_modulus: float, weight=None,
                 height=None, reference=None):
        self.hinges = np.ascontiguousarray(hinges, dtype=np.int64)
        self.bending_modulus = float(bending_modulus)
        self.C = self.hinge_constant(self.bending_modulus)
        nh = len(self.hinges)
        w = np.ones(nh) if weight is None else np.asarray(weight, float)
        self.weight = np.array(np.broadcast_to(w, (nh,)), dtype=np.float64)
        self.uniform = bool(nh == 0 or np.all(self.weight == 1.0))
        #: (N, 3) reference positions (a), or None: where the preconditioner's flat-hinge
        #: gradients are taken on a non-uniform mesh (:func:`bending_sparse`)
        self.reference = None if reference is None else np.ascontiguousarray(reference,
                                                                              dtype=np.float64)
        # Gershgorin as in bound(): per hinge 4 C w / h^2 (h its triangles' smaller height,
        # sqrt(3)/2 on the lattice) on each of its four particles, summed per particle
        if self.uniform or height is None:
            self._row = 12.0 * 4.0 / 0.75 if nh else 0.0
        else:
            per = 4.0 * self.weight / np.asarray(height, float) ** 2
            n = int(self.hinges.max()) + 1
            self._row = float(np.bincount(self.hinges.ravel(), weights=np.repeat(per, 4),
                                          minlength=n).max())

    @classmethod
    def enabled(cls, config):
        return forced(config.physics.bending, "bending")

    @classmethod
    def decide(cls, scene):
        B = scene.config.bending_modulus  # J, for the log
        return cls.enabled(scene.config) or (
            Decision(True, f"B = {B:.3g} J > 0") if B > 0 and scene.has_sheet
            else Decision(False, "B = 0"))

    @classmethod
    def build(cls, scene):
        mesh = scene.mesh
        if mesh.uniform:
            return cls(mesh.hinges, scene.bending_modulus)
        return cls(mesh.hinges, scene.bending_modulus, SQRT3 / 2.0 * mesh.hinge_weight,
                   hinge_height(mesh), reference=mesh.positions)  # the flat reference sheet

    @staticmethod
    def hinge_constant(bending_modulus: float) -> float:
        """``C = (2/sqrt(3)) B`` of one hinge (reduced)."""
        return 2.0 / SQRT3 * bending_modulus

    @staticmethod
    def bound(C: float) -> float:
        # Flat hinge: theta ~ g.z with |g_p| = 1/h (h = sqrt(3)/2 the triangle height), so its
        # z-Hessian is C g g^T. A particle sits in 12 hinges (6 as an edge end, 6 as a wing):
        # Gershgorin gives omega^2 <= 12 * C (1/h) (4/h) = 64 C (units a = m = 1).
        return 64.0 * C

    @classmethod
    def omega2_of(cls, params):
        return cls.bound(cls.hinge_constant(params.bending_modulus))

    @classmethod
    def lammps(cls, scene):
        # dihedral harmonic: E = K [1 + d cos(n phi)], K = (2/sqrt3) B, d = +1, n = 1; the
        # hinges (i, j, k, l) written as the dihedrals i j k l (mdfilm.export_lammps)
        K, d, n = cls.hinge_constant(scene.bending_modulus), 1, 1
        return LammpsPart(
            "dihedral_style harmonic", {"K": K, "d": d, "n": n}, "edihed", section="dihedral",
            label="bending", present_only=True, dihedrals=scene.lattice.hinges,
            head=("E = K [1 + cos(phi)] = (2/sqrt3) B (1 - n_a.n_b), atoms i j k l",
                  "dihedral_style  harmonic"),
            lines=lambda acting: [f"dihedral_coeff  1 {lammps_number(K if acting else 0.0)} "
                                  f"{d} {n}"])

    def compute(self, pos, box, fbuf, ebuf, vbuf=None):
        if len(self.hinges) == 0 or self.C == 0.0:
            return 0.0
        v, want = virial_args(vbuf)
        bending_kernel(pos, box, self.hinges, self.C, self.weight, fbuf, ebuf, v, want)
        return float(ebuf.sum())

    def omega2_bound(self):
        if not len(self.hinges):
            return 0.0
        return self.bound(self.C) if self.uniform else self.C * self._row

    def hessian_blocks(self, pos, box, H):
        if self.C > 0:
            bending_hessian(H, pos, box, self.hinges, self.C, self.weight)

    def hessian_sparse(self, pos, box):
        if self.C <= 0 or len(self.hinges) == 0:
            return EMPTY
        return bending_sparse(pos, box, self.hinges, self.C, self.weight, not self.uniform,
                              self.reference)

    def params(self):
        return {"bending_modulus": self.bending_modulus, "C": self.C,
                "n_hinges": len(self.hinges)}


def hinge_height(mesh) -> np.ndarray:
    """(nh,) each hinge's mean triangle height over its shared edge (``a``),
    ``(A_1 + A_2) / |e|`` in the reference state (sqrt(3)/2 on the lattice): the length the
    omega bound divides by (on a quality mesh the two heights differ by a bounded factor)."""
    h = mesh.hinges
    if len(h) == 0:
        return np.zeros(0)
    from ..mesh import bond_lookup

    e2 = mesh.rest_length[bond_lookup(mesh.bonds, mesh.n)(h[:, 1], h[:, 2])] ** 2
    pair_area = e2 / mesh.hinge_weight  # hinge_weight = |e|^2 / (A_1 + A_2)
    return pair_area / np.sqrt(e2)

