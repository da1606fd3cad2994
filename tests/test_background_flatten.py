"""The flattening against the background model, against independent computations: the gain
against numpy's median, the images against OpenCV's multiply and convertScaleAbs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from coinvision.measure.background import (
    BackgroundModel,
    _grey_median,
    changed_fraction,
    changed_fractions,
)

_STEP = 8


def _model(rng: np.random.Generator, h: int, w: int) -> BackgroundModel:
    bg = rng.integers(60, 250, (h, w)).astype(np.float32)
    return BackgroundModel(bg, float(np.median(bg)), (0,))


@pytest.mark.parametrize("shape", [(240, 320), (37, 53), (9, 9), (8, 17)])
def test_gain_is_numpys_median(shape):
    rng = np.random.default_rng(shape[0])
    model = _model(rng, *shape)
    for _ in range(20):
        g = rng.integers(0, 256, shape).astype(np.uint8)
        if rng.integers(2):          # many equal ratios: ties in the selection
            g[:] = rng.integers(0, 4) * 60
        grid = g[_STEP // 2::_STEP, _STEP // 2::_STEP].astype(np.float32)
        ratio = grid * (1.0 / model.image[_STEP // 2::_STEP, _STEP // 2::_STEP]).astype(
            np.float32)
        assert model.gain(g) == max(float(np.median(ratio)), 1e-3)
        assert model.gain(g.astype(np.float32)) == model.gain(g)


@pytest.mark.parametrize("dtype", [np.uint8, np.float32])
def test_flatten_is_opencvs_arithmetic(dtype):
    # OpenCV's multiply(frame, level/background, scale=1/gain) is (s·frame)·inv in float32
    # on images up to about 10^5 px (larger uint8 ones take another path, rounding
    # differently in the last bit), and convertScaleAbs rounds |x| half to even
    rng = np.random.default_rng(7)
    h, w = 120, 160
    model = _model(rng, h, w)
    inv = (np.float32(model.level) / np.maximum(model.image, 1.0)).astype(np.float32)
    for _ in range(10):
        g = rng.integers(0, 256, (h, w)).astype(dtype)
        if dtype == np.float32:
            g += rng.uniform(0, 1, (h, w)).astype(np.float32)
        scale = 1.0 / model.gain(g)
        ref = cv2.multiply(g, inv, scale=scale, dtype=cv2.CV_32F)
        g8, flat = model.flatten(g)
        assert np.array_equal(flat, ref) and np.array_equal(g8, cv2.convertScaleAbs(ref))
        u0, v0 = rng.integers(0, 80), rng.integers(0, 60)
        u1, v1 = u0 + rng.integers(1, 80), v0 + rng.integers(1, 60)
        wg8, wflat = model.flatten(g, window=(u0, v0, u1, v1))
        assert np.array_equal(wflat[v0:v1, u0:u1], ref[v0:v1, u0:u1])
        assert np.array_equal(wg8[v0:v1, u0:u1], g8[v0:v1, u0:u1])
    # rounding half to even and saturation, on exact halves and out-of-range values: the
    # gain grid's pixels (row 4, every 8th column) 100, as the background, at level
    # 100, so that the gain is 1 and the flattened image the frame itself
    x = np.concatenate([np.arange(-3.0, 300.0, 0.5), rng.uniform(-400, 400, 2000)])
    model1 = BackgroundModel(np.full((9, x.size), 100.0, np.float32), 100.0, (0,))
    g = np.tile(x.astype(np.float32), (9, 1))
    g[_STEP // 2, _STEP // 2::_STEP] = 100.0
    g8, flat = model1.flatten(g)
    assert model1.gain(g) == 1.0 and np.array_equal(flat, g)
    assert np.array_equal(g8, cv2.convertScaleAbs(g))
    tiny = BackgroundModel(np.full((3, 3), 100.0, np.float32), 100.0, (0,))  # no gain grid
    t8, tf = tiny.flatten(np.full((3, 3), 50, np.uint8))
    assert np.isnan(tiny.gain(np.zeros((3, 3), np.uint8))) and np.isnan(tf).all()
    assert not t8.any()
    with pytest.raises(ValueError, match="shape"):
        model.flatten(np.zeros((h + 1, w), np.uint8))


def test_grey_median_and_changed_fractions():
    rng = np.random.default_rng(3)
    for _ in range(200):
        a = rng.integers(rng.integers(0, 128), 256, tuple(rng.integers(1, 40, 2)))
        a = a.astype(np.float32)
        assert _grey_median(a) == float(np.median(a))
    b = rng.uniform(0, 255, (20, 20)).astype(np.float32)      # not whole grey levels
    assert _grey_median(b) == float(np.median(b))
    model = _model(rng, 96, 128)
    images = [np.clip(model.image * f, 0, 255).astype(np.uint8) for f in (0.7, 1.0, 1.4)]
    images[1][10:60, 20:90] = 20                                 # a dark object
    got = changed_fractions(model, images)
    for im, c in zip(images, got):
        s = _STEP
        gr = im[s // 2::s, s // 2::s].astype(np.float32)
        bb = model.image[s // 2::s, s // 2::s] * np.float32(model.gain(im))
        d = np.abs(gr - bb)
        assert c == float(np.mean((d > np.float32(0.12) * bb) & (d > 10.0)))
        assert changed_fraction(model, im) == c
    assert got[1] > 0.2 and got[0] < 0.05
