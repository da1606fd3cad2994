"""frames.csv without pandas: the same bytes as the DataFrame's ``to_csv``; the batch tables
without numpy: the same text as the numpy computation.

pandas and numpy are the independent computation here: every comparison is against what
``DataFrame.to_csv(index=False, float_format="%.6g")`` and the numpy rounding give.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from coinvision.measure.table import COLUMNS, format_csv, measurements_table
from coinvision.pipeline import FRAMES_COLUMNS, analyse_toss, frames_csv, frames_table
from coinvision.report.tables import _round_half_up_1, round_half_up, stem_and_leaf


def _pandas_csv(rows, columns) -> str:
    return pd.DataFrame(list(rows), columns=list(columns)).to_csv(index=False,
                                                                  float_format="%.6g")


def _render(folder: Path, psi: float = 1.4, seed: int = 3, **toss_kw) -> None:
    from coinvision.synth.camera import CameraParams
    from coinvision.synth.footage import write_toss
    from coinvision.synth.render import RenderParams, render_toss
    from coinvision.synth.simulate import TossParams

    camera = CameraParams(width=160, height=120, scale_px_per_mm=1.3)
    frames, truth = render_toss(TossParams(psi=psi, n_frames=20, **toss_kw), camera,
                                RenderParams(noise_sigma=2.0), seed=seed)
    write_toss(folder, frames, truth)


@pytest.fixture(scope="module")
def analyses(tmp_path_factory):
    """A good toss, the same with two corrupt frames, a toss with the coin out of frame."""
    from coinvision.ingest.toss import open_toss
    from coinvision.pipeline_config import load_pipeline

    base = tmp_path_factory.mktemp("frames_csv")
    _render(base / "good")
    _render(base / "corrupt")
    for k in (3, 11):
        frame = sorted((base / "corrupt").glob("*.png"))[k]
        frame.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(40)))
    _render(base / "outside", apex_mm=(400.0, 0.0, 0.0))
    cfg = load_pipeline("default")
    return {name: analyse_toss(open_toss(base / name), cfg)
            for name in ("good", "corrupt", "outside")}


@pytest.mark.parametrize("name", ["good", "corrupt", "outside"])
def test_frames_csv_is_the_dataframes_csv(analyses, name):
    a = analyses[name]
    expected = frames_table(a).to_csv(index=False, float_format="%.6g")
    assert frames_csv(a) == expected
    assert expected.splitlines()[0].split(",") == list(FRAMES_COLUMNS)
    if name == "good":
        assert a.ok and "True" in expected  # normals resolved, some frames used
    if name == "corrupt":
        assert sum("unreadable" in m.flags for m in a.measurements) == 2


def test_empty_measurements_give_the_header_only():
    assert format_csv([], COLUMNS) == measurements_table([]).to_csv(index=False,
                                                                    float_format="%.6g")
    assert format_csv([], COLUMNS) == ",".join(COLUMNS) + "\n"


def _column(kind: str, n: int, rng) -> list:
    specials = [math.nan, math.inf, -math.inf, -0.0, 0.0, 1e-300, 1e300, 5e-7, 123456.5,
                1234567.0, -2.5e-5, 0.1 + 0.2]
    if kind == "float":
        return [float(rng.choice(specials)) if rng.random() < 0.4 else
                float(rng.normal() * 10.0 ** rng.integers(-8, 9)) for _ in range(n)]
    if kind == "np_float":
        return [np.float64(rng.normal()) if rng.random() < 0.8 else np.nan for _ in range(n)]
    if kind == "float_none":
        return [None if rng.random() < 0.3 else float(rng.normal()) for _ in range(n)]
    if kind == "int_float":
        return [int(rng.integers(-5, 5)) if rng.random() < 0.5 else float(rng.normal())
                for _ in range(n)]
    if kind == "int_none":
        return [None if rng.random() < 0.3 else int(rng.integers(0, 10**9)) for _ in range(n)]
    if kind == "int":
        return [int(rng.integers(-10**12, 10**12)) for _ in range(n)]
    if kind == "np_int":
        return [np.int64(rng.integers(-9, 9)) for _ in range(n)]
    if kind == "bool":
        return [bool(rng.random() < 0.5) for _ in range(n)]
    if kind == "np_bool":
        return [np.bool_(rng.random() < 0.5) for _ in range(n)]
    if kind == "bool_none":
        return [None if rng.random() < 0.3 else bool(rng.random() < 0.5) for _ in range(n)]
    if kind == "bool_float":
        return [True if rng.random() < 0.3 else float(rng.normal()) for _ in range(n)]
    if kind == "str":
        words = ["", "a", "rim;edge", 'say "hi"', "x,y", "two\nlines", "tab\there", " lead"]
        return [words[int(rng.integers(len(words)))] for _ in range(n)]
    if kind == "str_nan":
        return [math.nan if rng.random() < 0.3 else f"f{int(rng.integers(99))}"
                for _ in range(n)]
    if kind == "str_float":
        return ["x" if rng.random() < 0.4 else float(rng.normal()) for _ in range(n)]
    if kind == "none":
        return [None] * n
    if kind == "nan":
        return [math.nan] * n
    raise AssertionError(kind)


KINDS = ("float", "np_float", "float_none", "int_float", "int_none", "int", "np_int", "bool",
         "np_bool", "bool_none", "bool_float", "str", "str_nan", "str_float", "none", "nan")


@pytest.mark.parametrize("n", [1, 2, 7, 40])
def test_format_csv_matches_pandas_for_every_column_kind(rng, n):
    for trial in range(6):
        kinds = [KINDS[int(k)] for k in rng.integers(0, len(KINDS), size=5)]
        if trial == 0:
            kinds = list(KINDS)
        columns = [f"c{i}_{k}" for i, k in enumerate(kinds)]
        data = {c: _column(k, n, rng) for c, k in zip(columns, kinds)}
        rows = [{c: data[c][i] for c in columns} for i in range(n)]
        assert format_csv(rows, columns) == _pandas_csv(rows, columns), kinds


def test_a_key_missing_from_a_row_is_a_missing_value():
    rows = [{"a": 1.5, "b": "x"}, {"a": 2.0}]
    assert format_csv(rows, ["a", "b"]) == _pandas_csv(rows, ["a", "b"]) == "a,b\n1.5,x\n2,\n"


# -- the batch tables without numpy -------------------------------------------------------------


def test_round_half_up_1_is_round_half_up_elementwise(rng):
    halves = (np.arange(0, 1001) + 0.5) / 1000.0  # every x.xxx5 in [0, 1]
    thirds = np.arange(0, 3001) / 3000.0
    draws = rng.random(3000)
    near = np.round(rng.random(2000), 4) + rng.choice([-1e-12, 0.0, 1e-12], 2000)
    for values in (halves, thirds, draws, near):
        expected = round_half_up(values, 3).tolist()
        assert [_round_half_up_1(float(x), 3) for x in values] == expected


def _stem_and_leaf_numpy(p) -> list[str]:
    """The stem-and-leaf lines computed with numpy (the layout rules of Table 1)."""
    a = np.asarray(p, dtype=float).ravel()
    a = a[~np.isnan(a)]
    if a.size == 0:
        return []
    k = np.sort(round_half_up(a, 3))
    stems, leaves = k // 10, k % 10
    line = 2 * stems + (leaves >= 5)
    width = len(str(int(stems.max())))
    out = []
    for ln in range(int(line.min()), int(line.max()) + 1):
        lv = "".join(str(int(d)) for d in leaves[line == ln])
        stem = str(ln // 2).rjust(width)
        out.append(f"{stem} | {lv}" if lv else f"{stem} |")
    return out


@pytest.mark.parametrize("spread", [0.0005, 0.01, 0.05, 0.5])
def test_stem_and_leaf_equals_the_numpy_computation(rng, spread):
    for n in (1, 2, 27, 200):
        p = np.clip(0.5 + spread * rng.standard_normal(n), 0.0, 1.0)
        p[rng.random(n) < 0.1] = np.nan
        assert stem_and_leaf(p) == _stem_and_leaf_numpy(p)
        assert stem_and_leaf(p.tolist()) == _stem_and_leaf_numpy(p)


def test_every_frames_csv_column_is_documented():
    """docs/frames-csv.md names every column frames.csv has, and no column it lacks."""
    import re

    from coinvision.pipeline import FRAMES_COLUMNS

    doc = (Path(__file__).parents[1] / "docs" / "frames-csv.md").read_text()
    table = doc[doc.index("| column | meaning |"):doc.index("## Flags")]
    documented: set[str] = set()
    for first in re.findall(r"^\| ([^|]+) \|", table, flags=re.M):
        names = re.findall(r"`([a-z_0-9]+)`", first)
        if "…" in first:  # "`inner_cx` … `inner_n`": the rim's fields with another prefix
            prefix = names[0].split("_")[0] + "_"
            names = [c for c in FRAMES_COLUMNS if c.startswith(prefix)]
        documented |= set(names)
    assert set(FRAMES_COLUMNS) <= documented, set(FRAMES_COLUMNS) - documented
    assert documented <= set(FRAMES_COLUMNS), documented - set(FRAMES_COLUMNS)
