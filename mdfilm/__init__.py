"""mdfilm: damped molecular dynamics of a thin elastic film floating on a liquid bath."""

__version__ = "0.1.0"
