"""The restart with glibc's heap keeping freed memory (hatching_fenicsx/allocator.py): the tunables it chooses, and
that memory freed and allocated again is then not faulted in again (the factorisations' case)."""

import os
import platform
import subprocess
import sys

import pytest

from hatching_fenicsx import allocator

OURS = "glibc.malloc.mmap_threshold=4294967295:glibc.malloc.trim_threshold=4294967295"


def test_the_tunables_are_added_to_the_users_and_a_users_own_heap_setting_stands():
    assert allocator.tunables({}, "glibc") == OURS
    assert allocator.tunables({"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX512F"}, "glibc") == \
        "glibc.cpu.hwcaps=-AVX512F:" + OURS
    assert allocator.tunables({"GLIBC_TUNABLES": "glibc.malloc.trim_threshold=131072"}, "glibc") is None
    assert allocator.tunables({"GLIBC_TUNABLES": "glibc.malloc.mmap_threshold=65536"}, "glibc") is None
    assert allocator.tunables({}, "") is None  # no glibc (musl, macOS): nothing to do


# A program that restarts itself as a command's entry does, then mallocs 200 MB, writes it and frees it, twice (as
# MUMPS's factors at every factorisation): it prints its GLIBC_TUNABLES and the page faults of each round
PROGRAM = """
import ctypes, os, resource
from hatching_fenicsx import allocator
allocator.keep_freed_memory()
libc = ctypes.CDLL("libc.so.6")
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, [ctypes.c_size_t]
libc.free.argtypes = [ctypes.c_void_p]
faults = []
for _ in range(2):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    block = libc.malloc(200_000_000)
    ctypes.memset(block, 1, 200_000_000)
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
    libc.free(block)
print(os.environ.get("GLIBC_TUNABLES", ""), *faults)
"""


def _run(environ: dict) -> tuple[str, int, int]:
    out = subprocess.run([sys.executable, "-c", PROGRAM], env=environ, capture_output=True, text=True, check=True)
    tunables, first, second = out.stdout.split()
    return tunables, int(first), int(second)


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="glibc's tunables")
def test_the_restarted_process_reuses_freed_memory_without_faulting_it_in_again():
    environ = {k: v for k, v in os.environ.items() if k != "GLIBC_TUNABLES"}
    tunables, first, second = _run(environ)
    assert tunables == OURS
    assert first > 40_000  # 200 MB: 48,828 pages of 4 kB
    assert second < 0.05 * first
    # glibc's default, chosen by the user: no restart, and the freed memory is faulted in again
    tunables, first, second = _run({**environ, "GLIBC_TUNABLES": "glibc.malloc.trim_threshold=131072"})
    assert tunables == "glibc.malloc.trim_threshold=131072"
    assert second > 0.9 * first
