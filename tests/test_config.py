"""Config loading and validation (mdfilm.config): fast, no simulation."""
from __future__ import annotations

import copy
import math
import re
import sys
import types
from pathlib import Path

import pytest

from mdfilm.config import (
    AUTO,
    MISSING,
    ConfigError,
    Integrator,
    Output,
    Physics,
    Protocol,
    Run,
    lattice_shape,
    load_config,
    parse_config,
)

ROOT = Path(__file__).resolve().parents[1]

# A valid scene without warnings: R = 11 mm, l_c/a = 4, half_width ~ R + 4 l_c, gamma/Y = 1e-3,
# eps = 8e-4 (wrinkle wavelength 4.25 a, resolved), indenter radius = a.
BASE = {
    "film": {"radius": 0.011, "thickness": 8e-6, "youngs_modulus": 9e6},
    "liquid": {"surface_tension": 0.072, "density": 1000.0},
    "domain": {"half_width": 0.0223, "spacing": 0.677e-3},
    "indenter": {"radius": 0.677e-3, "depth": 0.013},
}
LC = math.sqrt(0.072 / (1000.0 * 9.81))  # capillary length of BASE, m


# ---------------------------------------------------------------------------------------------
# A tiny TOML writer (independent of the code under test), so bad configs go through the file
# ---------------------------------------------------------------------------------------------

