"""Named quality presets: ``[run] preset = "draft" | "standard" | "publication"``.

A preset is a set of numerical controls chosen from the accuracy/cost study
(``scripts/accuracy_cost.py``, ``docs/ACCURACY.md``). It only fills the keys the config
does not write: an explicit key always wins over the preset. ``"standard"`` is exactly the
documented defaults, so a config without ``preset`` runs as it always did.

:func:`mdfilm.config.parse_config` calls :func:`fill` before validating the values, and keeps
what was filled in ``Config.preset_filled``; the run log lists it (:func:`describe`).
"""
from __future__ import annotations

from typing import Any, Mapping

__all__ = ["DEFAULT", "PRESETS", "fill", "describe"]

DEFAULT = "standard"

#: preset -> {dotted key: value}. Every preset names the same keys. The evidence is in
#: docs/ACCURACY.md (small scene, 13 depths from delta_* to 1.5 delta_***):
#: * relax_ftol/archimedes_tol 1e-3/1e-2 (draft): force within 0.34-0.44 % of the converged
#:   curve, 4.6x faster than the defaults (on the Pareto front); 1e-5/1e-4 (standard): 1e-4
#:   up to delta_***; 1e-6/1e-5 (publication): the FIRE tolerance no longer an error source
#:   (its cost is bounded by that of the 1e-8/1e-7 reference, about that of the defaults).
#: * dt_safety (dynamic mode): 1.0 changes a damped run's force by 2e-5 relative to 0.5 and
#:   is 2.4x faster; below 0.5 nothing changes (2e-6 at 0.25, for twice the cost), so
#:   publication keeps 0.5. Not 1.9 (5x faster, 8e-5): for stiff films omega_max is within
#:   2-3 % of the true stability limit (docs/STABILITY.md), so 1.0 keeps a factor 2 margin.
PRESETS: dict[str, dict[str, Any]] = {
    "draft": {
        "protocol.relax_ftol": 1e-3,
        "protocol.archimedes_tol": 1e-2,
        "integrator.dt_safety": 1.0,
    },
    # the documented defaults (mdfilm.config's dataclasses)
    "standard": {
        "protocol.relax_ftol": 1e-5,
        "protocol.archimedes_tol": 1e-4,
        "integrator.dt_safety": 0.5,
    },
    "publication": {
        "protocol.relax_ftol": 1e-6,
        "protocol.archimedes_tol": 1e-5,
        "integrator.dt_safety": 0.5,
    },
}


def fill(data: Mapping[str, Any], preset: str) -> tuple[dict, tuple[tuple[str, Any], ...]]:
    """``(data with the preset's values for the keys it does not write, what was filled)``.

    ``data`` is the raw nested mapping (as from ``tomllib``); it is not modified. A key that
    is present, whatever its value, is left alone.
    """
    out = {t: (dict(body) if isinstance(body, Mapping) else body) for t, body in data.items()}
    filled = []
    for dotted, value in PRESETS[preset].items():
        t, k = dotted.split(".")
        body = out.setdefault(t, {})
        if not isinstance(body, Mapping) or k in body:
            continue
        body[k] = value
        filled.append((dotted, value))
    return out, tuple(filled)


def describe(cfg) -> list[str]:
    """Run-log lines: the preset and which keys it filled (the rest were written)."""
    preset = cfg.run.preset
    filled = dict(getattr(cfg, "preset_filled", ()) or ())
    keys = PRESETS.get(preset, {})
    parts = []
    for dotted in keys:
        t, k = dotted.split(".")
        v = getattr(getattr(cfg, t), k)
        parts.append(f"{dotted} = {v:g} ({'preset' if dotted in filled else 'config'})")
    return [f"  preset: {preset!r}: " + ", ".join(parts)]
