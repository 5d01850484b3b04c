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

from ._kernels import SQRT3, add_block, add_virial, chunk_bounds, min_image
from .base import Decision, LammpsPart, Term, forced, virial_args


@nb.njit(parallel=True, cache=True)
def bending_kernel(pos, box, hinges, C, fbuf, ebuf, vbuf, want_virial):
    """``U = C (1 - n_a . n_b)`` per hinge."""
    nchunk = fbuf.shape[0]
    nh = hinges.shape[0]
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, nh)
        e = 0.0
        for h in range(lo, hi):
            i = hinges[h, 0]
            j = hinges[h, 1]
            k = hinges[h, 2]
            l = hinges[h, 3]
            # triangle a = (i, j, k): a1 = r_j - r_i, b1 = r_k - r_i
            a1x = min_image(pos[j, 0] - pos[i, 0], Lx, iLx)
            a1y = min_image(pos[j, 1] - pos[i, 1], Ly, iLy)
            a1z = pos[j, 2] - pos[i, 2]
            b1x = min_image(pos[k, 0] - pos[i, 0], Lx, iLx)
            b1y = min_image(pos[k, 1] - pos[i, 1], Ly, iLy)
            b1z = pos[k, 2] - pos[i, 2]
            # triangle b = (l, k, j): a2 = r_k - r_l, b2 = r_j - r_l
            a2x = min_image(pos[k, 0] - pos[l, 0], Lx, iLx)
            a2y = min_image(pos[k, 1] - pos[l, 1], Ly, iLy)
            a2z = pos[k, 2] - pos[l, 2]
            b2x = min_image(pos[j, 0] - pos[l, 0], Lx, iLx)
            b2y = min_image(pos[j, 1] - pos[l, 1], Ly, iLy)
            b2z = pos[j, 2] - pos[l, 2]
            m1x = a1y * b1z - a1z * b1y
            m1y = a1z * b1x - a1x * b1z
            m1z = a1x * b1y - a1y * b1x
            m2x = a2y * b2z - a2z * b2y
            m2y = a2z * b2x - a2x * b2z
            m2z = a2x * b2y - a2y * b2x
            im1 = 1.0 / np.sqrt(m1x * m1x + m1y * m1y + m1z * m1z)
            im2 = 1.0 / np.sqrt(m2x * m2x + m2y * m2y + m2z * m2z)
            n1x, n1y, n1z = m1x * im1, m1y * im1, m1z * im1
            n2x, n2y, n2z = m2x * im2, m2y * im2, m2z * im2
            cc = n1x * n2x + n1y * n2y + n1z * n2z
            e += C * (1.0 - cc)
            # g1 = C (n2 - c n1)/|m1|, g2 = C (n1 - c n2)/|m2|: forces are C grad(c)
            g1x = C * (n2x - cc * n1x) * im1
            g1y = C * (n2y - cc * n1y) * im1
            g1z = C * (n2z - cc * n1z) * im1
            g2x = C * (n1x - cc * n2x) * im2
            g2y = C * (n1y - cc * n2y) * im2
            g2z = C * (n1z - cc * n2z) * im2
            # from triangle a: f_j = b1 x g1, f_k = g1 x a1
            fjx = b1y * g1z - b1z * g1y
            fjy = b1z * g1x - b1x * g1z
            fjz = b1x * g1y - b1y * g1x
            fkx = g1y * a1z - g1z * a1y
            fky = g1z * a1x - g1x * a1z
            fkz = g1x * a1y - g1y * a1x
            fix, fiy, fiz = -fjx - fkx, -fjy - fky, -fjz - fkz
            # from triangle b: f_k += b2 x g2, f_j += g2 x a2
            gkx = b2y * g2z - b2z * g2y
            gky = b2z * g2x - b2x * g2z
            gkz = b2x * g2y - b2y * g2x
            gjx = g2y * a2z - g2z * a2y
            gjy = g2z * a2x - g2x * a2z
            gjz = g2x * a2y - g2y * a2x
            flx, fly, flz = -gkx - gjx, -gky - gjy, -gkz - gjz
            fjx += gjx
            fjy += gjy
            fjz += gjz
            fkx += gkx
            fky += gky
            fkz += gkz
            fbuf[c, i, 0] += fix
            fbuf[c, i, 1] += fiy
            fbuf[c, i, 2] += fiz
            fbuf[c, j, 0] += fjx
            fbuf[c, j, 1] += fjy
            fbuf[c, j, 2] += fjz
            fbuf[c, k, 0] += fkx
            fbuf[c, k, 1] += fky
            fbuf[c, k, 2] += fkz
            fbuf[c, l, 0] += flx
            fbuf[c, l, 1] += fly
            fbuf[c, l, 2] += flz
            if want_virial:
                # positions relative to r_i: r_j = a1, r_k = b1, r_l = b1 - a2
                rlx, rly, rlz = b1x - a2x, b1y - a2y, b1z - a2z
                wxx = a1x * fjx + b1x * fkx + rlx * flx
                wyy = a1y * fjy + b1y * fky + rly * fly
                wzz = a1z * fjz + b1z * fkz + rlz * flz
                wxy = a1x * fjy + b1x * fky + rlx * fly
                wxz = a1x * fjz + b1x * fkz + rlx * flz
                wyz = a1y * fjz + b1y * fkz + rly * flz
                for p in (i, j, k, l):
                    vbuf[c, p, 0] += 0.25 * wxx
                    vbuf[c, p, 1] += 0.25 * wyy
                    vbuf[c, p, 2] += 0.25 * wzz
                    vbuf[c, p, 3] += 0.25 * wxy
                    vbuf[c, p, 4] += 0.25 * wxz
                    vbuf[c, p, 5] += 0.25 * wyz
        ebuf[c] = e


