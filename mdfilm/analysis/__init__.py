"""Analysis of indentation runs: stresses, energies and geometry, regime fits, figures, exports.

Modules
-------
:mod:`~mdfilm.analysis.stress`
    Per-particle membrane stress ``sigma = -W/A`` from the internal terms' virial, resolved in
    the sheet's local radial/azimuthal frame; azimuthally averaged radial profiles.
:mod:`~mdfilm.analysis.geometry`
    Exposed liquid area and surface energy, lifted volume, profile ``zeta(r)``, edge radius and
    retraction, wrinkled zone (height variance and hoop stress).
:mod:`~mdfilm.analysis.regimes`
    Local exponent, regime I-IV coefficients in automatically chosen windows, transitions
    ``delta_*`` (collapse fit), ``delta_**`` and ``delta_***`` (crossings), with uncertainties
    and ratios to the theory; works on plain arrays.
:mod:`~mdfilm.analysis.reader`
    A run directory (``force.csv``, ``trajectory.h5``) opened for analysis.
:mod:`~mdfilm.analysis.pictures`
    The figures (matplotlib, Agg).
:mod:`~mdfilm.analysis.export`
    VTK (``.vtu`` + ``.pvd``) and extended XYZ.
:mod:`~mdfilm.analysis.report`
    ``analyze_run``: the ``mdfilm analyze`` pipeline, writing ``analysis/summary.json``.

Imports are lazy: ``from mdfilm.analysis import analyze_run`` loads matplotlib only then.
"""
from __future__ import annotations

import importlib

_LAZY = {
    "analyze_run": ("report", "analyze_run"),
    "analyze_force_curve": ("regimes", "analyze_force_curve"),
    "Predictions": ("regimes", "Predictions"),
    "local_exponent": ("regimes", "local_exponent"),
    "membrane_stress": ("stress", "membrane_stress"),
    "stress_profile": ("stress", "stress_profile"),
    "RunDir": ("reader", "RunDir"),
    "NotARunDirectory": ("reader", "NotARunDirectory"),
}

__all__ = sorted(_LAZY)


def __getattr__(name):
    if name in _LAZY:
        mod, attr = _LAZY[name]
        return getattr(importlib.import_module(f"{__name__}.{mod}"), attr)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
