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

Then it tests whether that radius trend is the ball's or the edge location's
(:func:`edge_evidence`, on the full bits): about each frame's fitted centre it samples 1440
radial grey profiles and prints, per frame, the background around the ball (the fraction of
the annulus r + 1.5 … r + 8 px at the sensor's full scale, and its mean), the ball's interior
level, and the radius's trend per frame at fixed grey levels of the edge (fractions of the
full scale) and at the gradient maximum, over the whole outline and along the four
directions (up, down, left, right: a ball that nears the camera grows alike in all four; a
brightness gradient, a motion blur along the path or a vignetting does not), and the trend of
the edge's width between two levels.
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
from coinvision.measure.subpixel import sample_profiles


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


def measured_ellipses(frames: list[_Frame]) -> list:
    """The rim ellipses the measurement finds (frames without one left out)."""
    ms = measure_frames(frames, MeasureConfig(coin_thickness_ratio=0.0))
    return [m.rim.ellipse for m in ms if m.rim is not None]


def measured(frames: list[_Frame]) -> dict[str, float]:
    ok = measured_ellipses(frames)
    return line_and_radius(np.array([(e.cx, e.cy) for e in ok]),
                           np.array([(e.a + e.b) / 2 for e in ok]))


#: Edge levels (fractions of the full scale) at which the radius is followed.
EDGE_LEVELS = (0.2, 0.25, 0.37, 0.5, 0.61, 0.73, 0.85, 0.95)
DIRECTIONS = {"up": -np.pi / 2, "down": np.pi / 2, "left": np.pi, "right": 0.0}


def edge_evidence(images: list[np.ndarray], ellipses: list, top: float, *,
                  n_rays: int = 1440, step: float = 0.05) -> dict[str, object]:
    """Where the ball's edge is, frame by frame, by several independent locators.

    About each frame's fitted centre, grey profiles along ``n_rays`` radial rays from
    r̄ − 14 to r̄ + 6 px (r̄ the mean radius of the first frame; bilinear samples every
    ``step`` px) give, per frame: the first radius where the profile reaches each of
    ``EDGE_LEVELS``·``top``, the radius of its steepest rise, both averaged over the whole
    outline and over the quarter of rays around each of ``DIRECTIONS`` (image up is −v);
    the interior level (mean grey over r̄ − 14 … r̄ − 8 px); and the background around the
    ball (pixels r + 1.5 … r + 8 px from the fitted ellipse's centre, r its mean radius): their
    mean and the fraction at ``top``. Returns the per-frame arrays and their linear trends
    per frame (px, or grey levels for the levels)."""
    r_ref = (ellipses[0].a + ellipses[0].b) / 2
    theta = np.arange(n_rays) * (2 * np.pi / n_rays)
    normals = np.c_[np.cos(theta), np.sin(theta)].astype(np.float32)
    offs = np.arange(-14.0, 6.0 + step / 2, step, dtype=np.float32)
    sectors = {d: np.abs(np.angle(np.exp(1j * (theta - a)))) < np.pi / 4
               for d, a in DIRECTIONS.items()}
    rows: dict[str, list] = {"level_radius": [], "gradmax_radius": [], "interior": [],
                             "background_mean": [], "background_at_top": []}
    vv, uu = np.mgrid[: images[0].shape[0], : images[0].shape[1]]
    for img, e in zip(images, ellipses):
        im = np.ascontiguousarray(img, dtype=np.float32)
        pts = (np.array([e.cx, e.cy]) + r_ref * normals).astype(np.float32)
        prof = sample_profiles(im, pts, normals, offs)
        rows_n = np.arange(n_rays)
        per_level = []
        for q in EDGE_LEVELS:
            lev = q * top
            j = np.maximum(np.argmax(prof >= lev, axis=1), 1)
            p0, p1 = prof[rows_n, j - 1], prof[rows_n, j]
            r = r_ref + offs[j - 1] + (lev - p0) / np.where(p1 > p0, p1 - p0, 1.0) * step
            per_level.append([r.mean()] + [r[m].mean() for m in sectors.values()])
        rows["level_radius"].append(per_level)
        g = np.argmax(np.diff(prof, axis=1), axis=1)
        rg = r_ref + offs[g] + step / 2
        rows["gradmax_radius"].append([rg.mean()] + [rg[m].mean() for m in sectors.values()])
        rows["interior"].append(float(prof[:, offs <= -8].mean()))
        rad = np.hypot(uu - e.cx, vv - e.cy)
        r_e = (e.a + e.b) / 2
        ring = (rad > r_e + 1.5) & (rad < r_e + 8)
        rows["background_mean"].append(float(img[ring].mean()))
        rows["background_at_top"].append(float((img[ring] >= top).mean()))
    arr = {k: np.array(v, dtype=np.float64) for k, v in rows.items()}
    k = np.arange(len(images))

    def trend(y: np.ndarray) -> np.ndarray:
        return np.polyfit(k, y.reshape(len(k), -1), 1)[0].reshape(y.shape[1:])

    i_lo, i_hi = EDGE_LEVELS.index(0.37), EDGE_LEVELS.index(0.85)
    width = arr["level_radius"][:, i_hi, 0] - arr["level_radius"][:, i_lo, 0]
    return {"frames": arr, "level_trend": trend(arr["level_radius"]),
            "gradmax_trend": trend(arr["gradmax_radius"]),
            "interior_trend": float(trend(arr["interior"])),
            "width": width, "width_trend": float(trend(width)),
            "width_levels": (EDGE_LEVELS[i_lo], EDGE_LEVELS[i_hi])}


