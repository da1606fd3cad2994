"""The measure stage's compiled kernels against independent references: bilinear sampling
against scipy, the sub-pixel pass on planar ramps (where bilinear interpolation is exact),
blob moments against numpy, grey levels against OpenCV, and the compiled run against the
same source run as Python."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy import ndimage

from coinvision.measure.levels import _class_means, _masked_hist, _mode
from coinvision.measure.marker import _blob_moments
from coinvision.measure.subpixel import edge_pass, sample_profiles

ROOT = Path(__file__).resolve().parents[1]


def test_bilinear_samples_match_scipy(rng):
    """Samples inside, on the border and far outside the image (border replicated) are
    scipy's order-1 spline with mode="nearest"; float32 greys of 0–255 through three
    lerps, each rounded once: |error| ≤ 3·2⁻²⁴·255 ≈ 5e-5."""
    img = (rng.random((30, 41)) * 255).astype(np.float32)
    pts = np.column_stack((rng.uniform(-3, 44, 400), rng.uniform(-3, 33, 400)))
    ang = rng.uniform(0, 2 * np.pi, 400)
    nrm = np.column_stack((np.cos(ang), np.sin(ang)))
    samples = np.float32([-2.5, -0.75, 0.0, 0.3, 1.0, 4.0])
    got = sample_profiles(img, pts, nrm, samples)
    p32, n32 = pts.astype(np.float32), nrm.astype(np.float32)
    u = p32[:, 0:1] + n32[:, 0:1] * samples
    v = p32[:, 1:2] + n32[:, 1:2] * samples
    ref = ndimage.map_coordinates(img.astype(np.float64), [v.ravel(), u.ravel()], order=1,
                                  mode="nearest").reshape(u.shape)
    assert np.abs(got - ref).max() < 1e-4
    # integer positions are the pixels themselves, exactly
    iu, iv = rng.integers(0, 41, 50), rng.integers(0, 30, 50)
    exact = sample_profiles(img, np.column_stack((iu, iv)), np.tile([1.0, 0.0], (50, 1)),
                            np.float32([0.0]))
    assert np.array_equal(exact[:, 0], img[iv, iu])


def _ramp_image(nu: float, nv: float, d: float, levels: list[tuple[float, float]],
                shape: tuple[int, int] = (64, 64)) -> np.ndarray:
    """Grey = piecewise-linear function of x = (p − centre)·n̂ through the (x, grey) knots."""
    vv, uu = np.mgrid[:shape[0], :shape[1]].astype(float)
    x = (uu - 32) * nu + (vv - 32) * nv - d
    xs, gs = zip(*levels, strict=True)
    return np.interp(x, xs, gs).astype(np.float32)


@pytest.mark.parametrize("angle_deg", [0.0, 17.0, 45.0, 100.0, 210.0, 333.0])
def test_edge_pass_on_a_planar_ramp_is_exact(rng, angle_deg):
    """Around the crossing the image is a plane (a ramp 4 px wide), which bilinear
    interpolation reproduces exactly, and so does linear interpolation between the profile's
    samples: the half-level crossing is the ramp's mid-line to float32 rounding (1e-4 px at
    coordinates ≈ 40 px). Fixed levels and the local outside level (sampled 3.5–4 px beyond
    points started 0–0.8 px outside the edge: their pixels all on the flat light side) give
    the same."""
    ang = math.radians(angle_deg)
    nu, nv = math.cos(ang), math.sin(ang)
    d = rng.uniform(-0.5, 0.5)
    img = _ramp_image(nu, nv, d, [(-2.0, 30.0), (2.0, 200.0)])
    t = np.linspace(-10, 10, 41)
    start = rng.uniform(0.0, 0.8, len(t))        # off the edge along the normal
    pts = np.column_stack((32 - t * nv + (d + start) * nu, 32 + t * nu + (d + start) * nv))
    nrm = np.tile([nu, nv], (len(pts), 1))
    for outside in (200.0, None):
        moved, keep = edge_pass(img, pts, nrm, 30.0, outside, half_width=2.5, step=0.5,
                                min_contrast=20.0)
        assert keep.all() and len(moved) == len(pts)
        x = (moved[:, 0] - 32) * nu + (moved[:, 1] - 32) * nv - d
        assert np.abs(x).max() < 1e-4
    # below the contrast floor nothing is kept
    moved, keep = edge_pass(img, pts, nrm, 30.0, 40.0, half_width=2.5, step=0.5,
                            min_contrast=20.0)
    assert len(moved) == 0 and not keep.any()


@pytest.mark.parametrize("band", [True, False])
@pytest.mark.parametrize("normal", [(1.0, 0.0), (0.0, -1.0)])
def test_edge_pass_local_inside_level(rng, band, normal):
    """The rim's pass with the level sampled inside each point: where a grey band (80) lies
    inside the edge, the half level is between the band and the light side (200), at the
    ramp's mid-line; where the inside is the black itself (10), between black and light,
    also at the mid-line. The edge is along an axis, so each sample reads two pixels 1 px
    apart: the ramp's 3 px hold the crossing's pixels, and points 0.5–1 px inside the edge
    put the inside samples (2 and 2.5 px deeper) and the outside ones (3.5–4 px out) on the
    flat sides, where the levels are exact; the crossing is then exact to float32 rounding."""
    nu, nv = normal
    inner_level = 80.0 if band else 10.0
    img = _ramp_image(nu, nv, 0.0, [(-1.5, inner_level), (1.5, 200.0)])
    t = np.linspace(-10, 10, 21)
    start = rng.uniform(-1.0, -0.5, len(t))
    pts = np.column_stack((32 - t * nv + start * nu, 32 + t * nu + start * nv))
    nrm = np.tile([nu, nv], (len(pts), 1))
    moved, keep = edge_pass(img, pts, nrm, None, None, half_width=2.5, step=0.5,
                            min_contrast=20.0, inside_offset=2.0, dark=10.0,
                            band_min_step=0.1)
    assert keep.all()
    x = (moved[:, 0] - 32) * nu + (moved[:, 1] - 32) * nv
    assert np.abs(x).max() < 1e-4
    # with the black level imposed, a band moves the half level (105) into the band's side
    moved0, _ = edge_pass(img, pts, nrm, 10.0, None, half_width=2.5, step=0.5,
                          min_contrast=20.0)
    x0 = (moved0[:, 0] - 32) * nu + (moved0[:, 1] - 32) * nv
    if band:   # 105 on the ramp 80 → 200 is at x = −1.5 + 3·25/120 = −0.875 (± the kink)
        assert np.all(x0 < -0.6)
    else:
        assert np.abs(x0).max() < 1e-4


def _blobs(rng):
    """Label images: labels scattered over the whole image (every box the image), and
    compact blobs, some touching the border, in a larger image (small separate boxes)."""
    scattered = rng.integers(0, 6, (37, 53)).astype(np.uint16)
    scattered[scattered == 4] = 0            # a label without pixels
    compact = np.zeros((90, 120), np.uint16)
    for k, (v, u, r) in enumerate([(5, 7, 4), (40, 60, 9), (80, 118, 6), (0, 100, 3)], 1):
        vv, uu = np.ogrid[:90, :120]
        blob = (vv - v) ** 2 + (uu - u) ** 2 <= r * r
        compact[blob & (rng.random((90, 120)) < 0.8)] = k
    return [scattered, compact]


@pytest.mark.parametrize("case", [0, 1])
def test_blob_moments_against_numpy(rng, case):
    """Per label: mean, population covariance, count and bounding box of its pixels
    (rtol 1e-12: sums of at most a few thousand integers' squares, exact to ~1e-15)."""
    labels = _blobs(rng)[case]
    out = np.zeros((6, 10))
    _blob_moments(labels, out)
    for k in range(1, 6):
        vv, uu = np.nonzero(labels == k)
        if not len(uu):
            assert np.all(out[k] == 0)
            continue
        cov = np.cov(np.vstack((uu, vv)).astype(float), bias=True)
        want = [uu.mean(), vv.mean(), cov[0, 0], cov[1, 1], cov[0, 1], len(uu),
                uu.min(), vv.min(), uu.max(), vv.max()]
        np.testing.assert_allclose(out[k], want, rtol=1e-12, atol=1e-12)


_SCRIPT = """
import json, numpy as np
from coinvision.measure import measure_frame
from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams
cam = CameraParams(width=160, height=120, scale_px_per_mm=120 / 3 / 30.6)
frames, _ = render_toss(TossParams(n_frames=6), cam,
                        RenderParams(noise_sigma=2.0, blur=0.1, marker=True), seed=3)
out = []
for f in frames[2:5]:
    m = measure_frame(f)
    out.append([None if e is None else list(e.ellipse.params) for e in (m.rim, m.inner,
                                                                        m.rim_mid)]
               + [m.marker_uv, sorted(m.flags)])
print(json.dumps(out))
"""


def test_compiled_kernels_equal_their_python_run():
    """NUMBA_DISABLE_JIT=1 runs the kernels' source as Python: the measurement is the same
    (float32 steps are numpy float32 scalars there; agreement to 1e-9 px)."""
    runs = []
    for jit_off in ("0", "1"):
        env = {**os.environ, "NUMBA_DISABLE_JIT": jit_off, "PYTHONPATH": str(ROOT)}
        res = subprocess.run([sys.executable, "-c", _SCRIPT], env=env, cwd=ROOT,
                             capture_output=True, text=True, timeout=300, check=True)
        runs.append(json.loads(res.stdout.strip().splitlines()[-1]))
    fast, slow = runs
    assert len(fast) == len(slow) == 3
    for a, b in zip(fast, slow, strict=True):
        assert a[-1] == b[-1]
        assert a[0] is not None
        for x, y in zip(a[:-1], b[:-1], strict=True):
            assert (x is None) == (y is None)
            if x is not None:
                np.testing.assert_allclose(x, y, rtol=0, atol=1e-9)


def test_grey_level_kernels_against_opencv(rng):
    """A crop's two class means are OpenCV's ``cv2.mean`` under the threshold's two masks
    (exactly: the same integer sums times the reciprocal count); the masked histogram is
    ``cv2.calcHist``'s; the mode is the highest bin's neighbourhood mean, by brute force."""
    img = rng.integers(0, 256, (60, 90)).astype(np.uint8)
    crop = img[5:50, 7:80]                              # a view, as the measurement's crops
    for thr in (0, 17, 128, 254, 255):
        _, dark_mask = cv2.threshold(crop, thr, 255, cv2.THRESH_BINARY_INV)
        dark, light = _class_means(crop, float(thr))
        assert dark == cv2.mean(crop, dark_mask)[0]
        assert light == cv2.mean(crop, cv2.bitwise_not(dark_mask))[0]
    mask = np.zeros(crop.shape, np.uint8)
    cv2.circle(mask, (36, 22), 15, 255, -1)
    hist = np.empty(256, np.float32)
    assert _masked_hist(crop, mask, hist) == cv2.countNonZero(mask)
    assert np.array_equal(hist, cv2.calcHist([crop], [0], mask, [256], [0, 256]).ravel())
    for lo, hi in ((0, 256), (40, 90), (200, 256), (90, 40)):
        got = _mode(hist, lo, hi)
        if hi <= lo:
            assert math.isnan(got)
            continue
        k = lo + int(np.argmax(hist[lo:hi]))
        bins = range(max(k - 8, 0), min(k + 9, 256))
        want = sum(hist[i] * i for i in bins) / sum(hist[i] for i in bins)
        assert got == pytest.approx(want, rel=1e-12)
