"""Per-frame measurement speed: decode + measure over decode alone, in one run.

Frames are rendered (orthographic, noise σ = 2 and σ = 0 by default, ``--noise``; coin ≈ 1/4
of the frame's height across),
encoded as PNG in memory, then timed on one thread (``cv2.setNumThreads(1)``, as in the batch
workers): ``cv2.imdecode`` alone, and ``cv2.imdecode`` followed by the measurement —
:func:`coinvision.measure.measure_frames` over the clip (the pipeline's path: each frame gets
the coin's predicted place as a hint), :func:`coinvision.measure.measure_frame` on each frame
alone (no hint), and the paper's pipeline (pixel edges + direct fit). Interleaved repetitions,
best of several rounds. Prints the ratio per frame size (the target is ≤ 1.3) and, with
``--breakdown``, where the measurement's time goes (ms per frame, inclusive; nested stages
are also counted in their callers); with ``--opencv``, the time spent inside OpenCV calls
(the floor of this measurement without any Python, as a ratio to the decode).

    python benchmarks/bench_measure.py [--frames N] [--rounds R] [--noise S ...] [--breakdown]
                                       [--opencv] [--cpu] [--no-rim-band]
"""

from __future__ import annotations

import argparse
import collections
import time
from collections.abc import Callable
from types import SimpleNamespace

import cv2
import numpy as np

import coinvision.measure.coin as coin_mod
import coinvision.measure.frame as frame_mod
import coinvision.measure.inner as inner_mod
import coinvision.measure.levels as levels_mod
import coinvision.measure.marker as marker_mod
import coinvision.measure.rim as rim_mod
from coinvision.measure import MeasureConfig, measure_frame, measure_frames
from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams

#: the timer: wall time, or with --cpu this process's CPU time (steadier on a shared machine)
_clock = time.perf_counter

# stages timed by --breakdown: (module where it lives, function name, label); the timer
# replaces it in every measure module that imported it
_STAGES = (
    (levels_mod, "_levels", "frame histogram + Otsu (untracked)"),
    (coin_mod, "_find_coin_near", "crop Otsu + contours + pick"),
    (coin_mod, "_find_coin", "threshold + contours (untracked)"),
    (frame_mod, "_coin_region", "ROI, mask, black level"),
    (rim_mod, "_refine_local_inside", "rim sub-pixel pass"),
    (rim_mod, "_refine", "inner sub-pixel pass"),
    (rim_mod, "_midplane_ellipse", "mid-plane iteration"),
    (rim_mod, "_rim_edge_model", "rim edge model (small coins)"),
    (rim_mod, "rim_band", "lit rim band (in the edge model)"),
    (inner_mod, "_measure_inner", "inner disk (incl. its pass)"),
    (marker_mod, "_measure_marker", "marker"),
    (rim_mod, "_first_ellipse", "OpenCV algebraic fits"),
    (frame_mod, "_apply_refinements", "batched rms/cov + refinement"),
)
_MODULES = (levels_mod, coin_mod, rim_mod, inner_mod, marker_mod, frame_mod)


def _frames(width: int, height: int, n: int, noise: float = 2.0) -> list[bytes]:
    cam = CameraParams(width=width, height=height, scale_px_per_mm=height / 4 / 30.6 * 1.0)
    frames, _ = render_toss(TossParams(n_frames=n), cam,
                            RenderParams(noise_sigma=noise, blur=0.1, marker=True), seed=1)
    return [cv2.imencode(".png", f)[1].tobytes() for f in frames]


def _decode(b: np.ndarray) -> np.ndarray:
    return cv2.imdecode(b, cv2.IMREAD_UNCHANGED)


def _time_pair(run: Callable[[list], object], bufs: list, rounds: int) -> tuple[float, float]:
    """Best-of-rounds seconds per frame of decoding alone and of ``run``, interleaved."""
    best_d = best_r = np.inf
    for _ in range(rounds):
        t0 = _clock()
        for b in bufs:
            _decode(b)
        t1 = _clock()
        run(bufs)
        t2 = _clock()
        best_d = min(best_d, (t1 - t0) / len(bufs))
        best_r = min(best_r, (t2 - t1) / len(bufs))
    return best_d, best_r


def _runners(cfg: MeasureConfig) -> dict[str, Callable[[list], object]]:
    def tracked(bufs: list) -> object:
        clip = (SimpleNamespace(index=i, t=i / 600.0, image=_decode(b))
                for i, b in enumerate(bufs))
        return measure_frames(clip, cfg)

    def alone(bufs: list) -> object:
        return [measure_frame(_decode(b), cfg) for b in bufs]

    return {"tracked": tracked, "per frame": alone}


