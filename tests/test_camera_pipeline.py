"""The camera's intrinsics through the pipeline: undistorted edge points, given intrinsics."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from coinvision.ingest.frames import Frame
from coinvision.measure.frame import measure_frames
from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams

STUDIES = Path(__file__).resolve().parents[1] / "pipelines" / "studies"


def test_point_map_moves_the_fitted_points_not_the_tracking():
    frames, _ = render_toss(TossParams(n_frames=40),
                            CameraParams(), RenderParams(marker=True), seed=3)
    seq = [Frame(index=k, t=k / 600, image=im, source=f"f{k}")
           for k, im in enumerate(frames) if k >= 30]
    plain = measure_frames(seq)
    moved = measure_frames(seq, point_map=lambda p, k, name: np.add(p, (5.0, -3.0)))
    assert sum(m.rim is not None for m in plain) >= 5
    for a, b in zip(plain, moved):
        assert (a.rim is None) == (b.rim is None)
        if a.rim is None:
            continue
        # the same points shifted: the same fit shifted. The rim's fit is OpenCV's algebraic
        # fit, computed in float32: shifted points round differently, by ~2⁻²⁴·|u| ≈ 2e-5 px
        # at |u| ≈ 300 px (OpenCV 4.14 gave 1.9e-6 here, 5.x less); 1e-4 px is above that
        # rounding and far below any real error in moving the points (≳ 0.01 px)
        assert (b.rim.ellipse.cx - a.rim.ellipse.cx, b.rim.ellipse.cy - a.rim.ellipse.cy) == \
            pytest.approx((5.0, -3.0), abs=1e-4)
        assert b.rim.ellipse.a == pytest.approx(a.rim.ellipse.a, abs=1e-4)
        if a.marker_uv is not None:
            assert np.allclose(np.subtract(b.marker_uv, a.marker_uv), (5.0, -3.0))


@pytest.mark.slow
def test_barrel_distortion_with_and_without_calibration(tmp_path):
    sys.path.insert(0, str(STUDIES))
    try:
        import lens as study
    finally:
        sys.path.remove(str(STUDIES))
    rows = {r["run"]: r for r in study.run_toss(tmp_path, "barrel", 0)}
    given = rows["given"]
    # calibration given: as accurate as the undistorted render (0.15°), goal 0.2°
    assert given["normal_med_deg"] <= 0.2
    assert given["normal_med_deg"] <= rows["no_distortion"]["normal_med_deg"] + 0.03
    assert given["dpsi"] <= 0.002 and given["swaps"] == 0
    summary = json.loads((tmp_path / "barrel000_given" / "toss.json").read_text())
    assert summary["dist_coeffs"][0] == -0.08 and math.isclose(summary["camera_matrix"][0][0],
                                                               732.0)


def test_focal_jackknife_matches_block_means():
    """The refined f's jackknife (coinvision.camera.decide._jackknife_se) against an
    independent computation: with cost Σ (f − x_i)² the refit with block b left out is the
    mean of the other rows, so se² = (B − 1)/B Σ (m₋b − m̄)² in closed form. Tolerance: the
    1-D minimiser stops at 1e-4·f (0.01 px here), far below the se (≈ 0.5 px)."""
    from coinvision.camera.decide import _jackknife_se, _student_factor

    rng = np.random.default_rng(5)
    x = 100.0 + rng.normal(0.0, 1.0, 100) + np.repeat(rng.normal(0.0, 2.0, 10), 10)

    def cost_on(f, sel=None):
        xs = x if sel is None else x[sel]
        return float(np.sum((f - xs) ** 2)), len(xs)

    got = _jackknife_se(cost_on, len(x), float(x.mean()), 0.5, blocks=10, min_rows=8)
    loo = np.array([np.delete(x, np.s_[10 * b:10 * b + 10]).mean() for b in range(10)])
    want = math.sqrt(9 / 10 * np.sum((loo - loo.mean()) ** 2))
    assert got == pytest.approx(want, abs=0.02)
    # the blocks' shared offsets (σ = 2 per block of 10) are what the jackknife sees
    # (expected ≈ 0.64): the iid standard error of the mean (≈ 0.22) misses them
    assert got > 2.0 * x.std(ddof=1) / math.sqrt(len(x))
    assert _jackknife_se(cost_on, 3, 100.0, 0.5, blocks=10, min_rows=8) == 0.0
    # 9 degrees of freedom: t₀.₉₇₅ = 2.2622 (tables), z₀.₉₇₅ = 1.9600
    assert _student_factor(9) == pytest.approx(2.2622 / 1.9600, rel=1e-4)


@pytest.mark.slow
def test_close_camera_no_silent_face_swap(tmp_path):
    """Issue 14's close camera (lens.py close, seed 0): both faces painted, the heads marker
    never found (the heads face shows in 5 of 90 frames). The faces cannot be told apart, so
    the toss is uncertain, not an ok toss with heads and tails swapped; f within 3 %, its
    95 % interval covering the truth."""
    sys.path.insert(0, str(STUDIES))
    try:
        import lens as study
    finally:
        sys.path.remove(str(STUDIES))
    (row,) = study.run_toss(tmp_path, "close", 0)
    assert row["status"] == "uncertain" or row["swaps"] == 0
    assert abs(row["f_rel_err"]) <= 0.03 and row["f_covered"]
