"""p(ψ) tables from per-toss ψ: the DataFrame, its CSV / Markdown / JSON forms, the summary,
and the paper's Table 1 (stem-and-leaf of p) and Table 2 (the ψ values) as text (docs/conventions.md
§5).

Pure formatting: functions return DataFrames, dicts and strings; nothing here writes files.
The text tables (:func:`stem_and_leaf`, :func:`format_table1`, :func:`format_table2`) need
only the standard library (a batch's main process writes them without importing numpy);
numpy and pandas are imported by the functions that return arrays and DataFrames.

Columns of :func:`p_table`
--------------------------
``toss``        the toss's label (1..n unless given)
``psi``         ψ, rad, in [0, π] (NaN where not measured)
``psi_folded``  min(ψ, π − ψ), rad: what p depends on
``p``           p(ψ) of Theorem 2, the chance of landing as started
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np
    import pandas as pd

__all__ = [
    "SUMMARY_FIELDS",
    "TABLE_COLUMNS",
    "format_summary",
    "format_table1",
    "format_table2",
    "p_table",
    "round_half_up",
    "stem_and_leaf",
    "summarise",
    "table_to_csv",
    "table_to_json",
    "table_to_markdown",
]

TABLE_COLUMNS = ("toss", "psi", "psi_folded", "p")

SUMMARY_FIELDS = ("count", "psi_mean", "psi_median", "psi_sd", "p_mean", "p_median", "p_sd")
"""Keys of :func:`summarise`: count of finite ψ; mean, median and sample sd (ddof = 1) of ψ
(rad) and of p(ψ)."""


def _psi_array(psi: Sequence[float] | np.ndarray) -> np.ndarray:
    import numpy as np

    a = np.asarray(psi, dtype=float).ravel()
    known = a[~np.isnan(a)]
    if np.any(known < 0) or np.any(known > np.pi):
        raise ValueError("psi values must lie in [0, pi]")
    return a


def p_table(psi: Sequence[float] | np.ndarray,
            toss: Sequence[Any] | None = None) -> pd.DataFrame:
    """The p(ψ) table, one row per toss: columns ``toss, psi, psi_folded, p`` (see module).

    Parameters
    ----------
    psi : sequence of float
        ψ per toss, rad, in [0, π]; NaN allowed (p is then NaN).
    toss : sequence, optional
        Labels, one per ψ (default 1..n).

    Raises
    ------
    ValueError
        ψ outside [0, π], or ``toss`` of the wrong length.
    """
    import numpy as np
    import pandas as pd

    from coinvision.physics.probability import p_same_side

    a = _psi_array(psi)
    labels = list(range(1, len(a) + 1)) if toss is None else list(toss)
    if len(labels) != len(a):
        raise ValueError(f"{len(labels)} toss labels for {len(a)} psi values")
    folded = np.minimum(a, np.pi - a)
    p = np.asarray(p_same_side(a), dtype=float).reshape(a.shape)
    return pd.DataFrame({"toss": labels, "psi": a, "psi_folded": folded, "p": p},
                        columns=list(TABLE_COLUMNS))


def summarise(psi: Sequence[float] | np.ndarray) -> dict[str, float | int]:
    """Count, mean, median and sample sd (ddof = 1) of ψ (rad) and of p(ψ).

    NaN values are left out. The sample sd reproduces the paper's figures (ψ sd 0.097,
    p sd 0.0125 for Table 2; the population sd gives 0.095 and 0.0123). sd is NaN for one
    value.

    Raises
    ------
    ValueError
        No finite ψ, or ψ outside [0, π].
    """
    import numpy as np

    from coinvision.physics.probability import p_same_side

    a = _psi_array(psi)
    a = a[~np.isnan(a)]
    if a.size == 0:
        raise ValueError("no psi values to summarise")
    p = np.asarray(p_same_side(a), dtype=float).reshape(a.shape)
    sd = (lambda x: float(np.std(x, ddof=1))) if a.size > 1 else (lambda x: math.nan)
    return {
        "count": int(a.size),
        "psi_mean": float(np.mean(a)), "psi_median": float(np.median(a)), "psi_sd": sd(a),
        "p_mean": float(np.mean(p)), "p_median": float(np.median(p)), "p_sd": sd(p),
    }


def round_half_up(x: np.ndarray | Sequence[float], decimals: int = 3) -> np.ndarray:
    """Round to ``decimals`` places, halves up, as integers in units of 10^−decimals.

    A guard of 1e-6 units absorbs binary representation (0.5005 → 501 thousandths, as
    printed, although 0.5005 is stored as 0.50049999…).
    """
    import numpy as np

    scaled = np.asarray(x, dtype=float) * 10.0**decimals
    return np.floor(np.round(scaled, 6) + 0.5).astype(int)


def _round_half_up_1(x: float, decimals: int = 3) -> int:
    """:func:`round_half_up` of one float, in plain Python, with the same floating-point
    operations (numpy's ``round(y, 6)`` is ``rint(y · 10⁶) / 10⁶``; ``round`` of a float is
    round-half-even like ``rint``), hence the same result for every finite ``x``."""
    scaled = float(x) * 10.0**decimals
    return math.floor(float(round(scaled * 1e6)) / 1e6 + 0.5)


def _floats(values: Sequence[float] | np.ndarray) -> list[float]:
    """``values`` flattened to a list of Python floats (as ``np.asarray(.., float).ravel()``).

    Without numpy imported no array can have been passed: the values are converted in plain
    Python.
    """
    np = sys.modules.get("numpy")
    if np is not None:
        return np.asarray(values, dtype=float).ravel().tolist()
    return [float(v) for v in values]


def stem_and_leaf(p: Sequence[float] | np.ndarray) -> list[str]:
    """Stem-and-leaf lines of probabilities in the layout of the paper's Table 1.

    p is rounded (half up) to three decimals; the stem is the hundredths (``50`` for
    0.50…), the leaf the third decimal; each stem has two lines, leaves 0–4 then 5–9, and
    every line from the smallest to the largest value is kept, empty ones as ``"51 |"``.
    Stems are right-aligned to the widest. NaN values are left out.

    Examples: Table 2's ψ give ``"50 | 001111111222333334"``, ``"50 | 555"``, ``"51 | 3"``,
    ``"51 |"``, … ``"54 | 5"``.
    """
    a = [x for x in _floats(p) if not math.isnan(x)]
    if not a:
        return []
    if any(x < 0 or x > 1 for x in a):
        raise ValueError("probabilities must lie in [0, 1]")
    k = sorted(_round_half_up_1(x, 3) for x in a)
    lines: dict[int, str] = {}
    for v in k:
        stem, leaf = divmod(v, 10)
        ln = 2 * stem + (leaf >= 5)
        lines[ln] = lines.get(ln, "") + str(leaf)
    width = len(str(k[-1] // 10))
    out = []
    for ln in range(min(lines), max(lines) + 1):
        stem_text = str(ln // 2).rjust(width)
        lv = lines.get(ln, "")
        out.append(f"{stem_text} | {lv}" if lv else f"{stem_text} |")
    return out


def format_table1(p: Sequence[float] | np.ndarray, *, title: bool = True) -> str:
    """Table 1 as text: an optional title line, then the :func:`stem_and_leaf` lines."""
    lines = stem_and_leaf(p)
    if title:
        lines = ["Table 1. Stem and leaf plot of p(psi) "
                 "(stem 0.01, leaf 0.001; p rounded to 3 decimals)", *lines]
    return "\n".join(lines) + "\n"


def format_table2(psi: Sequence[float] | np.ndarray, *, per_row: int = 5, decimals: int = 4,
                  title: bool = True) -> str:
    """Table 2 as text: the ψ values (rad), ``per_row`` to a row, as the paper prints them.

    NaN values print as ``-``.
    """
    if per_row < 1:
        raise ValueError("per_row must be >= 1")
    cells = ["-" if math.isnan(x) else f"{x:.{decimals}f}" for x in _floats(psi)]
    width = max((len(c) for c in cells), default=0)
    rows = ["  ".join(c.rjust(width) for c in cells[i:i + per_row])
            for i in range(0, len(cells), per_row)]
    if title:
        rows = ["Table 2. Estimates of psi (rad)", *rows]
    return "\n".join(rows) + "\n"


def format_summary(summary: dict[str, float | int]) -> str:
    """The summary as text, with the paper's decimals (ψ mean and sd to 3; p mean to 3,
    median and sd to 4)."""

    def f(x: float, d: int) -> str:
        return "nan" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{d}f}"

    s = summary
    return (f"n = {s['count']}\n"
            f"psi: mean {f(s['psi_mean'], 3)}, median {f(s['psi_median'], 4)}, "
            f"sd {f(s['psi_sd'], 3)}\n"
            f"p(psi): mean {f(s['p_mean'], 3)}, median {f(s['p_median'], 4)}, "
            f"sd {f(s['p_sd'], 4)}\n")


def table_to_csv(table: pd.DataFrame) -> str:
    """CSV text of a :func:`p_table` (full precision; NaN as an empty field)."""
    return table.to_csv(index=False, lineterminator="\n")


def _cell(x: Any, decimals: int) -> str:
    import numpy as np

    if isinstance(x, float | np.floating):
        return "" if np.isnan(x) else f"{x:.{decimals}f}"
    return str(x)


def table_to_markdown(table: pd.DataFrame, *, decimals: int = 4) -> str:
    """A GitHub-flavoured Markdown table (numbers right-aligned, ``decimals`` places)."""
    cols = list(table.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---:" for _ in cols) + "|"]
    for row in table.itertuples(index=False):
        lines.append("| " + " | ".join(_cell(x, decimals) for x in row) + " |")
    return "\n".join(lines) + "\n"


def _jsonable(x: Any) -> Any:
    import numpy as np

    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return None if np.isnan(x) else float(x)
    return x


def table_to_json(table: pd.DataFrame, summary: dict[str, float | int] | None = None) -> str:
    """JSON text: ``{"rows": [{toss, psi, psi_folded, p}, …], "summary": {…}}`` (NaN → null;
    ``summary`` omitted when not given)."""
    rows = [{k: _jsonable(v) for k, v in zip(table.columns, r)}
            for r in table.itertuples(index=False)]
    obj: dict[str, Any] = {"rows": rows}
    if summary is not None:
        obj["summary"] = {k: _jsonable(v) for k, v in summary.items()}
    return json.dumps(obj, indent=2) + "\n"
