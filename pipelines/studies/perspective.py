"""Study: perspective cameras (issue 7) — the pipeline against the renderer's truth.

Usage::

    python pipelines/studies/perspective.py [--n 12] [--n-ortho 3] [--seed0 0] [--keep DIR]
                                             [--csv OUT.csv]

Perspective tosses are drawn as in issue 7's acceptance: f ∈ [900, 1800] px, the coin 60–120 px
across (distance 250–600 mm), crossing ~60 % of a 480×360 field, noise σ ∈ [0.5, 3], ψ ∈
[0.5, 1.57], 32–44 rev/s, 0.15 s at 500–800 fps; toss.json carries no focal length, so f is
estimated. Each toss runs three ways: the pipeline (camera decided automatically), the same with
the tilt left to continuity (``PerspectiveConfig(tilt_fix=False)``), and the orthographic
pipeline (``CameraConfig(mode="orthographic")``). Printed per toss and summarised: f̂/f − 1, the
folded |ψ̂ − ψ|, the median per-frame angle of the used normals from truth.json's, the share of
frames whose tilt the pair fixed, and sign-resolution errors (used frames whose chosen normal is
more than 10° from the truth: a wrong row). Then orthographic renders: the decision, and whether
ψ̂ equals the orthographic pipeline's. Only this study reads truth.json, never the pipeline.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from coinvision.camera.decide import CameraConfig
from coinvision.camera.pairs import PerspectiveConfig
from coinvision.ingest.toss import open_toss
from coinvision.normals.candidates import normals_for_toss
from coinvision.normals.perspective import perspective_normals_for_toss
from coinvision.pipeline import analyse_toss
from coinvision.pipeline_config import load_pipeline
from coinvision.synth.camera import CameraParams
from coinvision.synth.footage import toss_meta, write_toss
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams

WIDTH, HEIGHT = 480, 360


def perspective_toss(seed: int) -> tuple[TossParams, CameraParams, RenderParams]:
    """One perspective toss of the study's distribution (seeded)."""
    rng = np.random.default_rng(seed)
    f = float(rng.uniform(900, 1800))
    distance = float(np.clip(f * 30.6 / rng.uniform(60, 120), 250, 600))
    fps = float(rng.uniform(500, 800))
    n = int(0.15 * fps)
    vx = 0.6 * WIDTH * distance / f / (n / fps) * float(rng.choice([-1, 1]))
    toss = TossParams(psi=float(rng.uniform(0.5, 1.57)), rev_s=float(rng.uniform(32, 44)),
                      m_azimuth=float(rng.uniform(0, 2 * math.pi)),
                      spin0=float(rng.uniform(0, 2 * math.pi)), fps=fps, n_frames=n,
                      velocity_mm_s=(vx, 0.0, 0.0))
    camera = CameraParams(width=WIDTH, height=HEIGHT, projection="perspective", focal_px=f,
                          distance_mm=distance)
    render = RenderParams(noise_sigma=float(rng.uniform(0.5, 3.0)), background="gradient",
                          marker=bool(rng.integers(2)), blur=float(rng.uniform(0.0, 0.2)))
    return toss, camera, render


def orthographic_toss(seed: int) -> tuple[TossParams, CameraParams, RenderParams]:
    """One orthographic toss (the accuracy study's kind, heads up so the disk is seen)."""
    rng = np.random.default_rng(10_000 + seed)
    fps = float(rng.uniform(500, 800))
    toss = TossParams(psi=float(rng.uniform(0.5, 1.57)), rev_s=float(rng.uniform(32, 44)),
                      m_azimuth=float(rng.uniform(0, 2 * math.pi)), spin0=1.0, fps=fps,
                      n_frames=int(0.15 * fps))
    camera = CameraParams(scale_px_per_mm=float(rng.uniform(60, 120) / 30.6))
    render = RenderParams(noise_sigma=float(rng.uniform(0.5, 3.0)), background="gradient",
                          tails="painted")
    return toss, camera, render


def _render(d: Path, spec: tuple[TossParams, CameraParams, RenderParams], seed: int) -> None:
    if (d / "truth.json").exists():
        return
    frames, truth = render_toss(*spec, seed=seed)
    meta = toss_meta(truth)
    meta = replace(meta, focal_length_px=None)  # f is to be estimated
    write_toss(d, frames, truth, meta)


def _angles(analysis, truth_normals: dict[int, np.ndarray]) -> np.ndarray:
    est = analysis.estimate
    nv, fr = est.normals[est.used], est.frames[est.used]
    return np.array([math.degrees(math.acos(float(np.clip(nv[i] @ truth_normals[int(f)],
                                                          -1, 1)))) for i, f in enumerate(fr)])


