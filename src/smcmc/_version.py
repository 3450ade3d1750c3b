"""The package version: its one source (pyproject reads it, ``smcmc.__version__`` re-exports it)."""

__version__ = "0.2.0.dev0"
