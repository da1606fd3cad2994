"""p(ψ) tables, summary and the paper's Tables 1–2 (docs/conventions.md §5)."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from coinvision.report.tables import (
    SUMMARY_FIELDS,
    format_summary,
    format_table1,
    format_table2,
    p_table,
    round_half_up,
    stem_and_leaf,
    summarise,
    table_to_csv,
    table_to_json,
    table_to_markdown,
)

DATA = Path(__file__).resolve().parents[1] / "data" / "paper2007" / "table2_psi.csv"
PAPER_TABLE2_PSI = [float(x) for x in (
    "1.3697 1.2125 1.4682 1.2778 1.3103 1.2611 1.5528 1.4478 1.5211 1.5182 1.5100 1.2560 "
    "1.4797 1.4829 1.4705 1.5228 1.4696 1.5114 1.5102 1.4983 1.4962 1.4603 1.5176 1.4408 "
    "1.4519 1.5489 1.4800").split()]
TABLE1 = ["50 | 001111111222333334", "50 | 555", "51 | 3", "51 |", "52 | 3", "52 | 9",
          "53 | 34", "53 |", "54 |", "54 | 5"]


def _p_direct(psi: float) -> float:
    """Theorem 2 written out independently: fraction of θ ∈ [0, 2π) with cos²ψ + sin²ψ cos θ > 0."""
    theta = (np.arange(400000) + 0.5) * 2 * np.pi / 400000
    return float(np.mean(np.cos(psi) ** 2 + np.sin(psi) ** 2 * np.cos(theta) > 0))


def test_data_file_is_the_guide_table2():
    df = pd.read_csv(DATA)
    assert list(df.columns) == ["toss", "psi"]
    assert df["toss"].tolist() == list(range(1, 28))
    assert df["psi"].tolist() == PAPER_TABLE2_PSI


def test_p_table_columns_and_values():
    psi = [0.5, 1.2, np.pi / 2, 2.0, np.nan]
    t = p_table(psi, toss=["a", "b", "c", "d", "e"])
    assert list(t.columns) == ["toss", "psi", "psi_folded", "p"]
    assert t["toss"].tolist() == ["a", "b", "c", "d", "e"]
    np.testing.assert_allclose(t["psi_folded"][:4], [0.5, 1.2, np.pi / 2, np.pi - 2.0])
    for x, p in zip(psi[:4], t["p"][:4]):
        assert p == pytest.approx(_p_direct(x), abs=2e-5)
    assert np.isnan(t["p"].iloc[4])
    assert p_table([1.0, 1.1])["toss"].tolist() == [1, 2]
    with pytest.raises(ValueError):
        p_table([1.0], toss=[1, 2])
    with pytest.raises(ValueError):
        p_table([3.5])


def test_summary_reproduces_the_paper():
    s = summarise(PAPER_TABLE2_PSI)
    assert tuple(s) == SUMMARY_FIELDS
    assert s["count"] == 27
    assert round(s["psi_mean"], 3) == 1.446 and round(s["psi_sd"], 3) == 0.097
    assert round(s["p_mean"], 3) == 0.508
    assert round(s["p_median"], 4) == 0.5027
    assert round(s["p_sd"], 4) == 0.0125
    # independent: the statistics module's sample sd (ddof = 1)
    import statistics
    assert s["psi_sd"] == pytest.approx(statistics.stdev(PAPER_TABLE2_PSI), rel=1e-12)
    # the population sd would not reproduce 0.097
    assert round(float(np.std(PAPER_TABLE2_PSI)), 3) != 0.097


def test_summary_edge_cases():
    s = summarise([1.0, np.nan])
    assert s["count"] == 1 and np.isnan(s["psi_sd"]) and s["psi_mean"] == 1.0
    with pytest.raises(ValueError):
        summarise([])
    with pytest.raises(ValueError):
        summarise([np.nan])


def test_stem_and_leaf_reproduces_table1():
    p = p_table(PAPER_TABLE2_PSI)["p"]
    assert stem_and_leaf(p) == TABLE1
    text = format_table1(p)
    assert text.splitlines()[1:] == TABLE1
    assert format_table1(p, title=False).splitlines() == TABLE1


def test_truncating_would_not_reproduce_table1():
    p = p_table(PAPER_TABLE2_PSI)["p"].to_numpy()
    truncated = np.floor(p * 1000) / 1000 + 1e-9
    assert stem_and_leaf(truncated) != TABLE1


def test_stem_and_leaf_layout_rules():
    assert stem_and_leaf([]) == []
    assert stem_and_leaf([0.5251, 0.5, 0.5244]) == ["50 | 0", "50 |", "51 |", "51 |",
                                                   "52 | 4", "52 | 5"]
    assert stem_and_leaf([0.5249]) == ["52 | 5"]
    # halves round up (0.5005 is stored below 0.5005 but prints as 0.5005)
    assert stem_and_leaf([0.5005]) == ["50 | 1"]
    assert round_half_up([0.5005, 0.50049, 0.9995]).tolist() == [501, 500, 1000]
    # stems right-aligned to the widest: p = 1 has stem 100
    assert stem_and_leaf([0.995, 1.0]) == [" 99 | 5", "100 | 0"]
    assert stem_and_leaf([0.0912]) == ["9 | 1"]
    with pytest.raises(ValueError):
        stem_and_leaf([1.2])


def test_format_table2_rows_as_printed():
    lines = format_table2(PAPER_TABLE2_PSI).splitlines()
    assert lines[1] == "1.3697  1.2125  1.4682  1.2778  1.3103"
    assert lines[-1] == "1.5489  1.4800"
    assert len(lines) == 1 + 6
    cells = " ".join(lines[1:]).split()
    assert [float(c) for c in cells] == PAPER_TABLE2_PSI
    assert format_table2([1.0, np.nan], title=False) == "1.0000       -\n"


def test_format_summary_decimals():
    text = format_summary(summarise(PAPER_TABLE2_PSI))
    assert "mean 1.446" in text and "sd 0.097" in text
    assert "mean 0.508" in text and "median 0.5027" in text and "sd 0.0125" in text


def test_csv_markdown_json_round_trip():
    t = p_table([1.3697, 2.0, np.nan])
    back = pd.read_csv(io.StringIO(table_to_csv(t)))
    assert list(back.columns) == list(t.columns)
    np.testing.assert_array_equal(back["p"].to_numpy(), t["p"].to_numpy())
    md = table_to_markdown(t).splitlines()
    assert md[0] == "| toss | psi | psi_folded | p |"
    assert md[1] == "|---:|---:|---:|---:|"
    assert md[2] == f"| 1 | 1.3697 | 1.3697 | {t['p'][0]:.4f} |"
    assert md[4] == "| 3 |  |  |  |"
    obj = json.loads(table_to_json(t, summarise([1.3697, 2.0])))
    assert [r["toss"] for r in obj["rows"]] == [1, 2, 3]
    assert obj["rows"][2]["p"] is None
    assert obj["rows"][1]["p"] == t["p"][1]
    assert obj["summary"]["count"] == 2
    assert "summary" not in json.loads(table_to_json(t))
