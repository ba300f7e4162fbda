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
