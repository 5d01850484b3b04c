"""Export frames for ParaView (VTK ``.vtu`` + ``.pvd`` series) and OVITO (extended XYZ).

VTK: one unstructured-grid file per frame (written with meshio) holding the lattice triangles
and the point data ``height`` (m), ``sigma_rr``, ``sigma_tt`` (N/m) and ``sheet`` (1 sheet,
0 liquid), plus the cell data ``sheet`` per triangle; and a ``.pvd`` collection listing the
frames with their depth (m) as the time value, so ParaView's time slider runs over depth.
Triangles that straddle the periodic boundary (the lattice is periodic in x and y) would be
drawn across the whole box, so they are left out; positions are written as stored (m).

Extended XYZ (hand-written, one multi-frame file): per frame a count line and a comment line
``Lattice="Lx 0 0 0 Ly 0 0 0 Lz" Properties=species:S:1:pos:R:3:radius:R:1:height:R:1:
sigma_rr:R:1:sigma_tt:R:1:sheet:I:1 pbc="T T F" depth=... force=... step=...``, then one line
per particle; lengths in m, stresses in N/m. ``radius`` (a/2) lets OVITO draw particles at a
sensible size without changing its defaults. The species are placeholder element symbols,
``C`` for the sheet and ``O`` for the liquid surface (ASE and OVITO need real elements;
nothing chemical is meant), and the ``sheet`` column says the same (1/0).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

__all__ = ["periodic_safe_triangles", "write_vtu", "write_pvd", "write_extxyz_frame",
           "FrameFields"]


@dataclass
class FrameFields:
    """Per-particle fields of one frame, SI."""

    index: int
    step: int
    depth: float
    force: float
    position: np.ndarray      # (N, 3) m
    height: np.ndarray        # (N,) m
    sigma_rr: np.ndarray      # (N,) N/m (NaN where undefined)
    sigma_tt: np.ndarray      # (N,) N/m
    sheet: np.ndarray         # (N,) int


def periodic_safe_triangles(pos: np.ndarray, box, triangles: np.ndarray) -> np.ndarray:
    """Boolean mask of the triangles whose edges need no periodic wrap (drawable as is)."""
    L = np.asarray(box, float)[:2]
    tri = np.asarray(triangles)
    ok = np.ones(len(tri), bool)
    for a, b in ((0, 1), (1, 2), (2, 0)):
        d = pos[tri[:, b], :2] - pos[tri[:, a], :2]
        ok &= np.all(np.abs(d) < 0.5 * L, axis=1)
    return ok


def write_vtu(path, fields: FrameFields, triangles: np.ndarray, box,
              triangle_is_sheet: np.ndarray | None = None) -> Path:
    """One frame as a ``.vtu`` file (meshio)."""
    import meshio

    path = Path(path)
    ok = periodic_safe_triangles(fields.position, box, triangles)
    tri = np.asarray(triangles, dtype=np.int64)[ok]
    cell_data = {}
    if triangle_is_sheet is not None:
        cell_data["sheet"] = [np.asarray(triangle_is_sheet, dtype=np.int32)[ok]]
    mesh = meshio.Mesh(
        points=np.asarray(fields.position, float),
        cells=[("triangle", tri)],
        point_data={
            "height": np.asarray(fields.height, float),
            "sigma_rr": np.nan_to_num(np.asarray(fields.sigma_rr, float), nan=0.0),
            "sigma_tt": np.nan_to_num(np.asarray(fields.sigma_tt, float), nan=0.0),
            "sheet": np.asarray(fields.sheet, dtype=np.int32),
        },
        cell_data=cell_data,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    meshio.write(path, mesh, file_format="vtu")
    return path


def write_pvd(path, entries) -> Path:
    """A ParaView collection: ``entries`` is a list of ``(time_value, file_name)``, the file
    names relative to the ``.pvd``'s folder."""
    path = Path(path)
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="0.1" byte_order="LittleEndian">',
             "  <Collection>"]
    for t, name in entries:
        lines.append(f'    <DataSet timestep="{float(t)!r}" group="" part="0" '
                     f'file={quoteattr(str(name))}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


#: Placeholder element symbols of the extended XYZ (ASE and OVITO need real ones; nothing
#: chemical is meant): C for the sheet (a film, as graphene), O for the liquid surface (water).
#: The ``sheet`` column (1/0) says the same without a convention.
SHEET_SPECIES, LIQUID_SPECIES = "C", "O"


def _num(x: float) -> str:
    x = float(x)
    return "0" if not np.isfinite(x) else f"{x:.9g}"


def write_extxyz_frame(fh, fields: FrameFields, box, z_edge: float, radius: float) -> None:
    """Append one frame to an open text file in extended XYZ."""
    Lx, Ly = float(box[0]), float(box[1])
    n = len(fields.position)
    fh.write(f"{n}\n")
    fh.write(f'Lattice="{Lx!r} 0 0 0 {Ly!r} 0 0 0 {float(z_edge)!r}" '
             "Properties=species:S:1:pos:R:3:radius:R:1:height:R:1:sigma_rr:R:1:"
             'sigma_tt:R:1:sheet:I:1 pbc="T T F" '
             f"depth={fields.depth!r} force={fields.force!r} step={fields.step} "
             f'frame={fields.index} units="m, N/m"\n')
    p = fields.position
    sp = np.where(np.asarray(fields.sheet) == 1, SHEET_SPECIES, LIQUID_SPECIES)
    for i in range(n):
        fh.write(f"{sp[i]} {p[i, 0]:.9g} {p[i, 1]:.9g} {p[i, 2]:.9g} {radius:.6g} "
                 f"{fields.height[i]:.9g} {_num(fields.sigma_rr[i])} "
                 f"{_num(fields.sigma_tt[i])} {int(fields.sheet[i])}\n")
