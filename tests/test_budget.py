"""The force budget (mdfilm.analysis.budget, `mdfilm analyze`'s ``force_budget``).

* the bookkeeping is exact: for a pair term the carried force across a circle equals the sum
  over the bonds it cuts, for a many-body term (bending hinges) the sum over the cut hinges of
  their forces on the inside vertices -- both recomputed here independently, interaction by
  interaction;
* terms are sorted by what they act on, not by name (a new term class is classified too);
* on a small real quasi-static run the budget closes within 2 % on every frame, and a state
  that is not an equilibrium does not close (the check has teeth);
* the membrane-stress estimate follows the exact curve; the liquid's edge tension is gamma at
  shallow depth.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from mdfilm.analysis import budget as bud
from mdfilm.analysis.reader import RunDir
from mdfilm.analysis.report import analyze_run
from mdfilm.config import parse_config
from mdfilm.forces import Bending
from mdfilm.forces._bonds import bond_kernel
from mdfilm.forces.base import Term, virial_args

from run_configs import tiny_config


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """The tiny scene (1840 particles, R/l_c = 2.5, to 0.8 l_curv), 6 quasi-static depths
    relaxed to 1e-4 gamma a: ~2 s of computing."""
    from mdfilm.run import run

    out = tmp_path_factory.mktemp("budget") / "run"
    run(parse_config(tiny_config(n_depths=6, protocol={"relax_ftol": 1e-4})), out=out)
    return out


@pytest.fixture(scope="module")
def scene(run_dir):
    with RunDir(run_dir) as rd:
        sc = rd.scene
        a = rd.units.length
        frames = [(rd.positions(i) / a, float(rd.frame_depths[i]) / a,
                   float(rd.frame_forces[i]) / rd.units.force) for i in range(rd.n_frames)]
    system = sc.build_system(threads=1)
    roles = bud.classify_terms(system, sc.lattice.positions, sc.lattice.is_sheet)
    return sc, system, roles, frames


@pytest.fixture(scope="module")
def summary(run_dir):
    s = analyze_run(run_dir, frames="0,-1")
    on_disk = json.loads((run_dir / "analysis" / "summary.json").read_text())
    assert on_disk["force_budget"]["frames"] == s["force_budget"]["frames"]
    return s


def _rho(pos, box):
    d = pos[:, :2] - box * np.floor(pos[:, :2] / box + 0.5)
    return np.hypot(d[:, 0], d[:, 1])


def _min_image(d, box):
    d = d.copy()
    d[:2] -= box * np.floor(d[:2] / box + 0.5)
    return d


def test_roles_by_what_the_terms_act_on(scene):
    sc, system, roles, _ = scene
    assert roles.sheet == [t for t in ("stretch", "bending", "contact") if system.has(t)]
    assert roles.liquid == ["liquid_springs"]
    assert roles.body == [sc.gravity_term] and roles.indenter == "indenter"

    class SurfaceLike(Term):
        """A new internal term on the liquid bonds, unknown to the budget by name."""

        name = "some_new_liquid_model"
        internal = True

        def __init__(self, bonds):
            self.bonds = np.ascontiguousarray(bonds, np.int64)

        def compute(self, pos, box, fbuf, ebuf, vbuf=None):
            v, want = virial_args(vbuf)
            w = np.ones(len(self.bonds))
            bond_kernel(pos, box, self.bonds, 0.3, w, w, True, fbuf, ebuf, v, want)
            return float(ebuf.sum())

    from mdfilm.system import System

    lat = sc.lattice
    s2 = System(lat.positions, lat.box, [SurfaceLike(lat.liquid_bonds),
                                         Bending(lat.hinges, 1.0)], is_sheet=lat.is_sheet)
    r2 = bud.classify_terms(s2, lat.positions, lat.is_sheet)
    assert r2.liquid == ["some_new_liquid_model"] and r2.sheet == ["bending"]


def test_pair_term_is_the_sum_over_cut_bonds(scene):
    """P_T(r) of the liquid springs against an independent sum over the bonds the circle
    cuts, each bond's force on its inside end (exact up to rounding: 1e-12 gamma a)."""
    sc, system, roles, frames = scene
    pos, depth, _ = frames[-1]
    fb = bud.frame_budget(system, roles, pos, depth, sc.lattice.is_sheet,
                          sc.lattice.edge_ring)
    box = system.box
    rho = _rho(pos, box)
    k = system.term("liquid_springs").k
    bonds = system.term("liquid_springs").bonds
    for r in (fb.edge["r_max"] + 0.3, fb.edge["r_max"] + 2.7):
        expect = 0.0
        for i, j in bonds:
            if (rho[i] < r) == (rho[j] < r):
                continue
            inside, outside = (i, j) if rho[i] < r else (j, i)
            d = _min_image(pos[outside] - pos[inside], box)
            expect += k * d[2]  # zero-rest-length spring pulls the inside end towards outside
        got = bud._parts_factory(rho, bud.term_forces(system, pos), roles)(
            np.array([r]))["carried"]["liquid_springs"][0]
        assert abs(got - expect) < 1e-12 * max(1.0, abs(expect)), (r, got, expect)
        assert abs(expect) > 1e-3  # the circle does cut loaded bonds


