import pytest

from hatching_fenicsx import parameters as P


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
