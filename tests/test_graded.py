"""The graded mesh in a scene (issue 24): its config, its bad inputs, and a run end to end.

What a graded run must show here is that the whole pipeline carries a non-uniform mesh —
config, scene, terms (on their per-element constants, not the stencil), protocol, outputs —
and that what it measures obeys the constraints that hold on any mesh: vertical force balance
(Archimedes, the run's own convergence test at its tolerance) and a force that grows with
depth. The accuracy against the uniform lattice and the mesh convergence are longer runs
(docs/PERFORMANCE.md, ``-m slow``).
"""
from __future__ import annotations

import copy
import subprocess
import sys

import numpy as np
import pytest

from mdfilm.config import ConfigError, parse_config
from mdfilm.scene import Scene

from run_configs import LC, tiny_config


def graded_config(**tables) -> dict:
    d = tiny_config(lc_over_a=2.0, R_over_lc=3.0, n_depths=4, depth_over_lcurv=0.6,
                    gamma_over_Y=1e-2)
    d["film"]["model"] = "tension_field"
    d["domain"].update({"mesh": "graded", "film_spacing": LC / 4.0, "grading": 1.3})
    d["indenter"]["radius"] = 0.2 * LC
    d["protocol"]["min_depth"] = 0.2 * d["indenter"]["depth"]
    for t, body in tables.items():
        d.setdefault(t, {}).update(body)
    return d


def test_a_graded_scene_is_fine_at_the_probe_and_runs_on_scatter_kernels():
    cfg = parse_config(graded_config())
    scene = Scene.from_config(cfg)
    mesh = scene.mesh
    assert mesh.kind == "graded" and not mesh.uniform
    a = cfg.domain.spacing
    # the auto min_spacing is half the probe radius; the mesh's finest bonds are that size
    assert mesh.min_spacing * a == pytest.approx(0.1 * LC, rel=0.3)
    # the node count the config estimated before building, within 15 %
    assert cfg.n_particles == pytest.approx(mesh.n, rel=0.15)
    system = scene.build_system(threads=1)
    plan, fused, rest = system.plan()
    assert plan is None and not fused, "a graded mesh must run on the scatter kernels"
    names = set(scene.active)
    assert {"tension_field", "liquid_springs", "indenter"} <= names
    assert "stretch" not in names and "contact" not in names


BAD = [
    ("seung_nelson_sheet", {"film": {"model": "lattice"}}, "film.model"),
    ("min_spacing_above_spacing", {"domain": {"min_spacing": 1.0}}, "domain.min_spacing"),
    ("contact_on", {"physics": {"contact": "on"}}, "physics.contact"),
    ("too_many_nodes", {"domain": {"min_spacing": 1e-7, "grading": 1.0}}, "domain.min_spacing"),
]


@pytest.mark.parametrize("name,change,key", BAD, ids=[b[0] for b in BAD])
def test_bad_graded_config_names_the_key(name, change, key):
    d = graded_config()
    for t, body in copy.deepcopy(change).items():
        d.setdefault(t, {}).update(body)
    with pytest.raises(ConfigError) as info:
        parse_config(d)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(key), msg


def _write_toml(path, d):
    lines = []
    for t, body in d.items():
        lines.append(f"[{t}]")
        for k, v in body.items():
            lines.append(f"{k} = {v!r}" if not isinstance(v, str) else f'{k} = "{v}"')
    path.write_text("\n".join(lines) + "\n")


def test_the_cli_refuses_a_bad_graded_config_with_exit_2(tmp_path):
    d = graded_config(film={"model": "lattice"})
    cfg = tmp_path / "bad.toml"
    _write_toml(cfg, d)
    res = subprocess.run([sys.executable, "-m", "mdfilm", "run", str(cfg), "--out",
                          str(tmp_path / "out")], capture_output=True, text=True, timeout=300)
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.strip().splitlines() if ln]
    assert len(lines) == 1 and "film.model" in lines[0], res.stderr
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_a_graded_run_balances_the_probe_force_and_grows_with_depth(tmp_path):
    from mdfilm.simulation import Simulation

    cfg = parse_config(graded_config())
    sim = Simulation(Scene.from_config(cfg))
    recs = sim.run()
    F = np.array([r.force for r in recs])
    assert np.isfinite(F).all() and len(F) == 4
    assert np.all(np.diff(F) > 0)
    for r in recs:
        assert r.converged
        # the relaxation's own Archimedes test, at the config's tolerance
        assert r.archimedes <= cfg.protocol.archimedes_tol


def test_a_graded_mesh_over_the_memory_budget_names_the_graded_keys():
    from mdfilm.io.resources import MemoryLimit, budget_problem

    limit = MemoryLimit(1e6, {"test limit": 1e6})
    msg = budget_problem(1_000_000, 10, None, limit)
    assert msg is not None and "\n" not in msg
    assert msg.startswith("domain.min_spacing / domain.spacing"), msg
    assert budget_problem(10, 10, None, MemoryLimit(1e12, {"big": 1e12})) is None


def test_a_graded_run_past_the_self_contact_depth_is_warned_about():
    # no self-contact on graded meshes: the R/l_c = 8 film passed through itself at 0.95
    # l_curv (docs/MESH.md), so a run asking for more than GRADED_NO_CONTACT_DEPTH says so
    from mdfilm.config import GRADED_NO_CONTACT_DEPTH

    shallow = parse_config(graded_config())
    assert shallow.indenter.depth / shallow.curvature_length < GRADED_NO_CONTACT_DEPTH
    assert not [w for w in shallow.warnings if "self-contact" in w]
    d = graded_config()
    d["indenter"]["depth"] *= 2.0  # 1.2 l_curv
    deep = parse_config(d)
    hits = [w for w in deep.warnings if "self-contact" in w]
    assert len(hits) == 1 and "indenter.depth" in hits[0]
    lattice = parse_config(tiny_config(depth_over_lcurv=1.2))
    assert not [w for w in lattice.warnings if "self-contact" in w]
