"""Study: real-looking scenes (issue 13): backdrops, shadow, hand, light, flicker, blur, defocus.

Usage::

    python pipelines/studies/scenes.py [--n 20] [--seed0 0] [--conditions all]
                                       [--size W H] [--coin-px MIN MAX]
                                       [--keep DIR] [--csv OUT.csv]
                                       [--frames-csv FRAMES.csv]

Each condition is rendered alone (and all of them combined) on ``--n`` seeded tosses with
:func:`coinvision.synth.scene.render_scene`: orthographic, by default 240×180 with the coin
48 px across (small, to be affordable on two shared cores; ``--size 320 240 --coin-px 60
120`` is accuracy.py's image and coin size), ψ ∈ [0.5, 1.57] (as accuracy.py), 32–44 rev/s,
60–75 frames of flight at 600–1000 fps, the coin drifting ≈ 2.2 diameters across the frame
(a static camera's background model needs the coin to move; a large coin drifts as far as
the image allows, at least 1.2 diameters), noise σ 0.5–2.5,
motion blur 0–0.2 of the frame interval, 2×2 anti-aliasing, the marker on half of the
tosses. The default pipeline runs on each; the study compares with the renderer's
truth.json (only the study reads it) and prints per condition:

- the folded ψ error (median, max), over the tosses whose ψ was estimated;
- the 95% interval's coverage;
- of the frames in flight, in the image and not edge-on (truth), the fraction used and the
  fraction measured (rim fitted);
- the flight window's error (frames, first and last) and whether ``end`` is right;
- the status (ok / uncertain / error) and the confusion table of |Δψ| > 0.01 rad against it.

``--frames-csv`` writes one row per target frame (in flight, in the image, not edge-on) with
its truth (``face``: heads / tails seen, ``hand``) against the pipeline's frames.csv
(``measured``, ``used``, ``heads_visible``, ``flags``, ``reason`` and ``why``, the reason in
a word: see :func:`reason_class`), and prints the rejected frames per condition and reason,
and the measured but unused ones per condition and face seen.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from coinvision.ingest.toss import open_toss
from coinvision.pipeline import analyse_toss, frames_rows, summary_dict
from coinvision.pipeline_config import load_pipeline
from coinvision.synth.camera import CameraParams
from coinvision.synth.footage import read_truth, toss_meta, write_toss
from coinvision.synth.render import RenderParams
from coinvision.synth.scene import SceneParams, render_scene
from coinvision.synth.simulate import TossParams

CONDITIONS = ("plain", "wood", "brick", "desk", "shadow", "hand", "side_light", "point_light",
              "gloss", "grey_disk", "flicker_vignetting", "long_exposure", "defocus",
              "combined")


def condition_params(cond: str, seed: int, *, size: tuple[int, int] = (240, 180),
                     coin_px: tuple[float, float] = (48.0, 48.0)
                     ) -> tuple[TossParams, CameraParams, RenderParams, SceneParams]:
    """One toss of the study's distribution under ``cond`` (seeded).

    ``size`` is the image (width, height), px; the coin's diameter is drawn uniformly in
    ``coin_px`` (px). The coin drifts 2.2 diameters across the frame, or as far as the image
    allows with a 10 px margin each side (at least 1.2 diameters).
    """
    rng = np.random.default_rng([seed, 13])
    fps = float(rng.uniform(600, 1000))
    n = int(rng.integers(60, 76))
    duration = n / fps
    d_px = float(coin_px[0]) if coin_px[0] == coin_px[1] else \
        float(np.random.default_rng([seed, 13, 1]).uniform(*coin_px))
    drift_d = max(1.2, min(2.2, (size[0] - d_px - 20.0) / d_px))
    drift = drift_d * 30.6 / duration
    toss = TossParams(psi=float(rng.uniform(0.5, 1.57)), rev_s=float(rng.uniform(32, 44)),
                      m_azimuth=float(rng.uniform(0, 2 * math.pi)),
                      spin0=float(rng.uniform(0, 2 * math.pi)), fps=fps, n_frames=n,
                      velocity_mm_s=(drift * (1 if rng.integers(2) else -1), 0.0, 0.0))
    camera = CameraParams(width=int(size[0]), height=int(size[1]), scale_px_per_mm=d_px / 30.6)
    render = RenderParams(marker=bool(rng.integers(2)), noise_sigma=float(rng.uniform(0.5, 2.5)),
                          supersample=2, blur=float(rng.uniform(0.0, 0.2)))
    light_ratio = float(rng.uniform(1.1, 1.3))
    light_angle = float(rng.uniform(0, 2 * math.pi))
    scene = SceneParams()
    if cond in ("wood", "brick", "desk"):
        scene = SceneParams(backdrop=cond)
    elif cond == "shadow":
        scene = SceneParams(shadow=float(rng.uniform(0.25, 0.45)))
    elif cond == "hand":
        scene = SceneParams(hold_frames=int(rng.integers(8, 16)),
                            catch_frames=int(rng.integers(8, 16)))
    elif cond == "side_light":
        scene = SceneParams(light="side", light_ratio=light_ratio, light_angle=light_angle)
    elif cond == "point_light":
        scene = SceneParams(light="point", light_ratio=light_ratio, light_angle=light_angle)
    elif cond == "gloss":
        scene = SceneParams(gloss=float(rng.uniform(40, 80)), light_angle=light_angle)
    elif cond == "grey_disk":
        render = replace(render, inner_grey=float(rng.uniform(120, 140)))
    elif cond == "flicker_vignetting":
        scene = SceneParams(flicker=float(rng.uniform(0.05, 0.15)), flicker_hz=100.0,
                            vignetting=float(rng.uniform(0.2, 0.4)))
    elif cond == "long_exposure":
        render = replace(render, blur=1.0)
    elif cond == "defocus":
        scene = SceneParams(defocus_px=float(rng.uniform(0.6, 1.2)))
    elif cond == "combined":
        scene = SceneParams(backdrop=str(rng.choice(["wood", "brick", "desk"])),
                            shadow=float(rng.uniform(0.25, 0.45)),
                            hold_frames=int(rng.integers(8, 16)),
                            catch_frames=int(rng.integers(8, 16)),
                            light=str(rng.choice(["side", "point"])), light_ratio=light_ratio,
                            light_angle=light_angle, gloss=float(rng.uniform(40, 80)),
                            flicker=float(rng.uniform(0.05, 0.15)),
                            vignetting=float(rng.uniform(0.2, 0.4)),
                            defocus_px=float(rng.uniform(0.4, 0.8)))
        render = replace(render, blur=float(rng.uniform(0.3, 0.6)))
    elif cond != "plain":
        raise ValueError(f"unknown condition {cond!r}")
    return toss, camera, render, scene


#: frames.csv reasons in a word (:func:`reason_class`), first match wins.
_REASONS = (("solidity", "solidity"), ("rms", " rms "), ("largest", "largest"),
            ("no rim edge", "rim edge not found"), ("fit failed", "fit failed"),
            ("no coin", "no dark"), ("border", "border"), ("not in flight", "outside the flight"))


def reason_class(reason: str, flags: str) -> str:
    """A frames.csv row's rejection in a word: ``solidity`` (the outline's solidity), ``rms``
    and ``largest`` (the rim's residual test), ``no rim edge``, ``fit failed``, ``no coin``,
    ``border``, ``not in flight``; ``ok`` for a measured frame; else the reason's start."""
    for word, pat in _REASONS:
        if pat in f" {reason} ":
            return word
    rejecting = {"no_coin", "touches_border", "occluded_or_poor_fit", "unreadable",
                 "not_in_flight"}
    if not rejecting & set(flags.split(";")):
        return "ok"
    return reason[:40]


def evaluate(toss_dir: Path, cond: str, seed: int,
             frame_rows: list[dict] | None = None) -> dict:
    """Run the default pipeline on one rendered toss and compare with its truth.json; with
    ``frame_rows``, append to it one row per target frame (``--frames-csv``)."""
    truth = read_truth(toss_dir / "truth.json")
    psi_true = float(truth["toss"]["psi"])
    t0 = time.perf_counter()
    analysis = analyse_toss(open_toss(toss_dir), load_pipeline("default"))
    wall = time.perf_counter() - t0
    s = summary_dict(analysis)
    row: dict = {"condition": cond, "seed": seed, "psi_true": psi_true, "status": s["status"],
                 "error": s["error"], "seconds": wall,
                 "segmentation": (s.get("segmentation") or {}).get("method")}
    frames = {int(r["frame"]): r for r in frames_rows(analysis)}
    target = [f["frame"] for f in truth["frames"]
              if f["in_flight"] and f["in_frame"] and f["visible_face"] != "edge"]
    row["frames_target"] = len(target)
    if frame_rows is not None:
        face = {f["frame"]: f for f in truth["frames"]}
        for k in target:
            r = frames[k]
            frame_rows.append({
                "condition": cond, "seed": seed, "frame": k, "face": face[k]["visible_face"],
                "hand": bool(face[k].get("hand", False)), "measured": bool(r["measured"]),
                "used": bool(r["used"]), "heads_visible": r["heads_visible"],
                "flags": r["flags"], "reason": r["reason"],
                "why": reason_class(str(r["reason"] or ""), str(r["flags"] or ""))})
    row["frac_used"] = float(np.mean([bool(frames[k]["used"]) for k in target])) if target \
        else math.nan
    row["frac_measured"] = float(np.mean([bool(frames[k]["measured"]) for k in target])) \
        if target else math.nan
    tf, fl = truth.get("flight"), s.get("flight")
    if tf is not None and fl is not None:
        row.update(d_first=fl["first_frame"] - tf["first_frame"],
                   d_last=fl["last_frame"] - tf["last_frame"],
                   end_ok=fl["end"] == tf["end"], end=fl["end"], end_true=tf["end"])
    if s["psi"] is not None:
        fold = min(psi_true, math.pi - psi_true)
        lo, hi = s["psi_ci95"]
        row.update(psi=s["psi"], err=abs(s["psi_folded"] - fold),
                   covered=bool(lo <= psi_true <= hi or lo <= math.pi - psi_true <= hi),
                   omega=s["omega_n_rev_s"], frames_used=s["frames_used"])
    return row


def summarise(df: pd.DataFrame) -> str:
    """The per-condition table and the confusion table, as text."""
    out = [f"{'condition':19s} {'n':>3s} {'ok':>3s} {'unc':>3s} {'err':>3s} {'med|dpsi|':>9s}"
           f" {'max|dpsi|':>9s} {'ok max':>8s} {'cover':>5s} {'used':>5s} {'meas':>5s}"
           f" {'win±1':>5s} {'end':>4s} {'bg':>3s}"]
    for cond, g in df.groupby("condition", sort=False):
        est = g[g["psi"].notna()] if "psi" in g else g.iloc[:0]
        ok = est[est["status"] == "ok"]
        win = ((g["d_first"].abs() <= 1) & (g["d_last"].abs() <= 1)).mean() \
            if "d_first" in g else math.nan
        out.append(
            f"{cond:19s} {len(g):3d} {int((g.status == 'ok').sum()):3d}"
            f" {int((g.status == 'uncertain').sum()):3d} {int((g.status == 'error').sum()):3d}"
            f" {est['err'].median():9.5f} {est['err'].max():9.5f}"
            f" {ok['err'].max() if len(ok) else math.nan:8.5f}"
            f" {est['covered'].mean():5.2f} {g['frac_used'].mean():5.2f}"
            f" {g['frac_measured'].mean():5.2f} {win:5.2f} {g['end_ok'].mean():4.2f}"
            f" {int((g.segmentation == 'background').sum()):3d}")
    est = df[df["psi"].notna()]
    bad = est["err"] > 0.01
    out.append("")
    out.append("confusion (tosses with psi):   ok  uncertain")
    for label, sel in (("|dpsi| <= 0.01", ~bad), ("|dpsi| >  0.01", bad)):
        e = est[sel]
        out.append(f"  {label:26s} {int((e.status == 'ok').sum()):4d} "
                   f"{int((e.status == 'uncertain').sum()):10d}")
    out.append(f"  not estimated (error): {int((df.status == 'error').sum())}")
    return "\n".join(out)


def summarise_frames(fr: pd.DataFrame) -> str:
    """The target frames not measured, per condition and reason (``why``), and those
    measured but not used, per condition and the face seen (truth) with the face the
    measurement read (``heads_visible``), as text."""
    out = ["target frames not measured (per condition and reason):"]
    lost = fr[~fr["measured"]]
    tab = lost.groupby(["condition", "why"], sort=False).size()
    out += [f"  {c:19s} {w:22s} {n:5d}" for (c, w), n in tab.items()]
    out.append("measured, not used (per condition, face seen, face read):")
    unused = fr[fr["measured"] & ~fr["used"]]
    read = unused["heads_visible"].map({True: "heads", False: "tails"}).fillna("unknown")
    tab = unused.assign(read=read).groupby(["condition", "face", "read"], sort=False).size()
    out += [f"  {c:19s} {f:6s} read {r:8s} {n:5d}" for (c, f, r), n in tab.items()]
    tot = fr.groupby("condition", sort=False).agg(frames=("frame", "size"),
                                                   measured=("measured", "mean"),
                                                   used=("used", "mean"))
    out.append(tot.to_string(float_format=lambda x: f"{x:.3f}"))
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=20, help="tosses per condition")
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--conditions", nargs="+", default=["all"], help="conditions or 'all'")
    ap.add_argument("--size", type=int, nargs=2, default=[240, 180], metavar=("W", "H"),
                    help="image size, px (accuracy.py renders 320 240)")
    ap.add_argument("--coin-px", type=float, nargs=2, default=[48.0, 48.0],
                    metavar=("MIN", "MAX"),
                    help="coin diameter range, px (accuracy.py draws 60 120)")
    ap.add_argument("--keep", type=Path, help="render into this folder and keep the tosses")
    ap.add_argument("--csv", type=Path, help="write the per-toss rows here")
    ap.add_argument("--frames-csv", type=Path,
                    help="write the target frames' rows here (truth against frames.csv)")
    args = ap.parse_args(argv)
    conds = CONDITIONS if args.conditions == ["all"] else tuple(args.conditions)
    root = args.keep or Path(tempfile.mkdtemp(prefix="coinvision-scenes-"))
    rows = []
    frame_rows: list[dict] | None = [] if args.frames_csv else None
    for cond in conds:
        for seed in range(args.seed0, args.seed0 + args.n):
            d = root / cond / f"toss{seed:03d}"
            if not (d / "truth.json").exists():
                toss, camera, render, scene = condition_params(
                    cond, seed, size=tuple(args.size), coin_px=tuple(args.coin_px))
                frames, truth = render_scene(toss, camera, render, scene, seed=seed)
                write_toss(d, frames, truth, toss_meta(truth))
            r = evaluate(d, cond, seed, frame_rows)
            rows.append(r)
            print(f"{cond}/{d.name}: {r['status']} err {r.get('err', math.nan):.5f} "
                  f"used {r['frac_used']:.2f} window {r.get('d_first')},{r.get('d_last')} "
                  f"{r.get('error') or ''}", file=sys.stderr, flush=True)
        if args.csv:
            pd.DataFrame(rows).to_csv(args.csv, index=False)
    df = pd.DataFrame(rows)
    if args.csv:
        df.to_csv(args.csv, index=False)
    print(summarise(df))
    if frame_rows is not None:
        fr = pd.DataFrame(frame_rows)
        fr.to_csv(args.frames_csv, index=False)
        print()
        print(summarise_frames(fr))
    return 0


if __name__ == "__main__":
    sys.exit(main())
