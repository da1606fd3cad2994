"""``coinvision ptable FILE``: the p(ψ) table, summary and stem-and-leaf plot of a ψ list.

FILE is either a CSV with a ``psi`` column (and optionally ``toss``), or one ψ value a line;
in both, blank lines and lines starting with ``#`` are skipped. ψ in radians, in [0, π].

Formats: ``text`` (default) — the paper's Table 1 (stem-and-leaf of p(ψ)) and the summary;
``csv`` / ``markdown`` — the table (columns toss, psi, psi_folded, p);
``json`` — ``{"rows": [...], "summary": {...}}``.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

from coinvision.errors import InputError

FORMATS = ("text", "csv", "markdown", "json")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``FILE``, ``--format`` and ``--json``."""
    parser.add_argument("file", metavar="FILE",
                        help="CSV with a 'psi' column, or one psi value (rad) a line")
    parser.add_argument("--format", choices=FORMATS, default="text",
                        help="output format (default: text = Table 1 and the summary)")
    parser.add_argument("--json", dest="format", action="store_const", const="json",
                        help="print JSON (the same as --format json)")


def _parse_psi(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"{where}: not a number: {text!r}") from None
    if math.isnan(value):
        raise InputError(f"{where}: psi is NaN")
    if not 0.0 <= value <= math.pi:
        raise InputError(f"{where}: psi = {text} is outside [0, pi]")
    return value


def read_psi_values(path: str | Path) -> tuple[list[float], list[str] | None]:
    """Read ψ values (rad) and, from a CSV with a ``toss`` column, their labels.

    Returns
    -------
    (psi, toss) : list of float, and list of str or None

    Raises
    ------
    InputError
        ``"FILE: problem"`` or ``"FILE:LINE: problem"`` for a missing or unreadable file, no
        values, a CSV without a ``psi`` column, a non-numeric value, NaN or ψ outside [0, π].
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not a file of psi values") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a UTF-8 text file") from None
    lines = [(i, ln.strip()) for i, ln in enumerate(text.splitlines(), start=1)]
    lines = [(i, ln) for i, ln in lines if ln and not ln.startswith("#")]
    if not lines:
        raise InputError(f"{path}: empty: no psi values")
    first_no, first = lines[0]
    try:
        float(first)
        is_list = True
    except ValueError:
        is_list = False
    psi: list[float] = []
    if is_list:
        for no, ln in lines:
            psi.append(_parse_psi(ln, f"{path}:{no}"))
        return psi, None
    header = [h.strip() for h in next(csv.reader([first]))]
    if "psi" not in header:
        raise InputError(f"{path}:{first_no}: not a number, and not a CSV header with a "
                         f"'psi' column: {first!r}")
    col = header.index("psi")
    tcol = header.index("toss") if "toss" in header else None
    toss: list[str] = []
    for no, ln in lines[1:]:
        row = next(csv.reader([ln]))
        if len(row) != len(header):
            raise InputError(f"{path}:{no}: {len(row)} fields, expected {len(header)}")
        psi.append(_parse_psi(row[col].strip(), f"{path}:{no}"))
        toss.append(row[tcol].strip() if tcol is not None else str(len(psi)))
    if not psi:
        raise InputError(f"{path}: no psi values after the header")
    return psi, toss


def run(args: argparse.Namespace) -> int:
    """Print the table in the chosen format; 0 on success (InputError for bad input)."""
    from coinvision.report import tables

    psi, toss = read_psi_values(args.file)
    labels: list[object] | None = None
    if toss is not None:
        labels = [int(t) if t.isdigit() else t for t in toss]
    table = tables.p_table(psi, labels)
    summary = tables.summarise(psi)
    if args.format == "csv":
        out = tables.table_to_csv(table)
    elif args.format == "markdown":
        out = tables.table_to_markdown(table)
    elif args.format == "json":
        out = tables.table_to_json(table, summary)
    else:
        out = tables.format_table1(table["p"]) + "\n" + tables.format_summary(summary)
    sys.stdout.write(out)
    return 0