def _breakdown(bufs: list, cfg: MeasureConfig, rounds: int) -> None:
    spent: dict[str, float] = collections.defaultdict(float)
    saved = []
    for home, name, label in _STAGES:
        fn = getattr(home, name)

        def timed(*a, _fn=fn, _label=label, **k):
            t0 = _clock()
            try:
                return _fn(*a, **k)
            finally:
                spent[_label] += _clock() - t0
        for mod in _MODULES:
            if getattr(mod, name, None) is fn:
                saved.append((mod, name, fn))
                setattr(mod, name, timed)
    try:
        imgs = [_decode(b) for b in bufs]
        clip = [SimpleNamespace(index=i, t=i / 600.0, image=im) for i, im in enumerate(imgs)]
        t0 = _clock()
        for _ in range(rounds):
            measure_frames(clip, cfg)
        total = (_clock() - t0) / (rounds * len(bufs))
    finally:
        for mod, name, fn in saved:
            setattr(mod, name, fn)
    n = rounds * len(bufs)
    print(f"    measure_frames (tracked, timers on): {total * 1e3:.3f} ms/frame")
    for _, _, label in _STAGES:
        print(f"      {label:34s} {spent[label] / n * 1e3:7.3f} ms")


def _opencv_floor(bufs: list, cfg: MeasureConfig, rounds: int) -> None:
    """The time measure_frames spends inside OpenCV calls: every cv2 function wrapped in a
    timer while the tracked default measurement runs. Its ratio to the decode is the least
    the measurement could cost with these calls and no Python at all."""
    import cv2 as cv

    spent: dict[str, float] = collections.defaultdict(float)
    calls: collections.Counter = collections.Counter()
    imgs = [_decode(b) for b in bufs]
    clip = [SimpleNamespace(index=i, t=i / 600.0, image=im) for i, im in enumerate(imgs)]
    saved = {}
    for name in dir(cv):
        fn = getattr(cv, name)
        if not name[:1].islower() or not callable(fn) or isinstance(fn, type):
            continue

        def timed(*a, _fn=fn, _name=name, **k):
            t0 = _clock()
            try:
                return _fn(*a, **k)
            finally:
                spent[_name] += _clock() - t0
                calls[_name] += 1
        saved[name] = fn
        setattr(cv, name, timed)
    try:
        for _ in range(rounds):
            measure_frames(clip, cfg)
    finally:
        for name, fn in saved.items():
            setattr(cv, name, fn)
    n = rounds * len(bufs)
    total = sum(spent.values()) / n
    td, _ = _time_pair(lambda b: None, bufs, rounds)
    print(f"    OpenCV calls inside the measurement: {total * 1e3:.3f} ms/frame "
          f"({sum(calls.values()) / n:.1f} calls); (decode + these) / decode = "
          f"{(td + total) / td:.2f}")
    top = sorted(spent.items(), key=lambda kv: -kv[1])[:6]
    print("      " + ", ".join(f"{k} {v / n * 1e6:.0f} µs ({calls[k] / n:.1f})" for k, v in top))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--noise", type=float, nargs="+", default=[2.0, 0.0],
                    help="the renders' noise σ (grey levels), one table block each")
    ap.add_argument("--breakdown", action="store_true", help="time the stages too")
    ap.add_argument("--cpu", action="store_true",
                    help="time this process's CPU time instead of wall time (one thread)")
    ap.add_argument("--no-rim-band", action="store_true",
                    help="the default config with MeasureConfig.edge_model_rim_band off")
    ap.add_argument("--opencv", action="store_true",
                    help="time the OpenCV calls inside the measurement (its floor)")
    args = ap.parse_args()
    if args.cpu:
        global _clock
        _clock = time.process_time
    cv2.setNumThreads(1)
    configs = {"default": MeasureConfig(edge_model_rim_band=not args.no_rim_band),
               "paper2007": MeasureConfig(subpixel=False, fit_method="direct")}
    print(f"{'frame':>9} {'noise':>5} {'config':>10} {'mode':>10} {'decode ms':>10} "
          f"{'dec+meas ms':>12} {'ratio':>6}")
    for noise in args.noise:
        for w, h in ((320, 240), (640, 480)):
            _table(w, h, noise, configs, args)


def _table(w: int, h: int, noise: float, configs: dict[str, MeasureConfig],
           args: argparse.Namespace) -> None:
    """The rows of one frame size and noise (and its breakdown, OpenCV floor)."""
    bufs = [np.frombuffer(b, np.uint8) for b in _frames(w, h, args.frames, noise)]
    measure_frames([SimpleNamespace(index=0, t=0.0, image=_decode(bufs[0]))],
                   configs["default"])   # compiled kernels loaded before timing
    for name, cfg in configs.items():
        for mode, run in _runners(cfg).items():
            if name != "default" and mode != "tracked":
                continue
            td, tb = _time_pair(run, bufs, args.rounds)
            print(f"{w}x{h:<5} {noise:5.1f} {name:>10} {mode:>10} {td * 1e3:10.3f} "
                  f"{tb * 1e3:12.3f} {tb / td:6.2f}")
    if args.breakdown:
        _breakdown(bufs, configs["default"], args.rounds)
    if args.opencv:
        _opencv_floor(bufs, configs["default"], args.rounds)


if __name__ == "__main__":
    main()
