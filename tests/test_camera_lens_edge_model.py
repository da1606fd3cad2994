"""The edge model under a distorting lens (docs/camera.md, "The edge models and the lens").

The measure stage runs the painted disk's edge model in the frame's pixels, on the ellipse
fitted there to the (distorted) edge points, and undistorts the corrected points after. A
lens's image of an ellipse is not an ellipse, but its local shear is affine over a coin and
the fit takes the affine part up: checked here against an edge model drawn through the lens
itself — the ideal-image ellipse of the undistorted points, imaged through the barrel
study's lens by sampling each pixel's area and undistorting every sample (independent of the
ellipse pixel areas the edge model uses) — on the exact image of a disk through that lens.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from coinvision.camera.lens import Intrinsics
from coinvision.geometry.ellipse import Ellipse
from coinvision.measure.config import MeasureConfig
from coinvision.measure.inner import _edge_model_correction, _inner_method
from coinvision.measure.rim import _first_ellipse, _refine, largest_outline, moved_by_model

LENS = Intrinsics(732.0, 732.0, 255.5, 191.5, (-0.08, 0.0, 0.0, 0.0, 0.0))   # the barrel study's
CFG = MeasureConfig()
WHITE, DARK = 215.0, 45.0
def _sector_or_triangle(p: np.ndarray, q: np.ndarray) -> float:
    """Signed area of the triangle (0, p, q) ∩ the unit disk: the segment split where it
    crosses the circle, each piece a triangle (inside) or a circular sector (outside)."""
    d = q - p
    aa, bb, cc = d @ d, 2 * p @ d, p @ p - 1.0
    ts = [0.0, 1.0]
    disc = bb * bb - 4 * aa * cc
    if aa > 0 and disc > 0:
        ts += [t for t in ((-bb - disc ** 0.5) / (2 * aa), (-bb + disc ** 0.5) / (2 * aa))
               if 0.0 < t < 1.0]
    ts.sort()
    area = 0.0
    for t0, t1 in itertools.pairwise(ts):
        a, b = p + t0 * d, p + t1 * d
        cross, dot = a[0] * b[1] - a[1] * b[0], a @ b
        mid = 0.5 * (a + b)
        area += 0.5 * cross if mid @ mid <= 1.0 else 0.5 * np.arctan2(cross, dot)
    return area


def _through_lens(ideal: Ellipse, x0: int, y0: int, shape: tuple[int, int]) -> np.ndarray:
    """The disk's image through LENS (ROI at (x0, y0)): dark + (white − dark)·coverage, each
    pixel's coverage the exact area of its undistorted square (a quadrilateral: the lens's
    curvature over one pixel is ~1e-4 px) inside ``ideal``, over that quadrilateral's area,
    by polygon–disk clipping in the frame where ``ideal`` is the unit circle."""
    h, w = shape
    c, s = np.cos(ideal.theta), np.sin(ideal.theta)
    img = np.full(shape, DARK)
    vv, uu = np.mgrid[0:h, 0:w]
    centre_d = ideal.signed_distance(LENS.undistort(np.column_stack(
        (uu.ravel() + x0, vv.ravel() + y0)))).reshape(shape)
    img[centre_d < -1.5] = WHITE
    corners = np.array([(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)])
    for v, u in zip(*np.nonzero(np.abs(centre_d) <= 1.5)):
        quad = LENS.undistort(np.add(corners, (u + x0, v + y0))) - (ideal.cx, ideal.cy)
        quad = np.column_stack(((quad @ (c, s)) / ideal.a, (quad @ (-s, c)) / ideal.b))
        inside = sum(_sector_or_triangle(quad[k], quad[(k + 1) % 4]) for k in range(4))
        total = 0.5 * sum(quad[k, 0] * quad[(k + 1) % 4, 1] - quad[k, 1] * quad[(k + 1) % 4, 0]
                          for k in range(4))
        img[v, u] = DARK + (WHITE - DARK) * inside / total
    return img


def _measure(img: np.ndarray) -> np.ndarray:
    """The painted disk's pixel outline and sub-pixel points, as the measure stage finds them."""
    pix = largest_outline((img > DARK + CFG.inner_level * (WHITE - DARK)).view(np.uint8))
    assert pix is not None
    pts = _refine(img, pix, WHITE, DARK, CFG)
    assert pts is not None
    return pts


