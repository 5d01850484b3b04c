"""Numba helpers shared by the triangle terms (:mod:`.area_liquid`, :mod:`.tension_field`)."""
from __future__ import annotations

import numba as nb
import numpy as np

from ._kernels import min_image


@nb.njit(inline="always", cache=True)
def edge_vectors(pos, p0, p1, p2, Lx, Ly, iLx, iLy):
    """``(r_1 - r_0, r_2 - r_0)`` as six floats, minimum image in x and y (z is not periodic)."""
    return (min_image(pos[p1, 0] - pos[p0, 0], Lx, iLx),
            min_image(pos[p1, 1] - pos[p0, 1], Ly, iLy),
            pos[p1, 2] - pos[p0, 2],
            min_image(pos[p2, 0] - pos[p0, 0], Lx, iLx),
            min_image(pos[p2, 1] - pos[p0, 1], Ly, iLy),
            pos[p2, 2] - pos[p0, 2])


@nb.njit(inline="always", cache=True)
def cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@nb.njit(inline="always", cache=True)
def unit_normal(ax, ay, az, bx, by, bz):
    """``(n_x, n_y, n_z, |m|)`` of ``m = a x b`` (``|m|`` = twice the triangle's area)."""
    mx, my, mz = cross(ax, ay, az, bx, by, bz)
    mm = np.sqrt(mx * mx + my * my + mz * mz)
    return mx / mm, my / mm, mz / mm, mm
