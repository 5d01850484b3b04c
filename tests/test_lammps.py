"""The LAMMPS export against mdfilm's own force terms.

Each term is evaluated by LAMMPS (``run 0`` on the exported data file, one term at a time, then
all together) and by mdfilm (``System.compute(pos, out, [term])``) on the same perturbed
state, and the energies and per-atom forces must agree to 1e-8 relative.

Why 1e-8: both codes evaluate the same closed-form energies in double precision, and every
number crosses between them at full precision (positions and coefficients written with
``repr``, LAMMPS output with ``%.17g``), so the only differences are floating-point rounding:
summation order and algebraically equivalent but different formulas (LAMMPS's dihedral
gradient vs mdfilm's cross-product form). Those are ~1e-16 per operation, amplified at most
by cancellations of order 1e3 here (e.g. forces near a flat hinge), i.e. < 1e-12. A mapping
error (the 1/2 in K, a wrong reference, a missing exclusion, a flipped dihedral) shows at
order one; 1e-8 leaves four orders of margin for rounding and none for a real discrepancy.
Forces are compared relative to the largest force of the term (components can be ~0).

Skipped with a reason when no LAMMPS binary (``lmp``, ``lmp_serial``, ``lmp_mpi`` or
``$MDFILM_LMP``) is on PATH.
"""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mdfilm.config import ConfigError, parse_config
from mdfilm.export_lammps import (build_model, check_script, export_lammps, lammps_binary,
                                  read_dump, write_data)
from mdfilm.forces.bending import Bending
from mdfilm.scene import Scene
from mdfilm.system import System

LMP = lammps_binary()
needs_lammps = pytest.mark.skipif(LMP is None, reason="no LAMMPS binary (lmp, lmp_serial, "
                                  "lmp_mpi or $MDFILM_LMP) on PATH")
RTOL = 1e-8
ROOT = Path(__file__).resolve().parents[1]


def tiny_config(**over):
    """A ~1,150-particle scene: l_c/a = 2.5, R = 10 a, half-width 15.5 a, indenter 2 a,
    every term LAMMPS has (linear gravity, contact with a wide cut-off)."""
    d = {
        "film": {"radius": 10.0e-3, "thickness": 50e-6, "youngs_modulus": 1.44e6},
        "liquid": {"surface_tension": 0.072, "density": 1174.3},
        "domain": {"half_width": 15.5e-3, "spacing": 1.0e-3},
        "indenter": {"radius": 2.0e-3, "depth": 3.0e-3},
        "physics": {"gravity": "linear", "contact": "on", "contact_cutoff": 1.7},
        "protocol": {"n_depths": 6},
    }
    for dotted, v in over.items():
        t, k = dotted.split(".")
        d.setdefault(t, {})[k] = v
    return parse_config(d)


def perturbed(scene, seed=3, xy=0.1, z=0.15):
    """Reproducibly perturbed lattice: random in-plane and out-of-plane displacements, with
    the sheet pushed into the probe near the axis."""
    lat = scene.lattice
    rng = np.random.default_rng(seed)
    pos = lat.positions.copy()
    pos[:, :2] += xy * rng.standard_normal((lat.n, 2))
    pos[:, 2] += z * rng.standard_normal(lat.n)
    r2 = pos[:, 0] ** 2 + pos[:, 1] ** 2
    pos[:, 2] -= 0.4 * np.exp(-r2 / 4.0)
    return pos


