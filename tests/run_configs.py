"""Tiny run configs for the run-pipeline tests (a few seconds each once numba has compiled).

The scene: l_c/a = 4, R/l_c = 2.5 (R = 10 a, the validator's minimum), half_width =
R + 2.5 l_c, indenter radius 2 a, depth 0.8 l_curv (contact stays off), gamma/Y = 1e-2:
1840 particles (367 sheet), 8 recorded depths, FIRE tolerances loosened (relax_ftol = 1e-3
gamma a, archimedes_tol = 1e-2), one thread: ~5000 relaxation iterations, ~1 s of computing
(plus ~2 s to start a process and load the compiled kernels).
"""
from __future__ import annotations

import copy
import math
from pathlib import Path

GAMMA, RHO, G = 0.072, 1000.0, 9.81
LC = math.sqrt(GAMMA / (RHO * G))


def tiny_config(lc_over_a: float = 4.0, R_over_lc: float = 2.5, n_depths: int = 8,
                depth_over_lcurv: float = 0.8, gamma_over_Y: float = 1e-2,
                **tables) -> dict:
    """The tiny scene as a dict of tables; ``tables`` are merged in (``protocol={...}``)."""
    a = LC / lc_over_a
    R = R_over_lc * LC
    lcurv = LC ** (2.0 / 3.0) * R ** (1.0 / 3.0)
    t = 2e-6
    d = {
        "film": {"radius": R, "thickness": t, "youngs_modulus": GAMMA / gamma_over_Y / t},
        "liquid": {"surface_tension": GAMMA, "density": RHO},
        "domain": {"half_width": R + 2.5 * LC, "spacing": a},
        "indenter": {"radius": 2.0 * a, "depth": depth_over_lcurv * lcurv},
        "protocol": {"n_depths": n_depths, "relax_ftol": 1e-3, "archimedes_tol": 1e-2},
        "output": {"checkpoint_every": 60.0},
        # one thread: on a loaded machine (parallel test sessions) an oversubscribed OpenMP
        # pool is orders of magnitude slower, and bit-identity only needs a fixed count
        "run": {"threads": 1},
    }
    for t_name, body in tables.items():
        d.setdefault(t_name, {}).update(copy.deepcopy(body))
    return d


def small_config(n_depths: int = 4, **tables) -> dict:
    """The tiny scene with fewer, closer records: ``n_depths`` depths from a tenth of the
    maximum depth (geometric), for tests that run several times."""
    d = tiny_config(n_depths=n_depths, **tables)
    d["protocol"].setdefault("min_depth", 0.1 * d["indenter"]["depth"])
    return d


def toml_value(v) -> str:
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
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(d: dict) -> str:
    lines = []
    for t, body in d.items():
        if not isinstance(body, dict):
            lines.append(f"{t} = {toml_value(body)}")
    for t, body in d.items():
        if isinstance(body, dict):
            lines.append(f"[{t}]")
            for k, v in body.items():
                lines.append(f"{k} = {toml_value(v)}")
            lines.append("")
    return "\n".join(lines) + "\n"


def write_config(path, d: dict) -> Path:
    p = Path(path)
    p.write_text(to_toml(d), encoding="utf-8")
    return p


# ---------------------------------------------------------------------------------------------
# Running mdfilm from the tests
# ---------------------------------------------------------------------------------------------

import subprocess  # noqa: E402
import sys  # noqa: E402

#: The shared run of the run-pipeline tests: the tiny scene, a frame every 3 records
#: (frames at records 0, 3, 6 and the last, 7).
SHARED = {"output": {"trajectory_every": 3}}


def mdfilm_cmd(*args) -> list[str]:
    """``python -m mdfilm ARGS`` with this interpreter."""
    return [sys.executable, "-m", "mdfilm", *map(str, args)]


def run_cli(*args, timeout: float = 600, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(mdfilm_cmd(*args), capture_output=True, text=True, timeout=timeout,
                          **kw)


_RUNS: dict = {}


def finished_run(base, name: str = "shared", tables: dict | None = None):
    """``(config_path, run_dir, completed_process)`` of ``mdfilm run --quiet`` on the tiny
    scene, run once per ``(base, name)`` in a subprocess (the tests share it)."""
    key = (str(base), name)
    if key not in _RUNS:
        d = Path(base) / f"run_{name}"
        d.mkdir(parents=True, exist_ok=True)
        cfg = write_config(d / "config.toml", tiny_config(**(SHARED if tables is None
                                                               else tables)))
        proc = run_cli("run", cfg, "--out", d / "out", "--quiet")
        _RUNS[key] = (cfg, d / "out", proc)
    return _RUNS[key]


def h5_datasets(path) -> dict:
    """Every dataset of a trajectory file under particles/, observables/ and mdfilm/ (to
    compare two runs bit for bit)."""
    import h5py

    out = {}
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and name.startswith(("particles/", "observables/",
                                                                   "mdfilm/")):
                out[name] = obj[...]
        f.visititems(visit)
    return out
