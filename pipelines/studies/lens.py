"""Study: real cameras (issue 14) — lens distortion, an off-centre principal point, a rolling
shutter and close cameras, the pipeline against the renderer's truth.

Usage::

    python pipelines/studies/lens.py CASE [--n 10] [--seed0 0] [--keep DIR] [--csv OUT.csv]
                                          [--no-refine] [--runs R1,R2] [--pixel-scale S]

CASE is one of:

- ``barrel``: 512×384, f = 732 px, 400 mm, OpenCV barrel distortion k1 = −0.08; each toss runs
  with the intrinsics given (toss.json ``camera_matrix`` + ``dist_coeffs``) and without them
  (f estimated, no undistortion); and the same toss rendered without distortion, f given.
- ``offcentre``: 512×384, f = 732 px, 400 mm, principal point 40 px off the centre (random
  direction); runs with the camera matrix given, and the same toss rendered with the
  principal point centred and f given.
- ``rolling``: 640×480 at 240 fps, 38 rev/s, 4 ms top-to-bottom readout, orthographic; runs
  with ``rolling_shutter_readout_s`` given and without.
- ``calibrate``: 20 chessboard images per camera (f 650–950 px, k1 −0.12…−0.03, principal
  point up to 30 px off the centre, noise σ = 1) through ``coinvision calibrate``.
- ``close``: 512×384, 250 ± 50 mm, 32° horizontal field, ψ ∈ [1.2, 1.57], both faces
  painted, the marker on heads only, f estimated: f̂/f − 1, whether the 95% interval
  f̂ ± 1.96·se covers f, and heads/tails swaps (used frames whose normal is > 90° from the
  truth's), counted only in tosses that state a labelling (summary.json ``face_labels`` =
  ``known``); a toss with no face cue states none and is counted apart. With
  ``--no-refine`` the focal length is the concentric pairs' alone (what a failed refinement
  reports), with its stated error (``f_refined`` column: False).

Per toss and summarised: the folded |ψ̂ − ψ| and the median angle of the used per-frame
normals from truth.json's (truth.json's normals are the heads normals in the camera frame, the
same for every camera model; up to the normal's sign where the toss states no face labelling).
Only this study reads truth.json, never the pipeline.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from coinvision.camera.decide import CameraConfig
from coinvision.ingest.metadata import TossMeta
from coinvision.ingest.toss import open_toss
from coinvision.pipeline import analyse_toss, face_labels
from coinvision.pipeline_config import load_pipeline
from coinvision.synth.camera import CameraParams
from coinvision.synth.footage import toss_meta, write_toss
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams

Spec = tuple[TossParams, CameraParams, RenderParams]


def _motion(rng: np.random.Generator, *, fps: float, n: int, vx_px: float, f: float,
            distance: float, rev_s: float | None = None) -> TossParams:
    vx = vx_px * distance / f / (n / fps) * float(rng.choice([-1, 1]))
    return TossParams(psi=float(rng.uniform(0.5, 1.57)),
                      rev_s=float(rev_s if rev_s is not None else rng.uniform(32, 44)),
                      m_azimuth=float(rng.uniform(0, 2 * math.pi)),
                      spin0=float(rng.uniform(0, 2 * math.pi)), fps=fps, n_frames=n,
                      velocity_mm_s=(vx, 0.0, 0.0))


def _render_params(rng: np.random.Generator, **kw: Any) -> RenderParams:
    return RenderParams(noise_sigma=float(rng.uniform(0.5, 2.0)), background="gradient",
                        marker=True, **kw)


def barrel(seed: int) -> dict[str, Spec]:
    rng = np.random.default_rng(seed)
    cam = CameraParams(width=512, height=384, projection="perspective", focal_px=732.0,
                       distance_mm=400.0, dist_coeffs=(-0.08, 0.0, 0.0, 0.0, 0.0))
    toss = _motion(rng, fps=600.0, n=90, vx_px=0.6 * 512, f=732.0, distance=400.0)
    rp = _render_params(rng)
    return {"": (toss, cam, rp), "no_distortion": (toss, replace(cam, dist_coeffs=None), rp)}


def offcentre(seed: int) -> dict[str, Spec]:
    rng = np.random.default_rng(1000 + seed)
    a = float(rng.uniform(0, 2 * math.pi))
    pp = (255.5 + 40 * math.cos(a), 191.5 + 40 * math.sin(a))
    cam = CameraParams(width=512, height=384, projection="perspective", focal_px=732.0,
                       distance_mm=400.0, principal_point=pp)
    toss = _motion(rng, fps=600.0, n=90, vx_px=0.6 * 512, f=732.0, distance=400.0)
    rp = _render_params(rng)
    return {"": (toss, cam, rp), "centred": (toss, replace(cam, principal_point=None), rp)}


def rolling(seed: int) -> dict[str, Spec]:
    rng = np.random.default_rng(2000 + seed)
    cam = CameraParams(width=640, height=480, scale_px_per_mm=110 / 30.6,
                       rolling_shutter_readout_s=0.004)
    toss = _motion(rng, fps=240.0, n=36, vx_px=0.3 * 640, f=1.0, distance=30.6 / 110,
                   rev_s=38.0)
    return {"": (toss, cam, _render_params(rng, tails="painted"))}


def close(seed: int) -> dict[str, Spec]:
    rng = np.random.default_rng(3000 + seed)
    distance = float(rng.uniform(200, 300))
    f = 0.5 * 512 / math.tan(math.radians(16.0))
    cam = CameraParams(width=512, height=384, projection="perspective", focal_px=f,
                       distance_mm=distance)
    toss = _motion(rng, fps=600.0, n=90, vx_px=0.4 * 512, f=f, distance=distance)
    toss = replace(toss, psi=float(rng.uniform(1.2, 1.57)))   # the case: ψ = 1.55
    return {"": (toss, cam, _render_params(rng, tails="painted"))}


def calibrate_boards(root: Path, seed: int) -> dict[str, Any]:
    """Render 20 boards through a barrel lens with an off-centre principal point, calibrate
    them with ``coinvision calibrate`` and compare with the truth."""
    from coinvision.cli import main as cli
    from coinvision.synth.chessboard import write_boards

    rng = np.random.default_rng(4000 + seed)
    f = float(rng.uniform(650, 950))
    k1 = float(rng.uniform(-0.12, -0.03))
    pp = (255.5 + float(rng.uniform(-30, 30)), 191.5 + float(rng.uniform(-30, 30)))
    cam = CameraParams(width=512, height=384, projection="perspective", focal_px=f,
                       distance_mm=400.0, principal_point=pp, dist_coeffs=(k1, 0, 0, 0, 0))
    d = root / f"boards{seed:03d}"
    d.mkdir(parents=True, exist_ok=True)
    write_boards(d, cam, 20, board="9x6", noise_sigma=1.0, seed=seed)
    square = json.loads((d / "boards.json").read_text())["square_mm"]
    out = d / "calibration.yml"
    code = cli(["calibrate", str(d), "--board", "9x6", "--square-mm", str(square),
                "--out", str(out), "-q"])
    meta = TossMeta.from_dict({"calibration": str(out)})
    k = np.array(meta.camera_matrix)
    row = {"case": "calibrate", "seed": seed, "run": "calibrate", "exit": code, "f_true": f,
           "k1_true": k1, "f_rel_err": k[0, 0] / f - 1, "fy_rel_err": k[1, 1] / f - 1,
           "k1_err": meta.dist_coeffs[0] - k1,
           "pp_err_px": float(np.hypot(k[0, 2] - pp[0], k[1, 2] - pp[1]))}
    print(f"{d.name}: f {f:.1f} -> {k[0, 0]:.1f}, k1 {k1:.4f} -> {meta.dist_coeffs[0]:.4f}, "
          f"pp error {row['pp_err_px']:.2f} px", file=sys.stderr, flush=True)
    return row


CASES: dict[str, Callable[[int], dict[str, Spec]]] = {
    "barrel": barrel, "offcentre": offcentre, "rolling": rolling, "close": close}


def _metas(case: str, meta: TossMeta) -> dict[str, TossMeta]:
    """The toss.json variants each toss is analysed with."""
    if case == "barrel":
        return {"given": meta,
                "none": replace(meta, camera_matrix=None, dist_coeffs=None,
                                focal_length_px=None)}
    if case == "offcentre":
        return {"given": meta}
    if case == "rolling":
        return {"given": meta, "none": replace(meta, rolling_shutter_readout_s=0.0)}
    return {"estimated": replace(meta, focal_length_px=None, camera_matrix=None,
                                 dist_coeffs=None)}


def _num(x: float | None) -> float:
    """NaN for a missing number (an orthographic camera has no focal length)."""
    return math.nan if x is None else float(x)


def _angles(analysis: Any, truth: dict[str, Any]) -> np.ndarray:
    """Angles, deg, of the used per-frame normals from the truth's heads normals at the
    frames' times: truth.json's (the first row's) for a global shutter; under a rolling
    shutter the pipeline dates each frame at its reference time (when the coin's centre row
    was read, up to 4 ms later: 55° of turn at 38 rev/s), so the truth's motion is evaluated
    there."""
    from coinvision.synth.render import camera_motion, params_from_truth

    est = analysis.estimate
    nv, fr, tt = est.normals[est.used], est.frames[est.used], est.t[est.used]
    if truth["camera"].get("rolling_shutter_readout_s"):
        toss, cam, _, _ = params_from_truth(truth)
        motion = camera_motion(toss, cam)
        tn = motion.normal(motion.clip_flight_times(tt))
    else:
        by_frame = {int(f["frame"]): np.asarray(f["normal"], float) for f in truth["frames"]}
        tn = np.array([by_frame[int(f)] for f in fr]).reshape(-1, 3)
    return np.degrees(np.arccos(np.clip(np.sum(nv * tn, axis=1), -1, 1)))


def _scaled(spec: Spec, factor: float) -> Spec:
    """The same toss through a camera ``factor`` × finer: image and focal length scaled, the
    field, distance and lens (normalised coordinates) kept; the coin ``factor`` × larger."""
    toss, cam, rp = spec
    if factor == 1:
        return spec
    cam = replace(cam, width=round(cam.width * factor), height=round(cam.height * factor),
                  focal_px=None if cam.focal_px is None else cam.focal_px * factor,
                  scale_px_per_mm=cam.scale_px_per_mm * factor,
                  principal_point=None if cam.principal_point is None else
                  tuple(factor * (c + 0.5) - 0.5 for c in cam.principal_point))
    return toss, cam, rp


def run_toss(root: Path, case: str, seed: int, pipeline: str = "default",
             camera_config: CameraConfig | None = None,
             runs: frozenset[str] | None = None, pixel_scale: float = 1.0) -> list[dict]:
    rows = []
    for variant, spec in CASES[case](seed).items():
        spec = _scaled(spec, pixel_scale)
        if variant and runs is not None and variant not in runs:
            continue
        frames, truth = render_toss(*spec, seed=seed)
        base = toss_meta(truth)
        psi = float(truth["toss"]["psi"])
        fold = min(psi, math.pi - psi)
        metas = _metas(case, base) if not variant else {variant: base}
        metas = {k: v for k, v in metas.items() if runs is None or k in runs}
        if not metas:
            continue
        for label, meta in metas.items():
            d = root / f"{case}{seed:03d}_{label}"
            if not (d / "truth.json").exists():
                write_toss(d, frames, truth, meta)
            a = analyse_toss(open_toss(d), load_pipeline(pipeline), camera_config=camera_config)
            row: dict[str, Any] = {"case": case, "seed": seed, "run": label, "psi_true": psi,
                                   "f_true": _num(truth["camera"]["focal_px"])}
            if a.estimate is None:
                row["error"] = a.error
                rows.append(row)
                continue
            ang = _angles(a, truth)
            cam = a.camera
            heads_seen = sum(f.get("visible_face") == "heads" for f in truth["frames"])
            labels = face_labels(a)
            flipped = int(np.count_nonzero(ang > 90.0))
            if labels != "known":   # the normal is stated up to its sign (N or −N)
                ang = np.minimum(ang, 180.0 - ang)
            row.update(dpsi=abs(a.estimate.psi_folded - fold), psi=a.estimate.psi,
                       heads_seen=heads_seen, status=a.status, face_labels=labels,
                       normal_med_deg=float(np.median(ang)), used=len(ang),
                       swaps=flipped if labels == "known" else math.nan,
                       flipped_unstated=flipped if labels != "known" else 0,
                       model=cam.model if cam else None,
                       f_hat=_num(cam.f_px if cam else None),
                       f_se=_num(cam.se_f_px if cam else None),
                       f_refined=bool(cam.f_refined) if cam else None)
            if math.isfinite(row["f_true"]):
                row["f_rel_err"] = row["f_hat"] / row["f_true"] - 1
                row["f_covered"] = bool(abs(row["f_hat"] - row["f_true"])
                                        <= 1.96 * row["f_se"])
            rows.append(row)
            swaps = (f"swaps {row['swaps']}/{row['used']}" if labels == "known" else
                     f"labels unknown ({flipped}/{row['used']} frames -N)")
            print(f"{d.name}: dpsi {row['dpsi']:.4f} normals {row['normal_med_deg']:.3f} deg "
                  f"{swaps} model {row['model']} f "
                  f"{row['f_hat']:.1f} ± {row['f_se']:.1f} (true {row['f_true']:.1f}) "
                  f"{row['status']}",
                  file=sys.stderr, flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("case", choices=sorted([*CASES, "calibrate"]))
    ap.add_argument("--n", type=int, default=10)
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--pipeline", default="default")
    ap.add_argument("--refine-blocks", type=int, default=None,
                    help="CameraConfig.refine_blocks (0: the focal length's curvature error "
                         "only)")
    ap.add_argument("--no-refine", action="store_true",
                    help="CameraConfig.refine = False: report the concentric pairs' focal "
                         "length and its error (the case of a failed refinement)")
    ap.add_argument("--runs", help="comma-separated runs to make (e.g. given,none; "
                    "default: all of the case's)")
    ap.add_argument("--pixel-scale", type=float, default=1.0,
                    help="render each toss through a camera this many times finer (image and "
                         "f scaled, field and lens kept): the coin this many times larger")
    ap.add_argument("--keep", type=Path, help="render into this folder and keep the tosses")
    ap.add_argument("--csv", type=Path, help="write the per-run rows here")
    args = ap.parse_args(argv)
    root = args.keep or Path(tempfile.mkdtemp(prefix=f"coinvision-{args.case}-"))
    if args.case == "calibrate":
        df = pd.DataFrame([calibrate_boards(root, s)
                           for s in range(args.seed0, args.seed0 + args.n)])
        if args.csv:
            df.to_csv(args.csv, index=False)
        print(f"calibrate: {len(df)} cameras; |f/f_true - 1| max {df['f_rel_err'].abs().max():.5f}"
              f" (fy {df['fy_rel_err'].abs().max():.5f}); |k1 error| max "
              f"{df['k1_err'].abs().max():.5f}; principal point error max "
              f"{df['pp_err_px'].max():.2f} px")
        return 0
    cam_kw: dict[str, Any] = {}
    if args.refine_blocks is not None:
        cam_kw["refine_blocks"] = args.refine_blocks
    if args.no_refine:
        cam_kw["refine"] = False
    cam_cfg = CameraConfig(**cam_kw) if cam_kw else None
    rows = [r for s in range(args.seed0, args.seed0 + args.n)
            for r in run_toss(root, args.case, s, args.pipeline, cam_cfg,
                              None if not args.runs else frozenset(args.runs.split(",")),
                              args.pixel_scale)]
    df = pd.DataFrame(rows)
    if args.csv:
        df.to_csv(args.csv, index=False)
    for label, g in df.groupby("run", sort=False):
        ok = g.dropna(subset=["dpsi"]) if "dpsi" in g else g.iloc[:0]
        line = (f"{args.case} / {label}: {len(ok)}/{len(g)} analysed; |dpsi| median "
                f"{ok['dpsi'].median():.4f} max {ok['dpsi'].max():.4f} rad; normals median "
                f"{ok['normal_med_deg'].median():.3f} deg (max of medians "
                f"{ok['normal_med_deg'].max():.3f})")
        stated = ok[ok["face_labels"] == "known"]
        line += (f"; heads/tails swaps (stated labels) {int(stated['swaps'].sum())} of "
                 f"{int(stated['used'].sum())} frames in {len(stated)} tosses")
        if len(stated) < len(ok):
            unstated = ok[ok["face_labels"] != "known"]
            line += (f" ({len(unstated)} tosses state no labelling, face_labels unknown: "
                     f"{int(unstated['flipped_unstated'].sum())} of "
                     f"{int(unstated['used'].sum())} of their frames' normals are -N)")
        if "status" in ok and (ok["status"] == "uncertain").any():
            sure = ok[ok["status"] == "ok"]
            line += (f"; {int((ok['status'] == 'uncertain').sum())} uncertain, swaps in the "
                     f"{len(sure)} ok tosses {int(sure['swaps'].fillna(0).sum())} of "
                     f"{int(sure['used'].sum())} frames, tosses swapped as a whole (ok): "
                     f"{int((sure['swaps'] > 0.5 * sure['used']).sum())}")
        if "f_rel_err" in ok and ok["f_rel_err"].notna().any() and label == "estimated":
            rel = ok["f_rel_err"].abs()
            line += (f"; |f/f_true - 1| median {rel.median():.4f} max {rel.max():.4f}; "
                     f"95% interval covers {int(ok['f_covered'].sum())}/{len(ok)}")
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
