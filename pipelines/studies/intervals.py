"""Study: do the 95% ψ intervals cover the truth? (issue 16's acceptance)

Usage (from the repository's root)::

    python -m pipelines.studies.intervals [--n 40] [--n-persp 20] [--n-short 0] [--seed0 0]
                                          [--keep DIR] [--csv OUT.csv] [--figure OUT.png]
    python -m pipelines.studies.intervals --redraw OUT.csv --figure OUT.png

Two sets of renders through the whole default pipeline: ``--n`` tosses drawn exactly as the
accuracy study draws them (:func:`pipelines.studies.accuracy.random_toss`: orthographic,
ψ ∈ [0.5, 1.57], 32–44 rev/s, noise σ 0.5–3, coin 60–120 px, marker or not, blur), and
``--n-persp`` tosses with a pinhole camera (f 900–1800 px, focal length estimated), a camera
roll of up to ±20°, the principal point up to 15% of the field off centre and the coin's
track off the image centre. ``--n-short`` adds short clips: the accuracy study's draw cut to
0.06 s at 600–1000 fps (36–60 frames, 1.9–2.6 revolutions), where the pose-misfit term
rests on few revolutions. For each toss: the reported ψ's 95% interval, whether it covers
the truth (ψ or π − ψ, the folded angle), and the error in units of the interval's half
width. Only this study reads truth.json, never the pipeline. The intervals themselves hold
no constant tuned on renders (``coinvision.estimate.methods.pose_misfit``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd

from coinvision.ingest.toss import open_toss
from coinvision.pipeline import analyse_toss
from coinvision.pipeline_config import load_pipeline
from coinvision.synth.camera import CameraParams
from coinvision.synth.footage import toss_meta, write_toss
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams
from pipelines.studies.accuracy import random_toss

WIDTH, HEIGHT = 400, 300


def perspective_roll_toss(seed: int) -> tuple[TossParams, CameraParams, RenderParams]:
    """A pinhole camera with roll, an off-centre principal point and an off-centre track."""
    rng = np.random.default_rng(50_000 + seed)
    f = float(rng.uniform(900, 1800))
    distance = float(np.clip(f * 30.6 / rng.uniform(60, 100), 250, 600))
    fps = float(rng.uniform(500, 800))
    n = int(0.15 * fps)
    pp = (0.5 * (WIDTH - 1) + float(rng.uniform(-0.15, 0.15)) * WIDTH,
          0.5 * (HEIGHT - 1) + float(rng.uniform(-0.15, 0.15)) * HEIGHT)
    # the track's middle up to a quarter of the field from the image centre, crossing ~40%
    off_u, off_v = (float(rng.uniform(-0.25, 0.25)) * WIDTH * distance / f,
                    float(rng.uniform(-0.2, 0.2)) * HEIGHT * distance / f)
    vx = 0.4 * WIDTH * distance / f / (n / fps) * float(rng.choice([-1, 1]))
    toss = TossParams(psi=float(rng.uniform(0.5, 1.57)), rev_s=float(rng.uniform(32, 44)),
                      m_azimuth=float(rng.uniform(0, 2 * math.pi)),
                      spin0=float(rng.uniform(0, 2 * math.pi)), fps=fps, n_frames=n,
                      velocity_mm_s=(vx, 0.0, 0.0), apex_mm=(off_u, off_v, 0.0))
    camera = CameraParams(width=WIDTH, height=HEIGHT, projection="perspective", focal_px=f,
                          distance_mm=distance, principal_point=pp,
                          roll=math.radians(float(rng.uniform(-20, 20))))
    render = RenderParams(noise_sigma=float(rng.uniform(0.5, 3.0)), background="gradient",
                          marker=bool(rng.integers(2)), blur=float(rng.uniform(0.0, 0.2)))
    return toss, camera, render


def short_toss(seed: int) -> tuple[TossParams, CameraParams, RenderParams]:
    """The accuracy study's draw (:func:`random_toss`) cut to a 0.06 s clip at 600–1000 fps."""
    toss, camera, render = random_toss(seed)
    fps = float(np.random.default_rng(90_000 + seed).uniform(600, 1000))
    return replace(toss, fps=fps, n_frames=round(0.06 * fps)), camera, render


def evaluate(d: Path, kind: str) -> dict:
    """Run the default pipeline on one render and compare its interval with the truth."""
    truth = json.loads((d / "truth.json").read_text())
    psi = float(truth["toss"]["psi"])
    a = analyse_toss(open_toss(d), load_pipeline("default"))
    tt = truth["toss"]
    row: dict = {"toss": d.name, "kind": kind, "psi_true": psi, "frames": int(tt["n_frames"]),
                 "revolutions": float(tt["rev_s"]) * int(tt["n_frames"]) / float(tt["fps"])}
    est = a.estimate
    if est is None:
        row["error"] = a.error
        return row
    lo, hi = est.psi_ci95
    ref = psi if abs(est.psi - psi) <= abs(est.psi - (math.pi - psi)) else math.pi - psi
    half = 0.5 * (hi - lo)
    row.update(psi=est.psi, method=est.psi_method, lo=lo, hi=hi, half_width=half,
               status=a.status, uncertain="; ".join(a.uncertain),
               err=est.psi - ref, covered=bool(lo <= ref <= hi),
               z=(est.psi - ref) / (half / 1.959963984540054) if half > 0 else math.inf,
               camera=a.camera.model if a.camera is not None else "")
    return row


