"""Study: render a set of tosses with known truth, run pipelines on them, print the errors.

Usage::

    python pipelines/studies/accuracy.py [--n 20] [--pipelines default paper2007]
                                          [--seed0 0] [--keep DIR] [--csv OUT.csv]

Tosses are drawn as in issue 5's acceptance: orthographic, ψ ∈ [0.5, 1.57], 38 ± 6 rev/s,
noise σ ≤ 3 grey levels, 60–150 frames at 400–1000 fps (clips of at most 0.2 s so the coin
stays in view), coin 60–120 px across, with and without the marker, one face painted or
both, mild motion blur. For every toss and pipeline it prints the folded ψ error, whether the
95% interval covers the truth, and the median per-frame error of the chosen normals against
the renderer's truth.json (which only this study reads, never the pipeline).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from coinvision.ingest.toss import open_toss
from coinvision.pipeline import analyse_toss, frames_table
from coinvision.pipeline_config import load_pipeline
from coinvision.synth.camera import CameraParams
from coinvision.synth.footage import toss_meta, write_toss
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams


def random_toss(seed: int) -> tuple[TossParams, CameraParams, RenderParams]:
    """One toss of the study's distribution (seeded)."""
    rng = np.random.default_rng(seed)
    fps = float(rng.uniform(400, 1000))
    n_frames = int(rng.integers(60, min(150, int(0.2 * fps)) + 1))
    toss = TossParams(psi=float(rng.uniform(0.5, 1.57)), rev_s=float(rng.uniform(32, 44)),
                      m_azimuth=float(rng.uniform(0, 2 * math.pi)),
                      spin0=float(rng.uniform(0, 2 * math.pi)), fps=fps, n_frames=n_frames)
    camera = CameraParams(scale_px_per_mm=float(rng.uniform(60, 120) / 30.6))
    render = RenderParams(marker=bool(rng.integers(2)),
                          tails="painted" if rng.integers(2) else "black",
                          background=str(rng.choice(["flat", "gradient", "textured"])),
                          noise_sigma=float(rng.uniform(0.5, 3.0)),
                          blur=float(rng.uniform(0.0, 0.3)))
    return toss, camera, render


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles between rows of unit vectors, degrees."""
    c = np.clip(np.sum(a * b, axis=1), -1.0, 1.0)
    return np.degrees(np.arccos(c))


def evaluate(toss_dir: Path, pipelines: list[str]) -> list[dict]:
    """Run each pipeline on one rendered toss and compare with its truth.json."""
    truth = json.loads((toss_dir / "truth.json").read_text())
    psi_true = float(truth["toss"]["psi"])
    true_n = {int(f["frame"]): np.asarray(f["normal"], float) for f in truth["frames"]}
    rows = []
    for name in pipelines:
        t0 = time.perf_counter()
        analysis = analyse_toss(open_toss(toss_dir), load_pipeline(name))
        wall = time.perf_counter() - t0
        row = {"toss": toss_dir.name, "pipeline": name, "psi_true": psi_true,
               "seconds": wall, "status": "ok" if analysis.ok else "error"}
        est = analysis.estimate
        if est is not None:
            fold = min(psi_true, math.pi - psi_true)
            lo, hi = est.psi_ci95
            df = frames_table(analysis)
            df = df[df["used"]]
            est_n = df[["nx", "ny", "nz"]].to_numpy()
            ref = np.array([true_n[int(f)] for f in df["frame"]])
            errs = angle_deg(est_n, ref)
            row.update(psi=est.psi, method=est.psi_method, err=abs(est.psi_folded - fold),
                       covered=bool(lo <= psi_true <= hi or lo <= math.pi - psi_true <= hi),
                       psi_plane=est.psi_plane, psi_model=est.psi_model,
                       psi_berry=est.psi_berry, normal_err_deg=float(np.median(errs)),
                       frames_used=est.frames_used)
        else:
            row.update(error=analysis.error)
        rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=20, help="number of tosses")
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--pipelines", nargs="+", default=["default", "paper2007"])
    ap.add_argument("--keep", type=Path, help="render into this folder and keep the tosses")
    ap.add_argument("--csv", type=Path, help="write the per-toss rows here")
    args = ap.parse_args(argv)
    root = args.keep or Path(tempfile.mkdtemp(prefix="coinvision-study-"))
    rows = []
    for seed in range(args.seed0, args.seed0 + args.n):
        toss, camera, render = random_toss(seed)
        d = root / f"toss{seed:03d}"
        if not (d / "truth.json").exists():
            frames, truth = render_toss(toss, camera, render, seed=seed)
            write_toss(d, frames, truth, toss_meta(truth))
        rows.extend(evaluate(d, args.pipelines))
        print(f"{d.name}: " + "  ".join(
            f"{r['pipeline']} {r.get('err', float('nan')):.4f}"
            for r in rows[-len(args.pipelines):]),
            file=sys.stderr)
    df = pd.DataFrame(rows)
    if args.csv:
        df.to_csv(args.csv, index=False)
    print(f"{'pipeline':10s} {'tosses':>6s} {'failed':>6s} {'median|dpsi|':>12s} {'max|dpsi|':>10s}"
          f" {'CI cover':>8s} {'normal med deg':>14s} {'s/toss':>7s}")
    for name, g in df.groupby("pipeline", sort=False):
        ok = g[g["status"] == "ok"]
        print(f"{name:10s} {len(g):6d} {len(g) - len(ok):6d} {ok['err'].median():12.5f}"
              f" {ok['err'].max():10.5f} {ok['covered'].mean():8.2f}"
              f" {ok['normal_err_deg'].median():14.3f} {g['seconds'].mean():7.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
