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


def test_readme_options_are_the_parsers(capsys):
    """Each option the README's Options paragraph gives a command is one its parser takes
    (as its --help lists them), and the ones it says a command does not take are refused."""
    import re
    from pathlib import Path

    text = (Path(__file__).parents[1] / "README.md").read_text()
    para = text[text.index("Options. Every command"):]
    para = " ".join(para[:para.index("\n\n")].split())
    takes = {}
    for command in ("report", "batch", "render", "ptable", "info", "study", "calibrate"):
        assert main([command, "--help"]) == 0
        takes[command] = set(re.findall(r"(?<![\w-])(--?[a-z][a-z-]*)", capsys.readouterr().out))
    claims = {
        "report": "`report` and `batch` take", "batch": "`report` and `batch` take",
        "render": "`render` takes", "ptable": "`ptable` takes", "info": "`info` takes",
        "study": "`study` takes", "calibrate": "`calibrate` takes",
    }
    for command, lead in claims.items():
        sentence = para[para.index(lead):].split(". ")[0]
        said = set(re.findall(r"`(--[a-z-]+)", sentence.split("(no ")[0]))
        if command == "batch":
            extra = para[para.index("`batch` also"):].split(". ")[0]
            said |= set(re.findall(r"`(--[a-z-]+)", extra))
        assert said and said <= takes[command], (command, said - takes[command])
        for refused in re.findall(r"no `(--[a-z-]+)`(?: or `(--[a-z-]+)`)?", sentence):
            assert not set(filter(None, refused)) & takes[command], (command, refused)
    for command, options in takes.items():
        assert {"-q", "-v", "--help"} <= options, command
