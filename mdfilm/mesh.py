"""The triangulated surface every term acts on: topology plus each element's reference geometry.

A :class:`Mesh` sits between the geometry builders and the force terms. A builder — the uniform
periodic lattice (:func:`mdfilm.lattice.build_lattice`) or the graded mesh
(:func:`mdfilm.meshing.graded_periodic_mesh`, through :func:`graded_mesh`) — makes positions
and triangles; the mesh derives the rest once, and the terms read their constants from it, never
from the equilateral lattice's numbers:

Topology (all ``int64``)
    ``bonds (nb, 2)`` every edge once; ``triangles (nt, 3)`` counter-clockwise seen from +z;
    ``hinges (nh, 4)`` ``(i, j, k, l)`` for each edge ``j-k`` shared by two *sheet* triangles
    ``(i, j, k)`` and ``(l, k, j)``; ``edge_ring (ne,)`` the sheet particles with a liquid
    neighbour. Masks ``is_sheet (N,)``, ``bond_is_sheet (nb,)``, ``triangle_is_sheet (nt,)``.

Reference geometry (the flat state; lengths in ``a``, areas in ``a^2``)
    ``rest_length (nb,)`` — each bond's length;
    ``bond_cot (nb,)`` — ``(cot alpha + cot beta) / 2`` over the (one or two) triangles beside
    the bond, ``alpha``, ``beta`` the angles opposite it: the weight of the cotangent Dirichlet
    energy ``(1/2) int |grad X|^2 = sum_b (bond_cot_b / 2) |x_i - x_j|^2`` (1/sqrt 3 on the
    lattice, the paper's spring constant in units of gamma);
    ``triangle_area (nt,)``; ``triangle_cot (nt, 3)`` — the cotangent of the angle at each
    vertex;
    ``vertex_area (N,)`` — a third of the areas of the triangles around the vertex (lumped
    mass; sqrt(3)/2 on the lattice);
    ``hinge_weight (nh,)`` — ``|e|^2 / (A_1 + A_2)`` of each hinge (Grinspun et al. 2003), so
    that the bending energy ``B sum_h w_h (1 - n_1 . n_2)`` is Seung–Nelson's
    ``(2/sqrt 3) B`` per hinge on the lattice;
    ``local_spacing (N,)`` — the mean length of the bonds at each vertex.

The lattice fills these from its exact constants (so its results are those of the equilateral
formulas to the last bit); any other mesh computes them from its positions
(:meth:`Mesh.from_triangles`). ``uniform`` says which: the fused stencil kernels
(:mod:`mdfilm.forces.stencil`) run only on a uniform lattice.

The box is periodic in x and y for every builder (the graded mesh triangulates the same torus),
so the minimum-image kernels serve both.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .units import SQRT3


@dataclass(frozen=True)
class Mesh:
    """A periodic triangulated surface in reduced units (lengths in ``a``).

    See the module docstring for every array's meaning, shape and units.
    """

    positions: np.ndarray
    box: np.ndarray
    is_sheet: np.ndarray
    bonds: np.ndarray
    bond_is_sheet: np.ndarray
    triangles: np.ndarray
    triangle_is_sheet: np.ndarray
    hinges: np.ndarray
    edge_ring: np.ndarray
    rest_length: np.ndarray
    bond_cot: np.ndarray
    triangle_area: np.ndarray
    triangle_cot: np.ndarray
    vertex_area: np.ndarray
    hinge_weight: np.ndarray
    local_spacing: np.ndarray
    film_radius: float = field(default=0.0)
    #: "lattice" or "graded" (the builder); ``uniform`` is True for the lattice only
    kind: str = field(default="mesh")
    uniform: bool = field(default=False)

    # ------------------------------------------------------------------ sizes and views
    @property
    def n(self) -> int:
        return self.positions.shape[0]

    @property
    def n_sheet(self) -> int:
        return int(self.is_sheet.sum())

    @property
    def sheet_bonds(self) -> np.ndarray:
        return self.bonds[self.bond_is_sheet]

    @property
    def liquid_bonds(self) -> np.ndarray:
        return self.bonds[~self.bond_is_sheet]

    @property
    def sheet_triangles(self) -> np.ndarray:
        return self.triangles[self.triangle_is_sheet]

    @property
    def centre_index(self) -> int:
        """Index of the particle nearest the origin (on the indenter's axis)."""
        return int(np.argmin(self.positions[:, 0] ** 2 + self.positions[:, 1] ** 2))

    @property
    def min_spacing(self) -> float:
        """Shortest reference bond (``a``)."""
        return float(self.rest_length.min()) if len(self.rest_length) else 1.0

    def spacing_near(self, radius: float) -> float:
        """Mean bond length (``a``) of the vertices within ``radius`` of the axis (at least the
        one nearest it): the element size the probe sees."""
        r2 = self.positions[:, 0] ** 2 + self.positions[:, 1] ** 2
        near = r2 <= radius * radius
        if not near.any():
            near = np.zeros(self.n, bool)
            near[self.centre_index] = True
        return float(self.local_spacing[near].mean())

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_triangles(cls, positions, box, triangles, is_sheet, *, film_radius=0.0,
                       kind="mesh") -> "Mesh":
        """A mesh from flat positions (N, 2 or 3), the periodic box (2,), counter-clockwise
        triangles (nt, 3) and the sheet mask (N,); every other array derived here."""
        pos = np.zeros((len(positions), 3))
        pos[:, : np.shape(positions)[1]] = positions
        box = np.asarray(box, float)
        tris = np.ascontiguousarray(triangles, dtype=np.int64)
        is_sheet = np.asarray(is_sheet, bool)
        bonds = unique_edges(tris)
        topo = topology(pos, tris, bonds, is_sheet)
        geo = reference_geometry(pos, box, tris, bonds, topo["hinges"])
        return cls(positions=pos, box=box, is_sheet=is_sheet, bonds=bonds, triangles=tris,
                   film_radius=float(film_radius), kind=kind, uniform=False, **topo, **geo)


# ---------------------------------------------------------------------------------------------
# topology
# ---------------------------------------------------------------------------------------------

def unique_edges(triangles: np.ndarray) -> np.ndarray:
    """(nb, 2) int64: each edge of ``triangles`` once, as (min, max), sorted."""
    t = np.asarray(triangles, np.int64)
    e = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    e.sort(axis=1)
    return np.unique(e, axis=0).astype(np.int64)


def topology(pos, triangles, bonds, is_sheet) -> dict:
    """Masks, hinges and the edge ring of a triangulation (see the module docstring)."""
    bond_is_sheet = is_sheet[bonds[:, 0]] & is_sheet[bonds[:, 1]]
    triangle_is_sheet = is_sheet[triangles].all(axis=1)
    hinges = hinges_of(triangles, triangle_is_sheet)
    mixed = is_sheet[bonds[:, 0]] != is_sheet[bonds[:, 1]]
    liquid_neighbour = np.zeros(len(pos), dtype=bool)
    liquid_neighbour[bonds[mixed].ravel()] = True
    edge_ring = np.flatnonzero(is_sheet & liquid_neighbour).astype(np.int64)
    return {"bond_is_sheet": bond_is_sheet, "triangle_is_sheet": triangle_is_sheet,
            "hinges": hinges, "edge_ring": edge_ring}


def hinges_of(triangles: np.ndarray, triangle_is_sheet: np.ndarray) -> np.ndarray:
    """Pairs of sheet triangles sharing an edge, as ``(i, j, k, l)`` (see the module
    docstring): triangle ``(i, j, k)`` holds the edge as ``j -> k``, its neighbour as
    ``k -> j`` with opposite vertex ``l``."""
    tris = triangles[triangle_is_sheet]
    if len(tris) == 0:
        return np.zeros((0, 4), dtype=np.int64)
    # For each directed edge (u -> v) of a CCW triangle, the opposite vertex. The neighbour
    # across that edge traverses it as (v -> u).
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    starts = np.concatenate([a, b, c])
    ends = np.concatenate([b, c, a])
    opp = np.concatenate([c, a, b])
    n = int(triangles.max()) + 1
    key = starts * n + ends
    order = np.argsort(key)
    skey = key[order]
    rev = ends * n + starts
    at = np.minimum(np.searchsorted(skey, rev), len(skey) - 1)
    found = skey[at] == rev
    keep = found & (starts < ends)  # each shared edge once
    return np.stack([opp[keep], starts[keep], ends[keep], opp[order[at[keep]]]],
                    1).astype(np.int64)


# ---------------------------------------------------------------------------------------------
# reference geometry
# ---------------------------------------------------------------------------------------------

def _min_image(d, box):
    d = d.copy()
    d[..., :2] -= box * np.round(d[..., :2] / box)
    return d


def triangle_geometry(pos, box, triangles):
    """(area (nt,), cot (nt, 3)) of flat triangles: signed area (positive counter-clockwise)
    and the cotangent of the angle at each vertex (minimum image)."""
    X = np.asarray(pos, float)[:, :2]
    p0, p1, p2 = (X[triangles[:, q]] for q in range(3))
    e01 = _min_image(p1 - p0, box)
    e02 = _min_image(p2 - p0, box)
    e12 = e02 - e01
    cr = e01[:, 0] * e02[:, 1] - e01[:, 1] * e02[:, 0]  # 2 A
    area = 0.5 * cr
    with np.errstate(divide="ignore", invalid="ignore"):
        cot0 = np.einsum("ij,ij->i", e01, e02) / cr
        cot1 = np.einsum("ij,ij->i", -e01, e12) / cr
        cot2 = np.einsum("ij,ij->i", -e02, -e12) / cr
    return area, np.stack([cot0, cot1, cot2], 1)


def reference_geometry(pos, box, triangles, bonds, hinges) -> dict:
    """The reference arrays of :class:`Mesh` from flat positions (see the module docstring).
    Raises ValueError on a degenerate or clockwise triangle."""
    n = len(pos)
    area, cot = triangle_geometry(pos, box, triangles)
    if len(area) and area.min() <= 0:
        raise ValueError("mesh: a reference triangle is degenerate or clockwise")
    d = _min_image(pos[bonds[:, 1]] - pos[bonds[:, 0]], box)
    rest = np.sqrt((d * d).sum(axis=1))
    # cotangent weight per bond: each triangle adds cot(angle opposite) / 2 to its three edges
    nb = len(bonds)
    bond_index = bond_lookup(bonds, n)
    bond_cot = np.zeros(nb)
    for (u, v), w in (((1, 2), 0), ((2, 0), 1), ((0, 1), 2)):
        np.add.at(bond_cot, bond_index(triangles[:, u], triangles[:, v]), 0.5 * cot[:, w])
    vertex_area = np.zeros(n)
    for q in range(3):
        np.add.at(vertex_area, triangles[:, q], area / 3.0)
    # hinge weights |e|^2 / (A1 + A2): the two triangles of hinge (i, j, k, l)
    if len(hinges):
        tk = _triangle_index(triangles, n)
        a1 = area[tk(hinges[:, 0], hinges[:, 1], hinges[:, 2])]
        a2 = area[tk(hinges[:, 3], hinges[:, 2], hinges[:, 1])]
        e = _min_image(pos[hinges[:, 2]] - pos[hinges[:, 1]], box)
        hinge_weight = (e * e).sum(axis=1) / (a1 + a2)
    else:
        hinge_weight = np.zeros(0)
    deg = np.bincount(bonds.ravel(), minlength=n)
    ssum = np.bincount(bonds.ravel(), weights=np.repeat(rest, 2), minlength=n)
    local = np.where(deg > 0, ssum / np.maximum(deg, 1), 1.0)
    return {"rest_length": rest, "bond_cot": bond_cot, "triangle_area": area,
            "triangle_cot": cot, "vertex_area": vertex_area, "hinge_weight": hinge_weight,
            "local_spacing": local}


def bond_lookup(bonds: np.ndarray, n: int):
    """A function (u, v) -> index in ``bonds`` (nb, 2) of the bond joining ``u`` and ``v``
    (arrays, either order; ``n`` the particle count)."""
    key = np.minimum(bonds[:, 0], bonds[:, 1]) * n + np.maximum(bonds[:, 0], bonds[:, 1])
    order = np.argsort(key)
    skey = key[order]

    def find(u, v):
        return order[np.searchsorted(skey, np.minimum(u, v) * n + np.maximum(u, v))]

    return find


def _triangle_index(triangles, n):
    """A function (i, j, k) -> index of the triangle listing the vertices in that cyclic
    order (every rotation of each triangle is indexed)."""
    t = np.asarray(triangles, np.int64)
    keys, idx = [], []
    for r in range(3):
        rt = np.roll(t, -r, axis=1)
        keys.append((rt[:, 0] * n + rt[:, 1]) * n + rt[:, 2])
        idx.append(np.arange(len(t)))
    keys = np.concatenate(keys)
    idx = np.concatenate(idx)
    order = np.argsort(keys)
    sk = keys[order]

    def find(i, j, k):
        q = (np.asarray(i) * n + j) * n + k
        at = np.searchsorted(sk, q)
        if np.any(at >= len(sk)) or np.any(sk[np.minimum(at, len(sk) - 1)] != q):
            raise ValueError("mesh: a hinge's triangle is missing")
        return idx[order[at]]

    return find


def lattice_reference(n: int, bonds, triangles, hinges) -> dict:
    """The reference arrays of the equilateral lattice from its exact constants (``a = 1``):
    the same numbers as the equilateral formulas, to the last bit."""
    nb, nt, nh = len(bonds), len(triangles), len(hinges)
    return {"rest_length": np.ones(nb), "bond_cot": np.full(nb, 1.0 / SQRT3),
            "triangle_area": np.full(nt, SQRT3 / 4.0),
            "triangle_cot": np.full((nt, 3), 1.0 / SQRT3),
            "vertex_area": np.full(n, SQRT3 / 2.0), "hinge_weight": np.full(nh, 2.0 / SQRT3),
            "local_spacing": np.ones(n)}


# ---------------------------------------------------------------------------------------------
# the graded mesh of a config
# ---------------------------------------------------------------------------------------------

def graded_sizes(cfg) -> dict:
    """The graded mesh's sizes for a config, SI (m): ``min_spacing`` (at the probe; auto: half
    the indenter radius, at most ``film_spacing``), ``film_spacing`` (auto: half
    ``domain.spacing``, the issue's l_c/4 in the film against l_c/2 in the bath),
    ``spacing`` (the bath's far field), ``edge_band`` (the width inside the film's edge kept
    at one size; auto: 1.5 x the geometric model's retraction R - W at the deepest depth, at
    least four film spacings, at most 0.9 R) and ``grading``."""
    d, R = cfg.domain, cfg.film.radius
    film = d.spacing / 2.0 if d.film_spacing == "auto" else float(d.film_spacing)
    if d.min_spacing == "auto":
        hmin = min(film, cfg.indenter.radius / 2.0)
    else:
        hmin = float(d.min_spacing)
    if d.edge_band == "auto":
        from .theory import geometric_model

        try:
            W = float(geometric_model(np.array([cfg.indenter.depth]), cfg.scales).edge_radius[0])
            retraction = max(R - W, 0.0)
        except Exception:  # the model has no solution this deep: keep the floor
            retraction = 0.0
        band = min(max(1.5 * retraction, 4.0 * film), 0.9 * R)
    else:
        band = float(d.edge_band)
    return {"min_spacing": hmin, "film_spacing": film, "spacing": float(d.spacing),
            "edge_band": band, "grading": float(d.grading)}


def _size_field(cfg, unit: float = 1.0):
    """(h(r), R, sizes) of a config's graded mesh in units of ``unit`` (m):
    :func:`mdfilm.meshing.graded_size_field` with the band of :func:`graded_sizes` on the
    inside of the edge and two edge elements outside it."""
    from .meshing import graded_size_field

    h = {k: (v / unit if k != "grading" else v) for k, v in graded_sizes(cfg).items()}
    R = cfg.film.radius / unit
    probe = graded_size_field(R, h["min_spacing"], h["spacing"], growth=h["grading"],
                              film_spacing=h["film_spacing"])
    edge = float(probe(np.array([R - h["edge_band"]]))[0])
    band = (R - h["edge_band"], R + 2.0 * edge)
    field = graded_size_field(R, h["min_spacing"], h["spacing"], growth=h["grading"],
                              film_spacing=h["film_spacing"], edge_band=band, edge_spacing=edge)
    return field, R, h, band, edge


def graded_node_estimate(cfg) -> int:
    """Nodes of a config's graded mesh, from its size field without building it:
    ``int dA / (sqrt(3)/2 h^2)`` over the box (equilateral elements of the local size)."""
    field, R, h, _, _ = _size_field(cfg)
    W = cfg.domain.half_width
    r = np.linspace(0.0, W, 4001)
    dens = 2.0 / (SQRT3 * np.asarray(field(r), float) ** 2)
    trap = getattr(np, "trapezoid", None) or np.trapz  # numpy < 2 has only trapz
    inner = float(trap(2.0 * np.pi * r * dens, r))
    corners = (4.0 - np.pi) * W * W * 2.0 / (SQRT3 * h["spacing"] ** 2)
    return int(round(inner + corners))


def mesh_for_config(cfg):
    """The scene's mesh (reduced units, lengths in ``domain.spacing``): the uniform lattice,
    or the graded periodic mesh of :func:`graded_sizes` (:mod:`mdfilm.meshing`)."""
    from .lattice import lattice_for_domain

    d = cfg.domain
    if d.mesh != "graded":
        return lattice_for_domain(d.half_width, d.spacing, cfg.film.radius)
    from .meshing import graded_periodic_mesh

    a = d.spacing
    _, R, h, band, edge = _size_field(cfg, a)
    xy, tris, box = graded_periodic_mesh(
        d.half_width / a, R, h["min_spacing"], h["spacing"], growth=h["grading"],
        edge_band=band, edge_spacing=edge, film_spacing=h["film_spacing"])
    r2 = xy[:, 0] ** 2 + xy[:, 1] ** 2
    is_sheet = r2 <= (R * (1.0 + 1e-9)) ** 2
    return Mesh.from_triangles(xy, box, tris, is_sheet, film_radius=R, kind="graded")


def graded_disc_mesh(half_width: float, film_radius: float, sizes: dict, *, growth: float,
                     edge_band: tuple[float, float], refine: float = 1.0) -> Mesh:
    """A graded :class:`Mesh` straight from sizes (any length unit, e.g. ``a``), for studies
    and tests that build meshes without a config: ``sizes`` holds ``min_spacing``,
    ``film_spacing``, ``spacing`` and ``edge_spacing``; ``refine`` scales every size and the
    grading slope ``growth - 1`` together, so ``refine = 0.5`` is the same size field halved
    everywhere (a mesh-convergence pair)."""
    from .meshing import graded_periodic_mesh, sheet_mask

    s = {k: v * refine for k, v in sizes.items()}
    xy, tri, box = graded_periodic_mesh(half_width, film_radius, s["min_spacing"], s["spacing"],
                                        growth=1.0 + (growth - 1.0) * refine,
                                        edge_band=edge_band, edge_spacing=s["edge_spacing"],
                                        film_spacing=s["film_spacing"])
    return Mesh.from_triangles(xy, box, tri, sheet_mask(xy, film_radius),
                               film_radius=film_radius, kind="graded")
