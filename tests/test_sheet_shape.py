"""``[film] shape_regularization``: the tension-field sheet's shape regulariser
(mdfilm.forces.sheet_shape). Its forces against finite differences run in test_forces.py
(the rough scene, alone and with every term) and its sparse Hessian's symmetry and PSD in
test_hessian_sparse.py; here what it must and must not do."""
from __future__ import annotations

import numpy as np
import pytest

from mdfilm.config import ConfigError, parse_config
from mdfilm.forces import SheetShape
from mdfilm.scene import Scene

from engine_fixtures import fd_forces, make_system
from run_configs import tiny_config
from test_graded import graded_config


def _flat(mesh) -> np.ndarray:
    pos = np.zeros((mesh.n, 3))
    pos[:, :2] = mesh.positions[:, :2]
    return pos


def test_no_force_under_a_dilation_and_rotation_of_a_graded_sheet():
    # zero for any similarity of each reference triangle, so a uniformly stretched sheet
    # (the taut axisymmetric state's local shape) feels nothing from it. Tolerance 1e-9 of
    # the force a shear of the same size gives: rounding of the per-triangle terms (~kappa
    # each) is ~1e-16 kappa. With the equilateral lattice's shape weights on the irregular
    # mesh (the bug this guards against) the dilated mesh's forces are O(kappa) instead.
    cfg = parse_config(graded_config(film={"shape_regularization": 0.01}))
    scene = Scene.from_config(cfg)
    mesh = scene.mesh
    term = SheetShape.build(scene)
    assert not term.uniform and len(term.triangles) > 100
    pos = _flat(mesh)
    c, s = np.cos(0.3), np.sin(0.3)
    similar = pos.copy()
    similar[:, 0] = 1.02 * (c * pos[:, 0] - s * pos[:, 1])
    similar[:, 1] = 1.02 * (s * pos[:, 0] + c * pos[:, 1])
    sheared = pos.copy()
    sheared[:, 0] += 0.02 * pos[:, 1]
    box = np.array([1e4, 1e4])  # the rotated sheet without periodic images

    def force(p):
        system = make_system(mesh, [term], p)
        system.box = box
        f = np.zeros_like(p)
        e = system.compute(p, f, [term])
        return f, e

    f_shear, e_shear = force(sheared)
    f_sim, e_sim = force(similar)
    scale = np.abs(f_shear).max()
    assert scale > 1e-6 and e_shear > 0
    assert np.abs(f_sim).max() <= 1e-9 * scale
    assert abs(e_sim) <= 1e-9 * e_shear
    wrong = SheetShape(term.triangles, 0.01)  # equilateral weights on the irregular mesh
    fw = np.zeros_like(similar)
    system = make_system(mesh, [wrong], similar)
    system.box = box
    system.compute(similar, fw, [wrong])
    assert np.abs(fw).max() > 1e-2 * scale


def test_energy_grows_without_bound_as_a_sheet_triangle_collapses():
    # what it is for: the slack sheet lets a triangle collapse at no cost (docs/MESH.md);
    # the regulariser's energy grows as 1/A. Crushing one vertex onto its opposite edge's
    # midpoint from 0.1 % to 0.01 % of its height multiplies it by 10 (1/A; the Dirichlet
    # energy D tends to that of the flattened triangle), within 1 %.
    cfg = parse_config(graded_config(film={"shape_regularization": 0.01}))
    scene = Scene.from_config(cfg)
    mesh = scene.mesh
    term = SheetShape.build(scene)
    pos = _flat(mesh)
    i, j, k = (int(v) for v in term.triangles[len(term.triangles) // 2])
    one = SheetShape(term.triangles[[len(term.triangles) // 2]], 0.01,
                     term.shape[:, [len(term.triangles) // 2]],
                     term.area0[[len(term.triangles) // 2]])
    mid = 0.5 * (pos[j] + pos[k])

    def energy(frac):
        p = pos.copy()
        p[i] = mid + frac * (pos[i] - mid)
        system = make_system(mesh, [one], p)
        return system.compute(p, np.zeros_like(p), [one])

    assert energy(1.0) == pytest.approx(0.0, abs=1e-12)
    ratio = energy(1e-4) / energy(1e-3)
    assert ratio == pytest.approx(10.0, rel=0.01)


def test_the_key_is_refused_on_the_bond_sheet_and_absent_at_its_default():
    with pytest.raises(ConfigError, match="film.shape_regularization") as e:
        parse_config(tiny_config(film={"shape_regularization": 0.01}))
    assert "\n" not in str(e.value)
    with pytest.raises(ConfigError, match="film.shape_regularization"):
        parse_config(graded_config(film={"shape_regularization": -0.1}))
    # the default leaves the term out and the config's identity as before the key existed
    cfg = parse_config(graded_config())
    assert "shape_regularization" not in cfg.identity()["film"]
    assert not Scene.from_config(cfg).decisions["sheet_shape"].on
    on = parse_config(graded_config(film={"shape_regularization": 0.01}))
    assert on.identity()["film"]["shape_regularization"] == 0.01
    assert Scene.from_config(on).decisions["sheet_shape"].on


def test_forces_match_finite_differences_on_a_rough_graded_sheet():
    # test_forces.py checks the term on the uniform lattice (equilateral weights); here the
    # graded mesh's shape-weighted path, on a rough state (in-plane jitter 0.1 of the local
    # size, out-of-plane 0.3 a). Tolerance as there: central differences with h = 1e-6 err
    # by ~1e-12 x the stiffness (truncation) and ~1e-16 |U| / h (rounding), far below 1e-6
    # of the largest force.
    cfg = parse_config(graded_config(film={"shape_regularization": 0.05}))
    scene = Scene.from_config(cfg)
    mesh = scene.mesh
    term = SheetShape.build(scene)
    rng = np.random.default_rng(3)
    pos = _flat(mesh)
    pos[:, :2] += 0.1 * mesh.min_spacing * rng.uniform(-1, 1, size=(mesh.n, 2))
    pos[:, 2] += 0.3 * rng.uniform(-1, 1, size=mesh.n)
    system = make_system(mesh, [term], pos)
    idx = np.unique(term.triangles[::37].ravel())  # a sample of the sheet's particles
    f, fd = fd_forces(system, pos, [term], idx=idx)
    scale = np.abs(f[idx]).max()
    assert scale > 0
    assert np.abs(fd[idx] - f[idx]).max() <= 1e-6 * scale
