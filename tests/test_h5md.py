"""``trajectory.h5``: H5MD 1.1 layout, consistency with ``force.csv``, and MDAnalysis's stock
H5MD reader.

Uses the shared run of the run-pipeline tests (tests/run_configs.py: 8 records, a frame every
3 records -> frames at records 0, 3, 6 and 7, the last). The ``particles/`` group is in nm
(``mdfilm_si_factor`` = 1e-9 m per stored unit), everything else SI."""
from __future__ import annotations

import tomllib
import warnings

import h5py
import numpy as np
import pytest

from mdfilm.config import parse_config
from mdfilm.io.h5md import (TrajectoryWriter, mdanalysis_reader, mdanalysis_universe,
                            read_trajectory)
from mdfilm.io.runfiles import read_force_csv
from mdfilm.run import frame_due, load_result

from run_configs import SHARED, finished_run, tiny_config

FRAME_RECORDS = [0, 3, 6, 7]
N, N_SHEET = 1840, 367


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    _, out, proc = finished_run(tmp_path_factory.getbasetemp())
    assert proc.returncode == 0, proc.stderr + proc.stdout
    return out


@pytest.fixture(scope="module")
def csv(run_dir):
    return read_force_csv(run_dir / "force.csv")


def _assert_vl_ascii(obj, name):
    """The attribute is a scalar variable-length ASCII string (H5MD units module)."""
    t = obj.attrs.get_id(name).get_type()
    assert isinstance(t, h5py.h5t.TypeStringID) and t.is_variable_str(), name
    assert t.get_cset() == h5py.h5t.CSET_ASCII, name
    assert obj.attrs.get_id(name).shape == (), name


def test_frame_rule():
    assert [k for k in range(8) if frame_due(k, 8, 3)] == FRAME_RECORDS
    assert [k for k in range(8) if frame_due(k, 8, 1)] == list(range(8))
    assert [k for k in range(3) if frame_due(k, 3, 10)] == [0, 2]


