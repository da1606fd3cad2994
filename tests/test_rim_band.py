"""The rim's edge model with the lit rim band (``MeasureConfig.edge_model_rim_band``,
:func:`coinvision.measure.rim.rim_band`): on the renderer's (independent, ray-cast) footage
of the barrel study's 56 px coin 12–35° from face-on, where the band beside the dark face
is 1–2 px wide, the mid-plane ellipse's b/a against truth.json's exact one (docs/camera.md,
"The edge model")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coinvision.geometry.ellipse import Ellipse
from coinvision.measure import MeasureConfig, measure_frame
from coinvision.measure.rim import rim_band
from coinvision.measure.subpixel import model_image, silhouette_coverage
from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams

K = 2.15 / 30.6   # the half dollar's h/(2ρ)


@pytest.fixture(scope="module")
def near_face_on():
    # the barrel study's seed 6 motion (ψ 0.867, 36.4 rev/s at 600 fps), orthographic, the
    # coin 56 px across on a 128×96 frame
    cam = CameraParams(width=128, height=96, scale_px_per_mm=56 / 30.6)
    toss = TossParams(psi=0.8673, n_frames=64, fps=600.0, rev_s=36.43, m_azimuth=2.353,
                      spin0=6.2043)
    return render_toss(toss, cam, RenderParams(noise_sigma=1.5, marker=True,
                                               background="gradient"), seed=3)


def _ratio_errors(frames, truth, cfg):
    err = []
    for img, tf in zip(frames, truth["frames"]):
        if not 12 <= math.degrees(math.acos(abs(tf["cos_view"]))) <= 35:
            continue
        m = measure_frame(img, cfg)
        assert m.rim_mid is not None, tf["frame"]
        t, e = tf["rim"], m.rim_mid.ellipse
        err.append(e.b / e.a - t["b"] / t["a"])
    return np.array(err)


def test_band_bias_removed(near_face_on):
    frames, truth = near_face_on
    before = _ratio_errors(frames, truth, MeasureConfig(coin_thickness_ratio=2 * K,
                                                        edge_model_rim_band=False))
    after = _ratio_errors(frames, truth, MeasureConfig(coin_thickness_ratio=2 * K))
    assert len(before) == len(after) >= 10, len(after)
    # without the band the edge sits inside the outline on the band's side: b/a low by
    # ≈ 0.004 (0.5-1.5° of tilt at 12-35°) in every frame (measured: mean -0.0039, 12
    # frames); with it the mean is -0.000002. 0.001 is a quarter of the bias and ≈ 3 times
    # the noise of the mean (per frame ≈ 0.001 with σ = 1.5 on a 1-2 px band)
    assert before.mean() < -0.003 and (before < 0).all()
    assert abs(after.mean()) < 0.001
    # what is left is the per-frame noise: ≈ 0.001 against the 0.0039 bias, a ratio of
    # ≈ 0.26 (measured: 0.0039 -> 0.0011, 0.27); 0.4 leaves room for the noise's spread
    assert np.abs(after).mean() < 0.4 * np.abs(before).mean()


def test_band_level_read_from_an_exact_image():
    """On a model image with a band of known level (an ideal sensor's image, the face at
    30, a band at 110 on 200), the band's level and its side are read back exactly."""
    mid = Ellipse(40.3, 30.7, 28.0, 28.0 * math.cos(0.5), 0.4)
    half = K * mid.a * math.sin(0.5)
    shape = (62, 82)
    cov = silhouette_coverage(mid, half, shape)
    for sg in (1.0, -1.0):
        face = silhouette_coverage(Ellipse(mid.cx - sg * half * math.sin(0.4),
                                           mid.cy + sg * half * math.cos(0.4), mid.a, mid.b,
                                           0.4), 0.0, shape)
        img = model_image(cov, 30.0, 200.0, band=(face, np.full(shape, 110.0)))
        got = rim_band(img.astype(np.float64), mid, half, cov, 30.0, 200.0)
        assert got is not None
        np.testing.assert_array_equal(got[0], face)            # the side seen
        band = (cov - face) > 0.25
        # exact up to the image's 1/4096 rounding
        np.testing.assert_allclose(got[1][band], 110.0, atol=1e-2)
    # no band to read face-on (the crescent under a pixel wide): None
    flat = Ellipse(40.3, 30.7, 28.0, 27.99, 0.4)
    h0 = K * flat.a * math.sqrt(1 - (flat.b / flat.a) ** 2)
    c0 = silhouette_coverage(flat, h0, shape)
    assert rim_band(model_image(c0, 30.0, 200.0).astype(np.float64), flat, h0, c0, 30.0,
                    200.0) is None
