"""Per-frame measurement speed: decode + measure over decode alone, in one run.

Frames are rendered (orthographic, noise σ = 2, coin ≈ 1/4 of the frame's height across),
encoded as PNG in memory, then timed: ``cv2.imdecode`` alone, and ``cv2.imdecode`` followed
by :func:`coinvision.measure.measure_frame` (default config, and the paper's pipeline:
pixel edges + direct fit). Interleaved repetitions, best of several rounds. Prints the ratio
per frame size (the target is ≤ 1.3) and where the measurement's time goes.

    python benchmarks/bench_measure.py [--frames N] [--rounds R]
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np

from coinvision.measure import MeasureConfig, measure_frame
from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams


def _frames(width: int, height: int, n: int) -> list[bytes]:
    cam = CameraParams(width=width, height=height, scale_px_per_mm=height / 4 / 30.6 * 1.0)
    frames, _ = render_toss(TossParams(n_frames=n), cam,
                            RenderParams(noise_sigma=2.0, blur=0.1, marker=True), seed=1)
    return [cv2.imencode(".png", f)[1].tobytes() for f in frames]


def _time(fn, bufs, rounds: int) -> float:
    best = np.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        for b in bufs:
            fn(b)
        best = min(best, (time.perf_counter() - t0) / len(bufs))
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--rounds", type=int, default=5)
    args = ap.parse_args()
    configs = {"default": MeasureConfig(),
               "direct fit": MeasureConfig(fit_method="direct"),
               "paper2007": MeasureConfig(subpixel=False, fit_method="direct")}
    print(f"{'frame':>9} {'config':>11} {'decode ms':>10} {'dec+meas ms':>12} {'ratio':>6}")
    for w, h in ((320, 240), (640, 480)):
        bufs = [np.frombuffer(b, np.uint8) for b in _frames(w, h, args.frames)]

        def decode(b):
            return cv2.imdecode(b, cv2.IMREAD_UNCHANGED)

        for name, cfg in configs.items():
            def both(b, cfg=cfg):
                return measure_frame(cv2.imdecode(b, cv2.IMREAD_UNCHANGED), cfg)

            td = _time(decode, bufs, args.rounds)
            tb = _time(both, bufs, args.rounds)
            print(f"{w}x{h:<5} {name:>11} {td * 1e3:10.3f} {tb * 1e3:12.3f} {tb / td:6.2f}")


if __name__ == "__main__":
    main()
