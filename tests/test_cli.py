"""The command line as a user meets it: the version, and ``python -m hatching_fenicsx``."""

import subprocess
import sys

import pytest

from hatching_fenicsx import cli, errors
from hatching_fenicsx import parameters as P

from conftest import without_solver


def test_version_is_the_installed_package_version(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as stop:
        cli.main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"hatching {version('hatching-fenicsx')}"


def test_python_m_runs_the_command_line():
    done = subprocess.run([sys.executable, "-m", "hatching_fenicsx", "presets"], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0 and "case6" in done.stdout


def test_a_run_says_when_the_mesh_rounds_the_opening(tmp_path, caplog):
    """47 deg on 24 meridian elements is 6 elements = 45 deg: warned, and both angles in summary.json."""
    import json

    with caplog.at_level("WARNING", logger="hatching_fenicsx"):
        assert cli.main(["run", "case1", "--set", "mesh.n_meridian=24", "--set", "mesh.n_thickness=1",
                         "--until-time", "0.5", "--out", str(tmp_path)]) == 0
    assert "theta0 = 45.000 deg" in caplog.text and "geometry.theta0 = 47 deg" in caplog.text
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["theta0_deg"] == 45.0 and summary["theta0_requested_deg"] == 47.0


def test_verbosity_flags_after_the_subcommand_scope_to_the_package(tmp_path, capsys):
    """-v after the subcommand: this package's debug lines (one per step), none of matplotlib's; -q: no info."""
    import logging

    args = ["run", "case1", "--set", "mesh.n_meridian=23", "--set", "mesh.n_thickness=1", "--until-time", "2"]
    try:
        assert cli.main([*args, "--out", str(tmp_path / "v"), "-v"]) == 0
        assert logging.getLogger("hatching_fenicsx").level == logging.DEBUG
        assert logging.getLogger().level == logging.WARNING
        assert cli.main([*args, "--out", str(tmp_path / "q"), "-q"]) == 0
        assert logging.getLogger("hatching_fenicsx").level == logging.WARNING
    finally:
        logging.getLogger("hatching_fenicsx").setLevel(logging.NOTSET)


def test_without_dolfinx_plot_works_and_a_solve_says_what_to_install(tmp_path):
    """The solver stack hidden (as on a machine without it): plot draws, run ends in one line, exit 2."""
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "history.csv").write_text("step,time,pressure,volume_ratio\n0,0,0,1\n1,1,0.001,1.1\n")
    done = without_solver("from hatching_fenicsx import cli\n"
                          f"assert cli.main(['plot', {str(run_dir)!r}, '--out', {str(tmp_path / 'pv.png')!r}]) == 0\n"
                          "sys.exit(cli.main(['run', 'case1']))\n")
    assert done.returncode == errors.EXIT_BAD_INPUT, done.stderr
    assert done.stderr.count("\n") == 1 and "needs DOLFINx 0.11" in done.stderr
    assert (tmp_path / "pv.png").read_bytes()[:4] == b"\x89PNG"


HEADER = "step,time,pressure,volume_ratio\n0,0,0,1\n"


@pytest.mark.parametrize("content, words", [
    ("", "no rows"), ("step,time,pressure,volume_ratio\n", "no rows"), ("step,time\n1,x\n", "line 2"),
    ("\n\n", "no rows"), (HEADER + "\n\n1,1,0.001\n", "line 5: 3 cells"),
    (HEADER + "1,1,0.001\n", "line 3: 3 cells"), (HEADER + "1,1,0.001,1.1,5\n", "line 3: 5 cells"),
    ("step,time\n1,2\n", "no column 'pressure'"),
    (HEADER + "1,1,0.001," + "1" * 140_000 + "\n", "field larger"),
    (HEADER + "1,1,1e308,1.1\n2,2,-1e308,1.2\n", "a pressure is not a number of magnitude below 1e+100")])
def test_plot_refuses_a_damaged_history_in_one_line(tmp_path, capsys, content, words):
    """A history.csv of short or long rows, a huge cell, values that break the axes: one line naming it."""
    (tmp_path / "history.csv").write_text(content)
    assert cli.main(["plot", str(tmp_path), "--out", str(tmp_path / "pv.png")]) == errors.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "history.csv" in err and words in err, err


@pytest.mark.parametrize("summary, words", [
    ("[1, 2]", "holds an array"), ('"text"', "holds a string"), ("5", "holds a number"), ("null", "holds null"),
    ("NaN", "holds a number"), ("[" * 5000 + "]" * 5000, "nested too deeply"), ("{", "not JSON"),
    *((f'{{"events": {e}}}', "events must be a list") for e in ("[1]", '"x"', "[{}]", "null", '{"a": 1}',
                                                                 '[{"name": "x", "pressure": 1e308, "volume_ratio": 1}]'))])
def test_plot_refuses_a_damaged_summary_naming_it(tmp_path, capsys, summary, words):
    (tmp_path / "history.csv").write_text(HEADER)
    (tmp_path / "summary.json").write_text(summary)
    assert cli.main(["plot", str(tmp_path), "--out", str(tmp_path / "pv.png")]) == errors.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "summary.json" in err and words in err, err


def test_plot_refuses_a_label_matplotlib_cannot_typeset_and_draws_a_case_name_as_written(tmp_path, capsys):
    (tmp_path / "history.csv").write_text(HEADER + "1,1,0.001,1.1\n")
    out = str(tmp_path / "pv.png")
    assert cli.main(["plot", str(tmp_path), "--label", "$x^$", "--out", out]) == errors.EXIT_BAD_INPUT
    assert "--label '$x^$'" in capsys.readouterr().err
    assert cli.main(["plot", str(tmp_path), "--label", "$x^2$", "--out", out]) == 0
    (tmp_path / "summary.json").write_text('{"case": "$x^$"}')
    assert cli.main(["plot", str(tmp_path), "--out", out]) == 0


def test_plot_refuses_an_unknown_picture_format(tmp_path, capsys):
    assert cli.main(["plot", str(tmp_path), "--out", "x.xyz"]) == errors.EXIT_BAD_INPUT
    assert "x.xyz" in capsys.readouterr().err


def test_python_api_load_and_run(tmp_path):
    """The Python example of docs/usage.md: parameters from a preset with overrides, a run, its result."""
    import hatching_fenicsx as hf

    params = hf.load("case1", ["mesh.n_meridian=23", "mesh.n_thickness=1", "run.t_end=1"])
    result = hf.run(params, tmp_path, progress=False)
    assert result.status == "finished" and result.termination == "end time reached"
    assert result.history[-1]["time"] == pytest.approx(1.0)
    with pytest.raises(AttributeError):
        hf.nothing_here  # noqa: B018


def test_python_api_refuses_a_used_folder_unless_overwrite_and_checks_every_parameter(tmp_path):
    """hf.run as hatching run (simulation/job.py): a second run into a folder holding one is refused in one line
    before any work (the run kept), overwrite=True replaces it; parameters out of range (made past load's checks,
    with dataclasses.replace) or a PETSc option PETSc refuses are refused naming the parameter, nothing written."""
    from dataclasses import replace

    import hatching_fenicsx as hf

    params = hf.load("case1", ["mesh.n_meridian=23", "mesh.n_thickness=1", "run.t_end=0.5"])
    hf.run(params, tmp_path / "a", progress=False)
    kept = (tmp_path / "a" / "history.csv").read_bytes()
    with pytest.raises(errors.FolderError, match=r"a holds a run \(history.csv, ...\): .*overwrite=True") as refused:
        hf.run(params, tmp_path / "a", progress=False)
    assert "\n" not in str(refused.value) and (tmp_path / "a" / "history.csv").read_bytes() == kept
    again = hf.run(params, tmp_path / "a", hf.RunOptions(overwrite=True, progress=False))
    assert again.termination == "end time reached" and again.history[-1]["time"] == pytest.approx(0.5)
    for bad, name in ((replace(params, geometry=replace(params.geometry, theta0=-5.0)), "geometry.theta0"),
                      (replace(params, numerics=replace(params.numerics, dt_min=-1.0)), "numerics.dt_min"),
                      (replace(params, petsc={"snes_max_it": "many"}), "snes_max_it")):
        with pytest.raises(P.ParameterError, match=name):
            hf.run(bad, tmp_path / "b", progress=False)
        assert not (tmp_path / "b").exists()


def test_progress_lines_when_the_output_is_not_a_terminal(tmp_path, capsys, monkeypatch):
    """Under nohup or a batch system a run prints a progress line every LOG_SECONDS, with the time left."""
    from hatching_fenicsx.simulation import progress

    monkeypatch.setattr(progress, "LOG_SECONDS", 0.0)
    assert cli.main(["run", "case1", "--set", "mesh.n_meridian=23", "--set", "mesh.n_thickness=1",
                     "--until-time", "3", "--out", str(tmp_path)]) == 0
    lines = [line for line in capsys.readouterr().err.splitlines() if "elapsed" in line]
    assert len(lines) >= 3 and all("left ~" in line and "\r" not in line for line in lines)


def test_a_used_folder_is_refused_unless_overwrite_and_variants_get_their_own(tmp_path, monkeypatch, capsys):
    """A second run into a folder holding one is refused (exit 2, nothing touched); --overwrite clears the old
    run's files (its snapshots too); without --out a run with overrides does not write into results/case1."""
    monkeypatch.chdir(tmp_path)
    args = ["run", "case1", "--set", "mesh.n_meridian=23", "--set", "mesh.n_thickness=1", "--until-time", "1"]
    assert cli.main([*args, "--out", "a", "--snapshot-last"]) == 0
    old = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert cli.main([*args, "--out", "a"]) == errors.EXIT_BAD_INPUT
    assert "holds a run" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == old
    assert cli.main([*args, "--out", "a", "--overwrite"]) == 0
    assert not list((tmp_path / "a").glob("snapshot_*.png"))
    assert cli.main(args) == 0
    (folder,) = (tmp_path / "results").iterdir()
    assert folder.name.startswith("case1-")


def test_a_comparison_into_a_used_folder_is_refused_unless_overwrite_or_resume(tmp_path, capsys):
    """hatching compare as hatching run: a second comparison into the same --out is refused in one line before
    any work (both runs kept); --resume reads the finished runs back (not run again); --overwrite runs anew
    (not together with --resume)."""
    args = ["compare", "case2", "--set", "mesh.n_meridian=8", "--set", "mesh.n_thickness=1", "--set",
            "loading.pdot=1e-2", "--until-volume", "1.02", "--out", str(tmp_path)]
    assert cli.main(args) == 0
    summaries = {s: tmp_path / s / "summary.json" for s in ("implicit", "explicit")}
    written = {s: path.stat().st_mtime_ns for s, path in summaries.items()}
    capsys.readouterr()
    assert cli.main(args) == errors.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert "implicit holds a run" in err and "--resume" in err and err.count("\n") == 1
    assert cli.main([*args, "--resume"]) == 0
    assert {s: path.stat().st_mtime_ns for s, path in summaries.items()} == written
    assert cli.main([*args, "--overwrite", "--resume"]) == errors.EXIT_BAD_INPUT
    assert "exclude each other" in capsys.readouterr().err
    assert cli.main([*args, "--overwrite"]) == 0
    assert all(path.stat().st_mtime_ns > written[s] for s, path in summaries.items())


def test_plot_labels_one_per_run(tmp_path, capsys):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    (run_dir / "history.csv").write_text("step,time,pressure,volume_ratio\n0,0,0,1\n1,1,0.001,1.1\n")
    out = str(tmp_path / "pv.png")
    assert cli.main(["plot", str(run_dir), str(run_dir), "--label", "a", "b", "--out", out]) == 0
    assert cli.main(["plot", str(run_dir), "--label", "a", "b", "--out", out]) == errors.EXIT_BAD_INPUT
    assert "one label per run folder (1), got 2" in capsys.readouterr().err


def test_an_argument_that_is_not_utf8_is_refused_before_dolfinx_starts(tmp_path):
    """A byte 0xff in argv (a file name in another encoding): one line, exit 2 (DOLFINx's log start-up failed)."""
    done = subprocess.run([sys.executable.encode(), b"-m", b"hatching_fenicsx", b"run", b"case1", b"--until-time",
                           b"1", b"--out", str(tmp_path).encode() + b"/o\xff"], capture_output=True, timeout=120)
    assert done.returncode == errors.EXIT_BAD_INPUT, done.stderr
    assert done.stderr == b"hatching: error: argument b'" + str(tmp_path).encode() + \
        b"/o\\xff' is not UTF-8 text (valid: file names and values in UTF-8)\n"
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("option, words", [
    (["--snapshots", "nan", "1.001"], "a snapshot at V/V0 = nan is out of range: valid is a finite V/V0 > 1"),
    (["--snapshots", "1.5", "inf"], "V/V0 = inf is"), (["--snapshots", "0"], "V/V0 = 0 is"),
    (["--snapshots", "-2"], "V/V0 = -2 is"), (["--snapshots", "1"], "V/V0 = 1 is"),
    (["--snapshot-pressures", "-1"], "a snapshot at p = -1 is out of range: valid is a finite pressure > 0"),
    (["--snapshot-pressures", "0"], "p = 0 is"), (["--snapshot-pressures", "nan"], "nan"),
    (["--snapshot-pressures", "inf"], "inf")])
def test_snapshots_that_cannot_be_drawn_are_refused_before_any_work(tmp_path, capsys, option, words):
    out = tmp_path / "run"
    assert cli.main(["run", "case1", "--set", "mesh.n_meridian=23", "--set", "mesh.n_thickness=1", *option,
                     "--out", str(out)]) == errors.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err, err
    assert not out.exists()


COARSE_CASE1 = ["case1", "--set", "mesh.n_meridian=23", "--set", "mesh.n_thickness=2", "--until-volume", "1.2"]


@pytest.mark.parametrize("files, words", [
    ({"config.toml": "contact = 5\n"}, "config.toml cannot be read (contact in"),
    ({"summary.json": "[1]"}, "summary.json: holds an array"),
    ({"checkpoint/state.json": '{"parameters": 5, "loop": {}, "ranks": 1, "history_rows": 1}'},
     "no checksum in state.json"),
    ({"checkpoint/state.json": "[1]"}, "state.json is damaged"),
    ({"summary.json": '{"status": "finished"}'}, "summary.json has no 'wall_seconds'"),
    ({"summary.json": '{"status": "finished", "wall_seconds": 1, "steps": 1, "newton_iterations": 1, '
                      '"residual_assemblies": 1, "termination": "x"}', "history.csv": "step\n1,2\n"},
     "history.csv, line 2: 2 cells"),
])
def test_a_resumed_comparison_refuses_a_damaged_run_folder_naming_the_damage(tmp_path, capsys, files, words):
    """compare --resume over cmp/implicit holding a damaged config.toml, summary.json, state.json or history:
    one line naming the file, exit 2, the folder kept as it was."""
    folder = tmp_path / "cmp" / "implicit"
    (folder / "checkpoint").mkdir(parents=True)
    (folder / "config.toml").write_text(P.to_toml(P.load(COARSE_CASE1[0], [*COARSE_CASE1[2:6:2],
                                                                          "run.volume_end=1.2"])))
    for name, text in files.items():
        (folder / name).write_text(text)
    kept = {p.name: p.read_bytes() for p in folder.rglob("*") if p.is_file()}
    assert cli.main(["compare", *COARSE_CASE1, "--out", str(tmp_path / "cmp"), "--resume"]) == errors.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "implicit holds a" in err and words in err, err
    assert {p.name: p.read_bytes() for p in folder.rglob("*") if p.is_file() and p.name != ".lock"} == kept


def test_a_comparison_whose_scheme_folder_is_a_file_says_so(tmp_path, capsys):
    (tmp_path / "cmp").mkdir()
    (tmp_path / "cmp" / "implicit").write_text("")
    assert cli.main(["compare", *COARSE_CASE1, "--out", str(tmp_path / "cmp")]) == errors.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "cmp/implicit: a file of that name is in the way" in err, err


def test_verbose_and_quiet_exclude_each_other(capsys):
    assert cli.main(["-v", "presets", "-q"]) == errors.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "-v (--verbose) and -q (--quiet) exclude each other" in err


def test_validate_report_only_without_runs_says_so_in_one_line(tmp_path, capsys):
    assert cli.main(["validate", "--out", str(tmp_path / "none"), "--report-only"]) == errors.EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds no complete run" in err
    assert not (tmp_path / "none" / "validation.md").exists()


def test_resuming_a_finished_run_changes_nothing_and_says_so(tmp_path, capsys):
    """A finished run resumed with its own parameters: exit 0, one line saying so, every file as it was; with a
    later end it continues."""
    out = tmp_path / "run"
    assert cli.main(["run", *COARSE_CASE1, "--out", str(out)]) == 0
    capsys.readouterr()
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != ".lock"}
    assert cli.main(["run", "--resume", str(out)]) == 0
    said = capsys.readouterr().out
    assert "the run is finished (end volume reached); nothing to do" in said
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file() and p.name != ".lock"} == before
    assert cli.main(["run", "--resume", str(out), "--until-volume", "1.3"]) == 0
    assert "end volume reached" in capsys.readouterr().out
    assert (out / "summary.json").read_bytes() != before[out / "summary.json"]


