"""The trajectory file, ``trajectory.h5``: H5MD 1.1 (https://nongnu.org/h5md/).

Layout (``{step, time, value}`` is an H5MD time-dependent element: ``step`` int64 [T],
``time`` float64 [T], ``value`` [T, ...])::

    h5md/                      version = [1, 1]
        author/                name
        creator/               name = "mdfilm", version
        modules/units/         version = [1, 0], system = "SI"
    particles/trajectory/      all particles in one group (MDAnalysis reads the first group)
        box/                   dimension = 3, boundary = ["periodic", "periodic", "none"]
            edges/             {step, time, value [T, 3]} in nm: (Lx, Ly, nominal z edge)
        position/              {step, time, value [T, N, 3]} float64, in nm
        velocity/              {step, time, value [T, N, 3]} in nm per reduced time unit
                               (dynamic mode only)
        species                [N] int32: 1 = sheet, 0 = liquid surface (time-independent)
    observables/               one element per frame, the same rows as the frames:
        depth, force, e_<term>, volume, edge_radius     {step, time, value [T]} (m, N, J, m^3, m)
    connectivity/              int64 index arrays, particles_group -> /particles/trajectory
        bonds [nb, 2]          sheet-sheet bonds (stretch)
        liquid_bonds [nl, 2]   every bond with a liquid end (liquid springs)
        triangles [nt, 3]      every lattice triangle, counter-clockwise from +z
        hinges [nh, 4]         (i, j, k, l): edge j-k shared by sheet triangles ijk and lkj
    parameters/                config_toml (the full resolved config, a string), config/
                               (the same flattened as attributes "table.key"), versions/,
                               units/, terms/ (ON/off and why), numerics/ (dt, omega_max, ...)
    mdfilm/
        force_curve/<column>   every record (force.csv's columns, possibly more often than
                               the frames), [R] each, with a ``unit`` attribute
        flat_position [N, 3]   the lattice (m)
        relaxed_position [N,3] the relaxed flat start, after the seeded imperfection (m);
                               NaN until the relaxation is done

Frames are written every ``output.trajectory_every`` records, starting with the first, and
always for the last record. ``time`` is reduced time (dynamic mode) or the cumulative
relaxation count (quasi-static mode), as in ``force.csv``.

Units (H5MD 1.1 units module, system "SI"; every ``unit`` attribute a scalar variable-length
ASCII string, as the module asks). The ``particles/`` group -- what molecular-dynamics tools
read -- is in **nanometres** (``unit = "nm"``, a unit MDAnalysis and the other H5MD readers
know; a mm-scale film is ~1e6 nm, stored as float64): its ``value`` datasets also carry
``mdfilm_si_factor = 1e-9`` (metres per stored unit: SI = value x factor; mdfilm's own readers
divide by 1e9). Everything else is SI as in ``force.csv`` ("m", "N", "J", "m+3"; dimensionless
columns "1"). No ``time`` dataset carries a ``unit``: the model's time is dimensionless (the
reduced time t/tau of a fictitious dynamics, or a count of relaxation iterations), and the
units module puts ``unit`` only on data with a physical dimension; each ``time`` has an
``mdfilm_unit`` attribute naming which it is. For the same reason the velocities (nm per
reduced time unit) carry no ``unit`` (MDAnalysis's table has no length-only velocity unit),
only ``mdfilm_unit`` and ``mdfilm_si_factor``.

The stock MDAnalysis H5MD reader opens the file (``convert_units=False``: there is no time
unit to convert; positions in nm; each frame's observables in ``ts.data``)::

    import MDAnalysis as mda
    u = mda.Universe("run/trajectory.h5", format="H5MD", topology_format="MINIMAL",
                     n_atoms=N, convert_units=False)

(``format="H5MD"`` because MDAnalysis picks its H5MD reader by the extension ``.h5md`` only;
``n_atoms`` because MDAnalysis has no H5MD topology parser; ``mda.Universe("data.lammps",
path, topology_format="DATA", format="H5MD", convert_units=False)`` takes the topology, bonds
and all, from the data file ``mdfilm export-lammps`` writes for the same scene instead.)
:func:`mdanalysis_universe` is that call in one line, ``N`` read from the file.

The file is written with HDF5's SWMR mode (``libver="latest"``; all datasets created first,
then appended and flushed frame by frame), so a run killed mid-way leaves a readable
``trajectory.h5.partial``: open it with ``h5py.File(path, "r", swmr=True)`` (a plain ``"r"``
open refuses a file that was not closed).
"""
from __future__ import annotations

