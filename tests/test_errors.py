"""errors.collectively: a decision taken on rank 0 holds on every rank, its refusal raised on every rank together;
a remedy worded by the interface that shows it."""

import pytest

from hatching_fenicsx import cli, errors  # first: the package loads the solver's MPI before mpi4py

from mpi4py import MPI  # noqa: E402


@pytest.mark.mpi
def test_a_decision_of_rank_0_holds_on_every_rank_and_so_does_its_refusal(tmp_path):
    """Each rank would decide its own rank number: every rank gets rank 0's; a UserError rank 0 raises (and an
    OSError, as a FolderError naming the file) is raised on every rank, marked collective (no rank aborts)."""
    comm = MPI.COMM_WORLD
    assert errors.collectively(comm, lambda: comm.rank) == 0

    def refuse():
        raise errors.InputFileError(f"rank {comm.rank} refuses")

    with pytest.raises(errors.InputFileError, match="rank 0 refuses") as refused:
        errors.collectively(comm, refuse)
    assert refused.value.collective
    missing = tmp_path / "no such file"
    with pytest.raises(errors.FolderError, match="no such file") as refused:
        errors.collectively(comm, lambda: missing.read_text())
    assert refused.value.collective


def test_a_remedy_is_worded_with_the_python_options_or_the_command_lines_flags():
    """The folder's refusal names the situation once; str() (the Python API) adds RunOptions' words, the
    command line its flags; either is one line, exit 2."""
    refusal = errors.FolderError("out holds a run (history.csv, ...)", remedy="used folder")
    assert str(refusal) == f"out holds a run (history.csv, ...): {errors.PYTHON_REMEDIES['used folder']}"
    assert "overwrite=True" in str(refusal) and "--overwrite" not in str(refusal)
    status, message = errors.exit_status(refusal, "run", cli.REMEDIES)
    assert status == errors.EXIT_BAD_INPUT and message.endswith("--overwrite to replace it, or --resume to continue it")
    assert message.startswith("out holds a run (history.csv, ...): ") and "\n" not in message
