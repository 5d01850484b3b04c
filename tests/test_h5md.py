"""``trajectory.h5``: H5MD 1.1 layout, consistency with ``force.csv``, and MDAnalysis.

Uses the shared run of the run-pipeline tests (tests/run_configs.py: 8 records, a frame every
3 records -> frames at records 0, 3, 6 and 7, the last)."""
from __future__ import annotations

import tomllib
import warnings

import h5py
import numpy as np
import pytest

from mdfilm.config import parse_config
from mdfilm.io.h5md import mdanalysis_reader, mdanalysis_universe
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
        assert p["box/edges/value"].attrs["unit"] == b"m"
        assert p["position/value"].attrs["unit"] == b"m"  # H5MD units module
        for el in ("box/edges", "position"):
            assert p[f"{el}/time"].attrs["unit"] == b"1"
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
        assert obs["depth/value"].attrs["unit"] == b"m"
        assert obs["force/value"].attrs["unit"] == b"N"
        assert obs["e_stretch/value"].attrs["unit"] == b"J"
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
        # the box: the lattice's periodic lengths, a nominal z edge
        edges = p["box/edges/value"][...]
        assert np.all(edges == edges[0])
        cfg = tiny_config()
        assert edges[0, 0] == pytest.approx(2 * cfg["domain"]["half_width"], rel=0.05)
        assert edges[0, 2] == pytest.approx(2 * (cfg["indenter"]["depth"]
                                                 + cfg["indenter"]["radius"]))
        pos = p["position/value"]
        # positions in m inside the box (x, y) and within the depth range (z)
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
    res = load_result(run_dir)
    assert np.array_equal(res.final_positions, last)
    assert int(res.sheet.sum()) == N_SHEET


def test_mdanalysis_reads_it(run_dir, csv):
    pytest.importorskip("MDAnalysis")
    import MDAnalysis as mda

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        u = mdanalysis_universe(run_dir / "trajectory.h5")
        # the same, spelled out (the stock H5MD reader refuses the SI unit "m" the file now
        # carries on position/value: mdanalysis_reader() is it, told "m" and "1")
        u2 = mda.Universe(str(run_dir / "trajectory.h5"), format=mdanalysis_reader(),
                          topology_format="MINIMAL", n_atoms=N, convert_units=False)
    assert u.atoms.n_atoms == N and u2.trajectory.n_frames == len(FRAME_RECORDS)
    with h5py.File(run_dir / "trajectory.h5", "r") as f:
        pos = f["particles/trajectory/position/value"][...]
        edges = f["particles/trajectory/box/edges/value"][...]
    assert u.trajectory.n_frames == len(FRAME_RECORDS)
    for i, ts in enumerate(u.trajectory):
        k = FRAME_RECORDS[i]
        assert np.allclose(ts.positions, pos[i], rtol=1e-6, atol=1e-12)  # float32 there
        assert np.allclose(ts.dimensions[:3], edges[i], rtol=1e-6)
        assert ts.time == csv["time"][k]
        assert ts.data["step"] == csv["step"][k]
        assert ts.data["depth"] == csv["depth"][k] and ts.data["force"] == csv["force"][k]
        assert ts.data["e_stretch"] == csv["e_stretch"][k]