import getpass
from pathlib import Path
from typing import Mapping, Sequence

import h5py
import numpy as np

from .runfiles import column_unit

H5MD_VERSION = (1, 1)
GROUP = "particles/trajectory"

#: Observables written at the frame cadence (besides ``e_<term>``).
FRAME_OBSERVABLES = ("depth", "force")
FRAME_OBSERVABLES_AFTER = ("volume", "edge_radius")

#: H5MD unit strings of the SI columns (H5MD 1.1 units module, system "SI": a unit symbol and
#: a signed power, "m+3"); "1": dimensionless (a numeric factor alone)
H5MD_UNIT = {"m": "m", "N": "N", "J": "J", "m^3": "m+3", "1": "1", "": None}
#: The unit of every ``time`` dataset: none (the model's time is dimensionless: the reduced
#: time t/tau of a fictitious dynamics, or a count of relaxation iterations; MDAnalysis
#: rejects "1"); its ``mdfilm_unit`` attribute says which it is.
TIME_UNIT = None

#: The length unit of the ``particles/`` group (positions, box edges; velocities per tau): one
#: MDAnalysis knows. A stored value is ``metres * LENGTH_PER_M``; ``mdfilm_si_factor`` (m per
#: stored unit) is written next to it.
LENGTH_UNIT = "nm"
LENGTH_PER_M = 1e9  # exact in float64: the conversions are one correctly rounded * or /
LENGTH_SI_FACTOR = 1e-9

#: Length units mdfilm's readers accept on ``particles/`` (stored units per metre): "nm" now,
#: "m" (or no ``unit`` at all) in files written before the group moved to nm.
_PER_M = {"nm": LENGTH_PER_M, "m": 1.0, None: 1.0}


def _ascii(s: str) -> np.bytes_:
    """A fixed-length ASCII string (what H5MD asks for its string attributes)."""
    return np.bytes_(str(s).encode("ascii", "replace"))


def _attr_value(v):
    if v is None:
        return "none"
    if isinstance(v, (bool, np.bool_)):
        return np.bool_(v)
    if isinstance(v, (int, np.integer)):
        return np.int64(v)
    if isinstance(v, (float, np.floating)):
        return np.float64(v)
    if isinstance(v, (list, tuple)):
        if all(isinstance(x, str) for x in v):
            return np.array([str(x) for x in v], dtype=h5py.string_dtype())
        return np.asarray(v)
    return v if isinstance(v, (str, np.ndarray)) else str(v)


def _vl_ascii(obj, name: str, value: str) -> None:
    """A scalar variable-length ASCII string attribute (what the H5MD units module asks for
    ``unit`` and ``system``; h5py reads it back as ``str``)."""
    obj.attrs.create(name, str(value), dtype=h5py.string_dtype("ascii"))


def _set_unit(ds, unit: str | None) -> None:
    u = H5MD_UNIT.get(unit, unit)
    if u:
        _vl_ascii(ds, "unit", u)


def _unit_of(ds) -> str | None:
    u = ds.attrs.get("unit")
    if isinstance(u, (bytes, np.bytes_)):
        u = u.decode("ascii")
    return None if u is None else str(u)


