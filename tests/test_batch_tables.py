"""tosses.csv rows and the batch statistics (the mean p's interval checked by simulation)."""

from __future__ import annotations

import csv
import io
import math

import numpy as np
import pytest

from coinvision.batch.aggregate import Z975, batch_statistics, mean_with_interval
from coinvision.batch.table import (
    COLUMNS,
    CONTRACT_COLUMNS,
    error_row,
    format_cell,
    format_tosses_csv,
    row_from_summary,
)
from coinvision.physics.probability import p_same_side

TABLE2 = [1.3697, 1.2125, 1.4682, 1.2778, 1.3103, 1.2611, 1.5528, 1.4478, 1.5211, 1.5182,
          1.5100, 1.2560, 1.4797, 1.4829, 1.4705, 1.5228, 1.4696, 1.5114, 1.5102, 1.4983,
          1.4962, 1.4603, 1.5176, 1.4408, 1.4519, 1.5489, 1.4800]


def test_guide_columns_come_first_in_order():
    assert COLUMNS[:15] == CONTRACT_COLUMNS == (
        "toss", "status", "error", "frames_used", "psi", "psi_folded", "psi_ci95_lo",
        "psi_ci95_hi", "psi_method", "p", "p_ci95_lo", "p_ci95_hi", "p_psi_phi",
        "omega_n_rev_s", "warnings")


def test_rows_sorted_naturally_and_cells_round_trip():
    psi = 0.1 + 0.2  # not exactly representable in a short decimal
    rows = [row_from_summary(n, {"psi": psi, "p_ci95": [0.5, 0.52], "warnings": ["a", "b;c"],
                                 "pipeline": {"name": "default"}})
            for n in ("toss10", "Toss2", "toss1", "toss2")]
    rows.append(error_row("toss3", "  bad\nthing  "))
    text = format_tosses_csv(rows)
    back = list(csv.DictReader(io.StringIO(text)))
    assert [r["toss"] for r in back] == ["toss1", "Toss2", "toss2", "toss3", "toss10"]
    assert float(back[0]["psi"]) == psi
    assert back[0]["warnings"] == "a;b,c" and back[0]["pipeline"] == "default"
    assert back[3]["status"] == "error" and back[3]["error"] == "bad thing"
    assert back[3]["psi"] == "" and back[0]["p_ci95_hi"] == "0.52"
    assert format_cell(float("nan")) == "" and format_cell(None) == ""


def test_statistics_reproduce_the_papers_table2_figures():
    rows = [row_from_summary(f"t{i}", {"psi": s, "p": float(p_same_side(s))})
            for i, s in enumerate(TABLE2)]
    rows.append(error_row("broken", "no coin"))
    st = batch_statistics(rows)
    assert (st["tosses"], st["ok"], st["error"]) == (28, 27, 1)
    assert round(st["psi_mean"], 3) == 1.446 and round(st["psi_sd"], 3) == 0.097
    assert round(st["p_mean"], 3) == 0.508
    assert round(st["p_median"], 4) == 0.5027 and round(st["p_sd"], 4) == 0.0125
    # Without per-toss intervals the mean's interval is the t interval of the spread.
    p = np.array([r["p"] for r in rows[:-1]])
    half = st["p_mean_ci95"][1] - st["p_mean"]
    assert half == pytest.approx(2.0555 * p.std(ddof=1) / math.sqrt(27), rel=1e-4)
    assert st["errors"] == {"broken": "no coin"}


def test_one_toss_gives_back_its_own_interval():
    mi = mean_with_interval([0.51], [(0.50, 0.52)])
    assert mi.lo == pytest.approx(0.50) and mi.hi == pytest.approx(0.52)
    assert mi.se == pytest.approx(0.01 / Z975)


@pytest.mark.parametrize("tau, se", [(0.0, 0.01), (0.01, 0.0005), (0.005, 0.005)])
def test_mean_interval_covers_95_percent(rng, tau, se):
    """Simulate batches from the model (between-toss spread tau, per-toss se) and count."""
    mu, n, sims = 0.508, 27, 2000
    hits = 0
    for _ in range(sims):
        se_i = se * rng.uniform(0.5, 1.5, n)
        p = mu + rng.normal(0, tau, n) + rng.normal(0, 1, n) * se_i
        mi = mean_with_interval(list(p), [(x - Z975 * s, x + Z975 * s) for x, s in zip(p, se_i)])
        hits += mi.lo <= mu <= mi.hi
    # Binomial sd of the coverage is 0.5%; the rule is exact for tau-dominated batches and
    # conservative when the per-toss errors dominate.
    assert 0.93 <= hits / sims <= 0.995


def test_no_ok_rows_gives_empty_statistics():
    st = batch_statistics([error_row("a", "x")])
    assert st["ok"] == 0 and st["p_mean"] is None and st["p_mean_ci95"] is None