def _outline_error(points: np.ndarray, ideal: Ellipse, x0: int, y0: int) -> np.ndarray:
    """Signed distance (px, + outside) of ROI points from ``ideal``'s outline through LENS
    (a dense polyline of it)."""
    dense = LENS.distort(ideal.points(t=np.linspace(0, 2 * np.pi, 8000, endpoint=False)))
    d = np.sqrt(((points[:, None, :] + (x0, y0) - dense[None]) ** 2).sum(-1)).min(1)
    return d * np.sign(ideal.signed_distance(LENS.undistort(np.add(points, (x0, y0)))))


def test_through_lens_without_distortion_is_the_ellipse_pixel_areas():
    """The independent model's clipping, with no distortion, gives the edge model's own
    exact pixel areas (``ellipse_coverage``) to rounding."""
    global LENS
    from coinvision.measure.subpixel import ellipse_coverage

    lens, LENS = LENS, Intrinsics(732.0, 732.0, 255.5, 191.5, (0.0,) * 5)
    try:
        e = Ellipse(20.3, 19.7, 14.0, 3.0, 0.4)
        cov = (_through_lens(e, 0, 0, (41, 41)) - DARK) / (WHITE - DARK)
    finally:
        LENS = lens
    assert np.abs(cov - ellipse_coverage(e, (41, 41))).max() < 1e-12


@pytest.mark.parametrize(("a", "ratio", "where", "theta"), [
    (14.0, 0.1, (110.3, 180.6), 0.74),   # the study's disk near edge-on, the field's end (r 0.2)
    (14.0, 0.35, (405.2, 60.7), 1.50),   # a corner (r 0.27)
    (28.0, 0.2, (440.4, 350.1), 2.32),   # twice the size in the far corner (r 0.33)
])
def test_disk_edge_model_needs_no_lens(a, ratio, where, theta):
    """On the exact image of a disk through the barrel study's lens, the measure stage's
    edge model (the pixel-space ellipse's pixel areas) and one drawn through the lens give
    the same corrected points and the same b/a in the ideal image."""
    truth = Ellipse(where[0], where[1], a, a * ratio, theta)
    c = LENS.distort(np.array([[truth.cx, truth.cy]]))[0]
    half = a + 6.0
    x0, y0 = int(c[0] - half), int(c[1] - half)
    shape = (int(2 * half) + 1,) * 2
    pts = _measure(_through_lens(truth, x0, y0, shape))
    e = _first_ellipse(pts, _inner_method(CFG))
    # the measure stage's model: the pixel-space ellipse, as an ideal sensor takes it
    ours = _edge_model_correction(pts, e, shape, WHITE, DARK, CFG)
    assert ours is not None
    # the model drawn through the lens
    ideal = _first_ellipse(LENS.undistort(np.add(pts, (x0, y0))), _inner_method(CFG))
    model = _measure(_through_lens(ideal, x0, y0, shape))
    lens_drawn = moved_by_model(pts, model, _outline_error(model, ideal, x0, y0), e)

    def ratio_error(p: np.ndarray) -> float:
        f = _first_ellipse(LENS.undistort(np.add(p, (x0, y0))), _inner_method(CFG))
        return f.b / f.a - truth.b / truth.a

    err_ours = np.abs(_outline_error(ours, truth, x0, y0)).mean()
    err_lens = np.abs(_outline_error(lens_drawn, truth, x0, y0)).mean()
    # the lens-drawn model is not better by more than 0.002 px (a tenth of the model's
    # corrections; measured over 21 such disks: |difference| ≤ 0.0012 px, either sign)
    assert err_ours <= err_lens + 0.002, (err_ours, err_lens)
    # nor is b/a in the ideal image, to 2e-4 (0.01° of tilt 80° from face-on; measured ≤ 1e-4
    # while the correction itself moves b/a by up to 0.004)
    assert abs(ratio_error(ours) - ratio_error(lens_drawn)) <= 2e-4
    assert abs(ratio_error(ours) - ratio_error(pts)) > 5 * abs(
        ratio_error(ours) - ratio_error(lens_drawn))      # the model did move them
