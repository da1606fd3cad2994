"""Study: the measurement on real 12-bit camera footage, from 12 bits and from 8 bits.

Usage::

    python pipelines/studies/camera_ball.py [--file ../shared/real-camera-files/ball_12bit.mraw]
                                            [--json OUT.json]

``ball_12bit.mraw`` (Photron FASTCAM Nova S16, 30 000 fps, 12-bit packed) shows a dark ball in
free flight: over its 15 frames (0.5 ms) the centre moves on a straight line (gravity moves it
by 0.5·g·t² ≈ 1 µm: nothing at this scale) and the radius is that of one sphere. The study
measures the ball's outline in every frame with the measurement stage
(:func:`coinvision.measure.frame.measure_frames`, ``coin_thickness_ratio=0``: a sphere's
outline is a circle, with no coin thickness under it) from

- the full 12 bits, as the MRAW reader delivers them, and
- an 8-bit conversion (round(v · 255 / 4095)), as a user converting to PNG would have it,

and, as the baseline, a plain Otsu threshold of the 8-bit frames with ``cv2.fitEllipse`` on
the pixel outline. It prints, for each: the frames where the outline was found, the rms
residual of the centres to their fitted straight line (total least squares), px, the standard
deviation of the radius (mean of the semi-axes), px, and the radius's linear trend per frame
with the standard deviation left about it (the ball's distance to the camera may change).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

from coinvision.ingest.readers import open_file
from coinvision.measure.config import MeasureConfig
from coinvision.measure.frame import measure_frames


def _default_file() -> Path:
    """``$COINVISION_CAMERA_FILES/ball_12bit.mraw``, else ``../shared/real-camera-files/`` of
    the repository (or of the folder holding it)."""
    import os

    env = os.environ.get("COINVISION_CAMERA_FILES")
    repo = Path(__file__).resolve().parents[2]
    roots = [Path(env)] if env else []
    roots += [up / "shared" / "real-camera-files" for up in (repo.parent, repo.parent.parent)]
    for root in roots:
        if (root / "ball_12bit.mraw").is_file():
            return root / "ball_12bit.mraw"
    return roots[0] / "ball_12bit.mraw"


DEFAULT_FILE = _default_file()


class _Frame:
    def __init__(self, index: int, t: float, image: np.ndarray, bit_depth: int | None):
        self.index, self.t, self.image, self.bit_depth = index, t, image, bit_depth
        self.source, self.error = f"frame {index}", None


def line_and_radius(centres: np.ndarray, radii: np.ndarray) -> dict[str, float]:
    """rms distance of ``centres`` (n, 2) to their total-least-squares line, the radius sd,
    the radius's linear trend per frame and the sd about that trend (all px)."""
    c0 = centres.mean(axis=0)
    _, _, vt = np.linalg.svd(centres - c0)
    residual = (centres - c0) @ vt[1]
    k = np.arange(len(radii))
    slope, icpt = np.polyfit(k, radii, 1)
    return {"frames": len(radii), "line_rms_px": float(np.sqrt(np.mean(residual**2))),
            "radius_sd_px": float(np.std(radii, ddof=1)), "radius_trend_px_per_frame":
            float(slope), "radius_sd_detrended_px": float(np.std(radii - (slope * k + icpt),
                                                                 ddof=2))}


def measured(frames: list[_Frame]) -> dict[str, float]:
    ms = measure_frames(frames, MeasureConfig(coin_thickness_ratio=0.0))
    ok = [m.rim.ellipse for m in ms if m.rim is not None]
    return line_and_radius(np.array([(e.cx, e.cy) for e in ok]),
                           np.array([(e.a + e.b) / 2 for e in ok]))


def baseline(frames8: list[np.ndarray]) -> dict[str, float]:
    """Otsu threshold + cv2.fitEllipse on the largest dark outline off the floor."""
    centres, radii = [], []
    for img in frames8:
        _, binary = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY_INV + cv2.THRESH_OTSU)
        contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        h = img.shape[0]
        off_border = [c for c in contours if len(c) >= 20 and
                      cv2.boundingRect(c)[1] + cv2.boundingRect(c)[3] < h - 1]
        c = max(off_border, key=cv2.contourArea)
        (cx, cy), (w, hh), _ = cv2.fitEllipse(c)
        centres.append((cx, cy))
        radii.append((w + hh) / 4)
    return line_and_radius(np.array(centres), np.array(radii))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--file", type=Path, default=DEFAULT_FILE)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    reader = open_file(args.file)
    full = [_Frame(f.index, f.t, f.image, reader.bit_depth) for f in reader]
    top = (1 << reader.bit_depth) - 1
    eight = [np.rint(f.image.astype(np.float64) * (255.0 / top)).astype(np.uint8)
             for f in full]
    rows = {f"measurement, {reader.bit_depth} bits": measured(full),
            "measurement, 8-bit conversion": measured(
                [_Frame(f.index, f.t, e, None) for f, e in zip(full, eight)]),
            "baseline: Otsu + cv2.fitEllipse, 8 bits": baseline(eight)}
    print(f"{args.file.name}: {len(reader)} frames, {reader.bit_depth} bits, "
          f"{reader.fps:g} fps")
    print(f"{'':42s} {'found':>5s} {'line rms':>9s} {'r sd':>7s} {'r trend':>8s} "
          f"{'r sd detr.':>10s}")
    for name, r in rows.items():
        print(f"{name:42s} {r['frames']:5d} {r['line_rms_px']:9.4f} {r['radius_sd_px']:7.4f} "
              f"{r['radius_trend_px_per_frame']:8.4f} {r['radius_sd_detrended_px']:10.4f}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