def _render(d: Path, spec: tuple[TossParams, CameraParams, RenderParams], seed: int,
            *, keep_f: bool) -> None:
    if (d / "truth.json").exists():
        return
    frames, truth = render_toss(*spec, seed=seed)
    meta = toss_meta(truth)
    if not keep_f:
        meta = replace(meta, focal_length_px=None)  # f is to be estimated
    write_toss(d, frames, truth, meta)


def figure(df: pd.DataFrame, out: Path) -> None:
    """|error| against the interval's half width, one point per toss, and the z histogram."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(9, 3.6))
    for kind, mk in (("accuracy", "o"), ("perspective", "s"), ("short", "^")):
        g = df[df["kind"] == kind]
        ax1.scatter(g["half_width"], g["err"].abs(), marker=mk, s=18, label=kind,
                    c=np.where(g["covered"], "tab:blue", "tab:red"))
    lo = float(min(df["half_width"].min(), df["err"].abs().replace(0, np.nan).min())) / 1.5
    hi = float(max(df["half_width"].max(), df["err"].abs().max())) * 1.5
    ax1.plot([lo, hi], [lo, hi], "k--", lw=0.8, label="|error| = half width")
    ax1.set(xscale="log", yscale="log", xlim=(lo, hi), ylim=(lo, hi),
            xlabel="95% half width (rad)", ylabel="|ψ̂ − ψ| (rad)  (red: not covered)")
    ax1.legend(fontsize=7)
    z = df["z"].clip(-6, 6)
    ax2.hist(z, bins=np.linspace(-6, 6, 25), color="0.6")
    ax2.axvline(-1.96, color="k", ls="--", lw=0.8)
    ax2.axvline(1.96, color="k", ls="--", lw=0.8)
    ax2.set(xlabel="error / standard error (clipped at ±6)", ylabel="tosses")
    fig.suptitle(f"95% intervals: {df['covered'].mean():.0%} of {len(df)} renders covered")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def _by_revolutions(ok: pd.DataFrame) -> str:
    """How the half width scales with the revolutions in the clip: a table by bands."""
    bands = pd.cut(ok["revolutions"], [0, 2.5, 3.5, 5, 7, np.inf],
                   labels=["< 2.5", "2.5-3.5", "3.5-5", "5-7", ">= 7"], right=False)
    lines = [f"{'revolutions':12s} {'tosses':>6s} {'frames':>6s} {'covered':>8s}"
             f" {'median half':>11s} {'median|err|':>11s}"]
    for band, g in ok.groupby(bands, observed=True):
        lines.append(f"{band!s:12s} {len(g):6d} {g['frames'].median():6.0f}"
                     f" {g['covered'].mean():8.1%} {g['half_width'].median():11.5f}"
                     f" {g['err'].abs().median():11.5f}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=40, help="renders drawn as the accuracy study's")
    ap.add_argument("--n-persp", type=int, default=20, help="perspective/roll/off-centre")
    ap.add_argument("--n-short", type=int, default=0, help="short clips (0.06 s)")
    ap.add_argument("--seed0", type=int, default=0)
    ap.add_argument("--keep", type=Path, help="render into this folder and keep the tosses")
    ap.add_argument("--csv", type=Path)
    ap.add_argument("--figure", type=Path)
    ap.add_argument("--redraw", type=Path, metavar="CSV",
                    help="only redraw --figure from a --csv this study wrote")
    args = ap.parse_args(argv)
    if args.redraw:
        df = pd.read_csv(args.redraw)
        figure(df[df["covered"].notna()].astype({"covered": bool}), args.figure)
        return 0
    root = args.keep or Path(tempfile.mkdtemp(prefix="coinvision-intervals-"))
    rows = []
    specs = [("accuracy", s, random_toss(s)) for s in range(args.seed0, args.seed0 + args.n)]
    specs += [("perspective", s, perspective_roll_toss(s))
              for s in range(args.seed0, args.seed0 + args.n_persp)]
    specs += [("short", s, short_toss(s)) for s in range(args.seed0, args.seed0 + args.n_short)]
    for kind, seed, spec in specs:
        d = root / f"{kind}{seed:03d}"
        _render(d, spec, seed, keep_f=kind != "perspective")
        rows.append(evaluate(d, kind))
        r = rows[-1]
        print(f"{d.name}: err {r.get('err', math.nan):+.5f}"
              f" half {r.get('half_width', math.nan):.5f}"
              f" {'covered' if r.get('covered') else 'NOT covered'} {r.get('error', '')}",
              file=sys.stderr)
    df = pd.DataFrame(rows)
    if args.csv:
        df.to_csv(args.csv, index=False)
    ok = df[df["covered"].notna()] if "covered" in df else df.iloc[:0]
    print(f"{'set':12s} {'tosses':>6s} {'failed':>6s} {'covered':>8s} {'median half':>11s}"
          f" {'median|err|':>11s} {'max|err|':>9s} {'ok':>4s} {'uncertain':>9s}")
    for kind, g in [*ok.groupby("kind", sort=False), ("all", ok)]:
        n_all = int((df["kind"] == kind).sum()) if kind != "all" else len(df)
        print(f"{kind:12s} {n_all:6d} {n_all - len(g):6d} {g['covered'].mean():8.1%}"
              f" {g['half_width'].median():11.5f} {g['err'].abs().median():11.5f}"
              f" {g['err'].abs().max():9.5f} {int((g['status'] == 'ok').sum()):4d}"
              f" {int((g['status'] == 'uncertain').sum()):9d}")
    if len(ok):
        print(_by_revolutions(ok))
    if args.figure and len(ok):
        figure(ok, args.figure)
    return 0


if __name__ == "__main__":
    sys.exit(main())
