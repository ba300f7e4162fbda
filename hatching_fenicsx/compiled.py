"""The package's C sources, compiled with cffi on first use and cached (no DOLFINx, no MPI).

A source ``NAME.c`` with its declarations in ``NAME.h`` (plain C that cffi's cdef reads: no preprocessor lines)
becomes the extension module ``_NAME_<key>`` in ``cache_dir()``, the key a hash of both files, the compiler
flags, cffi's version and the processor (the flags hold -march=native).  Processes that start at once (MPI
ranks, a sweep's runs) each build into a temporary folder beside the cache and move the library into place
with one atomic rename; a process that finds it there loads it.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import logging
import os
import platform
import shutil
import tempfile
import time
from functools import cache
from pathlib import Path

import numpy as np

from .errors import UserError

log = logging.getLogger(__name__)

#: C compiler flags: -march=native as for the FFCx kernels (schemes/newton.py); -ffp-contract=off rounds every
#: product and sum on its own (no fused multiply-add), as NumPy's element-wise arithmetic does
FLAGS = ("-O2", "-march=native", "-ffp-contract=off", "-g0")


def cache_dir() -> Path:
    """The folder of the compiled libraries: $XDG_CACHE_HOME/hatching_fenicsx (default ~/.cache/hatching_fenicsx)."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "hatching_fenicsx"


def _processor() -> str:
    """The processor's model and features (a library built with -march=native runs on such a processor only)."""
    try:
        with open("/proc/cpuinfo") as f:
            return "".join(sorted({line for line in f if line.startswith(("model name", "flags"))}))
    except OSError:
        return platform.processor() or platform.machine()


@cache
def load(source: Path):
    """The extension module (its ``ffi`` and ``lib``) of the C file ``source`` (declarations beside it in .h),
    compiled on first use; UserError without a working C compiler."""
    import cffi

    header, text = source.with_suffix(".h").read_text(), source.read_text()
    key = hashlib.sha256("\0".join([header, text, *FLAGS, cffi.__version__, _processor()]).encode()).hexdigest()
    name = f"_{source.stem}_{key[:16]}"
    path = cache_dir() / (name + importlib.machinery.EXTENSION_SUFFIXES[0])
    if not path.exists():
        start = time.perf_counter()
        ffi = cffi.FFI()
        ffi.cdef(header)
        ffi.set_source(name, text, include_dirs=[str(source.parent)], extra_compile_args=list(FLAGS))
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            build = tempfile.mkdtemp(prefix=name, dir=path.parent)
        except OSError as exc:
            raise UserError(f"cannot write the compiled C parts to {path.parent} ({exc.strerror}): set "
                            "XDG_CACHE_HOME to a writable folder") from None
        try:
            os.replace(ffi.compile(tmpdir=build), path)
        except (cffi.VerificationError, OSError) as exc:  # no compiler, or one that fails
            message = " ".join(str(exc).split())
            raise UserError(f"cannot compile {source.name} (DOLFINx's forms need a C compiler too): {message}") \
                from None
        finally:
            shutil.rmtree(build, ignore_errors=True)
        log.info("compiled %s into %s in %.1f s", source.name, path, time.perf_counter() - start)
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def pointer(ffi, array, integer: bool = False, writable: bool = False):
    """A C pointer (``double *``, or ``int64_t *`` if ``integer``) to ``array``, made contiguous of that type
    (a copy, which the pointer keeps alive, where it is not); ``ffi.NULL`` for None.  ``writable``: an output
    array, which must already be contiguous of that type (a copy would lose what C writes)."""
    if array is None:
        return ffi.NULL
    dtype, ctype = (np.int64, "int64_t[]") if integer else (np.float64, "double[]")
    if writable:
        if array.dtype != dtype or not array.flags.c_contiguous:
            raise ValueError(f"an output array of C must be contiguous {np.dtype(dtype).name}, got {array.dtype}")
        return ffi.from_buffer(ctype, array, require_writable=True)
    return ffi.from_buffer(ctype, np.ascontiguousarray(array, dtype=dtype))
