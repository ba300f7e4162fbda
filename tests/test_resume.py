"""Long runs survive interruption and bad input: checkpoints, resume, signals, input fuzzing."""

import random
import signal
import subprocess
import sys
import time

import pytest
from conftest import shared_dir
from mpi4py import MPI

from hatching_fenicsx import cli, errors
from hatching_fenicsx import parameters as P
from hatching_fenicsx.simulation.history import ENERGY_COLUMNS
from hatching_fenicsx.simulation.runner import run

COARSE = ["mesh.n_meridian=24", "mesh.n_thickness=2"]
#: with the energy account's (checkpointed) columns; not its relative error, NaN before any work is done
COLUMNS = ("step", "time", "dt", "pressure", "volume_ratio", "tau1_max", "newton_its", "rejected",
           *(c for c in ENERGY_COLUMNS if c != "relative_energy_error"))


def same_rows(a, b):
    """Bit-identical in serial; on several ranks to 1e-9 (MUMPS's parallel factorisation may round differently)."""
    assert len(a) == len(b)
    serial = MPI.COMM_WORLD.size == 1
    for x, y in zip(a, b):
        for key in COLUMNS:
            assert x[key] == (y[key] if serial else pytest.approx(y[key], rel=1e-9, abs=1e-15)), key


@pytest.mark.mpi
@pytest.mark.parametrize("preset", ["free-blastocyst", "case1"])
def test_resume_continues_exactly(tmp_path, preset):
    out = shared_dir(tmp_path)
    params = P.load(preset, [*COARSE, "run.t_end=20"])
    whole = run(params, out / "whole", progress=False).history
    first = P.load(preset, [*COARSE, "run.t_end=20", "run.max_steps=7", "run.checkpoint_minutes=1e-5"])
    assert run(first, out / "split", progress=False).termination == "step limit reached"
    resumed = run(params, out / "split", progress=False, resume=True).history
    same_rows(whole, resumed)


def test_resume_refuses_changed_physics(tmp_path, capsys):
    assert cli.main(["run", "free-blastocyst", *sum((["--set", o] for o in COARSE), []), "--set", "run.max_steps=3",
                     "--out", str(tmp_path)]) == 0
    assert cli.main(["run", "--resume", str(tmp_path), "--set", "blastocyst.E_a=2"]) == errors.EXIT_BAD_INPUT
    assert "blastocyst.E_a changed" in capsys.readouterr().err
    assert cli.main(["run", "--resume", str(tmp_path), "--until-time", "5"]) == 0


def test_sigint_checkpoints_and_resume_finishes(tmp_path):
    argv = [sys.executable, "-m", "hatching_fenicsx.cli", "run", "case1", "--set", "mesh.n_meridian=24",
            "--set", "mesh.n_thickness=2", "--set", "run.checkpoint_steps=100000", "--out", str(tmp_path)]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while not (tmp_path / "history.csv").exists() or len((tmp_path / "history.csv").read_text().splitlines()) < 6:
        assert time.time() < deadline and proc.poll() is None
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == errors.EXIT_INTERRUPTED, err
    assert "Traceback" not in err
    summary = (tmp_path / "summary.json").read_text()
    assert '"termination": "interrupted"' in summary
    assert (tmp_path / "checkpoint" / "state.json").exists()
    assert cli.main(["run", "--resume", str(tmp_path)]) == 0


BAD_VALUES = ["-1", "0", "nan", "inf", "-inf", "1e400", "abc", "true", "[1, 2]", "{a = 1}", "'x'", "1.5", "", "1e9"]


def fuzz_cases(seed=1234, count=120):
    rng = random.Random(seed)
    keys = [f"{section}.{key}" for section in P.SECTIONS if section != "petsc"
            for key in P.typing.get_type_hints(type(getattr(P.Parameters(), section)))]
    cases = [[f"{rng.choice(keys)}={rng.choice(BAD_VALUES)}"] for _ in range(count)]
    cases += [["nosuchsection.x=1"], ["geometry.nosuchkey=1"], ["geometry"], ["=3"], ["mesh.refine=100000"]]
    return cases


def test_fuzzed_overrides_give_exit_2_and_one_line(tmp_path, capsys):
    """Every malformed or out-of-range --set either is valid (then the mesh step runs) or gives exit 2
    with a one-line message naming the parameter; never a traceback."""
    refused = 0
    for overrides in fuzz_cases():
        try:
            P.load("case1", overrides)
            continue  # a valid draw (e.g. 1.5 for a float): not an input error
        except P.ParameterError:
            pass
        argv = ["mesh", "case1", *sum((["--set", o] for o in overrides), []), "--out", str(tmp_path / "x")]
        assert cli.main(argv) == errors.EXIT_BAD_INPUT
        err = capsys.readouterr().err.strip()
        assert err.startswith("hatching: error:") and len(err.splitlines()) == 1, err
        key = overrides[0].partition("=")[0]
        assert key.split(".")[0] in err or "section.key" in err, err
        assert not (tmp_path / "x" / "mesh.msh").exists()
        refused += 1
    assert refused > 60


def test_fuzzed_toml_files(tmp_path):
    texts = ["[geometry]\nR_i = 'big'\n", "[mesh]\nrefine = -3\n", "[[geometry]]\n", "geometry = 3\n",
             "[geometry]\ntheta0 = nan\n", "[zona]\nmu_a = -inf\n", "\x00\x01", "[run]\nt_end = 0\n",
             "[contact]\ntwo_pass = 'yes'\n", "[numerics]\nelement = 'P'\n"]
    for k, text in enumerate(texts):
        path = tmp_path / f"bad{k}.toml"
        path.write_text(text)
        proc = subprocess.run([sys.executable, "-m", "hatching_fenicsx.cli", "run", str(path), "--out",
                               str(tmp_path / f"out{k}")], capture_output=True, text=True, timeout=120)
        assert proc.returncode == errors.EXIT_BAD_INPUT, (text, proc.stderr)
        assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
        assert not (tmp_path / f"out{k}" / "history.csv").exists()


def test_memory_estimate_refuses_huge_meshes():
    with pytest.raises(P.ParameterError, match="would need about .* GB"):
        P.load("case1", ["mesh.refine=200"])
