"""Per-frame measurement and the calibration check on the renderer's footage, against truth.

Renders: orthographic 320×240, coin 80 px across, noise σ = 2, mild motion blur; a flat coin
(thickness 0) for the exact rim comparison (truth's ``rim`` is the mid-plane circle's image),
the real US half dollar for the thick case, a close pinhole camera and non-square pixels for
the calibration check. The comparison is OpenCV's fitEllipse on the pixel-level findContours
outline of the same frames.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from coinvision.measure import MeasureConfig, check_calibration, measure_frame
from coinvision.physics.coin import US_HALF_DOLLAR, Coin
from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams

FLAT = Coin(thickness_mm=0.0)
H_RHO = US_HALF_DOLLAR.thickness_ratio
RENDER = RenderParams(noise_sigma=2.0, blur=0.1, marker=True)


def _render(coin=US_HALF_DOLLAR, camera=None, n=40, seed=3):
    toss = TossParams(n_frames=n, coin=coin, fps=600.0)
    return render_toss(toss, camera or CameraParams(), RENDER, seed=seed)


def _baseline(img):
    _, bi = cv2.threshold(img, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    cs, _ = cv2.findContours(bi, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    (cx, cy), (w, h), _ = cv2.fitEllipse(max(cs, key=cv2.contourArea))
    return cx, cy, min(w, h) / max(w, h)


def _errors(frames, truth, cfg, *, rim_key="rim", which="rim"):
    """Centre errors and b/a errors over frames with true b/a ≥ 0.15; the baseline's too."""
    out = {"c": [], "r": [], "base_c": [], "base_r": []}
    for img, tf in zip(frames, truth["frames"]):
        t = tf["inner"] if which == "inner" else tf["rim"]
        if t is None or t["b"] / t["a"] < 0.15 or not tf["in_frame"]:
            continue
        if which == "inner" and tf["visible_face"] != "heads":
            continue
        m = measure_frame(img, cfg)
        fit = getattr(m, rim_key) if which == "rim" else m.inner
        assert fit is not None, (tf["frame"], m.flags, m.reason)
        e = fit.ellipse
        out["c"].append(math.hypot(e.cx - t["cx"], e.cy - t["cy"]))
        out["r"].append(e.b / e.a - t["b"] / t["a"])
        if which == "rim":
            bx, by, br = _baseline(img)
            out["base_c"].append(math.hypot(bx - t["cx"], by - t["cy"]))
            out["base_r"].append(br - t["b"] / t["a"])
    return {k: np.array(v) for k, v in out.items()}


@pytest.fixture(scope="module")
def flat():
    return _render(coin=FLAT)


@pytest.fixture(scope="module")
def thick():
    return _render()


def test_flat_coin_rim_accuracy_vs_truth(flat):
    frames, truth = flat
    e = _errors(frames, truth, MeasureConfig(coin_thickness_ratio=0.0))
    assert len(e["c"]) >= 20
    assert np.median(e["c"]) <= 0.1
    assert np.median(np.abs(e["r"])) <= 0.002
    assert 2 * np.median(e["c"]) <= np.median(e["base_c"])
    assert 2 * np.median(np.abs(e["r"])) <= np.median(np.abs(e["base_r"]))


def test_flat_coin_inner_accuracy_vs_truth(flat):
    frames, truth = flat
    e = _errors(frames, truth, MeasureConfig(coin_thickness_ratio=0.0), which="inner")
    assert len(e["c"]) >= 10
    assert np.median(e["c"]) <= 0.1
    assert np.median(np.abs(e["r"])) <= 0.002


def test_thick_coin_midplane_rim_and_inner_vs_truth(thick):
    """Truth's rim is the mid-plane circle's image. The raw silhouette is wider by
    ≈ (h/2ρ)·sin β; ``rim_mid`` (thickness modelled) removes most of that. The painted disk,
    on the face, has no thickness bias and meets the flat-coin accuracy. (The shaded rim band,
    up to grey 110 against the half level 115, shifts the silhouette's edge on its near side:
    the thick rim's centre is good to ≈ 0.2 px only; see docs/frames-csv.md.)"""
    frames, truth = thick
    mid = _errors(frames, truth, MeasureConfig(), rim_key="rim_mid")
    sil = _errors(frames, truth, MeasureConfig())
    assert np.median(sil["r"]) > 0.01
    assert 5 * np.median(np.abs(mid["r"])) <= np.median(np.abs(sil["r"]))
    inner = _errors(frames, truth, MeasureConfig(), which="inner")
    assert len(inner["c"]) >= 10
    assert np.median(inner["c"]) <= 0.1
    assert np.median(np.abs(inner["r"])) <= 0.002


def test_calibration_passes_on_orthographic_renders(thick):
    frames, _ = thick
    ms = [measure_frame(img, MeasureConfig(), frame=i, t=i / 600) for i, img in
          enumerate(frames)]
    rep = check_calibration(ms, inner_disk_ratio=0.5, coin_thickness_ratio=H_RHO)
    assert rep.ok, rep.warnings
    assert rep.model == "orthographic"


def test_calibration_flags_close_perspective():
    cam = CameraParams(projection="perspective", distance_mm=150.0)
    frames, _ = _render(camera=cam, n=30)
    ms = [measure_frame(img, MeasureConfig(), frame=i, t=i / 600) for i, img in
          enumerate(frames)]
    rep = check_calibration(ms, coin_thickness_ratio=H_RHO)
    assert not rep.ok
    assert "perspective?" in rep.verdict


def test_calibration_flags_non_square_pixels():
    frames, _ = _render(camera=CameraParams(pixel_aspect=1.05), n=30)
    ms = [measure_frame(img, MeasureConfig(), frame=i, t=i / 600) for i, img in
          enumerate(frames)]
    rep = check_calibration(ms, coin_thickness_ratio=H_RHO)
    assert not rep.ok
    assert rep.model == "non-square pixels?"
    assert rep.figures["pixel_aspect"] == pytest.approx(1.05, abs=0.01)
