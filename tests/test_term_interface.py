"""The term interface's single statements: each term's config switch (``enabled``) rules both
its decision and its omega^2 bound; Y and B from (E, t, nu) and back; the one time-step check;
the dimensionless-groups scene builder."""
from __future__ import annotations

import math

import pytest

from run_configs import small_config
from mdfilm.config import ConfigError, Integrator, parse_config, time_step
from mdfilm.forces import TERMS, bath_stiffness, gravity_of, probe_of
from mdfilm.scene import Scene, SceneParameters
from mdfilm.scenes import Groups, annulus_pull
from mdfilm.units import film_from_moduli, film_moduli

#: config switches, each with the terms it forces off (and on)
SWITCHES = [
    ({"physics": {"bending": "off"}}, {"bending"}, set()),
    ({"physics": {"bending": "on"}}, set(), {"bending"}),
    ({"physics": {"contact": "off"}}, {"contact"}, set()),
    ({"physics": {"contact": "on"}}, set(), {"contact"}),
    ({"physics": {"gravity": "off"}}, {"gravity_linear", "tilted_gravity"}, set()),
    ({"physics": {"gravity": "linear"}}, {"tilted_gravity"}, {"gravity_linear"}),
    ({"physics": {"gravity": "tilted"}}, {"gravity_linear"}, {"tilted_gravity"}),
    ({"film": {"model": "tension_field"}}, {"stretch"}, {"tension_field"}),
    ({"liquid": {"model": "area"}}, {"liquid_springs"}, {"area_liquid"}),
]


@pytest.mark.parametrize("tables,off,on", SWITCHES,
                         ids=[str(s[0]).replace(" ", "") for s in SWITCHES])
def test_enabled_rules_decision_and_omega_bound(tables, off, on):
    cfg = parse_config(small_config(n_depths=2, **tables))
    scene = Scene.from_config(cfg)
    params = SceneParameters.from_config(cfg)
    for name, cls in TERMS.items():
        forced = cls.enabled(cfg)
        if name in off:
            assert forced is not None and not forced.on, name
            assert not scene.decisions[name].on, name
            assert scene.decisions[name].reason == forced.reason
            assert cls.omega2_enabled(params) == 0.0, name
        elif name in on:  # forced on, or (a model key naming it) left to the scene
            assert forced is None or forced.on, name
            assert scene.decisions[name].on, name
            assert cls.omega2_enabled(params) == cls.omega2_of(params) > 0.0, name
    # the default config forces none of the [physics] switched terms either way
    default = parse_config(small_config(n_depths=2))
    for name in ("bending", "contact", "gravity_linear", "tilted_gravity", "stretch",
                 "liquid_springs"):
        assert TERMS[name].enabled(default) is None, name
    for name in ("tension_field", "area_liquid"):  # the other models' terms: off
        assert not TERMS[name].enabled(default).on, name


def test_term_without_switch_is_left_to_the_scene():
    cfg = parse_config(small_config(n_depths=2))
    assert TERMS["indenter"].enabled(cfg) is None
    params = SceneParameters.from_config(cfg)
    assert TERMS["indenter"].omega2_enabled(params) == TERMS["indenter"].omega2_of(params)


def test_capabilities_pick_the_gravity_and_the_bath_springs():
    scene = Scene.from_config(parse_config(small_config(n_depths=2,
                                                        physics={"gravity": "linear"})))
    system = scene.build_system(threads=1)
    assert gravity_of(system.terms).name == scene.gravity_term == "gravity_linear"
    assert probe_of(system.terms) is system.term("indenter")
    assert probe_of([t for t in system.terms if t.name != "indenter"]) is None
    springs = next(t for t in system.terms if t.bath_stiffness is not None)
    assert bath_stiffness(system.terms) == springs.k == pytest.approx(1.0 / math.sqrt(3.0))
    off = Scene.from_config(parse_config(small_config(n_depths=2, physics={"gravity": "off"})))
    assert off.gravity_term is None and gravity_of(off.build_terms()) is None
    area = Scene.from_config(parse_config(small_config(n_depths=2, liquid={"model": "area"})))
    assert bath_stiffness(area.build_terms()) == pytest.approx(1.0 / math.sqrt(3.0))


def test_film_moduli_and_inverse():
    E, t, nu = 3.4e9, 213e-9, 0.3
    Y, B = film_moduli(E, t, nu)
    assert Y == pytest.approx(E * t, rel=1e-15)
    assert B == pytest.approx(E * t ** 3 / (12 * (1 - nu ** 2)), rel=1e-15)
    E2, t2 = film_from_moduli(Y, B, nu)
    assert E2 == pytest.approx(E, rel=1e-12) and t2 == pytest.approx(t, rel=1e-12)
    cfg = parse_config(small_config(n_depths=2))
    f = cfg.film
    assert (cfg.stretching_modulus, cfg.bending_modulus) == film_moduli(
        f.youngs_modulus, f.thickness, f.poisson_ratio)


def test_time_step_check():
    w = 10.0
    assert time_step(Integrator(), w) == (Integrator().dt_safety / w, 0.2, None)
    assert time_step(Integrator(dt=0.1), w) == (0.1, 0.2, None)
    with pytest.raises(ConfigError) as e:
        time_step(Integrator(dt=0.2), w)
    assert e.value.key == "integrator.dt" and "stability limit" in str(e.value)
    dt, limit, warning = time_step(Integrator(dt=0.3, allow_unstable_dt=True), w)
    assert (dt, limit) == (0.3, 0.2) and "allow_unstable_dt" in warning


def test_groups_config_reproduces_the_groups():
    gr = Groups(R_over_lc=8.0, lc_over_a=3.0, gamma_over_Y=1e-4, eps=8e-4, margin_lc=3.0)
    d = gr.config(indenter_radius=gr.capillary_length, depth=2.0 * gr.curvature_length,
                  min_depth=0.3 * gr.curvature_length, n_depths=4,
                  protocol={"mode": "quasistatic"})
    cfg = parse_config(d)
    lc = cfg.capillary_length
    assert lc == pytest.approx(gr.capillary_length, rel=1e-14)
    assert cfg.film.radius / lc == pytest.approx(8.0, rel=1e-12)
    assert lc / cfg.domain.spacing == pytest.approx(3.0, rel=1e-12)
    assert cfg.liquid.surface_tension / cfg.stretching_modulus == pytest.approx(1e-4, rel=1e-12)
    assert cfg.bendability == pytest.approx(8e-4, rel=1e-12)
    assert cfg.domain.half_width == pytest.approx(cfg.film.radius + 3.0 * lc, rel=1e-14)
    assert cfg.protocol.mode == "quasistatic" and cfg.protocol.n_depths == 4
    assert "poisson_ratio" not in d["film"]
    assert Groups(8.0, 3.0, 1e-4, 8e-4, poisson_ratio=0.3).config(
        indenter_radius=1e-3, depth=1e-3)["film"]["poisson_ratio"] == 0.3


def test_annulus_pull_is_the_model_limit_over_its_flat_value():
    from mdfilm.analysis.model_limits import edge_pull_annulus

    R, L = 10.0, 20.0
    assert annulus_pull(0.0, R, L) == pytest.approx(1.0, rel=1e-15)
    assert annulus_pull(0.1, R, L) == pytest.approx(1.0 + 0.1 * 500.0 / 300.0, rel=1e-14)
    assert annulus_pull(0.2, R, L) * 2 * math.pi * R == pytest.approx(
        edge_pull_annulus(0.2, R, L), rel=1e-14)
