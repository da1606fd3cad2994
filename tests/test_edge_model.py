"""The painted disk's edge-model correction (``MeasureConfig.edge_model_passes``).

The exact pixel coverage of an ellipse (:func:`ellipse_coverage`) against a fine
supersampling of it, and the correction on the renderer's (independent, ray-cast) footage of
a small coin near edge-on: the painted disk's b/a against truth.json's exact ellipse, with the
correction and without (issue 14: the barrel study's 56 px coin, whose thin disks came out
≈ 0.25° short in tilt).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coinvision.geometry.ellipse import Ellipse
from coinvision.measure import MeasureConfig, measure_frame
from coinvision.measure.subpixel import ellipse_coverage, silhouette_coverage
from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams


def _sampled_coverage(e: Ellipse, half: float, shape: tuple[int, int]) -> np.ndarray:
    """Each pixel's fraction inside the ellipse swept ±half along its minor axis, from 64 × 64
    samples of it (the region x²/a² + ((|y| − half)₊/b)² ≤ 1; error ≲ 1/64 of a pixel's area):
    the brute-force reference of the exact coverage."""
    o = (np.arange(64) + 0.5) / 64 - 0.5
    u = np.arange(shape[1])[None, :, None, None] + o[None, None, None, :]
    v = np.arange(shape[0])[:, None, None, None] + o[None, None, :, None]
    c, s = math.cos(e.theta), math.sin(e.theta)
    x, y = c * (u - e.cx) + s * (v - e.cy), -s * (u - e.cx) + c * (v - e.cy)
    yy = np.maximum(np.abs(y) - half, 0)
    return ((x / e.a) ** 2 + (yy / e.b) ** 2 <= 1).mean(axis=(2, 3))


def test_coverage_is_exact():
    e = Ellipse(20.3, 15.7, 14.0, 1.7, 0.4)
    cov = ellipse_coverage(e, (32, 40))
    # the whole ellipse: the areas sum to π·a·b (to rounding)
    assert cov.sum() == pytest.approx(math.pi * e.a * e.b, rel=1e-12)
    assert np.abs(cov - _sampled_coverage(e, 0.0, (32, 40))).max() < 1 / 64


def test_silhouette_coverage_is_exact():
    # the ellipse swept ±h along its minor axis: area π·a·b + 2h·2a
    e, h = Ellipse(24.6, 18.2, 14.0, 3.1, 2.2), 1.7
    cov = silhouette_coverage(e, h, (40, 48))
    assert cov.sum() == pytest.approx(math.pi * e.a * e.b + 4 * h * e.a, rel=1e-12)
    assert np.abs(cov - _sampled_coverage(e, h, (40, 48))).max() < 1 / 64


def test_coverage_bounding_box_is_whole():
    # only the pixels about the region are visited (issue 15); the rest are 0. Thin and tilted,
    # swept: the whole region inside a large image still sums to its area, and the image cut
    # at the region (its box clipped at every side) holds the same values to the bit
    e, h = Ellipse(30.4, 26.9, 17.0, 0.8, 1.1), 1.3
    big = silhouette_coverage(e, h, (60, 64))
    assert big.sum() == pytest.approx(math.pi * e.a * e.b + 4 * h * e.a, rel=1e-12)
    # the region spans u ∈ cx ± (√(a²cos²θ + b²sin²θ) + h·|sin θ|) ≈ [21.6, 39.2]; outside
    # it the exact areas are 0 up to their rounding (sectors cancelling: ≲ 1e-14)
    assert big[:, :21].max() < 1e-12 and big[:, 40:].max() < 1e-12
    assert big[:, 22:39].max(axis=0).min() > 0.1
    cut = Ellipse(e.cx - 25.0, e.cy - 20.0, e.a, e.b, e.theta)      # exact shifts
    small = silhouette_coverage(cut, h, (20, 10))
    np.testing.assert_array_equal(small, big[20:40, 25:35])


def test_signed_distances():   # the distances the edge models' errors are (Ellipse's)
    e = Ellipse(5.0, 3.0, 4.0, 1.0, 0.5)
    c, s = math.cos(0.5), math.sin(0.5)
    # points on the axes' ends moved along the normal by ±0.3
    pts = np.array([[5 + 4.3 * c, 3 + 4.3 * s], [5 - 0.7 * s, 3 + 0.7 * c]])
    np.testing.assert_allclose(e.signed_distance(pts), [0.3, -0.3], atol=1e-9)


@pytest.fixture(scope="module")
def steep_small_coin():
    # a 56 px coin (the barrel study's), turning slowly about an axis nearly in the image
    # plane: its heads frames show the painted disk 53-83° from face-on, its major axis 32°
    # from the rows (the bias of the uncorrected edge depends on that angle: largest near
    # 45°, small near 0° and 90°)
    cam = CameraParams(width=128, height=96, scale_px_per_mm=56 / 30.6)
    toss = TossParams(psi=1.52, n_frames=30, fps=600.0, rev_s=4.0,
                      m_azimuth=0.3 + math.pi / 4)
    return render_toss(toss, cam, RenderParams(noise_sigma=1.0, marker=True), seed=5)


def _disk_ratio_errors(frames, truth, cfg):
    err = []
    for img, tf in zip(frames, truth["frames"]):
        t = tf["inner"]
        if t is None or tf["visible_face"] != "heads" or not 60 <= math.degrees(
                math.acos(t["b"] / t["a"])) <= 85:
            continue
        m = measure_frame(img, cfg)
        if m.inner is None:
            continue
        e = m.inner.ellipse
        err.append(e.b / e.a - t["b"] / t["a"])
    return np.array(err)


def test_thin_disks_unbiased(steep_small_coin):
    frames, truth = steep_small_coin
    before = _disk_ratio_errors(frames, truth, MeasureConfig(edge_model_passes=0))
    after = _disk_ratio_errors(frames, truth, MeasureConfig())
    assert len(after) >= 8 and len(before) >= 8
    # without the correction the thin disks' b/a is high by ≈ 0.002 (≈ 0.1-0.3° short in
    # tilt), in every frame; the mean's noise is ≈ 3e-4 (the renderer's 36-sample pixels
    # and σ = 1, over 9 frames), and with the correction the mean is within ~2 of it of 0
    assert before.mean() > 0.0012 and (before > 0).all()
    assert abs(after.mean()) < 0.0008
    # what is left is the noise: per frame σ ≈ 3e-4·√9 ≈ 9e-4, so mean |error| ≈ 0.8σ ≈ 7e-4,
    # about 0.35 of the uncorrected ≈ 0.002; 0.6 leaves room for the nine frames' scatter
    assert np.abs(after).mean() < 0.6 * np.abs(before).mean()


def test_rim_model_below_its_size_limit():
    # the silhouette's model runs on outlines whose ellipse is below edge_model_rim_max_px
    # (its effect falls as ~1/a, its cost does not): an ideal thick-coin silhouette (dark on
    # light) at a = 20 px is moved by it, one at a = 45 px is measured as without it
    import cv2

    from coinvision.measure.rim import _refine_local_inside
    from coinvision.measure.subpixel import model_image

    cfg = MeasureConfig()
    for a, moved in ((20.0, True), (45.0, False)):
        e = Ellipse(a + 12.3, 0.4 * a + 12.6, a, 0.4 * a, 0.3)
        shape = (int(0.8 * a) + 26, int(2 * a) + 26)
        img = model_image(silhouette_coverage(e, 0.035 * a * math.sqrt(1 - 0.16), shape),
                          20.0, 200.0)
        mask = np.where(img < 110, np.uint8(255), np.uint8(0))
        cs, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        pix = max(cs, key=cv2.contourArea)[:, 0, :].astype(np.float64)
        with_model = _refine_local_inside(img, pix, 20.0, cfg, from_pixels=True)
        without = _refine_local_inside(img, pix, 20.0, cfg, from_pixels=True, model=False)
        assert with_model is not None and without is not None
        # "moved": the model's per-point shifts are ≈ 0.01-0.1 px; 1e-3 px is far below them
        # and far above float32 rounding of the points (≈ 1e-5 px at these coordinates)
        assert (np.abs(with_model - without).max() > 1e-3) == moved
