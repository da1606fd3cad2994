"""``coinvision info PATH [--json]``: what a toss or file holds, without analysing it.

PATH is anything ``coinvision TOSS`` takes: a folder of frames, a video, a camera file
(``.cine``, ``.mraw`` with its ``.cihx``/``.cih``, ``.seq``) or a folder holding one; or a
Photron ``.cihx``/``.cih`` header (its ``.mraw``'s info, or the header's alone, ``"mraw":
null``, if the ``.mraw`` is not beside it). Only
headers are read (and, for an image folder, the first frame; for a video, one grab pass for
its presentation times). Nothing is written. The fields are documented in
docs/file-formats.md: at least ``format``, ``frames``, ``width``, ``height``, ``bit_depth``,
``frame_rate_header``, ``frame_rate_timestamps`` (null without timestamps) and ``duration_s``.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``PATH`` and ``--json``."""
    parser.add_argument("path", metavar="PATH",
                        help="a toss: frames folder, video, camera file, or a folder holding one")
    parser.add_argument("--json", action="store_true", help="print the fields as JSON")


def describe(path: str) -> dict[str, Any]:
    """The ``info`` fields of the toss at ``path``.

    Raises
    ------
    InputError
        As :func:`coinvision.ingest.toss.open_toss` (one line naming the file).
    """
    from pathlib import Path

    from coinvision.errors import InputError
    from coinvision.ingest.frames import VideoFile, timestamp_gaps, timestamp_rate
    from coinvision.ingest.readers.mraw import HEADER_SUFFIXES, header_info
    from coinvision.ingest.toss import open_toss

    p = Path(path)
    if p.suffix.lower() in HEADER_SUFFIXES and p.is_file():
        mraw = next((m for m in (p.with_suffix(".mraw"), p.with_suffix(".MRAW"))
                     if m.is_file()), None)
        if mraw is None:  # a Photron header alone: what it says
            try:
                return header_info(p)
            except (OSError, ValueError, KeyError) as exc:
                raise InputError(f"{p}: cannot read the Photron header: {exc}") from None
        path = str(mraw)
    toss = open_toss(path)
    frames = toss.frames
    if isinstance(frames, VideoFile):
        ts = frames.scan_timestamps()
        info = frames.info()
        info["frame_rate_timestamps"] = timestamp_rate(ts)
        info["gaps"] = timestamp_gaps(ts)
        if len(ts) > 1 and info["frame_rate_timestamps"]:
            info["duration_s"] = float(ts[-1] - ts[0]) + 1.0 / info["frame_rate_timestamps"]
    else:
        info = frames.info()
    info.update(toss=toss.name, source=str(toss.source), fps=toss.fps,
                fps_source=toss.fps_source, warnings=list(toss.warnings))
    return info


def run(args: argparse.Namespace) -> int:
    """Print what PATH holds; 0, or 2 (InputError) if it cannot be read."""
    info = describe(args.path)
    if args.json:
        json.dump(info, sys.stdout, indent=2, default=str)
        sys.stdout.write("\n")
        return 0
    if info.get("mraw", True) is None:
        print(f"{info['path']}: Photron header only (its .mraw is not beside it): "
              f"{info['frames']} frames, {info['width']}x{info['height']} px, "
              f"{info['bit_depth']}-bit, {_g(info['frame_rate_header'])}, "
              f"camera: {info['model']}")
        return 0
    rate_ts = info["frame_rate_timestamps"]
    lines = [f"{info['source']}: {info['format']}, {info['frames']} frames, "
             f"{info['width']}x{info['height']} px, {info['bit_depth']}-bit ({info['dtype']})",
             f"  frame rate: header {_g(info['frame_rate_header'])}, timestamps "
             f"{_g(rate_ts)}; used {info['fps']:g} fps ({info['fps_source']})",
             f"  duration {info['duration_s']:.6g} s"
             + (f", {info['gaps']} gap(s) in the timestamps" if info.get("gaps") else "")]
    if info.get("exposure_s") is not None:
        lines.append(f"  exposure {info['exposure_s']:.6g} s")
    if info.get("model"):
        lines.append(f"  camera: {info['model']}")
    print("\n".join(lines))
    return 0


def _g(x: float | None) -> str:
    return "none" if x is None else f"{x:.6g} fps"
