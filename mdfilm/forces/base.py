"""The interface every force term implements.

A term is one physical effect: its parameters (reduced units, see :mod:`mdfilm.units`), the
topology it acts on, and a numba kernel that returns its energy and adds its forces. A term
never knows the integrator. The :class:`~mdfilm.system.System` holds the list of active terms
and calls them in turn into shared per-chunk force buffers.
"""
from __future__ import annotations

from typing import ClassVar

import numpy as np


class LammpsRefusal(Exception):
    """Stock LAMMPS cannot run this term (``reason``: one line). Minimal stand-in for the
    "shape" branch's class of the same name and signature (terms branch; replace on merge)."""

    def __init__(self, reason: str, key: str | None = None, value=None,
                 expected: str = "a scene without this term for a LAMMPS export",
                 hint: str | None = None):
        super().__init__(reason)
        self.reason = reason
        self.key, self.value, self.expected, self.hint = key, value, expected, hint


class Term:
    """Base class of the force terms.

    Subclasses set :attr:`name` (the physics name, used for ``e_<name>`` columns and the
    registry) and :attr:`internal` (True when the term is an interaction between particles, so
    that it exerts no net force and enters the membrane stress; False for external fields:
    gravity and the indenter).
    """

    name: ClassVar[str] = "term"
    internal: ClassVar[bool] = True

    def compute(self, pos: np.ndarray, box: np.ndarray, fbuf: np.ndarray, ebuf: np.ndarray,
                vbuf: np.ndarray | None = None) -> float:
        """Add this term's forces into ``fbuf`` and return its energy.

        Parameters
        ----------
        pos : (N, 3) float64
            Positions, reduced units (unwrapped: min image is applied inside).
        box : (2,) float64
            Periodic lengths ``(Lx, Ly)``.
        fbuf : (nchunk, N, 3) float64
            Per-chunk force buffers (forces in ``gamma a``); added to, never cleared here.
        ebuf : (nchunk,) float64
            Scratch for per-chunk energies (overwritten).
        vbuf : (nchunk, N, 6) float64 or None
            Per-chunk per-particle virial buffers (``gamma a^2``), added to when given.
        """
        raise NotImplementedError

    def omega2_bound(self) -> float:
        """Upper bound of this term's contribution to ``omega_max^2`` (unit mass, reduced)."""
        return 0.0

    def params(self) -> dict:
        """Parameters for logs, checkpoints and exports (reduced units)."""
        return {}

    def __repr__(self) -> str:
        p = ", ".join(f"{k}={v!r}" for k, v in self.params().items() if np.isscalar(v))
        return f"{type(self).__name__}({p})"


def virial_args(vbuf):
    """(vbuf, want_virial) pair for a kernel call."""
    from ._kernels import DUMMY_VIRIAL

    if vbuf is None:
        return DUMMY_VIRIAL, False
    return vbuf, True
