"""Decode cost of 8-bit grey PNG frames: bare cv2.imread vs reading through ImageFolder.

The pipeline's per-frame speed is measured against bare decode (docs/conventions.md §6), so the
reader must
add almost nothing on top of it. For 320×240 and 640×480 frames (a dark coin with a white inner
disk on a lit background, noise σ = 2 grey levels, as the renderer makes them) this prints the
milliseconds per frame of

- ``cv2.imread(path, cv2.IMREAD_GRAYSCALE)``,
- ``cv2.imread(path, cv2.IMREAD_UNCHANGED)`` (what the reader calls),
- iterating ``ImageFolder`` (listing and natural sort included),

and the ratios ImageFolder / imread, all measured in the same run: the methods are
interleaved in every repeat and the median over repeats is reported. OpenCV runs on one
thread. Because the ratios are close to 1 and at the mercy of other load on the machine, it
also prints the reader's own overhead per frame with decoding stubbed out (best of repeats).
Usage: ``python benchmarks/bench_decode.py [--frames N] [--repeats R]``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from coinvision.ingest.frames import ImageFolder


def make_frames(folder: Path, shape: tuple[int, int], n: int, seed: int) -> None:
    """Write ``n`` 8-bit grey PNGs of a tilted two-tone coin with noise into ``folder``."""
    rng = np.random.default_rng(seed)
    h, w = shape
    for k in range(n):
        img = np.full((h, w), 200.0)
        centre = (w / 2 + rng.uniform(-w / 8, w / 8), h / 2 + rng.uniform(-h / 8, h / 8))
        a = 0.2 * h
        b = a * rng.uniform(0.2, 1.0)
        angle = rng.uniform(0, 180)
        canvas = np.zeros((h, w), np.uint8)
        cv2.ellipse(canvas, (centre, (2 * a, 2 * b), angle), 1, -1, cv2.LINE_AA)
        cv2.ellipse(canvas, (centre, (a, b), angle), 2, -1, cv2.LINE_AA)
        img[canvas == 1] = 30.0
        img[canvas == 2] = 235.0
        img = cv2.GaussianBlur(img, (0, 0), 0.8) + rng.normal(0, 2.0, (h, w))
        cv2.imwrite(str(folder / f"frame_{k}.png"), np.clip(np.round(img), 0, 255).astype(np.uint8))


def time_imread(files: list[str], flag: int) -> float:
    t0 = time.perf_counter()
    for f in files:
        image = cv2.imread(f, flag)
        assert image is not None
    return time.perf_counter() - t0


def time_folder(folder: Path) -> float:
    t0 = time.perf_counter()
    for frame in ImageFolder(folder):
        assert frame.image is not None
    return time.perf_counter() - t0


def reader_overhead_us(folder: Path, repeats: int) -> float:
    """µs per frame that ImageFolder adds around decoding (cv2.imread stubbed out)."""
    real = cv2.imread
    images = {str(p): real(str(p), cv2.IMREAD_UNCHANGED) for p in ImageFolder(folder).files}
    cv2.imread = lambda path, flag=cv2.IMREAD_COLOR: images[path]  # type: ignore[assignment]
    try:
        best = min(time_folder(folder) for _ in range(repeats))
    finally:
        cv2.imread = real
    return 1e6 * best / len(images)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200, help="frames per size (200)")
    parser.add_argument("--repeats", type=int, default=7, help="interleaved repeats (7)")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    print(f"cv2 {cv2.__version__}, one thread; {args.frames} frames, median of "
          f"{args.repeats} interleaved repeats; ms per frame")
    print(f"{'size':>9} {'GRAYSCALE':>10} {'UNCHANGED':>10} {'ImageFolder':>12} "
          f"{'ratio/UNCH':>11} {'ratio/GRAY':>11}")
    with tempfile.TemporaryDirectory(prefix="bench_decode_") as tmp:
        for h, w in [(240, 320), (480, 640)]:
            folder = Path(tmp) / f"{w}x{h}"
            folder.mkdir()
            make_frames(folder, (h, w), args.frames, seed=h)
            files = [str(p) for p in ImageFolder(folder).files]
            time_folder(folder)  # warm the page cache and the decoder
            runs: dict[str, list[float]] = {"gray": [], "unch": [], "folder": []}
            for _ in range(args.repeats):
                runs["gray"].append(time_imread(files, cv2.IMREAD_GRAYSCALE))
                runs["unch"].append(time_imread(files, cv2.IMREAD_UNCHANGED))
                runs["folder"].append(time_folder(folder))
            ms = {k: 1e3 * statistics.median(v) / args.frames for k, v in runs.items()}
            print(f"{w:>4}x{h:<4} {ms['gray']:>10.3f} {ms['unch']:>10.3f} {ms['folder']:>12.3f} "
                  f"{ms['folder'] / ms['unch']:>11.3f} {ms['folder'] / ms['gray']:>11.3f}")
            print(f"{'':>9} reader overhead without decode (listing included): "
                  f"{reader_overhead_us(folder, args.repeats):.1f} µs per frame")


if __name__ == "__main__":
    main()