def test_h5md_layout(run_dir):
    with h5py.File(run_dir / "trajectory.h5", "r") as f:
        h = f["h5md"]
        assert list(h.attrs["version"]) == [1, 1]
        assert h["creator"].attrs["name"] == b"mdfilm"
        assert h["creator"].attrs["version"]
        assert "name" in h["author"].attrs
        p = f["particles/trajectory"]
        assert list(f["particles"]) == ["trajectory"]  # one group: MDAnalysis reads the first
        box = p["box"]
        assert box.attrs["dimension"] == 3
        assert [b.decode() for b in box.attrs["boundary"]] == ["periodic", "periodic", "none"]
        nf = len(FRAME_RECORDS)
        for el in ("box/edges", "position"):
            assert p[f"{el}/step"].shape == (nf,) and p[f"{el}/time"].shape == (nf,)
        assert p["box/edges/value"].shape == (nf, 3)
        assert p["position/value"].shape == (nf, N, 3)
        assert p["position/value"].dtype == np.float64
        assert p["position/value"].maxshape[0] is None and p["position/value"].chunks
        # H5MD units module: particles/ in nm (a length unit MDAnalysis knows), the SI factor
        # stated next to it; unit strings scalar variable-length ASCII (h5py: str)
        for el in ("box/edges", "position"):
            v = p[f"{el}/value"]
            assert v.attrs["unit"] == "nm" and v.attrs["mdfilm_si_factor"] == 1e-9
            _assert_vl_ascii(v, "unit")
            # the model's time is dimensionless: no unit (MDAnalysis rejects "1"), named
            assert "unit" not in p[f"{el}/time"].attrs
            assert p[f"{el}/time"].attrs["mdfilm_unit"] == "cumulative relaxation count"
        assert f["h5md/modules/units"].attrs["system"] == "SI"
        _assert_vl_ascii(f["h5md/modules/units"], "system")
        assert "velocity" not in p  # quasi-static: no velocities
        assert p["species"].shape == (N,)
        assert int((p["species"][...] == 1).sum()) == N_SHEET
        assert set(np.unique(p["species"][...])) == {0, 1}
        # observables at the frame cadence only
        obs = f["observables"]
        names = ["depth", "force", "e_stretch", "e_bending", "e_liquid_springs",
                 "e_tilted_gravity", "e_indenter", "volume", "edge_radius"]
        assert sorted(obs) == sorted(names)
        for o in names:
            assert obs[f"{o}/value"].shape == (nf,)
            assert np.array_equal(obs[f"{o}/step"][...], p["position/step"][...])
        # observables (and mdfilm/) stay SI, as force.csv
        assert obs["depth/value"].attrs["unit"] == "m"
        assert obs["force/value"].attrs["unit"] == "N"
        assert obs["e_stretch/value"].attrs["unit"] == "J"
        assert obs["volume/value"].attrs["unit"] == "m+3"  # H5MD: a symbol and a signed power
        assert "unit" not in obs["depth/time"].attrs
        fc = f["mdfilm/force_curve"]
        assert fc["depth"].attrs["unit"] == "m" and "unit" not in fc["time"].attrs
        assert f["mdfilm/flat_position"].attrs["unit"] == "m"
        # connectivity, referring to the particles group
        con = f["connectivity"]
        assert sorted(con) == ["bonds", "hinges", "liquid_bonds", "triangles"]
        assert con["bonds"].shape[1] == 2 and con["triangles"].shape[1] == 3
        assert con["hinges"].shape[1] == 4
        assert con["bonds"].shape[0] + con["liquid_bonds"].shape[0] == 3 * N
        assert con["triangles"].shape[0] == 2 * N
        for name in con:
            assert f[con[name].attrs["particles_group"]].name == "/particles/trajectory"
            assert con[name].dtype.kind == "i"
        sp = p["species"][...]
        assert np.all(sp[con["bonds"][...]] == 1)  # sheet bonds join sheet particles
        # parameters: the full resolved config, versions, units, terms, numerics
        par = f["parameters"]
        toml = par["config_toml"][()].decode()
        cfg = parse_config(tomllib.loads(toml))
        assert cfg == parse_config(tiny_config(**SHARED))
        assert par["config"].attrs["film.radius"] == cfg.film.radius
        for k in ("mdfilm", "numba", "numpy", "h5py", "python"):
            assert par["versions"].attrs[k]
        assert par["units"].attrs["length_m"] == cfg.domain.spacing
        assert par["units"].attrs["force_N"] == pytest.approx(cfg.domain.spacing * 0.072)
        assert par["terms"].attrs["contact"].startswith("off: ")
        assert par["terms"].attrs["stretch"].startswith("ON: ")
        assert [t.decode() if isinstance(t, bytes) else t for t in par["active_terms"][...]] \
            == ["stretch", "bending", "liquid_springs", "tilted_gravity", "indenter"]
        num = par["numerics"].attrs
        assert 0 < num["dt_tau"] < num["dt_limit_tau"]
        assert num["omega_max_per_tau"] > 0 and num["threads"] >= 1


