"""What the background model adds to the measurement's time per frame (issue 13: ≤ 15%).

A toss is rendered on a wood backdrop (orthographic, noise σ = 2, the coin drifting across the
frame, 60 px across at 320×240) and encoded as PNG in memory. On one thread
(``cv2.setNumThreads(1)``) and with decode included, as the pipeline runs, it times per frame:

- the threshold path: :func:`coinvision.measure.measure_frames` without a background (on the
  same frames, most of them then rejected, so the same toss is also timed on a plain wall);
- the background path as the pipeline runs it: the clip wrapped so that the model's sample
  frames are decoded once (:func:`coinvision.measure.sample_frames.hold_sample`),
  :func:`coinvision.measure.background.choose_segmentation` (decoding and scoring its
  sample of frames, the model) plus ``measure_frames`` with the model, on the wood clip and
  (forced, ``background="model"``) on the plain one.

**Like with like.** The headline ratio, ``plain model/thr``, is the background path over
the threshold path on the same plain frames: both find the same coin and run the same
stages on it (the sub-pixel rim, the silhouette's edge model and its lit rim band, which
run on silhouettes under ``edge_model_rim_max_px`` = 36 px, here a ≈ 30 px, the mid-plane
fit, the inner disk, the fits' completion); what the model's path does besides is its own
cost: the choice, the flattening, the outliers' pass, the face's own histogram, the marker's
confirmation, the touch test and the size gate. Each run checks it (``same`` column): the
frames both paths measure and how far apart their rims are (px, the largest difference of
centre or semi-axes), and how many frames the model's path measures that the threshold's
rejects (its outliers' pass keeps some edge-on silhouettes, which no normal uses: a little
more work, counted in its time). ``model adds ms/f`` is that cost in milliseconds, the
figure to compare across versions (a ratio also moves with its denominator: when the edge
model entered both paths, the ratio fell while the model's own cost did not). The wood
ratio (``wood model/plain thr``) is not like with like: it adds what a textured backdrop
costs (more outline points trimmed, more retries) to the model's cost. The choice's fixed
cost is spread over the clip (longer clips pay less per frame). Interleaved, best of rounds.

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


def _same(thr: list, mod: list) -> str:
    """How alike the two paths' measurements of the plain clip are: the frames both measure
    (a rim fitted), the largest difference of their rims' centres and semi-axes (px), and
    the frames only the model's path measures (and only the threshold's, which would make
    the comparison unfair to it: asserted none)."""
    both = [(a.rim.ellipse, b.rim.ellipse) for a, b in zip(thr, mod)
            if a.rim is not None and b.rim is not None]
    extra = [b for a, b in zip(thr, mod) if a.rim is None and b.rim is not None]
    edge_on = sum("edge_on" in b.flags for b in extra)
    only_thr = sum(a.rim is not None and b.rim is None for a, b in zip(thr, mod))
    assert only_thr == 0 and both, (only_thr, len(both))
    d = max(max(abs(x.cx - y.cx), abs(x.cy - y.cy), abs(x.a - y.a), abs(x.b - y.b))
            for x, y in both)
    return (f"{len(both)} frames, rims within {d:.3f} px; +{len(extra)} in the model's "
            f"({edge_on} edge-on)")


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
          f"{'wood model':>10s} {'(choice ms)':>11s} {'model adds ms/f':>15s} "
          f"{'plain model/thr':>15s} {'wood model/plain thr':>20s}  same")
    for n in args.frames:
        plain, wood = _clip(n, w, h, "none"), _clip(n, w, h, "wood")
        best = {"plain": np.inf, "wood": np.inf, "model": np.inf, "choice": np.inf,
                "plain_model": np.inf}
        forced = MeasureConfig(background="model")
        for _ in range(args.rounds):
            t0 = clock()
            thr = measure_frames(iter(plain), cfg_off)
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
            mod = measure_frames(iter(frames), forced, background=chp.model)
            best["plain_model"] = min(best["plain_model"], clock() - t0)
        ms = {k: 1e3 * v / n for k, v in best.items()}
        print(f"{n:6d} {ms['plain']:14.3f} {ms['plain_model']:11.3f} {ms['wood']:8.3f} "
              f"{ms['model']:10.3f} {1e3 * best['choice']:11.1f} "
              f"{ms['plain_model'] - ms['plain']:15.3f} "
              f"{ms['plain_model'] / ms['plain']:15.2f} {ms['model'] / ms['plain']:20.2f}  "
              f"{_same(thr, mod)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