def test_progress_estimates_the_time_left_and_fits_the_terminal():
    """The time left at the rate so far (a resumed run's from where it resumed): half-way 60 s after a
    quarter, 120 s left; to an end volume in ln V; a line fitted to 80 columns keeps t, p, V/V0, the elapsed
    time and the time left, and leaves out the label, the step and the solver's counts."""
    from hatching_fenicsx.simulation import progress

    assert progress.time_left(60.0, 0.25, 0.5) == pytest.approx(120.0)
    assert progress.time_left(60.0, 0.5, 0.5) is None
    row = {"step": 1234, "time": 10.0, "hours": 10.0 / 3, "pressure": 0.0125, "volume_ratio": 3.0, "dt": 1e-3,
           "newton_its": 3, "rejected": 12}
    assert progress.done_fraction(row, 40.0, float("inf")) == pytest.approx(0.25)
    assert progress.done_fraction(row, float("inf"), 9.0) == pytest.approx(0.5)  # ln 3 / ln 9
    assert progress.done_fraction(row, 40.0, 9.0) == pytest.approx(0.5)
    assert progress.done_fraction(row, 5.0, 9.0) == 1.0
    assert progress.done_fraction(row, float("inf"), float("inf")) is None

    class Rank0:
        rank = 0

    resumed = {"time": 10.0, "volume_ratio": 1.5}  # a quarter of t_end = 40
    shown = progress.Progress(Rank0(), "case4 [implicit]", enabled=False, t_end=40.0, first_row=resumed)
    row.update(time=20.0, hours=20.0 / 3)  # half-way, an hour after a quarter: two hours left
    wide = shown._text(row, 3600.0)
    assert "dt 1.00e-03" in wide and "rejected 12" in wide and wide.endswith("elapsed 1:00:00  left ~2:00:00")
    narrow = shown._text(row, 3600.0, 80)
    assert len(narrow) <= 80 and "elapsed 1:00:00" in narrow and "left ~2:00:00" in narrow
    assert narrow.startswith("t        20 (  6.67 h)  p 0.01250  V/V0  3.0000  ") and "rejected" not in narrow