def test_consistent_with_force_csv(run_dir, csv):
    with h5py.File(run_dir / "trajectory.h5", "r") as f:
        p, obs, fc = f["particles/trajectory"], f["observables"], f["mdfilm/force_curve"]
        rows = np.array(FRAME_RECORDS)
        assert np.array_equal(p["position/step"][...], csv["step"][rows])
        assert np.array_equal(p["position/time"][...], csv["time"][rows])
        assert np.array_equal(p["box/edges/step"][...], csv["step"][rows])
        for o in obs:
            assert np.array_equal(obs[f"{o}/value"][...], csv[o][rows]), o
        # every record, every column, exactly as in force.csv
        assert sorted(fc) == sorted(csv)
        for col in csv:
            v = fc[col][...]
            if col == "phase":
                assert [x.decode() for x in v] == list(csv[col])
            else:
                assert np.array_equal(v, csv[col], equal_nan=True), col
        # the box: the lattice's periodic lengths, a nominal z edge (stored in nm)
        edges = p["box/edges/value"][...] / 1e9
        assert np.all(edges == edges[0])
        cfg = tiny_config()
        assert edges[0, 0] == pytest.approx(2 * cfg["domain"]["half_width"], rel=0.05)
        assert edges[0, 2] == pytest.approx(2 * (cfg["indenter"]["depth"]
                                                 + cfg["indenter"]["radius"]))
        pos = p["position/value"][...] / 1e9
        # positions (nm in the file) inside the box (x, y) and within the depth range (z)
        last = pos[-1]
        assert np.all(np.abs(last[:, :2]) <= edges[0, :2] / 2 + 1e-3 * edges[0, 0])
        assert last[:, 2].min() == pytest.approx(-csv["depth"][-1], rel=0.05)
        # the sheet is pushed down under the probe; the far liquid stays near z = 0
        sp = p["species"][...] == 1
        assert last[sp, 2].mean() < last[~sp, 2].mean() < 0
        flat = f["mdfilm/flat_position"][...]
        relaxed = f["mdfilm/relaxed_position"][...]
        assert np.all(flat[:, 2] == 0) and np.all(np.isfinite(relaxed))
        assert np.abs(relaxed - flat).max() < 0.1 * cfg["domain"]["spacing"]
    # mdfilm's own readers give SI: the stored nm divided by 1e9
    tr = read_trajectory(run_dir / "trajectory.h5")
    assert tr["position"].dtype == np.float64 and np.array_equal(tr["position"], pos)
    assert np.array_equal(tr["box"], edges[-1])
    res = load_result(run_dir)
    assert np.array_equal(res.final_positions, last)
    assert int(res.sheet.sum()) == N_SHEET
    from mdfilm.analysis.reader import RunDir

    with RunDir(run_dir) as rd:
        assert np.array_equal(rd.positions(rd.n_frames - 1), last)
        assert np.array_equal(rd.frame(0).position, pos[0])
        assert np.array_equal(rd.box, edges[-1, :2])




# ---------------------------------------------------------------------------------------------
# MDAnalysis's stock reader (no mdfilm code between it and the file)
# ---------------------------------------------------------------------------------------------

#: MDAnalysis holds coordinates in float32: 2^-24 = 6e-8 relative rounding, so 1e-6 relative
#: (with no absolute slack: float32 rounding is relative down to 1e-38) is a bound that a
#: wrong unit factor (x 10 or more) or a wrong frame cannot meet.
F32_RTOL = 1e-6


def _si(run_dir):
    """Positions and box edges of every frame, SI (m), as mdfilm's own reader gives them."""
    tr = read_trajectory(run_dir / "trajectory.h5")
    with h5py.File(run_dir / "trajectory.h5", "r") as f:
        edges = f["particles/trajectory/box/edges/value"][...] / 1e9
        factor = f["particles/trajectory/position/value"].attrs["mdfilm_si_factor"]
    return tr["position"], edges, factor


def _check_frames(trajectory, si, csv):
    pos_m, edges_m, factor = si
    assert factor == 1e-9
    assert trajectory.n_frames == len(FRAME_RECORDS)
    for i, ts in enumerate(trajectory):
        k = FRAME_RECORDS[i]
        np.testing.assert_allclose(ts.positions, pos_m[i] / factor, rtol=F32_RTOL, atol=0)
        np.testing.assert_allclose(ts.dimensions[:3], edges_m[i] / factor, rtol=F32_RTOL,
                                   atol=0)
        assert list(ts.dimensions[3:]) == [90, 90, 90]
        assert ts.time == csv["time"][k]  # the fictitious time, as stored (no unit)
        assert ts.data["step"] == csv["step"][k]
        assert ts.data["depth"] == csv["depth"][k] and ts.data["force"] == csv["force"][k]
        assert ts.data["e_stretch"] == csv["e_stretch"][k]


