"""``--resume``: which tosses of an earlier run are complete and valid, and may be skipped.

The rule (documented in ``docs/tosses-csv.md``). A toss is skipped, and its row rebuilt from
its folder, when ``<out>/<name>/summary.json``

1. exists and parses as a JSON object (the folder is installed by a rename only once the
   worker has finished, so an existing folder is complete);
2. has ``toss`` equal to the toss's name;
3. has ``version`` equal to this coinvision's version;
4. has ``pipeline`` matching the requested pipeline: same name and, where the summary records
   the stage tables, the same tables;
5. has ``source`` naming the same file or folder (after resolving the path), and
   ``frames_total`` equal to the number of frames found now (where both are known);
6. has ``fps`` equal to ``--fps`` when ``--fps`` is given.

Anything else (missing, unparsable, another pipeline or version, a changed toss, an earlier
failure — failures have no folder) is analysed again. Plots are not part of the rule: a
folder made with ``--no-plots`` is reused by a run with plots.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


def read_summary(path: str | Path) -> dict[str, Any] | None:
    """The JSON object in ``path``, or None if it is missing, unreadable or not an object."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return None
    return data if isinstance(data, dict) else None


@dataclass(frozen=True)
class Expected:
    """What a reusable summary.json of one toss must record (None: not checked)."""

    name: str
    version: str
    pipeline_name: str
    pipeline_tables: dict[str, Any] = field(default_factory=dict)
    source: Path | None = None
    frames_total: int | None = None
    fps: float | None = None
    plots: bool = False
    focal_px: float | None = None


def _same_path(recorded: Any, expected: Path) -> bool:
    if not isinstance(recorded, str) or not recorded:
        return False
    try:
        return Path(recorded).resolve() == expected.resolve()
    except (OSError, RuntimeError):
        return False


def _pipeline_matches(recorded: Any, exp: Expected) -> bool:
    if isinstance(recorded, str):
        return recorded == exp.pipeline_name
    if not isinstance(recorded, Mapping) or recorded.get("name") != exp.pipeline_name:
        return False
    return all(recorded.get(stage, {}) == table for stage, table in exp.pipeline_tables.items()
               if stage in recorded)


def why_not_reusable(summary: Mapping[str, Any] | None, exp: Expected) -> str | None:
    """None if ``summary`` satisfies the resume rule for ``exp``, else the first reason not."""
    if summary is None:
        return "no valid summary.json"
    if summary.get("toss") != exp.name:
        return f"summary.json is of toss {summary.get('toss')!r}"
    if summary.get("version") != exp.version:
        return f"made by coinvision {summary.get('version')!r}"
    if not _pipeline_matches(summary.get("pipeline"), exp):
        return "made with another pipeline"
    if exp.source is not None and not _same_path(summary.get("source"), exp.source):
        return f"made from another source ({summary.get('source')!r})"
    if exp.frames_total is not None and "frames_total" in summary \
            and summary.get("frames_total") != exp.frames_total:
        return f"made from {summary.get('frames_total')} frames, {exp.frames_total} now"
    if exp.fps is not None:
        fps = summary.get("fps")
        if not isinstance(fps, int | float) or not math.isclose(fps, exp.fps, rel_tol=1e-12):
            return f"made at fps {fps!r}, not {exp.fps!r}"
    if exp.focal_px is not None:
        camera = summary.get("camera")
        f = camera.get("f_px") if isinstance(camera, Mapping) else None
        if not isinstance(f, int | float) or not math.isclose(f, exp.focal_px, rel_tol=1e-12):
            return f"made with focal length {f!r} px, not {exp.focal_px!r}"
    if exp.plots and summary.get("plots") is not True:
        return "made without plots"
    return None


def reusable_summary(folder: str | Path, exp: Expected) -> dict[str, Any] | None:
    """The toss's summary if its folder may be reused under the resume rule, else None."""
    summary = read_summary(Path(folder) / "summary.json")
    return summary if why_not_reusable(summary, exp) is None else None
