"""hatching-fenicsx: implicit FEniCSx solver for the mechanics of blastocyst hatching."""

try:  # the PyPI wheel's DOLFINx must load MPI first; conda-forge/Docker DOLFINx lacks this module
    import dolfinx_solver  # noqa: F401
except ImportError:
    pass

from importlib.metadata import PackageNotFoundError, version

try:  # one version source: pyproject.toml, through the installed metadata
    __version__ = version("hatching-fenicsx")
except PackageNotFoundError:
    __version__ = "unknown (not installed)"

from .parameters import load  # noqa: E402  (parameters need no solver)

__all__ = ["load", "run", "Simulation", "__version__"]


def __getattr__(name: str):
    """``run`` and ``Simulation`` on first use, so that importing the package needs no DOLFINx."""
    if name in ("run", "Simulation"):
        from . import runner

        return getattr(runner, name)
    raise AttributeError(f"module 'hatching_fenicsx' has no attribute {name!r}")
