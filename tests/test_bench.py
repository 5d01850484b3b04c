"""``mdfilm bench --json --quick`` runs and its records carry the documented fields (no timing
assertions: the machine is shared)."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

FIELDS = {"n_particles", "threads", "dtype", "particle_steps_per_s", "ns_per_particle_step",
          "terms", "bytes_per_particle", "compile_s", "forces_ns_per_particle",
          "integrator_ns_per_particle"}
TERMS = {"stretch", "bending", "liquid_springs", "gravity_linear", "indenter"}


@pytest.fixture(scope="module")
def records():
    p = subprocess.run([sys.executable, "-m", "mdfilm", "bench", "--json", "--quick"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout)


def test_bench_quick_json_records(records):
    assert isinstance(records, list) and len(records) >= 2
    for r in records:
        assert FIELDS <= set(r), FIELDS - set(r)
        assert r["n_particles"] > 0 and r["threads"] >= 1 and r["dtype"] == "float64"
        assert r["particle_steps_per_s"] > 0 and r["ns_per_particle_step"] > 0
        assert r["particle_steps_per_s"] * r["ns_per_particle_step"] == pytest.approx(1e9)
        assert set(r["terms"]) == TERMS
        assert all(v > 0 for v in r["terms"].values())
        assert 50 < r["bytes_per_particle"] < 2000
        assert set(r["compile_s"]) >= {"cold", "cached"}
        assert r["compile_s"]["cached"] > 0
        assert set(r["fused"]) == TERMS and r["scatter"] == []
    sizes = sorted({r["n_particles"] for r in records})
    assert len(sizes) == 2


def test_bench_rejects_bad_sizes():
    p = subprocess.run([sys.executable, "-m", "mdfilm", "bench", "--sizes", "ten"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert "sizes" in p.stderr.lower() or "particle counts" in p.stderr
