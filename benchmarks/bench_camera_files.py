"""Reading a raw camera file per frame against decoding the same frames as PNG.

The same N frames (a dark two-tone coin on a lit background, noise σ = 2 grey levels, on a
12-bit scale) are written as a Photron ``.mraw`` (12-bit packed), a Phantom ``.cine``
(12-bit packed), a ``.cine`` of 16-bit words, a ``.mraw`` of 16-bit words, a folder of 16-bit
PNGs holding the same 12-bit samples, and a folder of 8-bit PNGs (the samples / 16). It prints
the milliseconds per frame of iterating each through its coinvision reader (the registry's
camera readers; ``ImageFolder`` for the PNGs: the header check before decoding included) and the
ratio of the 16-bit PNG's time to each, all in one run: the readers are interleaved in every
repeat and the median over repeats is reported. The frames are checked equal across all the
12-bit files. OpenCV runs on one thread; the files are in the page cache (the second and later
repeats), so this is decode cost, not disk speed.

Usage: ``python benchmarks/bench_camera_files.py [--frames N] [--size WxH] [--repeats R]``.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from coinvision.ingest.frames import FrameSequence, ImageFolder
from coinvision.ingest.readers import open_file
from coinvision.synth.camera_files import write_cine, write_mraw


def make_frames(shape: tuple[int, int], n: int, seed: int) -> list[np.ndarray]:
    """``n`` 12-bit frames (uint16 < 4096) of a tilted two-tone coin with noise."""
    rng = np.random.default_rng(seed)
    h, w = shape
    out = []
    for _ in range(n):
        img = np.full((h, w), 3200.0)
        centre = (w / 2 + rng.uniform(-w / 8, w / 8), h / 2 + rng.uniform(-h / 8, h / 8))
        a = 0.2 * h
        b = a * rng.uniform(0.2, 1.0)
        canvas = np.zeros((h, w), np.uint8)
        cv2.ellipse(canvas, (centre, (2 * a, 2 * b), rng.uniform(0, 180)), 1, -1, cv2.LINE_AA)
        cv2.ellipse(canvas, (centre, (a, b), rng.uniform(0, 180)), 2, -1, cv2.LINE_AA)
        img[canvas == 1] = 480.0
        img[canvas == 2] = 3760.0
        img = cv2.GaussianBlur(img, (0, 0), 0.8) + rng.normal(0, 32.0, (h, w))
        out.append(np.clip(np.rint(img), 0, 4095).astype(np.uint16))
    return out


def time_reader(seq: FrameSequence) -> float:
    t0 = time.perf_counter()
    for frame in seq:
        assert frame.image is not None
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--size", default="512x384")
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    w, h = (int(x) for x in args.size.split("x"))
    cv2.setNumThreads(1)
    frames = make_frames((h, w), args.frames, seed=1)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for name in ("png16", "png8"):
            (root / name).mkdir()
        for k, f in enumerate(frames):
            cv2.imwrite(str(root / "png16" / f"frame_{k:05d}.png"), f)
            cv2.imwrite(str(root / "png8" / f"frame_{k:05d}.png"), (f >> 4).astype(np.uint8))
        write_mraw(root / "p12.mraw", frames, 1000, container=12)
        write_mraw(root / "w16.mraw", frames, 1000, container=16)
        write_cine(root / "p12.cine", frames, 1000.0, packing="packed12")
        write_cine(root / "w16.cine", frames, 1000.0, packing="16")
        readers: dict[str, FrameSequence] = {
            "PNG 16-bit (12-bit samples)": ImageFolder(root / "png16"),
            "PNG 8-bit": ImageFolder(root / "png8"),
            ".mraw 12-bit packed": open_file(root / "p12.mraw"),
            ".mraw 16-bit words": open_file(root / "w16.mraw"),
            ".cine 12-bit packed": open_file(root / "p12.cine"),
            ".cine 16-bit words (bottom-up)": open_file(root / "w16.cine"),
        }
        ref = readers["PNG 16-bit (12-bit samples)"]
        for name, seq in readers.items():
            if "8-bit" not in name:
                for k in (0, args.frames // 2, args.frames - 1):
                    np.testing.assert_array_equal(seq[k].image, ref[k].image, err_msg=name)
        times: dict[str, list[float]] = {name: [] for name in readers}
        for _ in range(args.repeats):
            for name, seq in readers.items():
                times[name].append(time_reader(seq))
    per = {name: 1e3 * statistics.median(ts) / args.frames for name, ts in times.items()}
    base = per["PNG 16-bit (12-bit samples)"]
    print(f"{args.frames} frames {w}x{h}, median of {args.repeats} repeats, one thread")
    print(f"{'reader':34s} {'ms/frame':>9s} {'PNG16 / this':>13s}")
    for name, ms in per.items():
        print(f"{name:34s} {ms:9.3f} {base / ms:13.1f}")


if __name__ == "__main__":
    main()
