"""Block-Jacobi preconditioner for quasi-static relaxation.

Only equilibria are physical, so the relaxation may use any positive-definite "mass". FIRE
with unit masses is throttled by the stiffest mode (the sheet bonds, ``omega^2 ~ 6 k_s`` with
``k_s = sqrt(3)/2 Y`` up to 1e5 gamma) while the slowest (gravity, ``k_g ~ (a/l_c)^2``) sets
how many steps are needed: the iteration count grows like ``sqrt(k_s/k_g)``. Giving each
particle the 3x3 mass ``P_i = H_ii + lambda I``, with ``H_ii`` its own diagonal block of the
Hessian, makes every particle's local stiffness of order one in every direction (heavy along
stiff bonds, light across them), so the time step no longer depends on ``Y/gamma``.

``H_ii`` is assembled analytically per term type from the terms' public topology and
parameters (exact diagonal blocks for bonds, the indenter and linear gravity; the hinge's
out-of-plane block and the contact pair's normal stiffness as estimates: a preconditioner only
has to be close). Non-convex parts (compressed bonds' negative transverse stiffness) are
clipped at zero, so ``P_i`` is symmetric positive definite. Storage ``(N, 6)``: the inverse
blocks in the order xx, yy, zz, xy, xz, yz.
"""
from __future__ import annotations

import numba as nb
import numpy as np

from .forces import (Bending, Contact, GravityLinear, Indenter, LiquidSprings, Stretch,
                     TiltedGravity)
from .forces._kernels import min_image


@nb.njit(cache=True)
def _add_bonds(H, pos, box, bonds, k, r0, kt_floor):
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    for b in range(bonds.shape[0]):
        i = bonds[b, 0]
        j = bonds[b, 1]
        dx = min_image(pos[j, 0] - pos[i, 0], Lx, iLx)
        dy = min_image(pos[j, 1] - pos[i, 1], Ly, iLy)
        dz = pos[j, 2] - pos[i, 2]
        r = np.sqrt(dx * dx + dy * dy + dz * dz)
        if r0 > 0.0 and r > 0.0:
            # transverse stiffness = tension / r, at least kt_floor: the bath's tension will
            # stretch the sheet to about that, and a preconditioner built on the unstressed
            # start would otherwise leave the out-of-plane direction far too light
            kt = max(k * (1.0 - r0 / r), kt_floor)
            ex, ey, ez = dx / r, dy / r, dz / r
            a = k - kt  # k ee + kt (I - ee)
            for p in (i, j):
                H[p, 0] += kt + a * ex * ex
                H[p, 1] += kt + a * ey * ey
                H[p, 2] += kt + a * ez * ez
                H[p, 3] += a * ex * ey
                H[p, 4] += a * ex * ez
                H[p, 5] += a * ey * ez
        else:  # zero rest length: k I
            for p in (i, j):
                H[p, 0] += k
                H[p, 1] += k
                H[p, 2] += k


@nb.njit(cache=True)
def _add_hinges(H, pos, box, hinges, C):
    # theta ~ g.dz with |g_p| ~ 1/h, h = sqrt(3)/2: block C (4/3) n n^T on each of the 4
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
            p = hinges[h, q]
            H[p, 0] += c * nx * nx
            H[p, 1] += c * ny * ny
            H[p, 2] += c * nz * nz
            H[p, 3] += c * nx * ny
            H[p, 4] += c * nx * nz
            H[p, 5] += c * ny * nz


@nb.njit(cache=True)
def _add_z(H, members, kz):
    for m in range(members.shape[0]):
        H[members[m], 2] += kz


@nb.njit(cache=True)
def _add_tilted(H, pos, box, tris, rg):
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    for t in range(tris.shape[0]):
        p1 = tris[t, 0]
        x2 = min_image(pos[tris[t, 1], 0] - pos[p1, 0], Lx, iLx)
        y2 = min_image(pos[tris[t, 1], 1] - pos[p1, 1], Ly, iLy)
        x3 = min_image(pos[tris[t, 2], 0] - pos[p1, 0], Lx, iLx)
        y3 = min_image(pos[tris[t, 2], 1] - pos[p1, 1], Ly, iLy)
        A = abs(0.5 * (x2 * y3 - x3 * y2))
        for q in range(3):
            H[tris[t, q], 2] += rg * A / 9.0


