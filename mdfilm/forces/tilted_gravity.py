"""Gravity for large slopes: ``U = (1/2) rho g A_xy zbar^2`` per triangle (paper SI).

``A_xy`` is the triangle's *signed* area projected on the xy plane (positive for the
counter-clockwise flat state), ``zbar`` its centroid height. The lifted volume is
``V = -sum A_xy zbar``: a tilted element lifts less liquid than its reference area, and a
triangle flipped over by a fold counts negatively, so the sum stays the true volume of liquid
under the interface. Forces are the exact gradient:
``f_x^i = -(1/2) rho g zbar^2 dA/dx_i``, ``f_y^i = -(1/2) rho g zbar^2 dA/dy_i``,
``f_z^i = -(1/3) rho g zbar A``.
"""
from __future__ import annotations

import numba as nb
import numpy as np
from numba import prange

from ._kernels import SQRT3, add_virial, chunk_bounds, min_image
from .base import LammpsRefusal, StencilSlot, virial_args
from .gravity_linear import GravityTerm, gravity_model


THIRD = 1.0 / 3.0


@nb.njit(inline="always", cache=True)
def signed_area(x2, y2, x3, y3):
    """Signed xy area of a triangle from its two edges out of vertex 1 (positive CCW)."""
    return 0.5 * (x2 * y3 - x3 * y2)


@nb.njit(inline="always", cache=True)
def tilt_coefficients(rg, A, zbar):
    """One triangle's ``(h, q, U)``: ``h = rho g zbar^2 / 4``, ``q = rho g A zbar / 3``,
    ``U = rho g A zbar^2 / 2`` (``rg`` = rho g). Its vertices feel :func:`tilt_vertex_force`."""
    return 0.25 * rg * zbar * zbar, THIRD * rg * A * zbar, 0.5 * rg * A * zbar * zbar


@nb.njit(inline="always", cache=True)
def tilt_vertex_force(vx, vy, h, q):
    """Force on one vertex of a tilted-gravity triangle, ``(-h v_y, h v_x, -q)``, with ``v``
    the next vertex minus the previous one (CCW): ``-(1/2) rho g zbar^2 dA/dr`` in plane and
    ``-dU/dz = -(1/3) rho g A zbar`` along z. Shared by :func:`tilted_gravity_kernel` and the
    fused stencil."""
    return -h * vy, h * vx, -q


@nb.njit(inline="always", cache=True)
def triangle_xy(pos, p1, p2, p3, Lx, Ly, iLx, iLy):
    """In-plane edges ``r_2 - r_1``, ``r_3 - r_1`` (minimum image)."""
    return (min_image(pos[p2, 0] - pos[p1, 0], Lx, iLx), min_image(pos[p2, 1] - pos[p1, 1], Ly, iLy),
            min_image(pos[p3, 0] - pos[p1, 0], Lx, iLx), min_image(pos[p3, 1] - pos[p1, 1], Ly, iLy))


@nb.njit(parallel=True, cache=True)
def tilted_gravity_kernel(pos, box, tris, rg, fbuf, ebuf, vbuf, want_virial):
    nchunk = fbuf.shape[0]
    nt = tris.shape[0]
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    for c in prange(nchunk):
        lo, hi = chunk_bounds(c, nchunk, nt)
        e = 0.0
        for t in range(lo, hi):
            p1 = tris[t, 0]
            p2 = tris[t, 1]
            p3 = tris[t, 2]
            # xy relative to vertex 1 (minimum image); z absolute (not periodic)
            x2, y2, x3, y3 = triangle_xy(pos, p1, p2, p3, Lx, Ly, iLx, iLy)
            zb = (pos[p1, 2] + pos[p2, 2] + pos[p3, 2]) * THIRD
            h, q, en = tilt_coefficients(rg, signed_area(x2, y2, x3, y3), zb)
            e += en
            # v = next - previous vertex: r2 - r3, r3 - r1, r1 - r2 (r1 = 0)
            f1x, f1y, fz = tilt_vertex_force(x2 - x3, y2 - y3, h, q)
            f2x, f2y, _ = tilt_vertex_force(x3, y3, h, q)
            f3x, f3y, _ = tilt_vertex_force(-x2, -y2, h, q)
            for p, fx, fy in ((p1, f1x, f1y), (p2, f2x, f2y), (p3, f3x, f3y)):
                fbuf[c, p, 0] += fx
                fbuf[c, p, 1] += fy
                fbuf[c, p, 2] += fz
            if want_virial:
                # external field: W = sum_k r_k f_k with absolute (unwrapped) positions, split
                # equally; the membrane-stress analysis leaves external terms out
                x1, y1, z1 = pos[p1, 0], pos[p1, 1], pos[p1, 2]
                for p in (p1, p2, p3):
                    add_virial(vbuf, c, p, THIRD, x1, y1, z1, f1x, f1y, fz)
                    add_virial(vbuf, c, p, THIRD, x1 + x2, y1 + y2, pos[p2, 2], f2x, f2y, fz)
                    add_virial(vbuf, c, p, THIRD, x1 + x3, y1 + y3, pos[p3, 2], f3x, f3y, fz)
        ebuf[c] = e