def test_stock_mdanalysis_reader_opens_it(run_dir, csv):
    """``H5MDReader(path, convert_units=False)``: what failed with "time unit '1' is not
    recognized" (and would have with "m" lengths) when the file carried SI units."""
    pytest.importorskip("MDAnalysis")
    from MDAnalysis.coordinates.H5MD import H5MDReader

    si = _si(run_dir)  # (before MDAnalysis holds the file open without SWMR)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = H5MDReader(str(run_dir / "trajectory.h5"), convert_units=False)
    try:
        assert r.n_atoms == N
        assert r.units == {"time": None, "length": "nm", "velocity": None, "force": None}
        _check_frames(r, si, csv)
    finally:
        r.close()
    # with conversion (MDAnalysis's default) it refuses, saying so: the time has no unit to
    # convert (docs/OUTPUTS.md says to pass convert_units=False)
    with pytest.raises(ValueError, match="convert_units"):
        H5MDReader(str(run_dir / "trajectory.h5"))


def test_stock_mdanalysis_universe_opens_it(run_dir, csv, tmp_path):
    pytest.importorskip("MDAnalysis")
    import MDAnalysis as mda
    from MDAnalysis.coordinates.H5MD import H5MDReader

    from mdfilm.export_lammps import export_lammps

    path = str(run_dir / "trajectory.h5")
    with h5py.File(path, "r") as f:
        con = {k: f[f"connectivity/{k}"][...] for k in f["connectivity"]}
        sheet = f["particles/trajectory/species"][...] == 1
        toml = f["parameters/config_toml"][()].decode()
    # the topology from the LAMMPS data file mdfilm writes for the same scene (export-lammps
    # needs linear gravity; the lattice, its order and bonds do not depend on it)
    cfg = tomllib.loads(toml)
    cfg.setdefault("physics", {})["gravity"] = "linear"
    data = export_lammps(parse_config(cfg), tmp_path)["data"]
    si = _si(run_dir)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        universes = {
            # no topology file: MDAnalysis has no H5MD topology parser, n_atoms is given
            "minimal": mda.Universe(path, format="H5MD", topology_format="MINIMAL",
                                    n_atoms=N, convert_units=False),
            "data.lammps": mda.Universe(str(data), path, topology_format="DATA",
                                        format="H5MD", convert_units=False),
            # mdfilm's one-line helper: the same stock call
            "helper": mdanalysis_universe(run_dir / "trajectory.h5"),
        }
    assert mdanalysis_reader() is H5MDReader
    for name, u in universes.items():
        assert type(u.trajectory) is H5MDReader, name
        assert u.atoms.n_atoms == N, name
        _check_frames(u.trajectory, si, csv)
    u = universes["data.lammps"]
    bonds = np.sort(np.vstack([con["bonds"], con["liquid_bonds"]]), axis=1)
    assert set(map(tuple, np.sort(u.bonds.indices, axis=1))) == set(map(tuple, bonds))
    assert len(u.dihedrals) == len(con["hinges"])
    assert np.array_equal(u.atoms.types.astype(int) == 1, sheet)  # type 1: the sheet


# ---------------------------------------------------------------------------------------------
# The writer alone: velocities (dynamic mode), files written before particles/ moved to nm
# ---------------------------------------------------------------------------------------------

def _tiny_file(path, n=5, frames=3, seed=0, prefill=None):
    """A trajectory written by :class:`TrajectoryWriter` alone (dynamic mode: velocities),
    mm-scale positions; returns the SI arrays it was given."""
    rng = np.random.default_rng(seed)
    flat = rng.uniform(-3e-3, 3e-3, (n, 3))
    flat[:, 2] = 0.0
    w = TrajectoryWriter(path, flat_positions=flat, box=(6.1e-3, 5.9e-3), z_edge=2e-3,
                         species=np.r_[np.ones(2, int), np.zeros(n - 2, int)],
                         connectivity={"bonds": np.array([[0, 1]])},
                         columns=["step", "time", "depth", "force", "volume", "edge_radius",
                                  "phase"],
                         energy_columns=[], parameters={"config_toml": "# none\n"},
                         velocity=True, time_unit="reduced time t/tau", creator_version="t",
                         prefill=prefill)
    pos, vel = [], []
    for k in range(w.n_frames, frames):
        row = {"step": 10 * k, "time": 0.5 * k, "depth": 1e-4 * k, "force": 1e-6 * k,
               "volume": 1e-9 * k, "edge_radius": 3e-3, "phase": "load"}
        pos.append(flat + rng.normal(0, 1e-4, (n, 3)))
        vel.append(rng.normal(0, 1e-5, (n, 3)))
        w.append_record(row)
        w.append_frame(row, pos[-1], vel[-1])
    w.close()
    return flat, np.array(pos), np.array(vel)