@nb.njit(cache=True)
def _add_indenter(H, pos, box, cx, cy, cz, R, K, k_floor, margin):
    # Particles inside get the exact block; particles within ``margin`` of the sphere get at
    # least the normal stiffness ``k_floor`` (the one at the current force): they may enter
    # it before the next rebuild, and a light particle meeting the stiff sphere would blow up.
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    Rm = R + margin
    for i in range(pos.shape[0]):
        dz = pos[i, 2] - cz
        if dz * dz >= Rm * Rm:
            continue
        dx = min_image(pos[i, 0] - cx, Lx, iLx)
        dy = min_image(pos[i, 1] - cy, Ly, iLy)
        r = np.sqrt(dx * dx + dy * dy + dz * dz)
        if r >= Rm or r == 0.0:
            continue
        p = max(R - r, 0.0)
        kn = max(2.0 * K * p, k_floor)
        kt = K * p * p / r
        ex, ey, ez = dx / r, dy / r, dz / r
        a = kn - kt
        H[i, 0] += kt + a * ex * ex
        H[i, 1] += kt + a * ey * ey
        H[i, 2] += kt + a * ez * ez
        H[i, 3] += a * ex * ey
        H[i, 4] += a * ex * ez
        H[i, 5] += a * ey * ez


@nb.njit(cache=True)
def _add_pairs(H, pos, box, pairs, kn, rc):
    Lx, Ly = box[0], box[1]
    iLx, iLy = 1.0 / Lx, 1.0 / Ly
    for b in range(pairs.shape[0]):
        i = pairs[b, 0]
        j = pairs[b, 1]
        dx = min_image(pos[j, 0] - pos[i, 0], Lx, iLx)
        dy = min_image(pos[j, 1] - pos[i, 1], Ly, iLy)
        dz = pos[j, 2] - pos[i, 2]
        r = np.sqrt(dx * dx + dy * dy + dz * dz)
        if r == 0.0:  # every listed pair: it may come into contact before the next rebuild
            continue
        ex, ey, ez = dx / r, dy / r, dz / r
        for p in (i, j):
            H[p, 0] += kn * ex * ex
            H[p, 1] += kn * ey * ey
            H[p, 2] += kn * ez * ez
            H[p, 3] += kn * ex * ey
            H[p, 4] += kn * ex * ez
            H[p, 5] += kn * ey * ez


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


def block_jacobi(system, pos=None, regularisation: float | None = None) -> np.ndarray:
    """Inverse preconditioner blocks ``(H_ii + lambda I)^-1`` as an (N, 6) array.

    ``lambda`` defaults to a twentieth of a liquid particle's own stiffness
    (``6 k_l / 20``), which keeps free directions (a sheet particle's out-of-plane motion
    in the flat state) from taking huge steps.
    """
    pos = system.pos if pos is None else pos
    box = system.box
    H = np.zeros((len(pos), 6))
    k_liquid = 1.0 / np.sqrt(3.0)  # gamma / sqrt(3), gamma = 1 in reduced units
    for t in system.terms:
        if isinstance(t, LiquidSprings):
            k_liquid = t.k
    for t in system.terms:
        if isinstance(t, Stretch):
            _add_bonds(H, pos, box, t.bonds, t.k, t.rest_length, k_liquid)
        elif isinstance(t, LiquidSprings):
            _add_bonds(H, pos, box, t.bonds, t.k, 0.0, 0.0)
        elif isinstance(t, Bending):
            if t.C > 0:
                _add_hinges(H, pos, box, t.hinges, t.C)
        elif isinstance(t, GravityLinear):
            _add_z(H, t.members, t.kg)
        elif isinstance(t, TiltedGravity):
            _add_tilted(H, pos, box, t.triangles, t.weight_density)
        elif isinstance(t, Indenter):
            # normal stiffness of a particle carrying the current reaction (at least 1e-3)
            k_floor = 2.0 * np.sqrt(t.stiffness * max(abs(t.force), 1e-3))
            _add_indenter(H, pos, box, t.cx, t.cy, t.cz, t.radius, t.stiffness, k_floor, 1.0)
        elif isinstance(t, Contact):
            t.nlist.update(pos)
            _add_pairs(H, pos, box, t.nlist.pairs, np.pi * t.strength / t.cutoff, t.cutoff)
        else:
            # terms branch (issue 12): a term that states its own diagonal blocks (N, 3, 3);
            # one without them raises NotImplementedError here rather than being skipped
            H3 = np.zeros((len(pos), 3, 3))
            t.hessian_blocks(pos, box, H3)
            H += H3[:, [0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
    lam = 6.0 * k_liquid / 20.0 if regularisation is None else float(regularisation)
    _invert(H, lam)
    return H
