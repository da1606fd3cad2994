"""Study: the paper's Tables 1–2 from footage.

Renders 27 tosses with the ψ values of the paper's Table 2 (natural conditions: 38 ± 3 rev/s,
100 frames at 600 fps, noise σ = 2, mild blur, the marker, random orientation of M̂), runs
``coinvision batch`` on them, and compares the batch's Table 1 (stem-and-leaf of p(ψ)) with
the one made from the true ψ values, leaf by leaf.

Usage::

    python pipelines/studies/paper_tables.py [--root DIR] [--frames 100] [--jobs 2]
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

from coinvision.cli import main as coinvision_main
from coinvision.physics.probability import p_same_side
from coinvision.report.tables import round_half_up, stem_and_leaf
from coinvision.synth.footage import toss_meta, write_toss
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams

TABLE2 = Path(__file__).resolve().parents[2] / "data" / "paper2007" / "table2_psi.csv"


def render_paper_tosses(root: Path, *, n_frames: int = 100, seed0: int = 2007) -> pd.DataFrame:
    """Render one toss per Table 2 value into ``root/tossNN``; return toss names and true ψ."""
    table = pd.read_csv(TABLE2)
    rows = []
    for k, psi in enumerate(table["psi"].to_numpy(float), start=1):
        name = f"toss{k:02d}"
        d = root / name
        rows.append({"toss": name, "psi_true": psi})
        if (d / "truth.json").exists():
            continue
        rng = np.random.default_rng(seed0 + k)
        toss = TossParams(psi=float(psi), rev_s=float(rng.uniform(35, 41)),
                          m_azimuth=float(rng.uniform(0, 2 * math.pi)),
                          spin0=float(rng.uniform(0, 2 * math.pi)), n_frames=n_frames)
        render = RenderParams(marker=True, noise_sigma=2.0, blur=0.15, background="gradient")
        frames, truth = render_toss(toss, render=render, seed=seed0 + k)
        write_toss(d, frames, truth, toss_meta(truth))
    return pd.DataFrame(rows)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--root", type=Path, help="render here (kept); default a temporary folder")
    ap.add_argument("--out", type=Path, help="batch output folder")
    ap.add_argument("--frames", type=int, default=100)
    ap.add_argument("--jobs", type=int, default=2)
    args = ap.parse_args(argv)
    root = args.root or Path(tempfile.mkdtemp(prefix="coinvision-paper-"))
    out = args.out or Path(tempfile.mkdtemp(prefix="coinvision-paper-out-"))
    truth = render_paper_tosses(root, n_frames=args.frames)
    t0 = time.perf_counter()
    code = coinvision_main(["batch", str(root), "--out", str(out), "--no-plots", "-q",
                            "--jobs", str(args.jobs)])
    wall = time.perf_counter() - t0
    rows = pd.read_csv(out / "tosses.csv").merge(truth, on="toss")
    folded_true = np.minimum(rows["psi_true"], np.pi - rows["psi_true"])
    rows["err"] = (rows["psi_folded"] - folded_true).abs()
    rows["p_true"] = p_same_side(rows["psi_true"].to_numpy())
    rows["p_leaf_true"] = round_half_up(rows["p_true"].to_numpy(), 3)
    rows["p_leaf"] = round_half_up(rows["p"].to_numpy(), 3)
    print(f"batch exit {code}, {wall:.1f} s for {len(rows)} tosses")
    print(f"|psi - truth| (folded): median {rows['err'].median():.5f}, max {rows['err'].max():.5f}")
    ours, theirs = stem_and_leaf(rows["p"].to_numpy()), stem_and_leaf(rows["p_true"].to_numpy())
    print(f"{'from footage':24s}  {'from the true psi':24s}")
    for a, b in zip(ours, theirs):
        print(f"{a:24s}  {b:24s}{'' if a == b else '   <- differs'}")
    diff = rows[rows["p_leaf"] != rows["p_leaf_true"]]
    for r in diff.itertuples():
        print(f"{r.toss}: psi {r.psi_true:.4f} -> {r.psi:.4f}; p {r.p_true:.5f} -> {r.p:.5f}"
              " (a different leaf)")
    return 0 if ours == theirs else 1


if __name__ == "__main__":
    sys.exit(main())
