"""hatching-fenicsx: implicit FEniCSx solver for the mechanics of blastocyst hatching."""

try:  # the PyPI wheel's DOLFINx must load MPI first; conda-forge/Docker DOLFINx lacks this module
    import dolfinx_solver  # noqa: F401
except ImportError:
    pass

__version__ = "0.1.0"
