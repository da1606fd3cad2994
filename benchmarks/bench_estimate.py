"""Accuracy and speed of normals → signs → estimate on synthetic measurements (one run).

Usage: python benchmarks/bench_estimate.py [N_TOSSES]

Tosses from tests/test_normals_synth.make_toss (ψ ∈ [0.5, 1.57], 32–44 rev/s, 60–150 frames at
400–1000 fps, gaps, 2 undetected outliers, ellipse noise b/a σ 0.001–0.003, θ σ 0.1–0.3°).
Prints, for the default (inner disk + cues, global signs, model fit) and the paper2007
choices (rim only, thickness ignored, greedy signs, plane fit): |ψ̂ − ψ| folded (median, max),
95% interval coverage, per-frame normal error (median over tosses of the per-toss median;
paper2007 up to the −R_z symmetry it cannot resolve), and the time per toss (bootstrap 1000).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_normals_synth import make_toss

from coinvision.estimate import EstimateConfig, estimate_toss
from coinvision.normals import NormalsConfig

ROT_PI_Z = np.diag([-1.0, -1.0, 1.0])


def main(n: int = 40) -> None:
    rng = np.random.default_rng(2007)
    runs = {"default": dict(config=EstimateConfig()),
            "paper2007": dict(config=EstimateConfig(psi_method="plane"), signs="paper2007",
                              normals_config=NormalsConfig(source="rim",
                                                           model_thickness=False))}
    res = {k: {"err": [], "cover": [], "nerr": [], "time": []} for k in runs}
    for _ in range(n):
        meas, truth = make_toss(rng)
        for name, kw in runs.items():
            t0 = time.perf_counter()
            est = estimate_toss(meas, truth.meta, **kw)
            res[name]["time"].append(time.perf_counter() - t0)
            res[name]["err"].append(abs(est.psi_folded - min(truth.psi, math.pi - truth.psi)))
            res[name]["cover"].append(est.psi_ci95[0] <= truth.psi <= est.psi_ci95[1])
            per = []
            for tr in (np.eye(3), ROT_PI_Z):
                e = [math.degrees(math.acos(min(1.0, float(v @ (tr @ truth.normals[int(f)])))))
                     for f, v, u in zip(est.frames, est.normals, est.used) if u]
                per.append(float(np.median(e)))
            res[name]["nerr"].append(min(per))
    print(f"{n} synthetic tosses")
    for name, r in res.items():
        err = np.array(r["err"])
        print(f"{name:10s} |psi err| median {np.median(err):.5f} max {err.max():.5f} rad; "
              f"coverage {np.mean(r['cover']):.2f}; normals median {np.median(r['nerr']):.3f} "
              f"deg; {1e3 * np.median(r['time']):.0f} ms/toss")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 40)
