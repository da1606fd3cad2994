"""What the background model adds to the measurement's time per frame (issue 13: ≤ 15%).

A toss is rendered on a wood backdrop (orthographic, noise σ = 2, the coin drifting across the
frame) and encoded as PNG in memory. On one thread (``cv2.setNumThreads(1)``) and with decode
included, as the pipeline runs, it times per frame:

- the threshold path: :func:`coinvision.measure.measure_frames` without a background (on the
  same frames, most of them then rejected, so the same toss is also timed on a plain wall);
- the background path as the pipeline runs it: the clip wrapped so that the model's sample
  frames are decoded once (:func:`coinvision.measure.sample_frames.hold_sample`),
  :func:`coinvision.measure.background.choose_segmentation` (decoding and scoring its
  sample of frames, the model) plus ``measure_frames`` with the model, on the wood clip and
  (forced, ``background="model"``) on the plain one;

and prints the background path's time per frame over the threshold path's on the plain wall
(the measurement as it is today): on the same plain frames (what the model itself adds) and
on the wood frames (which also have more outline points to trim), for clips of ``--frames``
frames (the choice's fixed cost is spread over the clip: longer clips pay less per frame).
Interleaved, best of rounds.

    python benchmarks/bench_background.py [--frames 100 400] [--rounds 3] [--size 320x240]
                                          [--clock wall|cpu]

``--clock cpu`` times with the process's CPU time instead of the wall clock (on a machine
shared with other work the wall clock's ratios vary by ±15% from run to run).
"""

from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import cv2
import numpy as np

from coinvision.measure import MeasureConfig, measure_frames
from coinvision.measure.background import choose_segmentation
from coinvision.measure.sample_frames import hold_sample
from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams
from coinvision.synth.scene import SceneParams, render_scene
from coinvision.synth.simulate import TossParams


class _Lazy:
    """Frames decoded from PNG bytes on access, as the pipeline's readers do."""

    def __init__(self, blobs: list[bytes], fps: float) -> None:
        self.blobs, self.fps = blobs, fps

    def __len__(self) -> int:
        return len(self.blobs)

    def __getitem__(self, i: int) -> SimpleNamespace:
        img = cv2.imdecode(np.frombuffer(self.blobs[i], np.uint8), cv2.IMREAD_GRAYSCALE)
        return SimpleNamespace(index=i, t=i / self.fps, image=img)

    def __iter__(self):
        return (self[i] for i in range(len(self)))


def _clip(n: int, w: int, h: int, backdrop: str) -> _Lazy:
    fps = 1000.0
    toss = TossParams(n_frames=n, fps=fps, velocity_mm_s=(2.2 * 30.6 / (n / fps) * 0.9, 0, 0))
    cam = CameraParams(width=w, height=h, scale_px_per_mm=min(w, h) / 4.0 / 30.6)
    frames, _ = render_scene(toss, cam, RenderParams(noise_sigma=2.0, supersample=2),
                             SceneParams(backdrop=backdrop), seed=1)
    return _Lazy([cv2.imencode(".png", f)[1].tobytes() for f in frames], fps)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, nargs="+", default=[100, 400])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--size", default="320x240")
    ap.add_argument("--clock", choices=("wall", "cpu"), default="wall")
    args = ap.parse_args(argv)
    clock = time.perf_counter if args.clock == "wall" else time.process_time
    cv2.setNumThreads(1)
    w, h = (int(x) for x in args.size.lower().split("x"))
    cfg_off, cfg = MeasureConfig(background="off"), MeasureConfig()
    print(f"{'frames':>6s} {'plain thr ms/f':>14s} {'plain model':>11s} {'wood thr':>8s} "
          f"{'wood model':>10s} {'(choice ms)':>11s} {'plain model/thr':>15s} "
          f"{'wood model/plain thr':>20s}")
    for n in args.frames:
        plain, wood = _clip(n, w, h, "none"), _clip(n, w, h, "wood")
        best = {"plain": np.inf, "wood": np.inf, "model": np.inf, "choice": np.inf,
                "plain_model": np.inf}
        forced = MeasureConfig(background="model")
        for _ in range(args.rounds):
            t0 = clock()
            measure_frames(iter(plain), cfg_off)
            best["plain"] = min(best["plain"], clock() - t0)
            t0 = clock()
            measure_frames(iter(wood), cfg_off)
            best["wood"] = min(best["wood"], clock() - t0)
            t0 = clock()
            frames = hold_sample(wood, cfg)
            ch = choose_segmentation(frames, cfg)
            t1 = clock()
            measure_frames(iter(frames), cfg, background=ch.model)
            best["model"] = min(best["model"], clock() - t0)
            best["choice"] = min(best["choice"], t1 - t0)
            assert ch.method == "background", ch.reason
            t0 = clock()
            frames = hold_sample(plain, forced)
            chp = choose_segmentation(frames, forced)
            measure_frames(iter(frames), forced, background=chp.model)
            best["plain_model"] = min(best["plain_model"], clock() - t0)
        ms = {k: 1e3 * v / n for k, v in best.items()}
        print(f"{n:6d} {ms['plain']:14.3f} {ms['plain_model']:11.3f} {ms['wood']:8.3f} "
              f"{ms['model']:10.3f} {1e3 * best['choice']:11.1f} "
              f"{ms['plain_model'] / ms['plain']:15.2f} {ms['model'] / ms['plain']:20.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