def evaluate(d: Path, pipeline: str) -> dict:
    """The three runs of one toss, compared with its truth.json."""
    truth = json.loads((d / "truth.json").read_text())
    psi = float(truth["toss"]["psi"])
    fold = min(psi, math.pi - psi)
    tn = {int(f["frame"]): np.asarray(f["normal"], float) for f in truth["frames"]}
    f_true = truth["camera"]["focal_px"]
    pipe = load_pipeline(pipeline)
    row: dict = {"toss": d.name, "projection": truth["camera"]["projection"],
                 "f_true": f_true, "psi_true": psi}
    runs = {"auto": CameraConfig(),
            "no_tilt": CameraConfig(perspective=PerspectiveConfig(tilt_fix=False)),
            "ortho": CameraConfig(mode="orthographic")}
    for label, cfg in runs.items():
        if label == "no_tilt" and row["projection"] != "perspective":
            continue
        t0 = time.perf_counter()
        a = analyse_toss(open_toss(d), pipe, camera_config=cfg)
        row[f"{label}_s"] = time.perf_counter() - t0
        if a.estimate is None:
            row[f"{label}_error"] = a.error
            continue
        ang = _angles(a, tn)
        row[f"{label}_dpsi"] = abs(a.estimate.psi_folded - fold)
        row[f"{label}_psi"] = a.estimate.psi
        row[f"{label}_normal_med_deg"] = float(np.median(ang))
        row[f"{label}_sign_errors"] = int(np.count_nonzero(ang > 10.0))
        row[f"{label}_used"] = len(ang)
        if label == "auto":
            cam = a.camera
            row.update(model=cam.model, f_hat=cam.f_px, f_se=cam.se_f_px,
                       f_rel_err=(cam.f_px / f_true - 1) if f_true else math.nan,
                       bias_max_deg=cam.bias_deg_max, calibration=a.calibration.model,
                       f_pair=(cam.estimate.f_px if cam.estimate is not None else math.nan))
            if cam.pinhole is not None:
                toss = open_toss(d)
                fns = normals_for_toss(a.measurements, toss.meta)
                pf = perspective_normals_for_toss(fns, a.measurements, cam.pinhole, toss.meta)
                with_c = [f for f in pf if f.has_candidates]
                both = [f for f in with_c if f.source == "inner"]
                row["frames_with_both"] = len(both)
                row["tilt_fixed_share"] = (sum("pair_tilt" in f.flags for f in with_c)
                                           / max(len(with_c), 1))
                row["tilt_fixed_share_of_both"] = (sum("pair_tilt" in f.flags for f in both)
                                                   / max(len(both), 1))
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=12, help="perspective tosses")
    ap.add_argument("--n-ortho", type=int, default=3, help="orthographic tosses")
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--pipeline", default="default")
    ap.add_argument("--keep", type=Path, help="render into this folder and keep the tosses")
    ap.add_argument("--csv", type=Path, help="write the per-toss rows here")
    args = ap.parse_args(argv)
    root = args.keep or Path(tempfile.mkdtemp(prefix="coinvision-perspective-"))
    rows = []
    for i, seed in enumerate(range(args.seed0, args.seed0 + args.n + args.n_ortho)):
        persp = i < args.n
        d = root / (f"persp{seed:03d}" if persp else f"ortho{seed:03d}")
        _render(d, perspective_toss(seed) if persp else orthographic_toss(seed), seed)
        r = evaluate(d, args.pipeline)
        rows.append(r)
        print(f"{d.name}: model {r.get('model')} f {r.get('f_true') or 0:.0f} -> "
              f"{r.get('f_hat', math.nan):.0f}  dpsi {r.get('auto_dpsi', math.nan):.4f} "
              f"(ortho {r.get('ortho_dpsi', math.nan):.4f})  normals "
              f"{r.get('auto_normal_med_deg', math.nan):.2f} deg (ortho "
              f"{r.get('ortho_normal_med_deg', math.nan):.2f})", file=sys.stderr, flush=True)
    df = pd.DataFrame(rows)
    if args.csv:
        df.to_csv(args.csv, index=False)
    p = df[df["projection"] == "perspective"]
    if len(p):
        print(f"perspective renders: {len(p)}")
        print(f"  decided pinhole: {int((p['model'] == 'pinhole').sum())}")
        rel = p["f_rel_err"].abs()
        print(f"  |f/f_true - 1|: median {rel.median():.4f}  max {rel.max():.4f}  "
              f"within 5%: {int((rel <= 0.05).sum())}/{len(p)}")
        rel_pair = (p["f_pair"] / p["f_true"] - 1).abs()
        print(f"  concentric pairs alone (before the precession refinement): |f/f_true - 1| "
              f"median {rel_pair.median():.4f}  max {rel_pair.max():.4f}")
        for label, name in (("auto", "perspective pipeline"), ("no_tilt", "  tilt by continuity"),
                            ("ortho", "orthographic pipeline")):
            col = p.get(f"{label}_dpsi")
            if col is None:
                continue
            print(f"  {name:22s} |dpsi| median {col.median():.4f} max {col.max():.4f}  "
                  f"normals median {p[f'{label}_normal_med_deg'].median():.3f} deg  "
                  f"sign errors {int(p[f'{label}_sign_errors'].sum())} of "
                  f"{int(p[f'{label}_used'].sum())} frames  failed "
                  f"{int(p[f'{label}_dpsi'].isna().sum())}")
        if "tilt_fixed_share" in p:
            print(f"  tilt fixed by the pair: {p['tilt_fixed_share'].mean():.3f} of the frames "
                  f"with candidates, {p['tilt_fixed_share_of_both'].mean():.3f} of those with "
                  "both circles (means over tosses)")
        print(f"  seconds per toss (auto): {p['auto_s'].mean():.1f}")
    o = df[df["projection"] == "orthographic"]
    if len(o):
        same = (o["auto_psi"] - o["ortho_psi"]).abs() < 1e-12
        print(f"orthographic renders: {len(o)}; decided orthographic "
              f"{int((o['model'] == 'orthographic').sum())}; psi identical to the "
              f"orthographic pipeline {int(same.sum())}/{len(o)} (both faces painted: the "
              "heads/tails labelling is unresolved, normals may be off by 180°)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
