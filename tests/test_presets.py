"""Quality presets (mdfilm.presets, ``[run] preset``): fast, parse level, no simulation."""
from __future__ import annotations

import copy
import dataclasses
import tomllib

import pytest

from mdfilm import presets
from mdfilm.config import Config, ConfigError, Integrator, Protocol, parse_config

BASE = {
    "film": {"radius": 0.011, "thickness": 8e-6, "youngs_modulus": 9e6},
    "liquid": {"surface_tension": 0.072, "density": 1000.0},
    "domain": {"half_width": 0.0223, "spacing": 0.677e-3},
    "indenter": {"radius": 0.677e-3, "depth": 0.013},
}


def cfg_with(**tables) -> Config:
    d = copy.deepcopy(BASE)
    for t, body in tables.items():
        d.setdefault(t, {}).update(body)
    return parse_config(d)


def value(cfg: Config, dotted: str):
    t, k = dotted.split(".")
    return getattr(getattr(cfg, t), k)


def test_every_preset_names_the_same_known_keys():
    keys = set(presets.PRESETS["standard"])
    assert set(presets.PRESETS) == {"draft", "standard", "publication"}
    for name, body in presets.PRESETS.items():
        assert set(body) == keys, name
        parse_config({**copy.deepcopy(BASE), "run": {"preset": name}})  # values are valid


def test_standard_is_the_documented_defaults():
    """A config without a preset (or with "standard") runs exactly as before presets."""
    defaults = {"protocol": Protocol(), "integrator": Integrator()}
    for dotted, v in presets.PRESETS["standard"].items():
        t, k = dotted.split(".")
        assert getattr(defaults[t], k) == v, dotted
    assert cfg_with() == cfg_with(run={"preset": "standard"})
    assert cfg_with().protocol == Protocol() and cfg_with().integrator == Integrator()


@pytest.mark.parametrize("name", ["draft", "publication"])
def test_preset_fills_unwritten_keys(name):
    cfg = cfg_with(run={"preset": name})
    for dotted, v in presets.PRESETS[name].items():
        assert value(cfg, dotted) == v
    assert dict(cfg.preset_filled) == presets.PRESETS[name]


def test_draft_is_looser_and_publication_no_looser_than_standard():
    d, s, p = (presets.PRESETS[n] for n in ("draft", "standard", "publication"))
    for k in s:
        assert d[k] > s[k] >= p[k], k
    # the FIRE tolerances are tighter for publication (dt_safety: below 0.5 nothing changes)
    assert p["protocol.relax_ftol"] < s["protocol.relax_ftol"]
    assert p["protocol.archimedes_tol"] < s["protocol.archimedes_tol"]


@pytest.mark.parametrize("name", ["draft", "standard", "publication"])
def test_explicit_keys_win(name):
    cfg = cfg_with(run={"preset": name}, protocol={"relax_ftol": 3e-7},
                   integrator={"dt_safety": 0.7})
    assert cfg.protocol.relax_ftol == 3e-7
    assert cfg.integrator.dt_safety == 0.7
    filled = dict(cfg.preset_filled)
    assert "protocol.relax_ftol" not in filled and "integrator.dt_safety" not in filled
    assert cfg.protocol.archimedes_tol == presets.PRESETS[name]["protocol.archimedes_tol"]
    assert filled["protocol.archimedes_tol"] == presets.PRESETS[name]["protocol.archimedes_tol"]


def test_explicit_key_equal_to_the_default_still_wins():
    cfg = cfg_with(run={"preset": "draft"}, protocol={"relax_ftol": 1e-5})
    assert cfg.protocol.relax_ftol == 1e-5
    assert cfg.protocol.archimedes_tol == presets.PRESETS["draft"]["protocol.archimedes_tol"]


def test_other_keys_untouched():
    a, b = cfg_with(), cfg_with(run={"preset": "draft"})
    assert a.film == b.film and a.domain == b.domain and a.physics == b.physics
    assert a.protocol.n_depths == b.protocol.n_depths
    assert dataclasses.replace(b.protocol, relax_ftol=a.protocol.relax_ftol,
                               archimedes_tol=a.protocol.archimedes_tol) == a.protocol


def test_input_mapping_not_modified():
    d = copy.deepcopy(BASE)
    d["run"] = {"preset": "publication"}
    before = copy.deepcopy(d)
    parse_config(d)
    assert d == before


def test_bad_preset_is_a_config_error():
    with pytest.raises(ConfigError) as e:
        cfg_with(run={"preset": "fast"})
    assert e.value.key == "run.preset"
    with pytest.raises(ConfigError) as e:
        cfg_with(run={"preset": 3})
    assert e.value.key == "run.preset"