@nb.njit(cache=True)
def _volume(pos, box, tris):
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    v = 0.0
    for t in range(tris.shape[0]):
        p1 = tris[t, 0]
        p2 = tris[t, 1]
        p3 = tris[t, 2]
        x2, y2, x3, y3 = triangle_xy(pos, p1, p2, p3, Lx, Ly, iLx, iLy)
        A = signed_area(x2, y2, x3, y3)
        v -= A * (pos[p1, 2] + pos[p2, 2] + pos[p3, 2]) / 3.0
    return v


@nb.njit(cache=True)
def zz_stiffness(pos, box, tris, rg):
    """``rho g |A| / 9`` per triangle (nt,), ``gamma``: ``d f_z / dz`` of each vertex of
    ``f_z = -(1/3) rho g A zbar`` with respect to each vertex (the in-plane part of the
    Hessian is second order in z)."""
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    w = np.empty(tris.shape[0])
    for t in range(tris.shape[0]):
        x2, y2, x3, y3 = triangle_xy(pos, tris[t, 0], tris[t, 1], tris[t, 2], Lx, Ly, iLx, iLy)
        w[t] = rg * abs(signed_area(x2, y2, x3, y3)) / 9.0
    return w


class TiltedGravity(GravityTerm):
    """Tilted-triangle gravity.

    Parameters
    ----------
    triangles : (nt, 3) int64
        Counter-clockwise triangles that feel gravity (all, or the sheet's in the paper's
        variant).
    weight_density : float
        ``rho g`` in units of ``gamma / a^2``.
    """

    name = "tilted_gravity"
    #: fused by the lattice stencil's 'tilted_triangle' pass
    stencil = StencilSlot("tilted_triangle", params=("weight_density",),
                          topology="triangles")
    label = "tilt"
    model = "tilted"

    def __init__(self, triangles: np.ndarray, weight_density: float,
                 area_scale: float = 1.0):
        self.triangles = np.ascontiguousarray(triangles, dtype=np.int64)
        self.weight_density = float(weight_density)
        #: largest lumped vertex area over the lattice's sqrt(3)/2 (1 on the lattice): the
        #: omega bound's scale on any other mesh
        self.area_scale = float(area_scale)

    @classmethod
    def build(cls, scene):
        mesh = scene.mesh
        tris = (mesh.triangles if scene.config.physics.gravity_on == "interface"
                else mesh.sheet_triangles)
        scale = 1.0 if mesh.uniform else float(mesh.vertex_area.max()) / (SQRT3 / 2.0)
        return cls(tris, scene.weight_density, scale)

    @staticmethod
    def bound(weight_density: float) -> float:
        # f_z = -(1/3) rho g A zbar: d f_z / dz = rho g A / 9 per triangle and vertex, 6
        # triangles per particle, Gershgorin x3 (three vertices) -> 6 * 3 * (sqrt3/4)/9 rho g;
        # the in-plane part is second order in z. Bounded by the linear value sqrt(3)/2 rho g.
        return SQRT3 / 2.0 * weight_density

    @classmethod
    def lammps(cls, scene):
        g = scene.config.physics.gravity
        if g == "auto":
            why = gravity_model(scene)[1]
            hint = (f'"auto" chose tilted-triangle gravity here ({why.split(";")[0]}); set '
                    'physics.gravity = "linear" to export with per-particle gravity (it '
                    "over-weights a tilted element by ~slope^2/2)")
        else:
            hint = ('set physics.gravity = "linear" (per-particle gravity, fix spring/self) '
                    "to export")
        raise LammpsRefusal("stock LAMMPS has no tilted-triangle gravity", key="physics.gravity",
                            value=g, expected='"linear" or "off" for a LAMMPS export', hint=hint)

    def compute(self, pos, box, fbuf, ebuf, vbuf=None):
        if len(self.triangles) == 0:
            return 0.0
        v, want = virial_args(vbuf)
        tilted_gravity_kernel(pos, box, self.triangles, self.weight_density, fbuf, ebuf, v,
                              want)
        return float(ebuf.sum())

    def volume(self, pos, box) -> float:
        """Lifted volume ``-sum A_xy zbar`` in ``a^3`` (signed projected triangles)."""
        return float(_volume(pos, box, self.triangles))

    def omega2_bound(self):
        return float(self.bound(self.weight_density)) * self.area_scale

    def hessian_blocks(self, pos, box, H):
        # zz blocks rho g |A| / 9 per triangle and vertex
        w = zz_stiffness(pos, box, self.triangles, self.weight_density)
        np.add.at(H[:, 2, 2], self.triangles.ravel(), np.repeat(w, 3))

    def hessian_sparse(self, pos, box):
        # the zz coupling rho g |A| / 9 within each triangle: the part of
        # (1/2) rho g A zbar^2 that does not involve the in-plane motion (exact for A fixed)
        w = zz_stiffness(pos, box, self.triangles, self.weight_density)
        dof = 3 * self.triangles + 2
        return (np.repeat(dof, 3, axis=1).ravel(), np.tile(dof, (1, 3)).ravel(),
                np.repeat(w, 9))

    def params(self):
        return {"weight_density": self.weight_density, "n_triangles": len(self.triangles)}
