"""Errors a user can cause, what they mean for the process (exit status, one-line message), and the one way
an MPI run takes a decision on rank 0.

Exit status: 0 success or a physical stop, 2 bad input (one-line message, no traceback, nothing
computed), 3 a failed run (a numerical failure of the solve, an unphysical state, a full disk), 4
interrupted by SIGINT/SIGTERM (a checkpoint is written: ``hatching run --resume DIR``).  Under MPI an
error on one rank ends every rank.

A message raised below the command line names the situation; ``remedy`` says which of a run's options mends it,
worded for the Python API here (``PYTHON_REMEDIES``) and for the command line by cli.py (its flags).
"""

from __future__ import annotations

import contextlib
import errno
import os
import sys
import time
import traceback
from typing import Callable, TypeVar

T = TypeVar("T")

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


#: the remedies of ``UserError.remedy`` in the words of the Python API (``simulation.job.RunOptions``)
PYTHON_REMEDIES = {
    "used folder": "give another folder, RunOptions(overwrite=True) to replace the run, or resume=True to continue it",
    "other folder": "give another folder",
}


class UserError(Exception):
    """An error the user can mend (exit 2: one line, no traceback, nothing computed): the message names the
    situation; ``remedy`` (a key of ``PYTHON_REMEDIES``) the options that mend it, appended to ``str()``;
    ``collective``: raised by every MPI rank together (found through a collective call, or ``collectively``):
    the ranks end normally with the message said once, no rank aborts the others."""

    def __init__(self, message: str, remedy: str | None = None, collective: bool = False):
        super().__init__(message)
        self.remedy, self.collective = remedy, collective

    @property
    def situation(self) -> str:
        """The message without the remedy (what the command line words with its own flags)."""
        return str(self.args[0]) if self.args else ""

    def __str__(self) -> str:
        return self.situation if self.remedy is None else f"{self.situation}: {PYTHON_REMEDIES[self.remedy]}"


class ParameterError(UserError, ValueError):
    """Bad user input: the message names the parameter, its value and the valid range."""


class FolderError(UserError):
    """A run folder that cannot be used: held by another run, holding a run, a file in the way."""


class InputFileError(UserError):
    """A file read back (a checkpoint, a history, a config.toml) missing, damaged or of another version."""


class OutputError(UserError, RuntimeError):
    """The run folder cannot take more output: removed, the disk nearly full, or a write refused.
    ``disk_full``: because the disk (or the quota) is full (a failed run, exit 3), not because of the folder."""

    def __init__(self, message: str, disk_full: bool = False, collective: bool = False):
        super().__init__(message, collective=collective)
        self.disk_full = disk_full


def collectively(comm, decide: Callable[[], T]) -> T:
    """``decide()`` on rank 0, its result on every rank; a UserError (or OSError) it raises is raised on every
    rank together (``collective``: no rank aborts the others), so that the ranks take one decision whatever
    their clocks, file systems or caches see."""
    outcome = None
    if comm.rank == 0:
        try:
            outcome = (decide(), None)
        except UserError as exc:
            outcome = (None, exc)
        except OSError as exc:
            outcome = (None, FolderError(f"{exc.filename}: {exc.strerror or exc}" if exc.filename else str(exc)))
    value, error = comm.bcast(outcome, root=0) if comm.size > 1 else outcome
    if error is not None:
        error.collective = True
        raise error
    return value


def exit_status(exc: BaseException, command: str = "run",
                remedies: dict[str, str] = PYTHON_REMEDIES) -> tuple[int, str] | None:
    """(exit status, one-line message) of an error a user can cause, its remedy worded by ``remedies``; None for
    a bug (which keeps its traceback)."""
    if isinstance(exc, UserError):
        message = exc.situation if exc.remedy is None else f"{exc.situation}: {remedies[exc.remedy]}"
        failed = isinstance(exc, OutputError) and exc.disk_full
        return EXIT_NUMERICAL_FAILURE if failed else EXIT_BAD_INPUT, message
    if isinstance(exc, ModuleNotFoundError) and exc.name in SOLVER_MODULES:
        return EXIT_BAD_INPUT, (f"'hatching {command}' needs DOLFINx 0.11 ({exc.name} is missing): pip install "
                                "'hatching-fenicsx[dolfinx]', or use conda-forge's fenics-dolfinx=0.11")
    if isinstance(exc, ModuleNotFoundError) and exc.name in VIEW_MODULES:
        return EXIT_BAD_INPUT, f"'hatching {command}' needs {exc.name}: pip install 'hatching-fenicsx[view]'"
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
    Serial, and for an error every rank raised together (``UserError.collective``): the error goes on to
    the caller as usual."""
    try:
        yield
    except (Exception, KeyboardInterrupt) as exc:
        if comm.size == 1 or getattr(exc, "collective", False):
            raise
        status = exit_status(exc)
        if status is None:  # a bug: its traceback, then every rank ends
            traceback.print_exc()
            status = (1, f"{type(exc).__name__}: {exc}")
        print(f"hatching: error on MPI rank {comm.rank} of {comm.size}: {status[1]}", file=sys.stderr, flush=True)
        time.sleep(ABORT_DRAIN_SECONDS)
        comm.Abort(status[0])
        os._exit(status[0])  # MPI_Abort may return before the launcher ends this process