def test_many_body_term_is_the_sum_over_cut_hinges(scene):
    """P_bending(r) against the hinges cut by the circle, each evaluated alone, summing its
    forces on its inside vertices (1e-12 relative)."""
    sc, system, roles, frames = scene
    pos, depth, _ = frames[-1]
    box = system.box
    rho = _rho(pos, box)
    hinges = system.term("bending").hinges
    C = system.term("bending").bending_modulus
    r = 0.5 * rho[sc.lattice.edge_ring].mean()
    inside = rho < r
    cut = [h for h in hinges if 0 < inside[h].sum() < 4]
    assert len(cut) > 10
    expect = 0.0
    fbuf = np.zeros((1, len(pos), 3))
    for h in cut:
        fbuf[:] = 0.0
        Bending(np.array([h]), C).compute(pos, box, fbuf, np.zeros(1))
        expect += fbuf[0, h[inside[h]], 2].sum()
    got = bud._parts_factory(rho, bud.term_forces(system, pos), roles)(
        np.array([r]))["carried"]["bending"][0]
    assert abs(got - expect) <= 1e-12 * max(abs(expect), 1e-6), (got, expect)


def test_closes_on_every_frame(summary):
    """The real run: the parts add up to the indenter's force within 2 % at every radius on
    every frame (issue 12). What is left is the relaxation's residual force (FIRE stops at
    max |f| < 1e-4 gamma a per particle): the identity itself is exact."""
    fb = summary["force_budget"]
    rows = fb["frames"]
    assert len(rows) == summary["run"]["n_frames"] >= 6
    assert fb["frames_without_contact"] == []
    for r in rows:
        assert r["closes"] and r["max_residual_over_force"] < bud.CLOSURE_TOL, r
        # the recomputed indenter force is the stored one (same positions, same kernel)
        assert r["force"] == pytest.approx(r["force_stored"], rel=1e-9)
        # past the edge only liquid terms and buoyancy are left, and they carry everything
        out = r["at_edge_outside"]
        assert abs(out["sheet"]) < 1e-9
        assert out["liquid"] + out["gravity"] + out["residual"] == pytest.approx(1.0, abs=1e-9)
        assert 0 < out["liquid"] < 1 and 0 < out["gravity"] < 1
        assert r["sheet_terms_on_liquid"] == []
    assert fb["closes_on_every_frame"] is True
    assert fb["terms"]["liquid"] == ["liquid_springs"]
    # the selected frames carry their curves
    assert [c["frame"] for c in fb["curves"]] == summary["selected_frames"]


def test_out_of_equilibrium_does_not_close(scene):
    """Push the probe 0.05 a deeper without relaxing: the disc's unbalanced force is then of
    the order of the force itself and the budget must say so."""
    sc, system, roles, frames = scene
    pos, depth, _ = frames[-1]
    fb = bud.frame_budget(system, roles, pos, depth + 0.05, sc.lattice.is_sheet,
                          sc.lattice.edge_ring)
    assert fb.max_residual > 10 * bud.CLOSURE_TOL


def test_edge_and_model_numbers(summary):
    rows = summary["force_budget"]["frames"]
    first, deepest = rows[0], rows[-1]
    # flat limit: the springs pull the edge with gamma (the measured lattice edge pull
    # 2 pi gamma R (0.97 + c dR/R), docs/VALIDATION.md) -- within 5 %
    assert first["edge"]["tension_over_gamma"] == pytest.approx(1.0, abs=0.05)
    # the meniscus angle from the liquid's pull and the sheet's slope: both small and
    # positive (the liquid pulls the depressed edge up), and of the model's order at depth
    e = deepest["edge"]
    assert 0 < e["meniscus_angle_force_deg"] < 45 and e["model_angle_deg"] > 0
    assert 0.3 < e["meniscus_angle_force_deg"] / e["model_angle_deg"] < 3
    en = deepest["energies"]
    for k in ("u_surface_over_model", "u_gravity_over_model"):
        assert en[k] is not None and 0.1 < en[k] < 10
    assert 0 <= deepest["profile_rms_minus_model_over_depth"] < 1


def test_stress_estimate_follows_the_exact_curve(summary):
    """The membrane-stress estimate -(1/dr) sum W^{rho z} over an annulus is the mean of P(r)
    across it; against the exact curve's mean over the same annulus, mid-sheet (0.3 W < r <
    0.8 W: away from the probe's contact and the edge's mixed bonds), within 25 %: a bond's
    virial is split between its two ends, so a bond cut by the annulus' edge counts wholly
    inside or outside it -- with ~30 sheet particles per annulus here that is the 10-20 %
    scatter seen."""
    for c in summary["force_budget"]["curves"]:
        r = np.asarray(c["r"])
        exact = np.asarray(c["sheet"]) + np.asarray(c["liquid"])
        fr = np.asarray(c["flux_r"])
        half = 0.5 * (fr[1] - fr[0])
        est = np.asarray(c["flux_sheet"]) + np.asarray(c["flux_liquid"])
        W = c["edge_radius"]
        m = np.flatnonzero((fr > 0.3 * W) & (fr < 0.8 * W))
        assert len(m) >= 3
        ex = np.array([exact[(r >= fr[k] - half) & (r < fr[k] + half)].mean() for k in m])
        np.testing.assert_allclose(est[m], ex, rtol=0.25)


def test_pictures(summary):
    files = summary["files"]
    for key in ("force_budget", "hoop_sign", "budget_frames"):
        assert key in files, summary.get("picture_problems")
        with open(files[key], "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_closes_through_regime_III(tmp_path):
    """The analyze test's scene (R = 10 a, l_c/a = 3, 12 depths to 1.4 l_curv: tilted gravity,
    contact, wrinkles) relaxed to 1e-5 gamma a: the budget closes within 2 % on every frame
    (at 1e-4 the shallowest frames, F ~ 0.1 gamma a, leave 2 % unbalanced)."""
    import copy

    from mdfilm.run import run
    from test_analyze import TINY

    d = copy.deepcopy(TINY)
    d["protocol"]["relax_ftol"] = 1e-5
    run(parse_config(d), out=tmp_path / "run")
    s = analyze_run(tmp_path / "run", pictures=False)
    fb = s["force_budget"]
    assert fb["closes_on_every_frame"], fb["worst_frame"]
