"""mdfilm: damped molecular dynamics of a thin elastic film floating on a liquid bath."""

from . import _numba_cache  # noqa: F401  (first: keys numba's cache on the kernel sources)

__version__ = "0.1.0"
