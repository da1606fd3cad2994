"""Accuracy and speed of normals → signs → estimate, per step, in one run.

Usage::

    python benchmarks/bench_estimate.py [N_TOSSES] [--toss DIR ...] [--repeat R] [--profile]

Synthetic tosses from tests/test_normals_synth.make_toss (ψ ∈ [0.5, 1.57], 32–44 rev/s, 60–150
frames at 400–1000 fps, gaps, 2 undetected outliers, ellipse noise b/a σ 0.001–0.003, θ σ
0.1–0.3°). Prints, for the default (inner disk + cues, global signs, model fit) and the
paper2007 choices (rim only, thickness ignored, greedy signs, plane fit): |ψ̂ − ψ| folded
(median, max), 95% interval coverage, per-frame normal error (median over tosses of the
per-toss median; paper2007 up to the −R_z symmetry it cannot resolve), and the time per toss
(bootstrap 1000) of each step of :func:`coinvision.estimate.estimate_toss`: normals_for_toss
(+ perspective_normals_for_toss), resolve_signs, and the registered estimators plane (fit +
bootstrap), model, berry (marker angles + slope), the rest (up direction, τ fit, p,
bookkeeping). Times are medians over tosses of the best of R runs, as this thread's CPU
time (robust to other processes sharing the cores) and as wall time.

``--toss DIR [DIR ...]`` also measures each toss's frames once with the default pipeline
(e.g. data/toss27, or /tmp/bb20/footage/toss*) and times its estimation the same way, and the
camera decision (:func:`coinvision.camera.decide.decide_camera`, as coinvision.pipeline
calls it, best of R by CPU time); the last line, ``per toss (estimate + decide_camera)``, is
the median over those tosses of the two together, CPU ms. ``--profile`` adds a cProfile
listing of the first toss's estimation and camera decision (top functions by own time).
"""

from __future__ import annotations

import argparse
import cProfile
import math
import pstats
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_normals_synth import make_toss

import coinvision.estimate.toss as toss_mod
from coinvision.estimate import EstimateConfig, estimate_toss
from coinvision.normals import NormalsConfig

ROT_PI_Z = np.diag([-1.0, -1.0, 1.0])
STEPS = {"normals_for_toss": "normals", "perspective_normals_for_toss": "normals",
         "resolve_signs": "signs"}
#: the registered estimators (coinvision.estimate.registry) and their columns
ESTIMATORS = {"plane": "plane", "model": "model", "berry": "berry"}
COLUMNS = ["normals", "signs", "plane", "model", "berry", "rest", "total"]


class StepTimer:
    """Wraps the step functions that estimate_toss calls and adds up their times."""

    def __init__(self) -> None:
        self.cpu: dict[str, float] = {}
        self.wall: dict[str, float] = {}
        self._orig = {name: getattr(toss_mod, name) for name in STEPS}
        for name, col in STEPS.items():
            setattr(toss_mod, name, self._wrap(self._orig[name], col))
        orig_estimators = toss_mod.estimators

        def timed_estimators() -> dict[str, Callable[..., Any]]:
            return {name: self._wrap(fn, ESTIMATORS.get(name, name))
                    for name, fn in orig_estimators().items()}

        toss_mod.estimators = timed_estimators

    def _wrap(self, fn: Callable[..., Any], col: str) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            c0, w0 = time.thread_time(), time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.cpu[col] = self.cpu.get(col, 0.0) + time.thread_time() - c0
                self.wall[col] = self.wall.get(col, 0.0) + time.perf_counter() - w0
        return timed

    def run(self, fn: Callable[[], Any], repeat: int) -> tuple[Any, dict, dict]:
        """Best-of-``repeat`` (by CPU total) per-step CPU and wall times of ``fn()``, s."""
        best: tuple[Any, dict, dict] | None = None
        for _ in range(repeat):
            self.cpu, self.wall = {}, {}
            c0, w0 = time.thread_time(), time.perf_counter()
            out = fn()
            cpu, wall = dict(self.cpu), dict(self.wall)
            cpu["total"], wall["total"] = time.thread_time() - c0, time.perf_counter() - w0
            for d in (cpu, wall):
                d["rest"] = d["total"] - sum(v for k, v in d.items() if k != "total")
            if best is None or cpu["total"] < best[1]["total"]:
                best = (out, cpu, wall)
        assert best is not None
        return best


def _row(label: str, times: list[dict]) -> str:
    return f"{label:22s}" + "".join(
        f"{1e3 * float(np.median([t.get(c, 0.0) for t in times])):9.2f}" for c in COLUMNS)


def _header() -> str:
    return f"{'ms per toss':22s}" + "".join(f"{c:>9s}" for c in COLUMNS)