def length_per_m(ds) -> float:
    """Stored units per metre of a ``particles/`` length dataset (position, box edges,
    velocity), from its ``unit`` attribute: 1e9 for "nm", 1 for "m" or no unit (files written
    before the group moved to nm)."""
    u = _unit_of(ds)
    if u is None and "mdfilm_si_factor" in ds.attrs:  # the velocities: no H5MD unit
        u = {LENGTH_SI_FACTOR: LENGTH_UNIT, 1.0: "m"}.get(float(ds.attrs["mdfilm_si_factor"]),
                                                         f"{ds.attrs['mdfilm_si_factor']} m")
    try:
        return _PER_M[u]
    except KeyError:
        raise ValueError(f"{ds.file.filename}: {ds.name} has unit {u!r}, not a length unit "
                         f"mdfilm reads ({', '.join(k for k in _PER_M if k)})") from None


def to_si(ds, values) -> np.ndarray:
    """``values`` read from the ``particles/`` length dataset ``ds``, in m (float64). "nm"
    values are divided by 1e9: within 1 ulp of the metres the run computed."""
    k = length_per_m(ds)
    v = np.asarray(values, dtype=np.float64)
    return v if k == 1.0 else v / k


def write_tree(group: h5py.Group, tree: Mapping) -> None:
    """Mappings become subgroups whose scalar entries are attributes; strings and arrays at
    the top of ``tree`` become datasets."""
    for k, v in tree.items():
        if isinstance(v, Mapping):
            g = group.require_group(k)
            for kk, vv in v.items():
                if isinstance(vv, Mapping):
                    write_tree(g.require_group(kk), {a: b for a, b in vv.items()})
                else:
                    g.attrs[kk] = _attr_value(vv)
        elif isinstance(v, str):
            group.create_dataset(k, data=v, dtype=h5py.string_dtype())
        else:
            arr = np.asarray(v)
            if arr.dtype.kind in "UO":
                group.create_dataset(k, data=arr.astype(object), dtype=h5py.string_dtype())
            else:
                group.create_dataset(k, data=arr)