def constant_ball(images: list[np.ndarray], ellipses: list, top: float, *,
                  darken_per_frame: float = 0.0, noise_sd: float = 0.0,
                  seed: int = 0) -> list[np.ndarray]:
    """Control frames: a ball of constant size on the measured path, with the real edge.

    Frame k is the first frame's mean radial grey profile (binned every 0.05 px of the pixel
    centres' distance r to its fitted centre, as a function of r − r̄₀) drawn about the k-th
    fitted centre, with its inside (r < r̄₀ − 1.5 px, tapered to the edge over 1.5 px) scaled
    by 1 + ``darken_per_frame``·k, Gaussian noise of ``noise_sd`` added, rounded and clipped
    to 0 … ``top`` (``uint16``). Its true radius is the same in every frame."""
    e0, img0 = ellipses[0], images[0].astype(np.float64)
    vv, uu = np.mgrid[: img0.shape[0], : img0.shape[1]]
    d0 = np.hypot(uu - e0.cx, vv - e0.cy) - (e0.a + e0.b) / 2
    sel = np.abs(d0) < 40
    bins = np.round(d0[sel] / 0.05).astype(int)
    prof = np.bincount(bins - bins.min(), weights=img0[sel]) / np.maximum(
        np.bincount(bins - bins.min()), 1)
    xs = (np.arange(len(prof)) + bins.min()) * 0.05
    ok = np.bincount(bins - bins.min()) > 0
    rng = np.random.default_rng(seed)
    out = []
    for k, e in enumerate(ellipses):
        d = np.hypot(uu - e.cx, vv - e.cy) - (e0.a + e0.b) / 2
        img = np.interp(d, xs[ok], prof[ok], left=prof[ok][0], right=top)
        inside = np.clip((-1.5 - d) / 1.5, 0.0, 1.0)
        img *= 1.0 + darken_per_frame * k * inside
        img += rng.normal(0.0, noise_sd, img.shape) if noise_sd else 0.0
        out.append(np.clip(np.rint(img), 0, top).astype(np.uint16))
    return out


