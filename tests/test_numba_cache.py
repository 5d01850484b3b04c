"""numba's cache is keyed on the kernel sources (mdfilm/_numba_cache.py): a change to an inline
helper imported by a cached kernel (here the stretch bond formula, inlined into the stretch
scatter kernel) must never run the stale machine code. numba alone would: its cache checks
only the defining file's timestamp (shown below with the keying turned off)."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numba

import mdfilm
from mdfilm import _numba_cache

ROOT = Path(mdfilm.__file__).resolve().parent

PROBE = r"""
import numpy as np
from mdfilm.forces._bonds import bond_kernel
pos = np.array([[0.0, 0.0, 0.0], [1.5, 0.0, 0.0]])
fbuf = np.zeros((1, 2, 3)); ebuf = np.zeros(1)
bond_kernel(pos, np.array([10.0, 10.0]), np.array([[0, 1]]), 2.0, np.ones(1), np.ones(1),
            False, fbuf, ebuf, np.zeros((1, 1, 6)), False)
print(repr(float(ebuf[0])))
"""


def test_the_cache_directory_is_keyed_on_the_current_sources():
    assert numba.config.CACHE_DIR == _numba_cache.CACHE_DIR
    assert Path(numba.config.CACHE_DIR).name == "numba-" + _numba_cache.source_key()
    names = {p.relative_to(ROOT).as_posix() for p in _numba_cache.kernel_sources()}
    assert {"forces/_bonds.py", "forces/stencil/kernels.py", "integrate.py"} <= names


def _energy(pkg_root: Path, cache: Path, keyed: bool) -> float:
    env = dict(os.environ, PYTHONPATH=str(pkg_root), NUMBA_CACHE_DIR=str(cache),
               NUMBA_NUM_THREADS="1", MDFILM_NUMBA_CACHE_KEY="1" if keyed else "0")
    res = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True,
                         text=True, cwd=pkg_root, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    return float(res.stdout.strip().splitlines()[-1])


def test_a_changed_inline_helper_never_runs_stale(tmp_path):
    # a private copy of the package, so its sources can be edited
    pkg = tmp_path / "src"
    shutil.copytree(ROOT, pkg / "mdfilm", ignore=shutil.ignore_patterns("__pycache__"))
    stretch = pkg / "mdfilm" / "forces" / "_bonds.py"
    original = stretch.read_text()
    old = "return k - k * r0 * inv_r, 0.5 * k * dr * dr"
    assert old in original
    # the bond of length 1.5 with k = 2, r0 = 1: U = k/2 (0.5)^2 = 0.25, exactly on any IEEE
    # machine (r^2 = 2.25, sqrt exact, 2.25 * (1/1.5) rounds to 1.5; bond_kernel has
    # fastmath=False: no contraction), so == is no processor assumption
    for keyed in (True, False):
        stretch.write_text(original)
        cache = tmp_path / f"cache-{keyed}"
        assert _energy(pkg, cache, keyed) == 0.25
        # the helper now doubles the energy; the kernel's own file is untouched (keep the
        # helper edit outside bond_kernel: move it to a file numba does not watch)
        helper = pkg / "mdfilm" / "forces" / "_formula.py"
        helper.write_text("import numba as nb\n\n\n@nb.njit(inline='always', cache=True)\n"
                          "def stretch_bond(r2, inv_r, k, r0):\n"
                          "    dr = r2 * inv_r - r0\n"
                          "    return k - k * r0 * inv_r, FACTOR * k * dr * dr\n\n\n"
                          "FACTOR = 0.5\n")
        # first run: stretch.py imports the helper from _formula.py (a one-time edit, compiled)
        stretch.write_text(original.replace(
            "@nb.njit(inline=\"always\", cache=True)\ndef stretch_bond",
            "from ._formula import stretch_bond  # noqa: E402\n\n\n"
            "@nb.njit(inline=\"always\", cache=True)\ndef _old_stretch_bond"))
        shutil.rmtree(cache, ignore_errors=True)
        assert _energy(pkg, cache, keyed) == 0.25
        # then only the helper's file changes: U doubles, unless a stale kernel runs
        helper.write_text(helper.read_text().replace("FACTOR = 0.5", "FACTOR = 1.0"))
        e = _energy(pkg, cache, keyed)
        if keyed:
            assert e == 0.5, "a stale kernel ran although the cache is keyed"
        else:
            assert e == 0.25, "numba noticed the change itself: the keying may be dropped"
