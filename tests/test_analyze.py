"""``mdfilm analyze`` and ``mdfilm theory`` on a small real run.

The run: l_c/a = 3, R = 10 a (R/l_c = 3.3), indenter radius 2 a, 12 quasi-static depths up to
6.5 a = 1.4 l_curv (regimes I to the onset of IV), Y/gamma = 300, one thread (deterministic):
~1500 particles, a few seconds.
"""
from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest
from click.testing import CliRunner

from mdfilm.cli.main import cli
from mdfilm.config import parse_config

A = 0.9e-3  # lattice spacing (m); l_c = 2.709 mm
TINY = {
    "film": {"radius": 10 * A, "thickness": 1e-6, "youngs_modulus": 2.16e7},
    "liquid": {"surface_tension": 0.072, "density": 1000.0},
    "domain": {"half_width": 18 * A, "spacing": A},
    "indenter": {"radius": 2 * A, "depth": 6.5 * A},
    "protocol": {"n_depths": 12, "relax_ftol": 1e-4},
    "run": {"threads": 1},
}
PNG = b"\x89PNG\r\n\x1a\n"


def _toml(d: dict) -> str:
    lines = []
    for t, body in d.items():
        lines.append(f"[{t}]")
        for k, v in body.items():
            lines.append(f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"')
    return "\n".join(lines) + "\n"


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from mdfilm.run import run

    out = tmp_path_factory.mktemp("analyze") / "tiny_run"
    run(parse_config(TINY), out=out)
    return out


@pytest.fixture(scope="module")
def analyzed(run_dir):
    res = CliRunner().invoke(cli, ["analyze", str(run_dir), "--frames", "0,-1",
                                   "--export", "vtk,xyz"])
    assert res.exit_code == 0, res.output + repr(res.exception)
    summary = json.loads((run_dir / "analysis" / "summary.json").read_text())
    return run_dir / "analysis", summary, res.output


def test_summary_content(analyzed):
    out, s, text = analyzed
    assert "regime" in text and "delta_2star" in text
    for key in ("run", "theory", "regimes", "transitions", "archimedes", "edge", "energies",
                "surface", "wrinkles", "frames", "stress_profiles", "profiles", "files"):
        assert key in s, key
    assert s["selected_frames"] == [0, s["run"]["n_frames"] - 1]
    # every regime and transition is a number with an uncertainty, or null with a reason
    for group in ("regimes", "transitions"):
        for name, r in s[group].items():
            if r["value"] is None:
                assert r["reason"], (name, r)
            else:
                assert r["uncertainty"] is not None and r["uncertainty"] >= 0
    reg = s["regimes"]
    # this run spans I to III; the coarse lattice (l_c/a = 3) is far from the theory's limits,
    # but regime III is set by geometry (paper: "excellent" agreement) -- within 30 %
    assert reg["III"]["value"] is not None
    assert 0.7 < reg["III"]["ratio"] < 1.3, reg["III"]
    for name in ("I", "II"):
        assert reg[name]["value"] is not None and reg[name]["window"][0] > 0
    # regime I is stiffer than 4 pi gamma / ln(1/eps) (paper: "a somewhat higher prefactor";
    # here the lattice cuts the logarithm off at the indenter radius)
    assert reg["I"]["ratio"] > 1.0
    assert s["transitions"]["delta_2star"]["value"] is not None


def test_equilibrium_checks(analyzed):
    _, s, _ = analyzed
    # quasi-static records are equilibria: F = rho g V (the protocol's own Archimedes
    # tolerance is 1e-4) ...
    a = s["archimedes"]
    assert a["n"] == s["run"]["n_loading_records"] and a["max"] < 1e-3
    # ... and every term's energy change adds up to the work int F d delta, up to the
    # trapezoidal error of 12 log-spaced depths (~1 % for a curve bending from delta to
    # delta^2) and the relaxation tolerance
    assert abs(s["energies"]["relative_mismatch_at_max_depth"]) < 0.03
    # U_surface (projected liquid area) against the liquid springs' own energy change: the
    # same order (the springs also pay for the meniscus tilt and the lattice liquid's shear)
    deep = s["surface"]["deepest"]
    assert 0.5 < deep["ratio_liquid_springs_to_u_surface"] < 3.0
    assert deep["volume"] > 0 and deep["u_gravity"] > 0
    # the edge retracts, by the order of the geometric model's R - W
    e = s["edge"]["deepest"]
    assert e["retraction"] > 0 and 0.3 < e["ratio"] < 3.0


def test_stress_profiles(analyzed):
    _, s, _ = analyzed
    gamma = 0.072
    first, last = s["stress_profiles"]
    r = np.array(first["r"], float)
    R = TINY["film"]["radius"]
    inner = (r > 2 * A) & (r < R - 2 * A)
    # at the first depth (1e-3 of the maximum) the film is still flat: sigma = gamma (to the
    # O(gamma/Y) offset of the lattice liquid's shear, 0.6 %, and the indentation's own
    # perturbation near the axis): 3 %
    np.testing.assert_allclose(np.array(first["sigma_rr"], float)[inner], gamma, rtol=0.03)
    np.testing.assert_allclose(np.array(first["sigma_tt"], float)[inner], gamma, rtol=0.03)
    # at the deepest: anisotropy -- radial tension above gamma, hoop tension lost
    srr = np.array(last["sigma_rr"], float)
    stt = np.array(last["sigma_tt"], float)
    m = np.isfinite(srr) & (np.array(last["count"]) >= 6) & (np.array(last["r"], float) < R - 2 * A)
    assert np.all(srr[m] > gamma)
    assert np.nanmin(stt[m]) < 0.5 * gamma
    hoop = s["frames"][-1]["wrinkles_hoop"]
    assert hoop["r_outer"] is not None and hoop["r_outer"] > hoop["r_inner"]


def test_pictures(analyzed):
    out, s, _ = analyzed
    names = ["force.png", "stress.png", "profile.png", "energies.png"]
    n = s["run"]["n_frames"]
    for i in (0, n - 1):
        names += [f"sheet_top_{i:04d}.png", f"sheet_side_{i:04d}.png"]
    for name in names:
        p = out / name
        assert p.is_file(), name
        data = p.read_bytes()
        assert data[:8] == PNG and len(data) > 10_000, name


def test_vtk_export_opens_with_meshio(analyzed, run_dir):
    import meshio

    out, s, _ = analyzed
    pvd = (out / "vtk" / "series.pvd").read_text()
    files = re.findall(r'file="([^"]+)"', pvd)
    assert files == [f"frame_{i:04d}.vtu" for i in s["selected_frames"]]
    from mdfilm.analysis.reader import RunDir

    with RunDir(run_dir) as rd:
        n, n_sheet = rd.lattice.n, int(rd.lattice.n_sheet)
        last = rd.positions(rd.n_frames - 1)
    m = meshio.read(out / "vtk" / files[-1])
    assert m.points.shape == (n, 3)
    np.testing.assert_allclose(m.points, last)
    tri = m.cells_dict["triangle"]
    assert tri.shape[1] == 3 and len(tri) > n  # all triangles but those across the seam
    for key in ("height", "sigma_rr", "sigma_tt", "sheet"):
        assert m.point_data[key].shape[0] == n, key
    np.testing.assert_allclose(m.point_data["height"], last[:, 2])
    assert int(m.point_data["sheet"].sum()) == n_sheet
    srr = m.point_data["sigma_rr"][m.point_data["sheet"] == 1]
    assert np.median(srr) > 0.072  # N/m: deep indentation, radial tension above gamma


def test_extxyz_export(analyzed):
    out, s, _ = analyzed
    lines = (out / "frames.extxyz").read_text().splitlines()
    n = int(lines[0])
    assert 'Lattice="' in lines[1] and "Properties=species:S:1:pos:R:3" in lines[1]
    assert "sigma_rr:R:1" in lines[1] and 'pbc="T T F"' in lines[1]
    first = lines[2].split()
    assert first[0] in ("C", "O") and len(first) == 9  # placeholder elements: sheet, liquid
    assert len(lines) == len(s["selected_frames"]) * (n + 2)


def test_extxyz_opens_with_ase(analyzed, run_dir):
    """ASE reads every frame of the extended XYZ: real (placeholder) elements, the lattice,
    the periodicity, the sheet column and the per-frame depth."""
    import ase.io

    out, s, _ = analyzed
    frames = ase.io.read(out / "frames.extxyz", ":")
    assert len(frames) == len(s["selected_frames"])
    from mdfilm.analysis.reader import RunDir

    with RunDir(run_dir) as rd:
        n_sheet = int(rd.lattice.n_sheet)
        last = rd.positions(rd.n_frames - 1)
        box = rd.box
    at = frames[-1]
    assert set(at.get_chemical_symbols()) == {"C", "O"}
    assert int((at.arrays["sheet"] == 1).sum()) == n_sheet
    assert np.array_equal(at.arrays["sheet"] == 1, np.array(at.get_chemical_symbols()) == "C")
    np.testing.assert_allclose(at.positions, last, rtol=1e-8, atol=0)  # 9 digits written
    np.testing.assert_allclose(at.cell.lengths()[:2], box, rtol=1e-12)
    assert list(at.pbc) == [True, True, False]
    assert at.info["depth"] > 0 and "force" in at.info


def test_not_a_run_directory(tmp_path):
    r = CliRunner().invoke(cli, ["analyze", str(tmp_path)])
    assert r.exit_code == 2
    err = r.stderr if hasattr(r, "stderr") else r.output
    assert err.startswith("mdfilm: error:") and err.strip().count("\n") == 0, err
    assert "not a run directory" in err
    r = CliRunner().invoke(cli, ["analyze", str(tmp_path / "missing")])
    assert r.exit_code == 2 and "no such directory" in r.output


def test_bad_options(run_dir):
    r = CliRunner().invoke(cli, ["analyze", str(run_dir), "--frames", "nonsense"])
    assert r.exit_code == 2 and r.output.startswith("mdfilm: error: --frames")
    r = CliRunner().invoke(cli, ["analyze", str(run_dir), "--export", "vtk,pdf"])
    assert r.exit_code == 2 and "--export" in r.output


def test_theory_command(tmp_path):
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(_toml(TINY))
    r = CliRunner().invoke(cli, ["theory", str(cfg), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    for k in ("capillary_length", "curvature_length", "bendability", "delta_star",
              "delta_2star", "delta_3star", "coeff_I", "coeff_II_at_delta_tilde_6",
              "coeff_III", "plateau_IV", "geometric_model"):
        assert k in d, k
    assert len(d["delta_star"]) == 2 and d["delta_star"][0] < d["delta_star"][1]
    assert d["capillary_length"] == pytest.approx(math.sqrt(0.072 / 9810.0))
    assert d["plateau_IV"] == pytest.approx(2 * math.pi * 10 * A * 0.072)
    gm = d["geometric_model"]
    lengths = {k: len(gm[k]) for k in ("depth", "force", "volume", "u_gravity", "u_surface")}
    assert set(lengths.values()) == {TINY["protocol"]["n_depths"]}, lengths
    assert gm["depth"][-1] == pytest.approx(TINY["indenter"]["depth"])
    r = CliRunner().invoke(cli, ["theory", str(cfg)])
    assert r.exit_code == 0
    for needle in ("capillary length", " m ", "N/m", "delta_**", "plateau"):
        assert needle in r.output, needle
    bad = tmp_path / "bad.toml"
    bad.write_text("[film]\nradius = -1.0\n")
    for args in (["theory", str(bad)], ["theory", str(bad), "--json"],
                 ["theory", str(tmp_path / "none.toml")]):
        r = CliRunner().invoke(cli, args)
        assert r.exit_code == 2, args
        assert r.output.startswith("mdfilm: error:") and r.output.count("\n") == 1, r.output
        assert "Traceback" not in r.output