class TrajectoryWriter:
    """Writes ``trajectory.h5`` (normally to ``trajectory.h5.partial``) in SWMR mode.

    Parameters
    ----------
    path : path
        File to create (truncated).
    flat_positions : (N, 3) float64
        The lattice, in m.
    box : (2,) float64
        Periodic lengths ``(Lx, Ly)`` in m.
    z_edge : float
        Nominal z edge of the box (m); the z boundary is ``none``.
    species : (N,) int
        1 sheet, 0 liquid.
    connectivity : dict name -> int array
    columns : list of str
        The ``force.csv`` columns (stored under ``mdfilm/force_curve``).
    energy_columns : list of str
        The ``e_<term>`` columns (also observables).
    parameters : mapping
        Written under ``parameters/`` with :func:`write_tree`.
    velocity : bool
        Also store velocities (dynamic mode).
    time_unit : str
        Description of ``time`` (reduced time or relaxation count).
    creator_version : str
    prefill : (path, n_records, n_frames), optional
        Copy the first records and frames from an earlier (possibly killed) file before
        starting: this is how a resumed run truncates its ``.partial`` trajectory.
    """

    def __init__(self, path, *, flat_positions, box, z_edge, species, connectivity: Mapping,
                 columns: Sequence[str], energy_columns: Sequence[str], parameters: Mapping,
                 velocity: bool, time_unit: str, creator_version: str, prefill=None):
        self.path = Path(path)
        pos0 = np.asarray(flat_positions, dtype=np.float64)
        n = pos0.shape[0]
        self.n = n
        self.columns = list(columns)
        self.frame_obs = list(FRAME_OBSERVABLES) + list(energy_columns) + list(
            FRAME_OBSERVABLES_AFTER)
        self.velocity = bool(velocity)
        self.edges = np.array([box[0], box[1], z_edge], dtype=np.float64) * LENGTH_PER_M
        f = h5py.File(self.path, "w", libver="latest")
        self.f = f
        try:
            self._create(pos0, species, connectivity, parameters, time_unit, creator_version)
            self.n_frames = 0
            self.n_records = 0
            if prefill is not None:
                self._prefill(*prefill)
            f.swmr_mode = True
            f.flush()
        except BaseException:
            f.close()
            raise

    # ------------------------------------------------------------------ layout
    def _element(self, parent: h5py.Group, name: str, shape: tuple, dtype="f8",
                 unit: str | None = None, time_unit: str = "", chunk_rows: int | None = None,
                 si_factor: float | None = None):
        g = parent.create_group(name)
        g.create_dataset("step", shape=(0,), maxshape=(None,), chunks=(1024,), dtype="i8")
        t = g.create_dataset("time", shape=(0,), maxshape=(None,), chunks=(1024,), dtype="f8")
        _set_unit(t, TIME_UNIT)
        t.attrs["mdfilm_unit"] = time_unit
        rows = chunk_rows if chunk_rows is not None else (1 if shape else 1024)
        v = g.create_dataset("value", shape=(0,) + shape, maxshape=(None,) + shape,
                             chunks=(rows,) + shape, dtype=dtype)
        _set_unit(v, unit)
        if si_factor is not None:
            v.attrs["mdfilm_si_factor"] = np.float64(si_factor)
        return g

    def _create(self, pos0, species, connectivity, parameters, time_unit, creator_version):
        f = self.f
        n = self.n
        h = f.create_group("h5md")
        h.attrs["version"] = np.array(H5MD_VERSION, dtype=np.int32)
        try:
            user = getpass.getuser()
        except Exception:  # pragma: no cover - no user name in the environment
            user = "unknown"
        h.create_group("author").attrs["name"] = _ascii(user)
        c = h.create_group("creator")
        c.attrs["name"] = _ascii("mdfilm")
        c.attrs["version"] = _ascii(creator_version)
        um = h.create_group("modules").create_group("units")
        um.attrs["version"] = np.array([1, 0], dtype=np.int32)
        _vl_ascii(um, "system", "SI")

        p = f.create_group(GROUP)
        box = p.create_group("box")
        box.attrs["dimension"] = np.int32(3)
        box.attrs["boundary"] = np.array([b"periodic", b"periodic", b"none"], dtype="S8")
        L, k = LENGTH_UNIT, LENGTH_SI_FACTOR
        e = self._element(box, "edges", (3,), unit=L, time_unit=time_unit, chunk_rows=256,
                          si_factor=k)
        e["value"].attrs["mdfilm_note"] = "z edge is nominal: 2 (max depth + indenter radius)"
        self._element(p, "position", (n, 3), unit=L, time_unit=time_unit, si_factor=k)
        if self.velocity:
            # nm per unit of the (dimensionless) reduced time: no H5MD unit MDAnalysis reads
            v = self._element(p, "velocity", (n, 3), unit=None, time_unit=time_unit,
                              si_factor=k)
            v["value"].attrs["mdfilm_unit"] = f"{L} per reduced time unit tau"
        sp = p.create_dataset("species", data=np.asarray(species, dtype=np.int32))
        sp.attrs["mdfilm_meaning"] = "1 = sheet (film), 0 = liquid surface"

        obs = f.create_group("observables")
        for name in self.frame_obs:
            self._element(obs, name, (), unit=column_unit(name), time_unit=time_unit)

        con = f.create_group("connectivity")
        for name, arr in connectivity.items():
            ds = con.create_dataset(name, data=np.asarray(arr, dtype=np.int64))
            ds.attrs["particles_group"] = p.ref

        write_tree(f.create_group("parameters"), parameters)

        m = f.create_group("mdfilm")
        fc = m.create_group("force_curve")
        fc.attrs["mdfilm_note"] = ("every record, as force.csv; observables/ holds the rows "
                                   "at the trajectory frames only")
        for col in self.columns:
            if col == "phase":
                ds = fc.create_dataset(col, shape=(0,), maxshape=(None,), chunks=(1024,),
                                       dtype="S8")
            else:
                dt = "i8" if col in ("step", "converged", "n_iter") else "f8"
                ds = fc.create_dataset(col, shape=(0,), maxshape=(None,), chunks=(1024,),
                                       dtype=dt)
                if col == "time":
                    _set_unit(ds, TIME_UNIT)
                    ds.attrs["mdfilm_unit"] = time_unit
                else:
                    _set_unit(ds, column_unit(col))
        flat = m.create_dataset("flat_position", data=pos0)
        _set_unit(flat, "m")
        rel = m.create_dataset("relaxed_position", shape=(n, 3), dtype="f8",
                               fillvalue=np.nan)
        _set_unit(rel, "m")

    def _frame_elements(self):
        els = [f"{GROUP}/box/edges", f"{GROUP}/position"]
        if self.velocity:
            els.append(f"{GROUP}/velocity")
        els += [f"observables/{o}" for o in self.frame_obs]
        return els

    def _prefill(self, old_path, n_records: int, n_frames: int) -> None:
        with h5py.File(old_path, "r", swmr=True) as old:
            for el in self._frame_elements():
                for d in ("step", "time", "value"):
                    src = old[f"{el}/{d}"]
                    dst = self.f[f"{el}/{d}"]
                    dst.resize(n_frames, axis=0)
                    if not n_frames:
                        continue
                    data = src[:n_frames]
                    if d == "value" and el.startswith(GROUP):
                        k = length_per_m(src)  # a file written before the move to nm
                        if k != LENGTH_PER_M:
                            data = to_si(src, data) * LENGTH_PER_M
                    dst[:n_frames] = data
            for col in self.columns:
                src = old[f"mdfilm/force_curve/{col}"]
                dst = self.f[f"mdfilm/force_curve/{col}"]
                dst.resize(n_records, axis=0)
                if n_records:
                    dst[:n_records] = src[:n_records]
            self.f["mdfilm/relaxed_position"][...] = old["mdfilm/relaxed_position"][...]
        self.n_frames = n_frames
        self.n_records = n_records

    # ------------------------------------------------------------------ appending
    @staticmethod
    def _append(ds, value) -> None:
        i = ds.shape[0]
        ds.resize(i + 1, axis=0)
        ds[i] = value

    def append_record(self, row: Mapping, flush: bool = True) -> None:
        """One ``force.csv`` row into ``mdfilm/force_curve``."""
        fc = self.f["mdfilm/force_curve"]
        for col in self.columns:
            v = row[col]
            self._append(fc[col], np.bytes_(str(v).encode()) if col == "phase" else v)
        self.n_records += 1
        if flush:
            self.f.flush()

    def append_frame(self, row: Mapping, positions_m: np.ndarray,
                     velocities: np.ndarray | None = None, flush: bool = True) -> None:
        """One frame: positions (m; stored in nm), the box, the observables at this record."""
        step, time = int(row["step"]), float(row["time"])
        f = self.f
        for el in self._frame_elements():
            self._append(f[f"{el}/step"], step)
            self._append(f[f"{el}/time"], time)
        self._append(f[f"{GROUP}/box/edges/value"], self.edges)
        self._append(f[f"{GROUP}/position/value"],
                     np.asarray(positions_m, dtype=np.float64) * LENGTH_PER_M)
        if self.velocity:
            vel = np.zeros((self.n, 3)) if velocities is None else velocities
            self._append(f[f"{GROUP}/velocity/value"],
                         np.asarray(vel, dtype=np.float64) * LENGTH_PER_M)
        for o in self.frame_obs:
            self._append(f[f"observables/{o}/value"], row[o])
        self.n_frames += 1
        if flush:
            f.flush()

    def set_relaxed(self, positions_m: np.ndarray) -> None:
        self.f["mdfilm/relaxed_position"][...] = positions_m
        self.f.flush()

    def close(self) -> None:
        if self.f.id.valid:
            self.f.flush()
            self.f.close()


