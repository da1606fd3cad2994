"""A study's tosses from a batch: one record per tosses.csv row, with its study fields.

The study fields (``thrower``, ``session``, ``start_face``, ``landed_face``) are read from each
toss's own ``toss.json`` files (every toss, including those that failed, so that their
outcomes still count); ``start_face_observed`` and the predictions from the batch's rows.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from coinvision.errors import InputError
from coinvision.ingest.metadata import STUDY_FACE_KEYS, STUDY_TEXT_KEYS, TossMeta

STUDY_KEYS = (*STUDY_TEXT_KEYS, *STUDY_FACE_KEYS)


def study_fields(paths: Iterable[Path]) -> dict[str, Any]:
    """The study fields of the ``toss.json`` files ``paths`` (later override earlier).

    Raises
    ------
    InputError
        A file is unreadable or a field invalid (the message names the file).
    """
    merged: dict[str, Any] = {}
    read: list[str] = []
    for p in paths:
        if not p.is_file():
            continue
        try:
            d = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise InputError(f"{p}: cannot read toss metadata: {exc}") from None
        TossMeta.from_dict(d, source=str(p))
        merged.update(d)
        read.append(str(p))
    meta = TossMeta.from_dict(merged, source=" + ".join(read) or "toss.json")
    return {k: getattr(meta, k) for k in STUDY_KEYS}


def _num(v: Any) -> Any:
    if v in (None, ""):
        return None
    try:
        return float(v)
    except (TypeError, ValueError):
        return None


def study_records(rows: Sequence[Mapping[str, Any]],
                  metadata_paths: Mapping[str, Sequence[Path]]) -> list[dict[str, Any]]:
    """One study record per batch row (see :mod:`coinvision.study.analysis`).

    Parameters
    ----------
    rows : sequence of mapping
        The batch's tosses.csv rows (values or strings).
    metadata_paths : mapping of str to paths
        Each toss's ``toss.json`` files by toss name (a toss not in it has no study fields).
    """
    out = []
    for r in rows:
        name = str(r.get("toss"))
        rec: dict[str, Any] = {
            "toss": name, "status": r.get("status") or "error", "error": r.get("error") or None,
            "psi": _num(r.get("psi")), "p": _num(r.get("p")),
            "start_face_observed": r.get("start_face_observed") or None,
        }
        fields = dict.fromkeys(STUDY_KEYS)
        if name in metadata_paths:
            try:
                fields = study_fields(metadata_paths[name])
            except InputError as exc:
                rec["study_fields_error"] = str(exc)
        else:
            for k in STUDY_KEYS:  # from the row itself where the batch wrote them
                fields[k] = r.get(k) or None
        rec.update(fields)
        out.append(rec)
    return out
