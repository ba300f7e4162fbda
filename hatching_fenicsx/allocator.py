"""The C heap of a ``hatching`` process: memory that MUMPS frees is kept for its next factorisation (glibc).

MUMPS allocates the factors anew at every factorisation and frees them after (about 200 MB at refine 4).
glibc serves allocations of this size with mmap and gives them back to the system when they are freed, so
each factorisation faults all its pages in again: in case 1's first 8 steps at refine 4, 1.26 M page faults
and 4 s of system time in a 29 s run.  With glibc's tunables ``mmap_threshold`` and ``trim_threshold`` above
any allocation, freed memory stays in the process's heap and is reused (113 k page faults, 0.8 s); the peak
memory is the same, it is only not returned before the process ends (docs/benchmarks.md has the measured
effect).  The results do not change: the arithmetic is the same.

glibc reads its tunables once, when a process starts, so :func:`keep_freed_memory` starts the command again in
the same process (exec: the same PID, arguments and environment) with them added to ``GLIBC_TUNABLES``.  The
package calls it first thing when it is imported as the command line (``hatching``, ``python -m
hatching_fenicsx``, a sweep's worker: ``__init__.py``), before MPI starts, so that mpiexec's ranks restart
before they meet; a Python program that runs simulations can set ``GLIBC_TUNABLES`` itself.  Setting either tunable yourself in ``GLIBC_TUNABLES`` (e.g.
``glibc.malloc.trim_threshold=131072``, glibc's default) keeps your choice and skips the restart.  Without glibc
(macOS, musl) nothing is done.
"""

from __future__ import annotations

import logging
import os
import platform
import sys

log = logging.getLogger(__name__)

#: glibc's tunables that keep freed memory in the heap: no allocation is served by mmap, none trimmed [bytes]
KEEP = {"glibc.malloc.mmap_threshold": 4294967295, "glibc.malloc.trim_threshold": 4294967295}


def tunables(environ: dict, libc: str) -> str | None:
    """The value of GLIBC_TUNABLES that keeps freed memory, given the environment and the C library's name
    (``platform.libc_ver()[0]``), or None where nothing is to be done: no glibc, or either tunable set already."""
    if libc != "glibc":
        return None
    current = environ.get("GLIBC_TUNABLES", "")
    if any(name in current for name in KEEP):
        return None
    ours = ":".join(f"{name}={value}" for name, value in KEEP.items())
    return f"{current}:{ours}" if current else ours


def keep_freed_memory() -> None:
    """Start this process's command again with :func:`tunables` set, if they are not (module docstring): only
    before MPI has started."""
    value = tunables(os.environ, platform.libc_ver()[0])
    if value is None or not sys.orig_argv:
        return
    os.environ["GLIBC_TUNABLES"] = value
    try:
        os.execv(sys.executable, [sys.executable, *sys.orig_argv[1:]])
    except OSError as exc:  # cannot happen for a running interpreter; then run on with the default heap
        log.debug("could not restart with GLIBC_TUNABLES=%s: %s", value, exc)