def count_rows(path) -> tuple[int, int, int]:
    """``(n_particles, n_frames, n_records)`` of a (possibly partial) trajectory file."""
    with h5py.File(path, "r", swmr=True) as f:
        pv = f[f"{GROUP}/position/value"]
        n_frames = min(pv.shape[0], f[f"{GROUP}/position/step"].shape[0])
        fc = f["mdfilm/force_curve"]
        n_records = min(fc[c].shape[0] for c in fc)
        return pv.shape[1], n_frames, n_records


def read_trajectory(path, frames: slice | int | None = None) -> dict:
    """The main arrays of a trajectory file (SWMR-safe, so a ``.partial`` file works too).

    Returns a dict: ``position`` [T, N, 3] (or the selected frames) m, ``step``, ``time``,
    ``species``, ``box`` (Lx, Ly, z edge) m, ``observables`` name -> [T], ``force_curve``
    column -> [R], ``config_toml``, ``flat_position``, ``relaxed_position``, and in dynamic
    mode ``velocity`` (m per tau). Everything SI: the nm of ``particles/`` converted back.
    """
    sel = slice(None) if frames is None else frames
    with h5py.File(path, "r", swmr=True) as f:
        p = f[GROUP]
        out = {
            "position": to_si(p["position/value"], p["position/value"][sel]),
            "step": p["position/step"][sel],
            "time": p["position/time"][sel],
            "species": p["species"][...],
            "box": to_si(p["box/edges/value"], p["box/edges/value"][-1])
            if p["box/edges/value"].shape[0] else None,
            "observables": {k: f[f"observables/{k}/value"][...] for k in f["observables"]},
            "force_curve": {k: f[f"mdfilm/force_curve/{k}"][...]
                            for k in f["mdfilm/force_curve"]},
            "config_toml": f["parameters/config_toml"][()].decode()
            if isinstance(f["parameters/config_toml"][()], bytes)
            else str(f["parameters/config_toml"][()]),
            "flat_position": f["mdfilm/flat_position"][...],
            "relaxed_position": f["mdfilm/relaxed_position"][...],
        }
        if "velocity" in p:
            out["velocity"] = to_si(p["velocity/value"], p["velocity/value"][sel])
    return out


