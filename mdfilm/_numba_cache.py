"""numba's on-disk cache, keyed on the kernels' sources.

numba's cache checks only the timestamp of the file that *defines* a cached function: a kernel
that inlines a helper from another module (every term's formula is such a helper, called by
the fused stencil in :mod:`mdfilm.forces.stencil.kernels`) would keep running its stale
machine code after the helper changed. So before any kernel is decorated (this module runs
first, from ``mdfilm/__init__.py``), ``numba.config.CACHE_DIR`` is pointed at a directory
named after a hash of every mdfilm source file that holds a numba kernel: any change to any
of them starts a fresh cache, and a stale kernel can never run.

The base directory is ``$NUMBA_CACHE_DIR`` when set, else ``mdfilm/__pycache__`` when
writable, else ``~/.cache/mdfilm``. Keyed directories unused for a day are removed.
``MDFILM_NUMBA_CACHE_KEY=0`` turns the keying off (numba's own behaviour; for tests).
"""
from __future__ import annotations

import hashlib
import os
import shutil
import time
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
PREFIX = "numba-"
MAX_IDLE = 24 * 3600.0  # seconds a keyed directory may stay unused before it is removed


def kernel_sources(root: Path = PACKAGE) -> list[Path]:
    """The package's source files that define numba kernels (sorted)."""
    return sorted(p for p in root.rglob("*.py")
                  if "__pycache__" not in p.parts and "njit" in p.read_text())


def source_key(root: Path = PACKAGE) -> str:
    """A short hash of the kernel sources' paths (relative to ``root``) and contents."""
    h = hashlib.sha256()
    for p in kernel_sources(root):
        h.update(p.relative_to(root).as_posix().encode())
        h.update(b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()[:16]


def _base() -> Path:
    env = os.environ.get("NUMBA_CACHE_DIR")
    if env:
        return Path(env)
    here = PACKAGE / "__pycache__"
    try:
        here.mkdir(exist_ok=True)
        if os.access(here, os.W_OK):
            return here
    except OSError:
        pass
    return Path.home() / ".cache" / "mdfilm"


def _prune(base: Path, keep: Path) -> None:
    now = time.time()
    for d in base.glob(PREFIX + "*"):
        try:
            if d != keep and d.is_dir() and now - d.stat().st_mtime > MAX_IDLE:
                shutil.rmtree(d, ignore_errors=True)
        except OSError:
            pass


def configure() -> str | None:
    """Point numba's cache at the keyed directory; returns it (None when keying is off)."""
    if os.environ.get("MDFILM_NUMBA_CACHE_KEY", "1") == "0":
        return None
    import numba

    base = _base()
    path = base / (PREFIX + source_key())
    try:
        path.mkdir(parents=True, exist_ok=True)
        os.utime(path)  # marks it in use
    except OSError:
        return None  # unwritable: numba falls back to its own locators
    _prune(base, path)
    numba.config.CACHE_DIR = str(path)
    return str(path)


CACHE_DIR = configure()