def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def dump_toml(d: dict) -> str:
    top = [f"{k} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, dict)]
    out = top[:]
    for t, body in d.items():
        if isinstance(body, dict):
            out.append(f"\n[{t}]")
            out += [f"{k} = {_toml_value(v)}" for k, v in body.items()]
    return "\n".join(out) + "\n"


def write(tmp_path: Path, d: dict, name: str = "cfg.toml") -> Path:
    p = tmp_path / name
    p.write_text(dump_toml(d))
    return p


def with_(**changes):
    """A mutation of BASE: ``with_(**{"film.radius": -1})``; value ``None`` deletes the key,
    a dotted key without a dot addresses a whole table (or a top-level key)."""
    def mutate(d):
        for dotted, v in changes.items():
            t, _, k = dotted.partition(".")
            if not k:
                if v is None:
                    d.pop(t, None)
                else:
                    d[t] = v
                continue
            tab = d.setdefault(t, {})
            if v is None:
                tab.pop(k, None)
            else:
                tab[k] = v
        return d
    return mutate


# ---------------------------------------------------------------------------------------------
# Bad configs: (id, mutation of BASE, dotted key the message must name, extra text it must hold)
# ---------------------------------------------------------------------------------------------

BAD = [
    # missing keys
    ("missing-film-radius", with_(**{"film.radius": None}), "film.radius", "missing"),
    ("missing-liquid-table", with_(liquid=None), "liquid.surface_tension", "liquid.density"),
    ("missing-indenter-depth", with_(**{"indenter.depth": None}), "indenter.depth", "missing"),
    # unknown names, with a did-you-mean
    ("unknown-key-typo", with_(**{"film.radus": 0.011}), "film.radus", 'did you mean "radius"'),
    ("unknown-key-typo-protocol", with_(**{"protocol.ndepths": 10}), "protocol.ndepths",
     'did you mean "n_depths"'),
    ("key-in-wrong-table", with_(**{"film.surface_tension": 0.072}), "film.surface_tension",
     "liquid.surface_tension"),
    ("unknown-table", with_(flim={"radius": 0.01}), "flim", "did you mean [film]"),
    ("unknown-table-no-match", with_(banana={"x": 1}), "banana", "unknown table"),
    ("top-level-key", with_(radius=0.011), "radius", "film.radius"),
    ("table-not-a-table", with_(run=3), "run", "not a table"),
    # wrong types
    ("array-for-number", with_(**{"film.radius": [0.011]}), "film.radius", "array"),
    ("string-for-number", with_(**{"film.thickness": "213e-9"}), "film.thickness",
     "without quotes"),
    ("word-for-number", with_(**{"liquid.density": "water"}), "liquid.density", "string"),
    ("bool-for-number", with_(**{"liquid.density": True}), "liquid.density", "boolean"),
    ("bool-for-int", with_(**{"protocol.n_depths": True}), "protocol.n_depths", "boolean"),
    ("float-for-int", with_(**{"protocol.n_depths": 60.5}), "protocol.n_depths", "integer"),
    ("integral-float-for-int", with_(**{"integrator.seed": 3.0}), "integrator.seed",
     "write it as 3"),
    ("string-for-bool", with_(**{"protocol.unload": "yes"}), "protocol.unload", "true or false"),
    ("number-for-choice", with_(**{"protocol.mode": 1}), "protocol.mode", "quasistatic"),
    # out of range
    ("negative-radius", with_(**{"film.radius": -0.01}), "film.radius", "positive length in m"),
    ("zero-spacing", with_(**{"domain.spacing": 0}), "domain.spacing", "positive"),
    ("zero-thickness", with_(**{"film.thickness": 0.0}), "film.thickness", "positive"),
    ("negative-modulus", with_(**{"film.youngs_modulus": -3.4e9}), "film.youngs_modulus",
     "Pa"),
    ("zero-gravity", with_(**{"liquid.gravity": 0.0}), "liquid.gravity", 'gravity = "off"'),
    ("nan-modulus", with_(**{"film.youngs_modulus": math.nan}), "film.youngs_modulus", "NaN"),
    ("inf-tension", with_(**{"liquid.surface_tension": math.inf}), "liquid.surface_tension",
     "infinity"),
    ("minus-inf-depth", with_(**{"indenter.depth": -math.inf}), "indenter.depth", "infinity"),
    ("poisson-half", with_(**{"film.poisson_ratio": 0.5}), "film.poisson_ratio", "(-1, 0.5)"),
    ("poisson-minus-one", with_(**{"film.poisson_ratio": -1}), "film.poisson_ratio",
     "(-1, 0.5)"),
    ("indenter-radius-zero", with_(**{"indenter.radius": 0.0}), "indenter.radius", "positive"),
    ("stiffness-bad-word", with_(**{"indenter.stiffness": "automatic"}), "indenter.stiffness",
     '"auto"'),
    ("stiffness-negative", with_(**{"indenter.stiffness": -5.0}), "indenter.stiffness",
     "positive"),
    ("n-depths-one", with_(**{"protocol.n_depths": 1}), "protocol.n_depths", ">= 2"),
    ("relax-ftol-zero", with_(**{"protocol.relax_ftol": 0}), "protocol.relax_ftol", "positive"),
    ("relax-max-iter-zero", with_(**{"protocol.relax_max_iter": 0}), "protocol.relax_max_iter",
     ">= 1"),
    ("record-every-zero", with_(**{"protocol.record_every": 0}), "protocol.record_every", ">= 1"),
    ("speed-zero", with_(**{"protocol.speed": 0.0}), "protocol.speed", "positive"),
    ("imperfection-negative", with_(**{"protocol.imperfection": -1e-3}),
     "protocol.imperfection", "non-negative"),
    ("temperature-negative", with_(**{"integrator.temperature": -1.0}),
     "integrator.temperature", "non-negative"),
    ("damping-negative", with_(**{"integrator.damping": -0.1}), "integrator.damping",
     "non-negative"),
    ("mass-zero", with_(**{"integrator.mass": 0}), "integrator.mass", "positive"),
    ("seed-negative", with_(**{"integrator.seed": -1}), "integrator.seed", ">= 0"),
    ("dt-safety-two", with_(**{"integrator.dt_safety": 2.0}), "integrator.dt_safety", "(0, 2)"),
    ("threads-negative", with_(**{"run.threads": -1}), "run.threads", ">= 0"),
    ("trajectory-every-zero", with_(**{"output.trajectory_every": 0}),
     "output.trajectory_every", ">= 1"),
    ("checkpoint-every-zero", with_(**{"output.checkpoint_every": 0}),
     "output.checkpoint_every", "positive"),
    ("contact-strength-zero", with_(**{"physics.contact_strength": 0.0}),
     "physics.contact_strength", "positive"),
    ("contact-skin-negative", with_(**{"physics.contact_skin": -0.3}), "physics.contact_skin",
     "positive"),
    # bad choices
    ("bad-mode", with_(**{"protocol.mode": "quasi-static"}), "protocol.mode",
     'did you mean "quasistatic"'),
    ("bad-gravity", with_(**{"physics.gravity": "tilt"}), "physics.gravity",
     'did you mean "tilted"'),
    ("bad-gravity-on", with_(**{"physics.gravity_on": "everything"}), "physics.gravity_on",
     '"interface", "sheet"'),
    ("bad-preset", with_(**{"run.preset": "fast"}), "run.preset", '"draft"'),
    ("bad-spacing-rule", with_(**{"protocol.spacing_rule": "geometric"}),
     "protocol.spacing_rule", '"log"'),
    # contradictions between values
    ("domain-too-small", with_(**{"domain.half_width": 0.011 + 1.5 * LC}), "domain.half_width",
     "film.radius + 2 l_c"),
    ("spacing-too-coarse", with_(**{"domain.spacing": LC / 1.8}), "domain.spacing", "l_c/a"),
    ("film-too-few-spacings", with_(**{"film.radius": 0.005}), "domain.spacing",
     "10 lattice spacings"),
    ("depth-beyond-domain", with_(**{"indenter.depth": 0.03}), "indenter.depth",
     "domain.half_width"),
    ("min-depth-equals-depth", with_(**{"protocol.min_depth": 0.013}), "protocol.min_depth",
     "indenter.depth"),
    ("min-depth-above-depth", with_(**{"protocol.min_depth": 0.02}), "protocol.min_depth",
     "less than"),
    ("contact-cutoff-below", with_(**{"physics.contact_cutoff": 0.5}), "physics.contact_cutoff",
     "slip through"),
    ("contact-cutoff-at-sqrt3", with_(**{"physics.contact_cutoff": math.sqrt(3.0)}),
     "physics.contact_cutoff", "second neighbours"),
    ("contact-cutoff-at-inv-sqrt3", with_(**{"physics.contact_cutoff": 1.0 / math.sqrt(3.0)}),
     "physics.contact_cutoff", "strictly between"),
    ("dt-unstable", with_(**{"integrator.dt": 0.05}), "integrator.dt", "allow_unstable_dt"),
    ("lattice-too-large", with_(**{"domain.spacing": 1e-5, "domain.half_width": 0.05,
                                   "indenter.depth": 0.01}), "domain.spacing", "GB"),
]


def test_enough_distinct_bad_configs():
    assert len(BAD) >= 25
    assert len({case[0] for case in BAD}) == len(BAD)


@pytest.mark.parametrize("name,mutate,key,text", BAD, ids=[c[0] for c in BAD])
def test_bad_config_raises_one_line_naming_key(tmp_path, name, mutate, key, text):
    d = mutate(copy.deepcopy(BASE))
    path = write(tmp_path, d)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    err = info.value
    msg = str(err)
    assert "\n" not in msg
    assert err.key == key
    assert msg.startswith(key), msg
    assert text in msg, msg
    assert err.expected and err.expected in msg
    assert err.source == str(path)
    assert isinstance(err, ValueError)
    # the same problem from a dict (no file) gives the same message
    with pytest.raises(ConfigError) as info2:
        parse_config(d)
    assert str(info2.value) == msg


# ---------------------------------------------------------------------------------------------
# File-level problems: the message names the file
# ---------------------------------------------------------------------------------------------

def _nonexistent(tmp_path):
    return tmp_path / "nope.toml"


def _directory(tmp_path):
    d = tmp_path / "adir.toml"
    d.mkdir()
    return d


def _not_toml(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("[film]\nradius = 0.011\nthickness = \n")
    return p


def _not_toml_python(tmp_path):
    p = tmp_path / "pythonic.toml"
    p.write_text("film = dict(radius=0.011)\n")
    return p


def _empty(tmp_path):
    p = tmp_path / "empty.toml"
    p.write_text("")
    return p


def _comments_only(tmp_path):
    p = tmp_path / "comments.toml"
    p.write_text("# nothing here\n\n")
    return p


def _binary(tmp_path):
    p = tmp_path / "binary.toml"
    p.write_bytes(b"\xff\xfe\x00\x01radius")
    return p


FILE_BAD = [
    ("unreadable-missing-file", _nonexistent, "cannot read"),
    ("unreadable-directory", _directory, "cannot read"),
    ("not-toml", _not_toml, "line 3"),
    ("not-toml-python-syntax", _not_toml_python, "not valid TOML"),
    ("empty-file", _empty, "empty"),
    ("comments-only", _comments_only, "no settings"),
    ("not-utf8", _binary, "UTF-8"),
]


@pytest.mark.parametrize("name,make,text", FILE_BAD, ids=[c[0] for c in FILE_BAD])
def test_bad_file_raises_one_line_naming_file(tmp_path, name, make, text):
    path = make(tmp_path)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert info.value.key is None
    assert path.name in msg and msg.startswith(str(path))
    assert text in msg, msg


def test_total_bad_cases_at_least_25():
    assert len(BAD) + len(FILE_BAD) >= 25


def test_error_format_matches_the_documented_example():
    with pytest.raises(ConfigError) as info:
        parse_config(with_(**{"film.radius": -0.01})(copy.deepcopy(BASE)))
    err = info.value
    assert str(err) == "film.radius = -0.01: expected a positive length in m"
    assert (err.key, err.value, err.expected) == ("film.radius", -0.01,
                                                  "a positive length in m")


def test_missing_key_lists_the_others():
    with pytest.raises(ConfigError) as info:
        parse_config({})
    err = info.value
    assert err.key == "film.radius" and err.value is MISSING
    for k in ("film.thickness", "liquid.density", "domain.spacing", "indenter.depth"):
        assert k in str(err)


def test_not_a_mapping():
    with pytest.raises(ConfigError):
        parse_config([1, 2, 3])


# ---------------------------------------------------------------------------------------------
# Good configs
# ---------------------------------------------------------------------------------------------

def test_minimal_config_loads_with_documented_defaults(tmp_path):
    cfg = load_config(write(tmp_path, BASE))
    assert cfg.source == str(tmp_path / "cfg.toml")
    assert cfg.film.poisson_ratio == pytest.approx(1.0 / 3.0)
    assert cfg.liquid.gravity == 9.81
    assert cfg.indenter.stiffness == AUTO
    assert cfg.physics == Physics(gravity="auto", gravity_on="interface", contact="auto",
                                  bending="auto", contact_cutoff=1.0, contact_strength=20.0,
                                  contact_skin=0.3)
    assert cfg.protocol == Protocol(mode="quasistatic", min_depth="auto", n_depths=60,
                                    spacing_rule="log", unload=False, speed="auto",
                                    relax_ftol=1e-5, relax_max_iter=200000,
                                    record_every="auto", imperfection=1e-3)
    assert cfg.integrator == Integrator(dt="auto", dt_safety=0.5, damping="auto",
                                        temperature=0.0, seed=0, mass=1.0,
                                        allow_unstable_dt=False)
    assert cfg.output == Output(trajectory_every=1, checkpoint_every=60.0)
    assert cfg.run == Run(threads=0, preset="standard")
    # values are plain Python types; ints given for floats become floats
    assert isinstance(cfg.physics.contact_cutoff, float)
    assert isinstance(cfg.protocol.n_depths, int)
    assert cfg.warnings == ()  # BASE is a clean scene (indenter radius = a, nu = 1/3)


def test_ints_accepted_for_floats():
    d = copy.deepcopy(BASE)
    d["liquid"]["density"] = 1000
    d["physics"] = {"contact_strength": 20}
    cfg = parse_config(d)
    assert cfg.liquid.density == 1000.0 and isinstance(cfg.liquid.density, float)
    assert isinstance(cfg.physics.contact_strength, float)


def test_explicit_values_are_kept():
    d = copy.deepcopy(BASE)
    d["indenter"]["stiffness"] = 500
    d["physics"] = {"gravity": "tilted", "gravity_on": "sheet", "contact": "on",
                    "bending": "off", "contact_cutoff": 1.2}
    d["protocol"] = {"mode": "dynamic", "min_depth": 1e-5, "n_depths": 10,
                     "spacing_rule": "linear", "unload": True, "speed": 1e-3,
                     "record_every": 100}
    d["integrator"] = {"dt": 1e-3, "damping": 0.1, "temperature": 1e-6, "seed": 7}
    d["run"] = {"threads": 4, "preset": "draft"}
    cfg = parse_config(d)
    assert cfg.indenter.stiffness == 500.0
    assert cfg.physics.gravity == "tilted" and cfg.physics.bending == "off"
    assert cfg.protocol.min_depth == 1e-5 and cfg.protocol.record_every == 100
    assert cfg.integrator.seed == 7 and cfg.run.threads == 4
    assert cfg.warnings == ()


def test_to_dict_round_trips(tmp_path):
    d = copy.deepcopy(BASE)
    d["film"]["poisson_ratio"] = 0.35
    d["protocol"] = {"min_depth": 2e-5, "unload": True}
    cfg = parse_config(d, source="x.toml")
    full = cfg.to_dict()
    assert set(full) == {"film", "liquid", "domain", "indenter", "physics", "protocol",
                         "integrator", "output", "run"}
    assert full["protocol"]["n_depths"] == 60 and full["integrator"]["dt"] == "auto"
    again = parse_config(full)
    assert again == cfg and again.to_dict() == full
    assert again.warnings == cfg.warnings
    # through TOML text as well
    p = tmp_path / "resolved.toml"
    p.write_text(cfg.to_toml())
    assert load_config(p) == cfg


def test_with_overrides_revalidates():
    cfg = parse_config(copy.deepcopy(BASE))
    c2 = cfg.with_overrides({"protocol.n_depths": 12, "film.thickness": 300e-9})
    assert c2.protocol.n_depths == 12 and c2.film.thickness == 300e-9
    assert cfg.protocol.n_depths == 60  # frozen original untouched
    with pytest.raises(ConfigError, match="protocol.n_depths"):
        cfg.with_overrides({"protocol.n_depths": 0})
    with pytest.raises(ConfigError, match="film.radus"):
        cfg.with_overrides({"film.radus": 0.01})


def test_frozen():
    cfg = parse_config(copy.deepcopy(BASE))
    with pytest.raises(Exception):
        cfg.film.radius = 1.0  # type: ignore[misc]


# ---------------------------------------------------------------------------------------------
# Warnings
# ---------------------------------------------------------------------------------------------

def _warnings(**changes):
    return parse_config(with_(**changes)(copy.deepcopy(BASE))).warnings


def _has(warnings, *parts):
    return any(all(p in w for p in parts) for w in warnings)


def test_warning_poisson_not_one_third():
    w = _warnings(**{"film.poisson_ratio": 0.3})
    assert _has(w, "film.poisson_ratio = 0.3", "1/3")
    assert not _has(_warnings(**{"film.poisson_ratio": 1.0 / 3.0}), "poisson")


def test_warning_coarse_capillary_length():
    a = LC / 3.0  # 2 <= l_c/a < 4: a warning, not an error
    w = _warnings(**{"domain.spacing": a, "film.radius": 12 * a})
    assert _has(w, "domain.spacing", "l_c/a = 3", "< 4")


def test_warning_domain_between_2_and_4_lc():
    w = _warnings(**{"domain.half_width": 0.011 + 3 * LC})
    assert _has(w, "domain.half_width", "R + 4 l_c".replace("R", "film.radius"))


def test_warning_narrow_indenter():
    w = _warnings(**{"indenter.radius": 110e-6})
    assert _has(w, "indenter.radius", "slip between particles")


def test_warning_unresolved_wrinkles():
    # BASE: lambda = 2 pi (B/(rho g))^(1/4) = 4.25 a, resolved
    assert not _has(_warnings(), "wrinkle")
    # the Fig. 9 film at l_c/a = 4: lambda ~ 0.84 mm = 1.24 a < 4 a
    w = _warnings(**{"film.thickness": 213e-9, "film.youngs_modulus": 3.4e9})
    assert _has(w, "domain.spacing", "wrinkle wavelength", "lambda/a = 1.24")


def test_warning_outside_theory():
    w = _warnings(**{"film.thickness": 20e-6})  # eps ~ 5e-3
    assert _has(w, "film.thickness", "eps", ">= 1e-3")
    w = _warnings(**{"film.youngs_modulus": 5e5})  # gamma/Y = 0.018
    assert _has(w, "film.youngs_modulus", "gamma/Y", ">= 1e-2")
    w = _warnings(**{"film.radius": 7.5e-3, "domain.spacing": 0.677e-3,
                     "domain.half_width": 0.02})  # R/l_c = 2.8
    assert _has(w, "film.radius", "R/l_c")


def test_warning_ignored_in_quasistatic_and_unstable_dt_allowed():
    w = _warnings(**{"protocol.speed": 0.01})
    assert _has(w, "protocol.speed", "quasistatic")
    w = _warnings(**{"integrator.dt": 0.05, "integrator.allow_unstable_dt": True})
    assert _has(w, "integrator.dt", "stability")


def test_every_warning_names_a_key():
    cfg = parse_config({
        "film": {"radius": 0.0075, "thickness": 20e-6, "youngs_modulus": 2e6,
                 "poisson_ratio": 0.45},
        "liquid": {"surface_tension": 0.072, "density": 1000.0},
        "domain": {"half_width": 0.014, "spacing": 0.7e-3},
        "indenter": {"radius": 1e-4, "depth": 0.005},
        "physics": {"gravity": "off"},
        "protocol": {"record_every": 5},
    })
    keyish = re.compile(r"\b(film|liquid|domain|indenter|physics|protocol|integrator|output|run)"
                        r"\.[a-z_]+")
    assert len(cfg.warnings) >= 6
    for w in cfg.warnings:
        assert "\n" not in w and keyish.search(w), w


# ---------------------------------------------------------------------------------------------
# Derived numbers, the lazy theory hook, docs and examples
# ---------------------------------------------------------------------------------------------

def test_derived_numbers():
    cfg = parse_config(copy.deepcopy(BASE))
    assert cfg.capillary_length == pytest.approx(LC)
    assert cfg.stretching_modulus == pytest.approx(9e6 * 8e-6)
    assert cfg.bending_modulus == pytest.approx(9e6 * 8e-6**3 / (12 * (1 - 1 / 9)))
    assert cfg.bendability == pytest.approx(cfg.bending_modulus * 9810 / 0.072**2)
    assert cfg.curvature_length == pytest.approx(LC ** (2 / 3) * 0.011 ** (1 / 3))
    nx, ny = cfg.lattice_shape
    assert nx % 2 == 0 and ny % 2 == 0
    assert nx == round(2 * 0.0223 / 0.677e-3)
    assert ny == 2 * round(nx / math.sqrt(3))
    assert cfg.n_particles == nx * ny
    assert 0 < cfg.auto_dt * cfg.omega_max == pytest.approx(0.5)
    assert cfg.units.force == pytest.approx(0.072 * 0.677e-3)


def test_lattice_shape_matches_lattice_module():
    lattice = pytest.importorskip("mdfilm.lattice")
    for hw, a in [(0.0223, 0.677e-3), (0.0217, 0.677e-3), (0.033, 0.677e-3), (10.0, 1.0)]:
        nx = int(round(2 * hw / a))
        nx += nx % 2
        assert lattice_shape(hw, a) == (nx, lattice.rows_for_width(nx))


def test_scales_is_lazy_and_cached(monkeypatch):
    calls = []

    def fake_scales(*args, **kwargs):
        calls.append((args, kwargs))
        return types.SimpleNamespace(capillary_length=LC)

    fake = types.ModuleType("mdfilm.theory")
    fake.scales = fake_scales
    monkeypatch.setitem(sys.modules, "mdfilm.theory", fake)
    cfg = parse_config(copy.deepcopy(BASE))
    assert calls == []  # parsing does not touch the theory
    s = cfg.scales
    assert s is cfg.scales and len(calls) == 1
    args, kwargs = calls[0]
    assert args == (0.011, 8e-6, 9e6, pytest.approx(1 / 3), 0.072, 1000.0, 9.81)
    assert kwargs == {"indenter_radius": 0.677e-3}


def test_docs_mention_every_key():
    doc = ROOT / "docs" / "CONFIG.md"
    if not doc.exists():
        pytest.skip("docs/CONFIG.md not present")
    text = doc.read_text()
    for t, body in parse_config(copy.deepcopy(BASE)).to_dict().items():
        assert f"[{t}]" in text
        for k in body:
            assert f"`{k}`" in text, f"{t}.{k} undocumented"


EXAMPLES = sorted(p for p in (ROOT / "examples").glob("*.toml") if not p.name.startswith("sweep"))


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_examples_load(path):
    cfg = load_config(path)
    text = path.read_text()
    assert text.startswith("#")
    assert "# wall time:" in text
    if cfg.domain.mesh == "graded":
        # the film's elements resolve l_c at least as the lattice examples do (l_c/a = 4);
        # the bath's far field may be coarser
        from mdfilm.mesh import graded_sizes

        assert cfg.capillary_length / graded_sizes(cfg)["film_spacing"] >= 4.0 - 0.05
    else:
        assert abs(cfg.capillary_length / cfg.domain.spacing - 4.0) < 0.05
    assert cfg.n_particles < 100_000


def test_quickstart_is_small_and_clean():
    path = ROOT / "examples" / "quickstart.toml"
    if not path.exists():
        pytest.skip("no quickstart example")
    cfg = load_config(path)
    assert 1000 < cfg.n_particles < 10_000
    assert cfg.warnings == ()
    assert cfg.protocol.mode == "quasistatic"
    assert cfg.liquid.surface_tension / cfg.stretching_modulus == pytest.approx(1e-3, rel=0.05)