def run_lammps(workdir: Path, script: str, name="in.check") -> str:
    (workdir / name).write_text(script)
    res = subprocess.run([LMP, "-in", name, "-log", "none", "-nocite"], cwd=workdir,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, f"LAMMPS failed:\n{res.stdout[-3000:]}\n{res.stderr[-2000:]}"
    return res.stdout


def parse_values(stdout: str, tag: str) -> dict:
    out = {}
    for line in stdout.splitlines():
        parts = line.split()
        if len(parts) == 3 and parts[0] == tag:
            out[parts[1]] = float(parts[2])
    return out


def mdfilm_terms(scene, pos, depth):
    """{term: (energy, forces)} from mdfilm, one term at a time, plus 'all'."""
    system = scene.build_system(threads=1)
    system.term("indenter").depth = depth
    res = {}
    for t in system.terms:
        f = np.zeros_like(pos)
        e = system.compute(pos, f, [t])
        res[t.name] = (e, f)
    f = np.zeros_like(pos)
    e = system.compute(pos, f)
    res["all"] = (e, f)
    return res, system


def assert_close_energy(name, e_lmp, e_md):
    assert abs(e_lmp - e_md) <= RTOL * abs(e_md), \
        f"{name}: LAMMPS {e_lmp!r} vs mdfilm {e_md!r} (rel {abs(e_lmp - e_md) / abs(e_md):.2e})"


def assert_close_forces(name, f_lmp, f_md):
    scale = np.abs(f_md).max()
    err = np.abs(f_lmp - f_md).max()
    assert err <= RTOL * scale, f"{name}: max |dF| = {err:.3e}, max |F| = {scale:.3e} " \
                                f"(rel {err / scale:.2e})"


# ---------------------------------------------------------------------------------------------
# Pure-Python checks (no LAMMPS needed)
# ---------------------------------------------------------------------------------------------

def test_export_writes_files_and_units(tmp_path):
    cfg = tiny_config()
    out = export_lammps(cfg, tmp_path / "x")
    m = out["model"]
    text = out["input"].read_text()
    assert "units           lj" in text
    assert f"length 1 = a       = {1e-3!r} m" in text
    assert "special_bonds   lj/coul 0.0 1.0 1.0" in text
    assert "boundary        p p f" in text
    data = out["data"].read_text()
    assert f"{m.n} atoms" in data and f"{len(m.bonds)} bonds" in data
    assert f"{len(m.dihedrals)} dihedrals" in data
    # coefficients: LAMMPS's harmonic bond has no 1/2
    scene = Scene.from_config(cfg)
    assert m.coeffs["stretch"]["K"] == pytest.approx(math.sqrt(3) / 4 * scene.youngs_2d)
    assert m.coeffs["liquid_springs"]["K"] == pytest.approx(1 / (2 * math.sqrt(3)))
    assert m.coeffs["bending"]["K"] == pytest.approx(2 / math.sqrt(3) * scene.bending_modulus)
    assert m.coeffs["gravity_linear"]["K"] == pytest.approx(math.sqrt(3) / 2 *
                                                            scene.weight_density)
    assert m.coeffs["contact"]["A"] == pytest.approx(20.0 * 1.7 / math.pi)
    # the z bounds hold the deepest indentation
    assert m.box[4] < -2 * scene.max_depth and m.box[5] > 0


def test_tilted_gravity_is_refused(tmp_path):
    with pytest.raises(ConfigError) as e:
        build_model(tiny_config(**{"physics.gravity": "tilted"}))
    msg = str(e.value)
    assert "physics.gravity" in msg and '"linear"' in msg and "\n" not in msg


def test_cli_refuses_tilted_with_exit_2(tmp_path):
    toml = tmp_path / "t.toml"
    cfg = tiny_config(**{"physics.gravity": "tilted"})
    toml.write_text(cfg.to_toml())
    res = subprocess.run([sys.executable, "-m", "mdfilm", "export-lammps", str(toml),
                          str(tmp_path / "out")], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 2, res.stderr
    err = res.stderr.strip().splitlines()
    assert len(err) == 1 and "physics.gravity" in err[0] and "linear" in err[0]
    assert not (tmp_path / "out" / "in.lammps").exists()


def test_cli_export(tmp_path):
    toml = tmp_path / "t.toml"
    toml.write_text(tiny_config().to_toml())
    res = subprocess.run([sys.executable, "-m", "mdfilm", "export-lammps", str(toml),
                          str(tmp_path / "out")], capture_output=True, text=True, cwd=ROOT)
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "out" / "in.lammps").exists()
    assert (tmp_path / "out" / "data.lammps").exists()


# ---------------------------------------------------------------------------------------------
# LAMMPS cross-checks
# ---------------------------------------------------------------------------------------------

@needs_lammps
@pytest.mark.parametrize("gravity_on", ["interface", "sheet"])
def test_each_term_matches_mdfilm(tmp_path, gravity_on):
    cfg = tiny_config(**{"physics.gravity_on": gravity_on})
    scene = Scene.from_config(cfg)
    pos = perturbed(scene)
    depth = 0.6  # the probe's lowest point at z = -0.6: the pushed-in sheet is inside it
    m = build_model(cfg, positions=pos)
    write_data(tmp_path / "data.lammps", m.positions, m.box, m.types, m.bonds, m.bond_types,
               m.dihedrals, mols=m.mols, masses=(m.mass, m.mass))
    stdout = run_lammps(tmp_path, check_script(m, depth))
    energies = parse_values(stdout, "ENERGY")
    styles = parse_values(stdout, "STYLE")
    ref, system = mdfilm_terms(scene, pos, depth)
    assert set(energies) == set(m.terms) | {"all"}
    for name in list(m.terms) + ["all"]:
        e_md, f_md = ref[name]
        assert e_md > 0, f"the test state must exercise {name}"
        assert_close_energy(name, energies[name], e_md)
        assert_close_forces(name, read_dump(tmp_path / f"check_{name}.dump"), f_md)
    # the per-style split that in.lammps writes to force.csv (e_<term> columns)
    for name in m.terms:
        assert_close_energy(f"e_{name} column", styles[f"e_{name}"], ref[name][0])
    # fix indent's f_ID[3] is the force on the indenter: mdfilm's F, same sign
    ind = system.term("indenter")
    assert ind.force > 0
    assert styles["indenter_force"] == pytest.approx(ind.force, rel=RTOL)


@needs_lammps
def test_state_exercises_the_exclusions():
    """The perturbed state must have non-bonded sheet pairs within r_c (1-3 pairs, which
    must interact) for the contact comparison to test the exclusions; bonded pairs are all
    within r_c (and must not interact)."""
    scene = Scene.from_config(tiny_config())
    pos = perturbed(scene)
    lat = scene.lattice
    sheet = np.flatnonzero(lat.is_sheet)
    p = pos[sheet]
    box = lat.box
    d = p[:, None, :] - p[None, :, :]
    d[..., :2] -= box * np.round(d[..., :2] / box)
    r = np.sqrt((d ** 2).sum(-1))
    close = (r < 1.7) & np.triu(np.ones_like(r, bool), 1)
    bonded = set(map(tuple, np.sort(lat.sheet_bonds, axis=1)))
    pairs = [(sheet[i], sheet[j]) for i, j in zip(*np.nonzero(close))]
    nonbonded = [q for q in pairs if tuple(sorted(q)) not in bonded]
    assert len(nonbonded) > 20 and len(pairs) - len(nonbonded) > 100


@needs_lammps
@pytest.mark.parametrize("theta_deg", [-150.0, -90.0, -30.0, -5.0, 0.0, 5.0, 30.0, 90.0, 150.0])
def test_dihedral_sign_convention(tmp_path, theta_deg):
    """A hand-made hinge (i, j, k, l) folded by theta about its edge j-k: LAMMPS's dihedral
    harmonic (K, d=+1, n=1, atoms i j k l) gives (2/sqrt3) B (1 - cos theta), zero when flat,
    and mdfilm's forces."""
    B = 0.7
    C = 2.0 / math.sqrt(3.0) * B
    h = math.sqrt(3.0) / 2.0
    th = math.radians(theta_deg)
    # edge j-k along x; triangle (i, j, k) in the plane z = 0 with i at y < 0 (CCW from +z);
    # triangle (l, k, j) rotated by theta about the x axis (l at y > 0 when flat)
    pos = np.array([[0.5, -h, 0.0],             # i
                    [0.0, 0.0, 0.0],            # j
                    [1.0, 0.0, 0.0],            # k
                    [0.5, h * math.cos(th), h * math.sin(th)]])  # l
    hinges = np.array([[0, 1, 2, 3]])
    term = Bending(hinges, B)
    system = System(pos, np.array([50.0, 50.0]), [term], threads=1)
    f_md = np.zeros_like(pos)
    e_md = system.compute(pos, f_md)
    assert e_md == pytest.approx(C * (1.0 - math.cos(th)), rel=1e-12, abs=1e-15)
    write_data(tmp_path / "hinge.data", pos, (-5, 5, -5, 5, -5, 5), [1, 1, 1, 1],
               dihedrals=hinges, masses=(1.0,), n_bond_types=0)
    script = "\n".join([
        "units lj", "atom_style molecular", "boundary f f f", "read_data hinge.data",
        "pair_style none", "dihedral_style harmonic", f"dihedral_coeff 1 {C!r} 1 1",
        "compute phi all dihedral/local phi", "compute phimax all reduce max c_phi",
        "thermo_style custom step pe c_phimax", "thermo_modify norm no",
        "run 0 post no",
        "write_dump all custom hinge.dump id fx fy fz modify sort id format float %.17g",
        'print "ENERGY hinge $(pe:%.17g)"', 'print "ENERGY phi $(c_phimax:%.17g)"'])
    out = parse_values(run_lammps(tmp_path, script), "ENERGY")
    # LAMMPS's phi is 180 deg for the flat hinge: |phi| = 180 - |theta|
    assert abs(out["phi"]) == pytest.approx(180.0 - abs(theta_deg), abs=1e-6)
    if theta_deg == 0.0:
        assert abs(out["hinge"]) < 1e-14
        return
    assert_close_energy("hinge", out["hinge"], e_md)
    assert_close_forces("hinge", read_dump(tmp_path / "hinge.dump"), f_md)


@needs_lammps
@pytest.mark.slow
def test_force_curve_matches_mdfilm(tmp_path):
    """The same damped-dynamics indentation (linear gravity, no contact) in both codes: force
    curves within 3% above the smallest depths (scripts/compare_lammps.py; a few minutes)."""
    import json
    import subprocess
    import sys

    run = subprocess.run([sys.executable, str(ROOT / "scripts" / "compare_lammps.py"),
                          "--out", str(tmp_path),
                          "--plot", str(tmp_path / "lammps_vs_mdfilm.png")],
                         cwd=ROOT, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    s = json.loads((tmp_path / "comparison.json").read_text())
    assert s["depth_max_rel_difference"] < 1e-9
    assert s["records_compared"] >= 10
    assert s["max_rel_force_difference_above"] < s["tolerance"], s["rel_force_difference"]
    assert (tmp_path / "lammps_vs_mdfilm.png").exists()
