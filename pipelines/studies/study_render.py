"""``coinvision study`` on rendered footage with known outcomes: throwers x tosses.

    python pipelines/studies/study_render.py [--throwers 3] [--tosses 8] [--frames 41:51]
        [--size 192x144] [--seed 17] [--out DIR]

Each toss is rendered by ``coinvision render --catch-time T`` with T = (frames - 1)/fps, so
the clip runs from the release (frame 0) to the catch; ψ, spin, frames and the start face
vary; toss.json carries thrower, start_face and landed_face (the exact motion's). Then
``coinvision study ROOT`` runs, and the script prints how the footage's start face and p
compare with the renders' truth.json (which the pipeline never reads), and how many tosses
came out ``ok``, ``uncertain`` (with the reasons, counted) or ``error``.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from coinvision.cli import main as cli
from coinvision.physics.probability import p_same_side

#: The kinds of reason an `uncertain` toss gives (coinvision.estimate.status), by a phrase.
REASONS = {"psi interval": "interval wider than the limit", "disagree": "estimates disagree",
           "spin": "spin implausible or aliased", "frames used": "too few frames",
           "painted disk": "face cannot be read", "heads and tails": "faces not told apart"}


def _reason_kind(error: str) -> str:
    """The kinds of reason in an ``uncertain`` toss's error text, joined by " + "."""
    kinds = [kind for phrase, kind in REASONS.items() if phrase in error]
    return " + ".join(kinds) or error


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--throwers", type=int, default=3)
    ap.add_argument("--tosses", type=int, default=8)
    ap.add_argument("--frames", default="41:51", help="frames drawn from LO:HI (HI excluded)")
    ap.add_argument("--size", default="192x144")
    ap.add_argument("--seed", type=int, default=17)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    lo, hi = (int(v) for v in args.frames.split(":"))
    rng = np.random.default_rng(args.seed)
    work = Path(tempfile.mkdtemp(prefix="study_render_"))
    root, out = work / "root", args.out or work / "out"
    truth = {}
    t0 = time.perf_counter()
    for t in range(args.throwers):
        thrower = f"thrower{t + 1}"
        for k in range(args.tosses):
            name = f"{thrower}_{k}"
            frames = int(rng.integers(lo, hi))
            a = ["render", str(root / name), "--psi", f"{rng.uniform(1.25, 1.55):.4f}",
                 "--rev-s", f"{rng.uniform(34, 42):.3f}", "--frames", str(frames),
                 "--catch-time", repr((frames - 1) / 600.0), "--size", args.size,
                 "--supersample", "2", "--seed", str(100 * t + k), "--thrower", thrower, "-q"]
            if k % 2:
                a.append("--tails-up")
            if cli(a) != 0:
                return 1
            truth[name] = json.loads((root / name / "truth.json").read_text())
    t_render = time.perf_counter() - t0
    rc = cli(["study", str(root), "--out", str(out), "-q"])
    t_study = time.perf_counter() - t0 - t_render
    study = json.loads((out / "study.json").read_text())
    rows = {r["toss"]: r for r in study["per_toss"]}
    match = sum(rows[n]["start_face_observed"] == tr["outcome"]["start_face"]
                for n, tr in truth.items())
    dp = [abs(rows[n]["p"] - p_same_side(tr["motion"]["psi"])) for n, tr in truth.items()
          if rows[n]["p"] is not None]
    pooled = study["pooled"]
    print(f"{len(truth)} tosses rendered in {t_render:.1f} s; coinvision study: exit {rc}, "
          f"{t_study:.1f} s")
    print(f"  start face from the footage = truth in {match} of {len(truth)} tosses "
          "(the release is frame 0 in every clip)")
    print(f"  |p - p(psi_truth)|: median {np.median(dp):.2e}, max {np.max(dp):.2e}")
    pp, ob = pooled["p_predicted"], pooled["same_side_observed"]
    print(f"  pooled predicted p {pp['mean']:.4f} [{pp['ci95'][0]:.4f}, {pp['ci95'][1]:.4f}]; "
          f"observed {ob['k']}/{ob['n']} = {ob['rate']:.3f} "
          f"[{ob['ci95'][0]:.3f}, {ob['ci95'][1]:.3f}]; test p = {study['test']['p_value']:.3g}")
    status = Counter(str(r.get("status")) for r in rows.values())
    print("  status: " + ", ".join(f"{k} {status[k]}" for k in ("ok", "uncertain", "error")))
    why = Counter(_reason_kind(str(r.get("reason") or "")) for r in study["excluded"]
                  if r.get("status") == "uncertain")
    for reason, k in why.most_common():
        print(f"    uncertain: {k} x {reason}")
    print(f"  outputs: {', '.join(sorted(p.name for p in out.glob('study*')))} in {out}")
    return 0 if rc == 0 and match == len(truth) else 1


if __name__ == "__main__":
    sys.exit(main())