def print_evidence(ev: dict[str, object], top: float) -> None:
    """The tables of :func:`edge_evidence`."""
    fr = ev["frames"]
    print(f"\nbackground r+1.5..r+8 px: at full scale ({top:g}) in "
          f"{fr['background_at_top'].min():.3f}..{fr['background_at_top'].max():.3f} of its "
          f"pixels, mean {fr['background_mean'].min():.1f}..{fr['background_mean'].max():.1f}")
    print(f"interior (r-14..r-8 px): {fr['interior'][0]:.1f} -> {fr['interior'][-1]:.1f}, "
          f"trend {ev['interior_trend']:+.2f} levels/frame")
    print(f"radius trend, px/frame   {'all':>7s} " + " ".join(f"{d:>7s}" for d in DIRECTIONS)
          + "   radius, frame 0")
    for q, t, r0 in zip(EDGE_LEVELS, ev["level_trend"], fr["level_radius"][0]):
        print(f"  level {q:4.2f} x full scale " + " ".join(f"{x:+7.4f}" for x in t)
              + f"   {r0[0]:8.3f}")
    print("  gradient maximum       " + " ".join(f"{x:+7.4f}" for x in ev["gradmax_trend"])
          + f"   {fr['gradmax_radius'][0][0]:8.3f}")
    lo, hi = ev["width_levels"]
    print(f"edge width (level {lo} to {hi}): {ev['width'][0]:.3f} -> {ev['width'][-1]:.3f} px, "
          f"trend {ev['width_trend']:+.4f} px/frame")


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
    ells = measured_ellipses(full)
    ev = edge_evidence([f.image for f in full], ells, float(top))
    print_evidence(ev, float(top))
    # light on the unsaturated floor (rows below the ball's path, pixels < 0.85 full scale)
    floor = full[0].image[340:] < 0.85 * top
    light = np.array([f.image[340:][floor].mean() for f in full])
    kk = np.arange(len(full))
    lt = np.polyfit(kk, light, 1)
    ball_dark = ev["interior_trend"] / float(ev["frames"]["interior"].mean())
    print(f"floor light ({int(floor.sum())} px): trend {100 * lt[0] / light.mean():+.4f} %/frame, "
          f"flicker sd {100 * np.std(light - np.polyval(lt, kk)) / light.mean():.2f} %; "
          f"ball interior {100 * ball_dark:+.3f} %/frame")
    # noise: frame-to-frame differences of the static floor
    noise = float(np.std(full[1].image[340:][floor].astype(float)
                         - full[0].image[340:][floor]) / np.sqrt(2))
    print(f"control: a ball of constant size on the measured path (frame 0's edge, noise "
          f"sd {noise:.1f})")
    controls = {}
    for name, dk in (("edge only", 0.0), ("+ the interior's darkening", ball_dark)):
        ctl = constant_ball([f.image for f in full], ells, float(top), darken_per_frame=dk,
                            noise_sd=noise)
        r = measured([_Frame(f.index, f.t, c, reader.bit_depth) for f, c in zip(full, ctl)])
        controls[name] = r
        print(f"  {name:28s} found {r['frames']:2d}  r sd {r['radius_sd_px']:.4f}  "
              f"r trend {r['radius_trend_px_per_frame']:+.4f} px/frame  line rms "
              f"{r['line_rms_px']:.4f}")
    if args.json:
        rows["edge_evidence"] = {
            "levels_of_full_scale": list(EDGE_LEVELS), "directions": ["all", *DIRECTIONS],
            "radius_trend_px_per_frame": ev["level_trend"].tolist(),
            "gradient_max_trend_px_per_frame": ev["gradmax_trend"].tolist(),
            "interior_trend_levels_per_frame": ev["interior_trend"],
            "width_trend_px_per_frame": ev["width_trend"],
            "background_at_full_scale": ev["frames"]["background_at_top"].tolist(),
            "floor_light_trend_percent_per_frame": float(100 * lt[0] / light.mean()),
            "constant_ball_controls": controls}
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