def test_round_trip_and_toml():
    cfg = cfg_with(run={"preset": "draft"}, protocol={"relax_ftol": 2e-4})
    again = parse_config(cfg.to_dict())
    assert again == cfg
    assert parse_config(tomllib.loads(cfg.to_toml())) == cfg
    # the resolved config writes every key, so the preset fills nothing on the way back
    assert again.preset_filled == ()


def test_with_overrides_changes_the_preset():
    cfg = cfg_with(run={"preset": "draft"}, protocol={"relax_ftol": 2e-4})
    pub = cfg.with_overrides({"run.preset": "publication"})
    assert pub.protocol.archimedes_tol == presets.PRESETS["publication"]["protocol.archimedes_tol"]
    assert pub.integrator.dt_safety == presets.PRESETS["publication"]["integrator.dt_safety"]
    assert pub.protocol.relax_ftol == 2e-4  # written in the config: stays
    same = cfg.with_overrides({"film.radius": 0.012})
    assert same.protocol.archimedes_tol == presets.PRESETS["draft"]["protocol.archimedes_tol"]


def test_describe_names_what_the_preset_filled():
    cfg = cfg_with(run={"preset": "draft"}, protocol={"relax_ftol": 2e-4})
    (line,) = presets.describe(cfg)
    assert "'draft'" in line
    assert "protocol.relax_ftol = 0.0002 (config)" in line
    assert "protocol.archimedes_tol = 0.01 (preset)" in line


def test_run_log_names_the_preset(tmp_path):
    pytest.importorskip("h5py")
    import mdfilm.run as mr
    from run_configs import small_config

    d = small_config(n_depths=4, run={"preset": "draft", "threads": 1})
    del d["protocol"]["archimedes_tol"]  # left to the preset
    lines = []
    mr.run(parse_config(d), out=tmp_path / "r", log=lines.append)
    text = "\n".join(lines)
    assert "preset: 'draft'" in text
    assert "protocol.relax_ftol = 0.001 (config)" in text
    assert "protocol.archimedes_tol = 0.01 (preset)" in text


# ---------------------------------------------------------------------------------------------
# protocol.speed_ramp (the dynamic-mode option the accuracy study added, docs/ACCURACY.md)
# ---------------------------------------------------------------------------------------------

def test_speed_ramp_is_parsed_and_warned_in_quasistatic_mode():
    assert cfg_with().protocol.speed_ramp is False
    assert cfg_with(protocol={"mode": "dynamic", "speed_ramp": True}).protocol.speed_ramp
    cfg = cfg_with(protocol={"speed_ramp": True})
    assert any("protocol.speed_ramp" in w and "ignored" in w for w in cfg.warnings)
    assert not any("speed_ramp" in w for w in cfg_with().warnings)
    with pytest.raises(ConfigError) as e:
        cfg_with(protocol={"speed_ramp": 1})
    assert e.value.key == "protocol.speed_ramp"


def test_speed_ramp_moves_the_probe_with_speed_proportional_to_depth():
    import numpy as np

    from run_configs import small_config
    from mdfilm.scene import Scene
    from mdfilm.simulation import Simulation

    d = small_config(n_depths=4, protocol={"mode": "dynamic", "speed": 0.01,
                                           "speed_ramp": True})
    sim = Simulation(Scene.from_config(parse_config(d)))
    dyn = sim.protocol  # the Dynamic protocol moves the probe
    dyn.turn = (0, 0.0, 1.0)
    dyn.speed = 0.01
    d_r = float(sim.schedule[0])

    def depth(step):
        dyn.move_probe(step)
        return sim.indenter.depth

    n_r = d_r / (dyn.speed * sim.dt)  # steps to reach d_r at the constant speed
    assert depth(int(n_r * 0.5)) == pytest.approx(dyn.speed * sim.dt * int(n_r * 0.5))
    for k in (1.5, 3.0):  # beyond d_r: d(step) = d_r exp(u/d_r - 1), u = speed dt step
        s = int(n_r * k)
        assert depth(s) == pytest.approx(d_r * np.exp(dyn.speed * sim.dt * s / d_r - 1.0))
        v = (depth(s + 1) - depth(s)) / sim.dt
        assert v == pytest.approx(dyn.speed * depth(s) / d_r, rel=1e-3)
    # unloading from a turning point mirrors it: up at speed ~ depth, back to d_r exactly
    top = depth(int(n_r * 3))
    dyn.turn = (int(n_r * 3), top, -1.0)
    back = int(n_r * 3) + int(round(d_r * np.log(top / d_r) / (dyn.speed * sim.dt)))
    assert depth(back) == pytest.approx(d_r, rel=1e-3)
    # without the ramp: the constant speed, as before
    sim.cfg = parse_config(small_config(n_depths=4, protocol={"mode": "dynamic",
                                                              "speed": 0.01}))
    dyn.turn = (0, 0.0, 1.0)
    assert depth(int(n_r * 3)) == pytest.approx(dyn.speed * sim.dt * int(n_r * 3))
