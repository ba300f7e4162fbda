"""What an error a user can cause means for the process: its exit status and one-line message.

Exit status: 0 success or a physical stop, 2 bad input (one-line message, no traceback, nothing
computed), 3 a failed run (a numerical failure of the solve, an unphysical state, a full disk), 4
interrupted by SIGINT/SIGTERM (a checkpoint is written: ``hatching run --resume DIR``).  Under MPI an
error on one rank ends every rank.
"""

from __future__ import annotations

import contextlib
import errno
import os
import sys
import time
import traceback

from .parameters import CollectiveParameterError, ParameterError

EXIT_BAD_INPUT = 2
EXIT_NUMERICAL_FAILURE = 3
EXIT_INTERRUPTED = 4
#: errno values of a full disk or quota: a failed run (exit 3), not bad input
DISK_FULL = (errno.ENOSPC, errno.EDQUOT)
#: modules of the solver stack: without them only presets and plot work
SOLVER_MODULES = ("dolfinx", "dolfinx_solver", "petsc4py", "mpi4py", "ufl", "basix", "ffcx")
#: modules of the fields reader and the 3-D pictures (the extra "view"): without them ``hatching render`` says so
VIEW_MODULES = ("pyvista", "vtk", "vtkmodules", "adios2")
#: seconds a failing rank waits after printing its message before MPI_Abort: the launcher forwards a
#: process's output asynchronously and may drop what is still in flight when the abort ends the job
ABORT_DRAIN_SECONDS = 1.0


def exit_status(exc: BaseException, command: str = "run") -> tuple[int, str] | None:
    """(exit status, one-line message) of an error a user can cause; None for a bug (which keeps its traceback)."""
    if isinstance(exc, ParameterError):
        return EXIT_BAD_INPUT, str(exc)
    if isinstance(exc, ModuleNotFoundError) and exc.name in SOLVER_MODULES:
        return EXIT_BAD_INPUT, (f"'hatching {command}' needs DOLFINx 0.11 ({exc.name} is missing): pip install "
                                "'hatching-fenicsx[dolfinx]', or use conda-forge's fenics-dolfinx=0.11")
    if isinstance(exc, ModuleNotFoundError) and exc.name in VIEW_MODULES:
        return EXIT_BAD_INPUT, f"'hatching {command}' needs {exc.name}: pip install 'hatching-fenicsx[view]'"
    output = sys.modules.get("hatching_fenicsx.simulation.output")  # only loaded (its error only raised) by a solve
    if output is not None and isinstance(exc, output.OutputError):
        return EXIT_NUMERICAL_FAILURE if exc.disk_full else EXIT_BAD_INPUT, str(exc)
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        return EXIT_NUMERICAL_FAILURE if exc.errno in DISK_FULL else EXIT_BAD_INPUT, f"{where}{exc.strerror or exc}"
    if isinstance(exc, KeyboardInterrupt):
        return EXIT_INTERRUPTED, "interrupted"
    return None


@contextlib.contextmanager
def every_rank_ends_on_error(comm):
    """Under MPI, an error on one rank ends every rank (MPI_Abort with the exit status the error maps to),
    instead of leaving the others waiting in a collective call; the failing rank prints the one-line message.
    Serial, and for an error every rank raised together (CollectiveParameterError): the error goes on to
    the caller as usual."""
    try:
        yield
    except (Exception, KeyboardInterrupt) as exc:
        if comm.size == 1 or isinstance(exc, CollectiveParameterError):
            raise
        status = exit_status(exc)
        if status is None:  # a bug: its traceback, then every rank ends
            traceback.print_exc()
            status = (1, f"{type(exc).__name__}: {exc}")
        print(f"hatching: error on MPI rank {comm.rank} of {comm.size}: {status[1]}", file=sys.stderr, flush=True)
        time.sleep(ABORT_DRAIN_SECONDS)
        comm.Abort(status[0])
        os._exit(status[0])  # MPI_Abort may return before the launcher ends this process
