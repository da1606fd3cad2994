"""``coinvision study ROOT`` end to end: rendered footage with outcomes, and bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from coinvision.cli import main

FIGURES = ("study_forest.png", "study_psi.png", "study_p_curve.png", "study_calibration.png")


def _render(root, name, *, psi, rev_s, frames, thrower, tails, seed):
    # fps 600 and catch time (frames - 1)/600: the clip runs from the release to the catch
    catch = (frames - 1) / 600.0
    args = ["render", str(root / name), "--psi", f"{psi:.4f}", "--rev-s", f"{rev_s:.3f}",
            "--frames", str(frames), "--catch-time", repr(catch), "--size", "192x144",
            "--supersample", "2", "--seed", str(seed), "--thrower", thrower, "-q"]
    if tails:
        args.append("--tails-up")
    assert main(args) == 0


@pytest.mark.slow
def test_study_rendered_three_throwers(tmp_path, capsys):
    root, out = tmp_path / "root", tmp_path / "out"
    rng = np.random.default_rng(17)
    truth = {}
    for t, thrower in enumerate(("ann", "bob", "cy")):
        for k in range(8):
            name = f"{thrower}{k}"
            _render(root, name, psi=rng.uniform(1.25, 1.55), rev_s=rng.uniform(34, 42),
                    frames=int(rng.integers(41, 51)), thrower=thrower, tails=bool(k % 2),
                    seed=10 * t + k)
            truth[name] = json.loads((root / name / "truth.json").read_text())
    assert main(["study", str(root), "--out", str(out), "-q"]) == 0
    study = json.loads((out / "study.json").read_text())
    for f in ("study.html", "tosses.csv", *FIGURES):
        assert (out / f).stat().st_size > 0, f
    assert study["figures"] == list(FIGURES)
    # a toss whose ψ interval is too wide to trust (status `uncertain`) gives no prediction,
    # but it is listed with its reason, and its outcome still counts as observed
    counts = study["tosses"]
    excluded = {e["toss"]: e for e in study["excluded"]}
    assert counts["total"] == counts["with_outcome"] == 24
    # at least half predicted: on these ~3-revolution clips the intervals are conservative
    # (README, rendered study: 6–9 of 24 uncertain for their width alone, by library version)
    assert counts["predicted"] == counts["both"] == 24 - len(excluded) >= 12
    assert counts["excluded"] == len(excluded)
    assert all(e["status"] == "uncertain" and e["reason"] for e in excluded.values())
    rows = {r["toss"]: r for r in study["per_toss"]}
    for name, tr in truth.items():
        # the release is the clip's frame 0 in every toss: the face read from the footage
        # is the truth's start face
        assert rows[name]["start_face_observed"] == tr["outcome"]["start_face"], name
        assert rows[name]["same_side"] == float(tr["outcome"]["same_side"])
    k = sum(tr["outcome"]["same_side"] for tr in truth.values())
    assert study["pooled"]["same_side_observed"]["k"] == k
    assert [t["n"] for t in study["throwers"]] == [8, 8, 8]
    # the footage's p against the truth's p(psi): |dp/dpsi| < 0.25 on [1.25, 1.55] and psi
    # is within ~0.008 rad on these 41-50-frame renders, so p is within 2e-3
    from coinvision.physics.probability import p_same_side

    p_truth = np.mean([p_same_side(tr["motion"]["psi"]) for name, tr in truth.items()
                       if name not in excluded])
    assert study["pooled"]["p_predicted"]["mean"] == pytest.approx(p_truth, abs=2e-3)
    assert study["test"]["n"] == counts["both"]
    assert study["between_thrower_sd"]["predicted"] is not None
    # a second run reuses the batch's toss folders (ok and uncertain alike)
    assert main(["study", str(root), "--out", str(out), "--no-plots", "-q"]) == 0
    again = json.loads((out / "study.json").read_text())
    assert again["batch"]["reused"] == 24 and again["figures"] == []
    assert again["pooled"] == study["pooled"]


def _blank_toss(folder, meta, n=6):
    import cv2

    folder.mkdir(parents=True)
    for i in range(n):
        cv2.imwrite(str(folder / f"frame_{i:04d}.png"), np.full((48, 64), 200, np.uint8))
    (folder / "toss.json").write_text(json.dumps({"fps": 600, **meta}))


def test_study_no_ok_tosses(tmp_path, capsys):
    root, out = tmp_path / "root", tmp_path / "out"
    _blank_toss(root / "a", {"thrower": "ann", "start_face": "heads", "landed_face": "heads"})
    _blank_toss(root / "b", {"thrower": "bob", "start_face": "heads", "landed_face": "tails"})
    _blank_toss(root / "c", {"thrower": "bob"})
    rc = main(["study", str(root), "--out", str(out), "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 1
    assert f"{root}: no toss could be analysed (3 found)" in err
    assert "Traceback" not in err
    study = json.loads((out / "study.json").read_text())
    assert study["pooled"]["p_predicted"] is None
    assert {x["toss"] for x in study["excluded"]} == {"a", "b", "c"}
    # outcomes are computed from what was recorded, analysed or not
    assert study["pooled"]["same_side_observed"]["k"] == 1
    assert study["pooled"]["same_side_observed"]["n"] == 2
    assert (out / "study.html").exists()


def test_study_bad_toss_json_is_one_line(tmp_path, capsys):
    root = tmp_path / "root"
    _blank_toss(root / "a", {"start_face": "up"})
    rc = main(["study", str(root), "--out", str(tmp_path / "out"), "--no-plots"])
    err = capsys.readouterr().err
    assert rc == 1  # the toss is an error row; the study says why
    study = json.loads((tmp_path / "out" / "study.json").read_text())
    reason = study["excluded"][0]["reason"]
    assert "toss.json: start_face must be 'heads' or 'tails', got 'up'" in reason
    assert "Traceback" not in err
    assert main(["study", str(tmp_path / "missing")]) == 2
