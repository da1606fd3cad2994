"""Speed and accuracy of the ellipse fits (docs/conventions.md §6 anchors; issue 2 acceptance).

Speed: µs per fit of a 300-point contour (σ = 0.5 px noise, a = 50 px; b/a = 0.5 and 0.08),
for each of 30 contours the fastest of ``--repeats`` calls (robust to other processes on a
shared machine; the load average is printed), averaged over the contours, for our direct fit
(Halir–Flusser; its time includes the first-order rms and covariance), ``direct exact``
(the same with exact orthogonal rms and covariance), our refined fit (direct +
Levenberg–Marquardt on exact orthogonal distances, rms and covariance exact),
``cv2 direct+cov`` / ``cv2 AMS+cov`` (``fit_ellipse_cv2``: OpenCV's fits with the first-order
rms and covariance), cv2.fitEllipse, cv2.fitEllipseAMS, cv2.fitEllipseDirect (float32 input,
no covariance) and
the scipy maximum-likelihood reference (``fit_ellipse_ml``, nested, 3 contours once); also
``refined, batched``: :func:`coinvision.geometry.ellipse_batch.refine_ellipses` refining all
30 contours in one call from their AMS fits (the measure stage's path), per fit; and the
refined/cv2.fitEllipseDirect time ratio. The refinements (one or batched) and the exact
distances run in the compiled kernels of :mod:`coinvision.geometry.ellipse_kernels`, compiled
(or loaded from numba's cache) by a warm-up call before any timing.

Accuracy: RMS error in b/a over ``--trials`` seeded trials (ML on the first ``--ml-trials``;
on those same trials the ratio refined/ML is printed), σ = 0.5 px, 300 points uniform in the
parametric angle, random centre and angle, a = ``--a`` px, for: full ring b/a = 0.5, ring
b/a = 0.08, and two half arcs of a b/a = 0.5 ellipse — parametric angles [0, π] (through a
minor vertex) and [−π/2, π/2] (through a major vertex).

Usage: ``python benchmarks/bench_ellipse.py [--trials 200] [--ml-trials 40] [--a 50]
[--repeats 15] [--speed-only]``.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import cv2
import numpy as np

from coinvision.geometry.ellipse import (
    Ellipse,
    fit_ellipse,
    fit_ellipse_cv2,
    fit_ellipse_direct,
    fit_ellipse_ml,
)
from coinvision.geometry.ellipse_batch import refine_ellipses

SIGMA = 0.5
N_POINTS = 300
CASES = {
    "full ring b/a=0.5": (0.5, 0.0, 2 * math.pi),
    "ring b/a=0.08": (0.08, 0.0, 2 * math.pi),
    "half arc [0,π] b/a=0.5": (0.5, 0.0, math.pi),
    "half arc [-π/2,π/2] b/a=0.5": (0.5, -math.pi / 2, math.pi / 2),
}


def _cv2(fn):
    def fit(pts: np.ndarray) -> Ellipse | None:
        box = fn(pts.astype(np.float32))
        try:
            return Ellipse.from_cv2_box(box)
        except ValueError:
            return None
    return fit


def _ours(fn):
    def fit(pts: np.ndarray) -> Ellipse | None:
        r = fn(pts)
        return r.ellipse if r else None
    return fit


FITTERS = {
    "direct": _ours(fit_ellipse_direct),
    "direct exact": _ours(lambda p: fit_ellipse_direct(p, exact=True)),
    "refined": _ours(fit_ellipse),
    "cv2 direct+cov": _ours(fit_ellipse_cv2),
    "cv2 AMS+cov": _ours(lambda p: fit_ellipse_cv2(p, method="ams")),
    "cv2.fitEllipse": _cv2(cv2.fitEllipse),
    "cv2.fitEllipseAMS": _cv2(cv2.fitEllipseAMS),
    "cv2.fitEllipseDirect": _cv2(cv2.fitEllipseDirect),
}


def _contour(rng: np.random.Generator, a: float, ratio: float, t0: float, t1: float
             ) -> tuple[Ellipse, np.ndarray]:
    e = Ellipse(*rng.uniform(100.0, 400.0, 2), a, a * ratio, rng.uniform(0.0, math.pi))
    return e, e.points(t=rng.uniform(t0, t1, N_POINTS)) + rng.normal(0, SIGMA, (N_POINTS, 2))


def speed(a: float, repeats: int) -> None:
    warm = _contour(np.random.default_rng(0), a, 0.5, 0.0, 2 * math.pi)[1]
    for fit in FITTERS.values():                # compile / load the kernels: not timed
        fit(warm)
    refine_ellipses([warm], [fit_ellipse_cv2(warm, method="ams").ellipse])
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
    print(f"Speed: µs per fit, {N_POINTS} points, σ = {SIGMA} px, a = {a:g} px (per contour the "
          f"fastest of {repeats} calls, mean over 30 contours; load average {load:.2f} on "
          f"{os.cpu_count()} CPUs)")
    for ratio in (0.5, 0.08):
        rng = np.random.default_rng(7)
        contours = [_contour(rng, a, ratio, 0.0, 2 * math.pi)[1] for _ in range(30)]
        row = {}
        for name, fit in FITTERS.items():
            best = np.full(len(contours), math.inf)
            for _ in range(repeats):
                for i, p in enumerate(contours):
                    t = time.perf_counter()
                    fit(p)
                    best[i] = min(best[i], time.perf_counter() - t)
            row[name] = float(best.mean()) * 1e6
        starts = [fit_ellipse_cv2(p, method="ams").ellipse for p in contours]
        best_b = math.inf
        for _ in range(repeats):
            t = time.perf_counter()
            refine_ellipses(contours, starts)
            best_b = min(best_b, time.perf_counter() - t)
        row["refined, batched (per fit, 30 at once)"] = best_b / len(contours) * 1e6
        t = time.perf_counter()
        for p in contours[:3]:
            fit_ellipse_ml(p)
        row["ml (scipy)"] = (time.perf_counter() - t) / 3 * 1e6
        print(f"  b/a = {ratio}: " + ", ".join(f"{k} {v:,.0f}" for k, v in row.items())
              + f"; refined / cv2.fitEllipseDirect = "
                f"{row['refined'] / row['cv2.fitEllipseDirect']:.1f}×")


def accuracy(a: float, trials: int, ml_trials: int) -> None:
    fitters = {k: v for k, v in FITTERS.items()    # (the same ellipses as other columns)
               if k not in ("direct exact", "cv2 direct+cov", "cv2 AMS+cov")}
    names = [*fitters, "ml"]
    print(f"\nAccuracy: RMS error in b/a, {trials} trials (ml: first {ml_trials}), σ = {SIGMA} px,"
          f" {N_POINTS} points, a = {a:g} px")
    print(f"  {'case':30s}" + "".join(f"{n:>22s}" for n in names)
          + f"{'direct/refined':>16s}{'refined/ml':>12s}")
    for case, (ratio, t0, t1) in CASES.items():
        rng = np.random.default_rng(20070101)
        err: dict[str, list[float]] = {n: [] for n in [*names, "refined_ml_trials"]}
        fails = dict.fromkeys(names, 0)
        for k in range(trials):
            e, pts = _contour(rng, a, ratio, t0, t1)
            for n, fit in fitters.items():
                got = fit(pts)
                if got is None:
                    fails[n] += 1
                else:
                    err[n].append(got.axis_ratio - e.axis_ratio)
            if k < ml_trials:
                m = fit_ellipse_ml(pts)
                if m:
                    err["ml"].append(m.ellipse.axis_ratio - e.axis_ratio)
                    err["refined_ml_trials"].append(err["refined"][-1])
                else:
                    fails["ml"] += 1
        rms = {n: float(np.sqrt(np.mean(np.square(v)))) if v else math.nan
               for n, v in err.items()}
        cells = "".join(f"{rms[n]:>22.4f}" if not fails[n] else
                        f"{f'{rms[n]:.4f} ({fails[n]} failed)':>22s}" for n in names)
        print(f"  {case:30s}{cells}{rms['direct'] / rms['refined']:>16.2f}"
              f"{rms['refined_ml_trials'] / rms['ml']:>12.3f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=200)
    ap.add_argument("--ml-trials", type=int, default=40)
    ap.add_argument("--a", type=float, default=50.0, help="semi-major axis, px")
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--speed-only", action="store_true")
    args = ap.parse_args()
    speed(args.a, args.repeats)
    if not args.speed_only:
        accuracy(args.a, args.trials, args.ml_trials)


if __name__ == "__main__":
    main()