def mdanalysis_reader():
    """MDAnalysis's stock H5MD reader class (``MDAnalysis.coordinates.H5MD.H5MDReader``): it
    opens the file as it is. (Kept for code that called it when the file's SI units needed a
    subclass.)"""
    from MDAnalysis.coordinates.H5MD import H5MDReader

    return H5MDReader


def mdanalysis_universe(path, **kwargs):
    """An ``MDAnalysis.Universe`` of ``trajectory.h5`` in one line, with MDAnalysis's own H5MD
    reader (positions and box in nm, as stored; the observables of each frame, SI, in
    ``universe.trajectory.ts.data``)::

        u = mdfilm.io.h5md.mdanalysis_universe("run/trajectory.h5")

    It is ``MDAnalysis.Universe(path, format="H5MD", topology_format="MINIMAL", n_atoms=N,
    convert_units=False)``: ``format`` because MDAnalysis picks its H5MD reader by the
    extension ``.h5md`` only, ``n_atoms`` because it has no H5MD topology parser, and no unit
    conversion because the model's time has no unit. ``kwargs`` go to ``Universe``.
    """
    import MDAnalysis as mda
    from MDAnalysis.coordinates.H5MD import H5MDReader

    # (opened as MDAnalysis opens it, so that it may already hold the file open)
    n = H5MDReader.parse_n_atoms(str(path))
    kw = dict(format="H5MD", topology_format="MINIMAL", n_atoms=n, convert_units=False)
    kw.update(kwargs)
    return mda.Universe(str(path), **kw)


__all__ = ["GROUP", "H5MD_VERSION", "LENGTH_PER_M", "LENGTH_SI_FACTOR", "LENGTH_UNIT",
           "TrajectoryWriter", "count_rows", "length_per_m", "mdanalysis_reader",
           "mdanalysis_universe", "read_trajectory", "to_si", "write_tree"]
