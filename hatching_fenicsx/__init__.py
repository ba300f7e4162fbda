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
