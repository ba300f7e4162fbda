"""The command line as a user meets it: the version, and ``python -m hatching_fenicsx``."""

import subprocess
import sys

import pytest

from hatching_fenicsx import cli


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
