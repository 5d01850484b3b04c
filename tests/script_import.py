"""Import a file of ``scripts/`` (scripts, not part of the package) by path, for its tests."""
from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def load_script(name: str):
    """``scripts/<name>.py`` as a module, registered in ``sys.modules`` (dataclasses look
    their module up). The scripts pin NUMBA_NUM_THREADS for their own runs at import; that
    must not leak into the test process, where numba is already running (its next config
    reload would fail), so the variable is restored afterwards."""
    import numba  # noqa: F401  (initialised with this process's threads before a script pins 1)

    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    threads = os.environ.get("NUMBA_NUM_THREADS")
    try:
        spec.loader.exec_module(module)
    finally:
        if threads is None:
            os.environ.pop("NUMBA_NUM_THREADS", None)
        else:
            os.environ["NUMBA_NUM_THREADS"] = threads
    return module