def synthetic(n: int, repeat: int, timer: StepTimer) -> None:
    rng = np.random.default_rng(2007)
    runs = {"default": dict(config=EstimateConfig()),
            "paper2007": dict(config=EstimateConfig(psi_method="plane"), signs="paper2007",
                              normals_config=NormalsConfig(source="rim",
                                                           model_thickness=False))}
    res: dict[str, dict[str, list]] = {k: {"err": [], "cover": [], "nerr": [], "cpu": [],
                                           "wall": []} for k in runs}
    for _ in range(n):
        meas, truth = make_toss(rng)
        for name, kw in runs.items():
            est, cpu, wall = timer.run(
                lambda m=meas, meta=truth.meta, kw=kw: estimate_toss(m, meta, **kw), repeat)
            r = res[name]
            r["cpu"].append(cpu)
            r["wall"].append(wall)
            r["err"].append(abs(est.psi_folded - min(truth.psi, math.pi - truth.psi)))
            r["cover"].append(est.psi_ci95[0] <= truth.psi <= est.psi_ci95[1])
            per = []
            for tr in (np.eye(3), ROT_PI_Z):
                e = [math.degrees(math.acos(min(1.0, float(v @ (tr @ truth.normals[int(f)])))))
                     for f, v, u in zip(est.frames, est.normals, est.used) if u]
                per.append(float(np.median(e)))
            r["nerr"].append(min(per))
    print(f"{n} synthetic tosses (best of {repeat} runs each)")
    for name, r in res.items():
        err = np.array(r["err"])
        print(f"{name:10s} |psi err| median {np.median(err):.5f} max {err.max():.5f} rad; "
              f"coverage {np.mean(r['cover']):.2f}; normals median {np.median(r['nerr']):.3f} "
              f"deg")
    print(_header())
    for name, r in res.items():
        print(_row(f"{name} (cpu)", r["cpu"]))
        print(_row(f"{name} (wall)", r["wall"]))


def _best_cpu(fn: Callable[[], Any], repeat: int) -> tuple[Any, float, float]:
    """Best-of-``repeat`` (by CPU) result, CPU and wall time of ``fn()``, s."""
    best: tuple[Any, float, float] | None = None
    for _ in range(repeat):
        c0, w0 = time.thread_time(), time.perf_counter()
        out = fn()
        cpu, wall = time.thread_time() - c0, time.perf_counter() - w0
        if best is None or cpu < best[1]:
            best = (out, cpu, wall)
    assert best is not None
    return best


def real_toss(path: Path, repeat: int, timer: StepTimer, profile: bool) -> tuple[float, float]:
    """Print the estimation's steps and the camera decision's time for one toss; returns
    (estimate, decide_camera) CPU s."""
    from coinvision.camera.decide import CameraConfig, decide_camera
    from coinvision.ingest.toss import open_toss
    from coinvision.measure.frame import measure_frames
    from coinvision.pipeline import stage_configs
    from coinvision.pipeline_config import load_pipeline

    toss = open_toss(path)
    mc, nc, sm, sc, ec = stage_configs(load_pipeline("default"), toss)
    meas = measure_frames(toss.frames, mc)
    height, width = toss.frames.shape

    def camera() -> Any:
        return decide_camera(meas, toss.meta, image_size=(int(width), int(height)),
                             config=CameraConfig())

    cam, cam_cpu, cam_wall = _best_cpu(camera, repeat)

    def run() -> Any:
        return estimate_toss(meas, toss.meta, config=ec, signs=sm, normals_config=nc,
                             signs_config=sc, camera=cam.pinhole,
                             perspective_config=CameraConfig().perspective)

    est, cpu, wall = timer.run(run, repeat)
    print(f"{path}: {len(meas)} frames, psi {est.psi:.4f} "
          f"[{est.psi_ci95[0]:.4f}, {est.psi_ci95[1]:.4f}] ({est.psi_method}), "
          f"camera {cam.model}, best of {repeat}")
    print(_header() + f"{'camera':>9s}{'both':>9s}")
    print(_row("default (cpu)", [cpu])
          + f"{1e3 * cam_cpu:9.2f}{1e3 * (cpu['total'] + cam_cpu):9.2f}")
    print(_row("default (wall)", [wall])
          + f"{1e3 * cam_wall:9.2f}{1e3 * (wall['total'] + cam_wall):9.2f}")
    if profile:
        prof = cProfile.Profile()
        prof.enable()
        camera()
        run()
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(20)
    return cpu["total"], cam_cpu


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("n", nargs="?", type=int, default=40, help="synthetic tosses")
    ap.add_argument("--toss", type=Path, nargs="+",
                    help="also time these tosses (frames measured once)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per toss, best kept")
    ap.add_argument("--profile", action="store_true", help="cProfile the --toss estimation")
    args = ap.parse_args(argv)
    timer = StepTimer()
    if args.n > 0:
        synthetic(args.n, args.repeat, timer)
    if args.toss:
        times = [real_toss(p, args.repeat, timer, args.profile and i == 0)
                 for i, p in enumerate(args.toss)]
        est, cam = (1e3 * np.array(v) for v in zip(*times))
        print(f"per toss (estimate + decide_camera), median of {len(times)} tosses, CPU: "
              f"{float(np.median(est + cam)):.2f} ms (estimate {float(np.median(est)):.2f} ms, "
              f"decide_camera {float(np.median(cam)):.2f} ms; means {float(np.mean(est)):.2f} "
              f"+ {float(np.mean(cam)):.2f} ms)")


if __name__ == "__main__":
    main()
