"""hatching-fenicsx: implicit FEniCSx solver for the mechanics of blastocyst hatching."""

import sys as _sys


def _started_as_the_command_line() -> bool:
    """Whether this process is ``hatching ...``, ``python -m hatching_fenicsx[.cli] ...`` or a sweep's worker
    (``python -m hatching_fenicsx.simulation.job``)."""
    argv = getattr(_sys, "orig_argv", _sys.argv)
    as_module = any(a == "-m" and b in ("hatching_fenicsx", "hatching_fenicsx.cli", "hatching_fenicsx.simulation.job")
                    for a, b in zip(argv, argv[1:]))
    return as_module or (bool(_sys.argv) and _sys.argv[0].rsplit("/", 1)[-1] == "hatching")


if _started_as_the_command_line():  # Ctrl-C outside a run's loop (while the solver stack loads, say): one line
    import os as _os                  # and exit 4, never a KeyboardInterrupt inside a C++ extension's import
    import signal as _signal          # (std::terminate); runner.run installs its own handler for the run

    def _interrupted_while_starting(signum, frame):
        _os.write(2, b"hatching: interrupted\n")
        _os._exit(4)

    _signal.signal(_signal.SIGINT, _interrupted_while_starting)

try:  # the PyPI wheel's DOLFINx must load MPI first; conda-forge/Docker DOLFINx lacks this module
    import dolfinx_solver  # noqa: F401
except ImportError:
    pass

from .parameters import load  # noqa: E402  (parameters need no solver)
from .version import __version__  # noqa: E402

__all__ = ["load", "run", "RunOptions", "Simulation", "__version__"]


def __getattr__(name: str):
    """``run`` (simulation/job.py: the folder claimed, the input checked as the command line checks it),
    ``RunOptions`` and ``Simulation`` on first use, so that importing the package needs no DOLFINx."""
    if name in ("run", "RunOptions"):
        from .simulation import job

        return getattr(job, name)
    if name == "Simulation":
        from .simulation.simulation import Simulation

        return Simulation
    raise AttributeError(f"module 'hatching_fenicsx' has no attribute {name!r}")
