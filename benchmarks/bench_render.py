"""Rendering speed: frames per second of ``render_toss`` at 320×240 and 640×480.

Prints, from one run on this machine, frames/s (CPU time of this process, best of 3, so that
other load on the machine counts less) for the default options (noise σ = 2, no blur), with the
marker and mild blur (as data/toss27), and noise-free with 8×8 supersampling; and the time a
100-frame toss takes. Usage: ``python benchmarks/bench_render.py``.
"""

from __future__ import annotations

import time

from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams

CASES = [
    ("default (noise 2)", RenderParams(noise_sigma=2.0)),
    ("toss27-like (marker, blur 0.15, gradient)",
     RenderParams(noise_sigma=2.0, marker=True, blur=0.15, background="gradient")),
    ("noise-free, supersample 8", RenderParams(supersample=8)),
]


def _bench(camera: CameraParams, render: RenderParams, n_frames: int, repeats: int) -> float:
    toss = TossParams(n_frames=n_frames)
    best = float("inf")
    for _ in range(repeats):
        t0 = time.process_time()
        render_toss(toss, camera, render, seed=1)
        best = min(best, time.process_time() - t0)
    return best


def main() -> None:
    render_toss(TossParams(n_frames=2))  # warm-up (imports, lattice tables)
    print("render_toss speed (CPU time, best of 3, one core)")
    for w, h in ((320, 240), (640, 480)):
        scale = min(w, h) / 3.0 / 30.6  # the coin min(W, H)/3 across, as the CLI does
        camera = CameraParams(width=w, height=h, scale_px_per_mm=scale)
        for name, render in CASES:
            sec = _bench(camera, render, 100, 3)
            print(f"  {w}x{h}  {name:45s} {100 / sec:7.1f} frames/s "
                  f"({sec:.2f} s per 100-frame toss)")
    persp = CameraParams(projection="perspective", distance_mm=400.0)
    sec = _bench(persp, RenderParams(noise_sigma=2.0), 100, 3)
    print(f"  320x240  {'perspective, noise 2':45s} {100 / sec:7.1f} frames/s")


if __name__ == "__main__":
    main()