def test_writer_velocities_and_stock_reader(tmp_path):
    pytest.importorskip("MDAnalysis")
    from MDAnalysis.coordinates.H5MD import H5MDReader

    path = tmp_path / "t.h5"
    flat, pos, vel = _tiny_file(path)
    with h5py.File(path, "r") as f:
        p = f["particles/trajectory"]
        assert p["velocity/value"].attrs["mdfilm_si_factor"] == 1e-9
        assert p["velocity/value"].attrs["mdfilm_unit"] == "nm per reduced time unit tau"
        assert "unit" not in p["velocity/value"].attrs  # no length-per-tau unit in MDAnalysis
        assert "unit" not in p["velocity/time"].attrs
        # stored: metres x 1e9, float64 (one correctly rounded product)
        assert p["position/value"].dtype == np.float64
        assert np.array_equal(p["position/value"][...], pos * 1e9)
        assert np.array_equal(p["velocity/value"][...], vel * 1e9)
    tr = read_trajectory(path)
    # back in SI: the division by 1e9 returns the metres to within 1 ulp
    for got, want in ((tr["position"], pos), (tr["velocity"], vel),
                      (tr["box"], np.array([6.1e-3, 5.9e-3, 2e-3]))):
        assert np.all(np.abs(got - want) <= np.spacing(np.abs(want)))
    assert np.array_equal(tr["flat_position"], flat)  # mdfilm/ stays in m
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = H5MDReader(str(path), convert_units=False)
    try:
        assert r.has_velocities and r.n_frames == len(pos)
        for i, ts in enumerate(r):
            np.testing.assert_allclose(ts.positions, pos[i] * 1e9, rtol=F32_RTOL, atol=0)
            np.testing.assert_allclose(ts.velocities, vel[i] * 1e9, rtol=F32_RTOL, atol=0)
            assert ts.time == 0.5 * i
    finally:
        r.close()


def _to_legacy(path):
    """Rewrite a file as mdfilm wrote it before particles/ moved to nm: lengths in m with a
    fixed-length ASCII ``unit = "m"``, no ``mdfilm_si_factor``."""
    with h5py.File(path, "r+") as f:
        for el in ("position", "box/edges", "velocity"):
            v = f[f"particles/trajectory/{el}/value"]
            v[...] = v[...] / 1e9
            del v.attrs["mdfilm_si_factor"]
            v.attrs["unit"] = np.bytes_(b"m")


def test_reads_and_resumes_files_in_metres(tmp_path):
    """A file written before the change (positions in m) still reads in SI, and a run resumed
    from it (``prefill``) continues in nm."""
    new, old = tmp_path / "new.h5", tmp_path / "old.h5"
    _tiny_file(new)
    _tiny_file(old)
    _to_legacy(old)
    a, b = read_trajectory(new), read_trajectory(old)
    for k in ("position", "velocity", "box"):
        assert np.all(np.abs(a[k] - b[k]) <= np.spacing(np.abs(b[k]))), k
    with h5py.File(old, "r") as f:
        raw_m = f["particles/trajectory/position/value"][...]
    assert np.array_equal(b["position"], raw_m)  # "m": read as stored
    resumed = tmp_path / "resumed.h5"
    _tiny_file(resumed, frames=3, prefill=(old, 2, 2))
    with h5py.File(resumed, "r") as f:
        v = f["particles/trajectory/position/value"]
        assert v.attrs["unit"] == "nm" and v.shape[0] == 3
        assert np.array_equal(v[:2], raw_m[:2] * 1e9)
    c = read_trajectory(resumed)
    assert np.all(np.abs(c["position"][:2] - raw_m[:2]) <= np.spacing(np.abs(raw_m[:2])))
