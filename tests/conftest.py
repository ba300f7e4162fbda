from pathlib import Path

import pytest

from hatching_fenicsx import parameters as P


def folder_state(folder: Path) -> dict | None:
    """What ``folder`` holds: {relative path: (size, mtime_ns)} of everything in it; None if it does not exist."""
    if not folder.exists():
        return None
    return {str(path.relative_to(folder)): (path.lstat().st_size, path.lstat().st_mtime_ns)
            for path in folder.rglob("*")}


@pytest.fixture(scope="session", autouse=True)
def results_left_untouched():
    """No test writes into results/ of the folder the suite was started in (a user's runs are kept): every
    test writes under its tmp_path.  Fails the session (an error at its last test's teardown) otherwise."""
    results = Path.cwd() / "results"
    before = folder_state(results)
    yield
    after = folder_state(results)
    assert after == before, f"the test suite changed {results}: " + (
        "created it" if before is None else "removed it" if after is None else
        ", ".join(sorted(set(before) ^ set(after) | {k for k in before if k in after and before[k] != after[k]})[:5]))


@pytest.fixture
def coarse():
    """Parameters of a preset on a coarse mesh (tests never use the published mesh)."""

    def make(preset: str = "case1", *overrides: str, n_meridian: int = 16, n_thickness: int = 2):
        return P.load(preset, [f"mesh.n_meridian={n_meridian}", f"mesh.n_thickness={n_thickness}", *overrides])

    return make


def without_solver(body: str):
    """Run the Python code ``body`` in a subprocess with the solver stack (DOLFINx, PETSc, MPI) hidden, as on a
    machine without it: the finished process (text output captured)."""
    import subprocess
    import sys

    hide = "import sys\nfor m in ('dolfinx', 'dolfinx_solver', 'petsc4py', 'mpi4py'): sys.modules[m] = None\n"
    return subprocess.run([sys.executable, "-c", hide + body], capture_output=True, text=True, timeout=120)


def shared_dir(tmp_path):
    """rank 0's tmp_path on every rank (a run on COMM_WORLD needs one folder)."""
    from mpi4py import MPI

    return type(tmp_path)(MPI.COMM_WORLD.bcast(str(tmp_path), root=0))


def assert_parallel_equals_serial(params, tmp_path, keys):
    """The same run on COMM_WORLD and on COMM_SELF (each rank alone) gives the same history to 1e-8."""
    from mpi4py import MPI

    from hatching_fenicsx.simulation.runner import run

    world = run(params, shared_dir(tmp_path) / "world", MPI.COMM_WORLD, progress=False).history
    alone = run(params, tmp_path / f"self{MPI.COMM_WORLD.rank}", MPI.COMM_SELF, progress=False).history
    assert len(world) == len(alone)
    for a, b in zip(world, alone):
        for key in keys:
            assert a[key] == pytest.approx(b[key], rel=1e-8, abs=1e-14), key
