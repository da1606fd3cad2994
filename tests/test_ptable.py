"""``coinvision ptable``: output formats, the paper's Table 1, and one-line input errors."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from coinvision.cli import main

DATA = Path(__file__).resolve().parents[1] / "data" / "paper2007" / "table2_psi.csv"
TABLE1 = ["50 | 001111111222333334", "50 | 555", "51 | 3", "51 |", "52 | 3", "52 | 9",
          "53 | 34", "53 |", "54 |", "54 | 5"]


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(["ptable", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_paper_table1_and_summary(capsys):
    code, out, err = _run(capsys, str(DATA))
    assert code == 0 and err == ""
    lines = out.splitlines()
    start = lines.index(TABLE1[0])
    assert lines[start:start + len(TABLE1)] == TABLE1
    summary = "\n".join(lines[start + len(TABLE1):])
    assert "psi: mean 1.446," in summary and "sd 0.097" in summary
    assert "p(psi): mean 0.508, median 0.5027, sd 0.0125" in summary
    assert "n = 27" in summary


def test_default_command_is_not_report_for_ptable(capsys):
    # 'ptable' is a known command, so it is not rewritten into 'report ptable'
    code, out, _ = _run(capsys, str(DATA), "--format", "text")
    assert code == 0 and TABLE1[0] in out


def test_csv_format(capsys):
    code, out, _ = _run(capsys, str(DATA), "--format", "csv")
    assert code == 0
    t = pd.read_csv(io.StringIO(out))
    assert list(t.columns) == ["toss", "psi", "psi_folded", "p"]
    assert len(t) == 27 and t["toss"].tolist() == list(range(1, 28))
    assert t["p"].min() == pytest.approx(0.5001, abs=1e-4)
    assert t["p"].max() == pytest.approx(0.5448, abs=1e-4)


def test_markdown_and_json_formats(capsys):
    code, out, _ = _run(capsys, str(DATA), "--format", "markdown")
    assert code == 0
    md = out.splitlines()
    assert md[0] == "| toss | psi | psi_folded | p |" and len(md) == 2 + 27
    code, out, _ = _run(capsys, str(DATA), "--format", "json")
    obj = json.loads(out)
    assert len(obj["rows"]) == 27
    assert round(obj["summary"]["p_median"], 4) == 0.5027
    assert _run(capsys, str(DATA), "--json")[1] == out  # --json is --format json


def test_plain_list_with_comments_and_blanks(tmp_path, capsys):
    f = tmp_path / "psi.txt"
    f.write_text("# psi of three tosses\n\n1.2\n  1.5  \n# done\n2.0\n")
    code, out, _ = _run(capsys, str(f), "--format", "csv")
    assert code == 0
    t = pd.read_csv(io.StringIO(out))
    np.testing.assert_allclose(t["psi"], [1.2, 1.5, 2.0])
    np.testing.assert_allclose(t["psi_folded"], [1.2, 1.5, np.pi - 2.0])


def test_csv_without_toss_column_and_with_names(tmp_path, capsys):
    f = tmp_path / "a.csv"
    f.write_text("name,psi\nx,1.3\ny,1.4\n")
    code, out, _ = _run(capsys, str(f), "--format", "csv")
    assert code == 0 and pd.read_csv(io.StringIO(out))["toss"].tolist() == [1, 2]
    f.write_text("toss,psi\nrun-a,1.3\nrun-b,1.4\n")
    code, out, _ = _run(capsys, str(f), "--format", "json")
    assert [r["toss"] for r in json.loads(out)["rows"]] == ["run-a", "run-b"]


@pytest.mark.parametrize("content, where, problem", [
    ("", "", "empty"),
    ("# only a comment\n\n", "", "empty"),
    ("1.2\nabc\n", ":2", "not a number"),
    ("1.2\n\nnan\n", ":3", "NaN"),
    ("1.2\n3.5\n", ":2", "outside [0, pi]"),
    ("-0.1\n", ":1", "outside [0, pi]"),
    ("inf\n", ":1", "outside [0, pi]"),
    ("toss,psi\n1,1.2\n2,x\n", ":3", "not a number"),
    ("toss,psi\n1,1.2\n2\n", ":3", "fields"),
    ("toss,psi\n", "", "no psi values"),
    ("toss,angle\n1,1.2\n", ":1", "'psi' column"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, content, where, problem):
    f = tmp_path / "bad.csv"
    f.write_text(content)
    code, out, err = _run(capsys, str(f))
    assert code == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert f"{f}{where}:" in lines[0] and problem in lines[0]
    assert "Traceback" not in err


def test_missing_file_and_directory(tmp_path, capsys):
    code, _, err = _run(capsys, str(tmp_path / "nope.csv"))
    assert code == 2 and err.strip().count("\n") == 0 and "nope.csv: no such file" in err
    code, _, err = _run(capsys, str(tmp_path))
    assert code == 2 and err.strip().count("\n") == 0 and "directory" in err


def test_binary_file(tmp_path, capsys):
    f = tmp_path / "x.bin"
    f.write_bytes(b"\xff\xfe\x00\x81")
    code, _, err = _run(capsys, str(f))
    assert code == 2 and "UTF-8" in err


def test_bad_format_is_usage_error(capsys):
    code, _, err = _run(capsys, str(DATA), "--format", "xml")
    assert code == 2 and len(err.strip().splitlines()) == 1
