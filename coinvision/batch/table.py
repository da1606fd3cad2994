"""``tosses.csv``: the per-toss p(ψ) table of a batch (one row per toss).

The columns (documented in ``docs/tosses-csv.md``) start with docs/contract.md's, in this order, and
extend after them; :data:`COLUMNS` is the full list. Rows are sorted by toss name in natural
order (``toss2`` before ``toss10``), so the file does not depend on the order in which the
tosses finished, nor on ``--jobs``. Floats are written in Python's shortest round-trip form;
missing values are empty.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from coinvision.ingest.listing import natural_key
from coinvision.ioutil import atomic_write_text

#: docs/contract.md's columns, in order (the user contract: never renamed).
CONTRACT_COLUMNS: tuple[str, ...] = (
    "toss", "status", "error", "frames_used", "psi", "psi_folded", "psi_ci95_lo",
    "psi_ci95_hi", "psi_method", "p", "p_ci95_lo", "p_ci95_hi", "p_psi_phi", "omega_n_rev_s",
    "warnings",
)

#: Columns after docs/contract.md's: where the toss came from and the other estimates of its report.
EXTRA_COLUMNS: tuple[str, ...] = (
    "source", "frames_total", "fps", "phi", "psi_plane", "psi_model", "psi_berry",
    "pipeline", "version",
    # the study fields (docs/study-json.md): toss.json's, and the start face read from the footage
    "thrower", "session", "start_face", "landed_face", "start_face_observed",
)

COLUMNS: tuple[str, ...] = CONTRACT_COLUMNS + EXTRA_COLUMNS

OK = "ok"
UNCERTAIN = "uncertain"
ERROR = "error"

def _pair(value: Any) -> tuple[Any, Any]:
    if isinstance(value, list | tuple) and len(value) == 2:
        return value[0], value[1]
    return None, None


def _pipeline_name(value: Any) -> Any:
    if isinstance(value, Mapping):
        return value.get("name")
    return value


def row_from_summary(name: str, summary: Mapping[str, Any], *,
                     source: str = "", frames_total: int | None = None) -> dict[str, Any]:
    """The tosses.csv row of a toss that was analysed (status ``ok``, or ``uncertain`` with
    the reasons in ``error`` when its summary says so).

    Parameters
    ----------
    name : str
        The toss's name (its row key).
    summary : mapping
        The toss's ``summary.json`` content (docs/contract.md keys; missing keys give empty cells).
    source : str
        Where the toss came from, relative to the batch's root (POSIX separators).
    frames_total : int, optional
        Frames found at discovery; used when the summary has no ``frames_total``.
    """
    psi_lo, psi_hi = _pair(summary.get("psi_ci95"))
    p_lo, p_hi = _pair(summary.get("p_ci95"))
    warnings = summary.get("warnings") or []
    if isinstance(warnings, str):
        warnings = [warnings]
    total = summary.get("frames_total", frames_total)
    return {
        "toss": name,
        "status": UNCERTAIN if summary.get("status") == UNCERTAIN else OK,
        "error": str(summary.get("error") or "") if summary.get("status") == UNCERTAIN else "",
        "frames_used": summary.get("frames_used"),
        "psi": summary.get("psi"), "psi_folded": summary.get("psi_folded"),
        "psi_ci95_lo": psi_lo, "psi_ci95_hi": psi_hi,
        "psi_method": summary.get("psi_method"),
        "p": summary.get("p"), "p_ci95_lo": p_lo, "p_ci95_hi": p_hi,
        "p_psi_phi": summary.get("p_psi_phi"), "omega_n_rev_s": summary.get("omega_n_rev_s"),
        "warnings": ";".join(str(w).replace(";", ",") for w in warnings),
        "source": source, "frames_total": total, "fps": summary.get("fps"),
        "phi": summary.get("phi"), "psi_plane": summary.get("psi_plane"),
        "psi_model": summary.get("psi_model"), "psi_berry": summary.get("psi_berry"),
        "pipeline": _pipeline_name(summary.get("pipeline")), "version": summary.get("version"),
        **{k: (summary.get("meta") or {}).get(k) for k in ("thrower", "session", "start_face",
                                                            "landed_face")},
        "start_face_observed": summary.get("start_face_observed"),
    }


def error_row(name: str, reason: str, *, source: str = "",
              frames_total: int | None = None) -> dict[str, Any]:
    """The tosses.csv row of a toss that failed: status ``error`` and its one-line reason."""
    row: dict[str, Any] = dict.fromkeys(COLUMNS)
    row.update(toss=name, status=ERROR, error=" ".join(str(reason).split()), source=source,
               frames_total=frames_total)
    return row


def format_cell(value: Any) -> str:
    """One CSV cell: empty for None/NaN, shortest round-trip repr for floats."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return str(value)


def sort_rows(rows: Iterable[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    """Rows in natural order of their ``toss`` name."""
    return sorted(rows, key=lambda r: natural_key(str(r["toss"])))


def format_tosses_csv(rows: Iterable[Mapping[str, Any]],
                      columns: Sequence[str] = COLUMNS) -> str:
    """The tosses.csv text: a header of ``columns``, then the rows in natural toss order."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in sort_rows(rows):
        writer.writerow([format_cell(row.get(c)) for c in columns])
    return buf.getvalue()


def write_tosses_csv(path: str | Path, rows: Iterable[Mapping[str, Any]]) -> None:
    """Write tosses.csv atomically (a temporary file beside ``path``, then a rename)."""
    atomic_write_text(path, format_tosses_csv(rows))


def read_tosses_csv(path: str | Path) -> list[dict[str, str]]:
    """Read a tosses.csv back as a list of dicts of strings (cells as written)."""
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))
