"""The command line's contract: exit statuses and one-line errors."""

from __future__ import annotations

import subprocess
import sys

from coinvision.cli import main


def test_no_command_is_usage_error(capsys):
    assert main([]) == 2


def test_unknown_option_is_one_line_usage_error(capsys):
    assert main(["--no-such-option"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error" in err[0]


def test_version(capsys):
    assert main(["--version"]) == 0
    assert "coinvision" in capsys.readouterr().out


def test_python_m_runs():
    out = subprocess.run([sys.executable, "-m", "coinvision", "--version"],
                         capture_output=True, text=True, check=False)
    assert out.returncode == 0 and "coinvision" in out.stdout