@nb.njit(cache=True)
def bending_hessian(H, pos, box, hinges, C):
    """Out-of-plane estimate of each hinge's diagonal blocks: ``theta ~ g . dz`` with
    ``|g_p| ~ 1/h``, ``h = sqrt(3)/2``, so a block ``C (4/3) n n^T`` on each of the four
    particles (``n`` the normal of the hinge's first triangle)."""
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    c = C * 4.0 / 3.0
    for h in range(hinges.shape[0]):
        i = hinges[h, 0]
        j = hinges[h, 1]
        k = hinges[h, 2]
        ax = min_image(pos[j, 0] - pos[i, 0], Lx, iLx)
        ay = min_image(pos[j, 1] - pos[i, 1], Ly, iLy)
        az = pos[j, 2] - pos[i, 2]
        bx = min_image(pos[k, 0] - pos[i, 0], Lx, iLx)
        by = min_image(pos[k, 1] - pos[i, 1], Ly, iLy)
        bz = pos[k, 2] - pos[i, 2]
        nx = ay * bz - az * by
        ny = az * bx - ax * bz
        nz = ax * by - ay * bx
        nn = np.sqrt(nx * nx + ny * ny + nz * nz)
        if nn == 0.0:
            continue
        nx, ny, nz = nx / nn, ny / nn, nz / nn
        for q in range(4):
            add_block(H, hinges[h, q], c * nx * nx, c * ny * ny, c * nz * nz, c * nx * ny,
                      c * nx * nz, c * ny * nz)


class Bending(Term):
    """Dihedral bending of the sheet.

    Parameters
    ----------
    hinges : (nh, 4) int64
        ``(i, j, k, l)`` per shared edge ``j-k`` (see :mod:`mdfilm.lattice`).
    bending_modulus : float
        ``B = E t^3 / (12 (1 - nu^2))`` in units of ``gamma a^2``.
    """

    name = "bending"
    internal = True

    def __init__(self, hinges: np.ndarray, bending_modulus: float):
        self.hinges = np.ascontiguousarray(hinges, dtype=np.int64)
        self.bending_modulus = float(bending_modulus)
        self.C = self.hinge_constant(self.bending_modulus)

    @classmethod
    def decide(cls, scene):
        B = scene.config.bending_modulus  # J, for the log
        return forced(scene.config.physics.bending, "bending") or (
            Decision(True, f"B = {B:.3g} J > 0") if B > 0 and scene.has_sheet
            else Decision(False, "B = 0"))

    @classmethod
    def build(cls, scene):
        return cls(scene.lattice.hinges, scene.bending_modulus)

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
        if params.config.physics.bending == "off":
            return 0.0
        return cls.bound(cls.hinge_constant(params.bending_modulus))

    @classmethod
    def lammps(cls, scene):
        # dihedral harmonic: E = K [1 + d cos(n phi)], K = (2/sqrt3) B, d = +1, n = 1
        return LammpsPart("dihedral_style harmonic",
                          {"K": cls.hinge_constant(scene.bending_modulus), "d": 1, "n": 1},
                          "edihed")

    def compute(self, pos, box, fbuf, ebuf, vbuf=None):
        if len(self.hinges) == 0 or self.C == 0.0:
            return 0.0
        v, want = virial_args(vbuf)
        bending_kernel(pos, box, self.hinges, self.C, fbuf, ebuf, v, want)
        return float(ebuf.sum())

    def omega2_bound(self):
        return self.bound(self.C) if len(self.hinges) else 0.0

    def hessian_blocks(self, pos, box, H):
        if self.C > 0:
            bending_hessian(H, pos, box, self.hinges, self.C)

    def params(self):
        return {"bending_modulus": self.bending_modulus, "C": self.C,
                "n_hinges": len(self.hinges)}
