"""The static camera's background model (coinvision.measure.background) and its use."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coinvision.measure.background import (
    _bright_stack,
    _good_outline,
    bright_rank,
    choose_segmentation,
    estimate_background,
    sample_indices,
)
from coinvision.measure.config import MeasureConfig
from coinvision.measure.frame import measure_frame
from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams
from coinvision.synth.scene import SceneParams, make_backdrop, render_scene
from coinvision.synth.simulate import TossParams


@pytest.mark.parametrize("k", [5, 6, 11, 12])
def test_bright_stack_is_the_kth_brightest(k):
    rng = np.random.default_rng(k)
    stack = [rng.integers(0, 256, (7, 9), dtype=np.uint8) for _ in range(k)]
    r = bright_rank(k)
    assert r == math.ceil(k / 3)
    expect = np.sort(np.stack(stack), axis=0)[k - r]      # numpy's sort, independent
    before = [s.copy() for s in stack]
    assert np.array_equal(_bright_stack(stack), expect)
    assert all(np.array_equal(s, b) for s, b in zip(stack, before))   # inputs kept


def test_background_of_a_large_coin_that_moves_little():
    # a dark disk 60 px across moving 5 px a frame (55 px over the clip): pixel (60, 120) is
    # covered in 8 of the 12 frames, so the median is the coin; the backdrop, seen in the
    # other 4 (a third), must be the model's
    bg = make_backdrop("wood", 120, 200, np.random.default_rng(0), scale_px=30)
    vv, uu = np.mgrid[0:120, 0:200]
    frames = []
    for k in range(12):
        img = bg.copy()
        img[np.hypot(uu - (72 + 5 * k), vv - 60) < 30] = 30.0
        frames.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    covered = np.mean([f[60, 120] == 30 for f in frames])
    assert covered == pytest.approx(8 / 12)
    assert abs(float(np.median(np.stack(frames), axis=0)[60, 120]) - 30) < 1   # median: coin
    model = estimate_background(frames, list(range(12)))
    assert abs(model.image[60, 120] - bg[60, 120]) < 1.0          # quantisation: ±0.5 grey
    assert choose_segmentation(_Frames(frames), MeasureConfig()).method == "background"


def test_good_outline_tolerates_a_thick_coin_seen_large():
    # under the cap a large thick coin's outline is its dark face and the part of its band
    # left dark: here the face ellipse (a = 60 px, b/a = 0.3) and, on one half, the band of a
    # coin h = 0.14 a thick (8.4 px); off an ellipse by 1-2.5 px RMS, under a cap it is still
    # a coin; the threshold's own test (no cap) stays at 1 px
    cfg = MeasureConfig()
    vv, uu = np.mgrid[0:240, 0:320]
    a, b, h = 60.0, 18.0, cfg.coin_thickness_ratio * 60.0
    img = np.full((240, 320), 200, np.uint8)
    img[((uu - 160) / a) ** 2 + ((vv - 120) / b) ** 2 < 1] = 30
    for dv in np.linspace(0, h, 9):
        img[(((uu - 160) / a) ** 2 + ((vv - 120 - dv) / b) ** 2 < 1) & (uu > 160)] = 30
    got = _good_outline(img, cfg, 100)
    assert got is not None and abs(got[2] - a) < 2.0
    assert _good_outline(img, cfg) is None
    blob = np.full((240, 320), 200, np.uint8)       # a non-elliptical dark blob: not a coin
    blob[100:140, 100:220] = 30
    blob[60:180, 140:180] = 30
    assert _good_outline(blob, cfg, 100) is None


def test_sample_indices_spread_over_the_clip():
    assert sample_indices(5, 12) == [0, 1, 2, 3, 4]
    idx = sample_indices(1000, 12)
    assert len(idx) == 12 and idx[0] == 0 and idx[-1] == 999


class _Frames:
    """A minimal indexable clip: ``len`` and ``[i].image``."""

    def __init__(self, images):
        self.images = images

    def __len__(self):
        return len(self.images)

    def __getitem__(self, i):
        return type("F", (), {"image": self.images[i]})()


def _textured_clip(n=12, flicker=0.0):
    """A dark disk crossing a wood backdrop, with a global gain per frame."""
    bg = make_backdrop("wood", 120, 200, np.random.default_rng(0), scale_px=30)
    vv, uu = np.mgrid[0:120, 0:200]
    out = []
    for k in range(n):
        img = bg.copy()
        img[np.hypot(uu - (20 + 14 * k), vv - 60) < 12] = 30.0
        img *= 1.0 + flicker * math.sin(1.3 * k)
        out.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    return bg, out


def test_background_recovered_under_flicker():
    bg, frames = _textured_clip(flicker=0.1)
    model = estimate_background(frames, list(range(len(frames))))
    # the background is of gain-corrected frames: the backdrop up to one global factor
    scale = float(np.median(model.image / bg))
    assert np.median(np.abs(model.image / scale - bg)) < 1.0       # quantisation: ±0.5 grey
    # flattened: the backdrop is flat at the model's level, the disk stays dark
    flat8, _ = model.flatten(frames[5])
    disk = np.hypot(*np.mgrid[-60:60, -90:110]) < 8
    assert np.std(flat8[~np.roll(disk, 0)][:2000]) < 4.0
    assert flat8[60, 90] < 0.4 * model.level


def test_choose_segmentation_textured_plain_and_moving_camera():
    cfg = MeasureConfig()
    _, frames = _textured_clip()
    ch = choose_segmentation(_Frames(frames), cfg)
    assert ch.method == "background" and ch.model is not None and ch.warning is None
    vv, uu = np.mgrid[0:120, 0:200]
    plain = []
    for k in range(12):
        f = np.full((120, 200), 200, np.uint8)
        f[np.hypot(uu - (20 + 14 * k), vv - 60) < 12] = 30
        plain.append(f)
    assert choose_segmentation(_Frames(plain), cfg).method == "threshold"
    wide = make_backdrop("wood", 120, 600, np.random.default_rng(1), scale_px=30)
    moving = [np.clip(wide[:, 30 * k:30 * k + 200], 0, 255).astype(np.uint8)
              for k in range(12)]      # the camera pans 30 px a frame
    ch = choose_segmentation(_Frames(moving), cfg)
    assert ch.method == "threshold" and "moving camera" in ch.warning
    assert choose_segmentation(_Frames(frames), MeasureConfig(background="off")).model is None


def test_rim_on_wood_with_the_model_as_on_a_plain_wall():
    toss = TossParams(n_frames=40, fps=600.0, velocity_mm_s=(1600.0, 0.0, 0.0))
    camera = CameraParams(width=240, height=180, scale_px_per_mm=60.0 / 30.6)
    rp = RenderParams(supersample=3, noise_sigma=1.0)
    wood, truth = render_scene(toss, camera, rp, SceneParams(backdrop="wood", shadow=0.3),
                               seed=5)
    plain, _ = render_scene(toss, camera, rp, SceneParams(), seed=5)
    ch = choose_segmentation(_Frames(wood), MeasureConfig())
    assert ch.method == "background"
    diffs = []
    for k in range(0, 40, 4):
        if truth["frames"][k]["rim"]["b"] / truth["frames"][k]["rim"]["a"] < 0.4:
            continue
        m = measure_frame(wood[k], background=ch.model)
        ref = measure_frame(plain[k])           # the threshold path on the plain wall
        if m.rim_mid is not None and ref.rim_mid is not None:
            e, r = m.rim_mid.ellipse, ref.rim_mid.ellipse
            diffs.append(max(abs(e.cx - r.cx), abs(e.cy - r.cy), abs(e.b / e.a - r.b / r.a) * e.a))
    # most such frames measured, and as on the plain wall to a tenth of a pixel: the grain
    # and the shadow under the rim move a few half-level crossings, which the fit averages
    # (measured: median 0.05 px; the rejected-frame retry below half the level adds ~0.05)
    assert len(diffs) >= 4
    assert float(np.median(diffs)) < 0.1


def _coin_over_dark_object(desk: np.ndarray | None = None):
    """A coin (64 px across) crossing a dark round object (grey 35, r = 22 px: nearly the
    coin's black) on a 190 desk (or on ``desk``, 160 × 240 greys), with its truth. The
    renderer is linear in the backdrop, so two noise-free renders on flat greys 200 and 100
    give each pixel's coverage by the coin (1 − α) = (A − B)/100, and
    A − 200·(1 − α) + (1 − α)·desk is the coin on the desk."""
    import cv2

    toss = TossParams(n_frames=30, fps=500.0, velocity_mm_s=(1500.0, 0.0, 0.0), psi=1.0,
                      rev_s=38.0)
    camera = CameraParams(width=240, height=160, scale_px_per_mm=64.0 / 30.6)
    a, truth = render_scene(toss, camera, RenderParams(supersample=2, noise_sigma=0.0,
                                                       background_grey=200.0), seed=3)
    b, _ = render_scene(toss, camera, RenderParams(supersample=2, noise_sigma=0.0,
                                                   background_grey=100.0), seed=3)
    vv, uu = np.mgrid[0:160, 0:240]
    if desk is None:
        desk = cv2.GaussianBlur(np.where(np.hypot(uu - 118, vv - 74) < 22, 35.0, 190.0),
                                (0, 0), 0.7)
    rng = np.random.default_rng(0)
    frames = []
    for fa, fb in zip(a, b):
        fa, fb = fa.astype(float), fb.astype(float)
        behind = (fa - fb) / 100.0
        img = fa - 200.0 * behind + behind * desk + rng.normal(0.0, 1.0, desk.shape)
        frames.append(np.clip(np.rint(img), 0, 255).astype(np.uint8))
    return frames, truth


def _with_and_without(desk: np.ndarray, **off: object):
    """The coin of :func:`_coin_over_dark_object` over ``desk``, measured against its
    background model with the default configuration and with ``off`` changed:
    ``(measured, measured with off, truth, model)``."""
    from types import SimpleNamespace

    from coinvision.measure.frame import measure_frames

    frames, truth = _coin_over_dark_object(desk)
    idx = sample_indices(len(frames), 12)
    model = estimate_background([frames[i] for i in idx], idx)
    clip = [SimpleNamespace(index=k, t=k / 500.0, image=f) for k, f in enumerate(frames)]
    return (measure_frames(clip, MeasureConfig(), background=model),
            measure_frames(clip, MeasureConfig(**off), background=model), truth, model)


def test_coin_crossing_a_dark_object_is_measured_from_its_seen_edge():
    from types import SimpleNamespace

    from coinvision.measure.frame import measure_frames

    frames, truth = _coin_over_dark_object()
    idx = sample_indices(len(frames), 12)
    model = estimate_background([frames[i] for i in idx], idx)
    clip = [SimpleNamespace(index=k, t=k / 500.0, image=f) for k, f in enumerate(frames)]
    got = measure_frames(clip, MeasureConfig(), background=model)
    off = measure_frames(clip, MeasureConfig(unseen_level=0.0, clutter_level=0.0), background=model)
    partial = [m for m in got if m.reason.startswith("rim seen over")]
    # the coin's rim crosses the object in frames 9-19 (truth); in front of it the coin's
    # black over the object's flattens to near the backdrop's level: the outline has a bite
    # (solidity 0.4-0.76) or follows the object, and without the pass every one of them
    # is rejected. At least 7 of those 11 (10 on this seeded render: a floor with room for
    # a frame or three whose seen arc falls under unseen_min_arc, not a count from one run)
    regained = [m for m in partial
                if off[m.frame].rim is None and "occluded_or_poor_fit" in off[m.frame].flags]
    assert len(regained) >= 7
    # (the others: measured whole without the pass, their outline along the object for
    # unseen_touch of its points, fitted clear of it)
    for m in partial:
        t, e = truth["frames"][m.frame]["rim"], m.rim_mid.ellipse
        # from 2/3-3/4 of the outline, as from a whole one to a few tenths of a pixel
        # (measured: centre ≤ 0.37 px, a ≤ 0.22 px, b/a ≤ 0.0031 off; a whole outline on
        # this render: ≤ 0.17 px, 0.28 px, 0.0039)
        assert math.hypot(e.cx - t["cx"], e.cy - t["cy"]) < 0.6
        assert abs(e.a - t["a"]) < 0.5
        assert abs(e.b / e.a - t["b"] / t["a"]) < 0.006
    # without a track the coin's size is unknown, and a part of an outline fits a smaller
    # ellipse as well as the right one: a single frame stays rejected
    k = regained[0].frame
    assert measure_frame(frames[k], background=model).rim is None


def test_arc_fraction_counts_the_covered_bins():
    from coinvision.geometry.ellipse import Ellipse
    from coinvision.measure.frame import _arc_fraction

    e = Ellipse(50.0, 40.0, 30.0, 12.0, 0.4)
    c, s = math.cos(e.theta), math.sin(e.theta)

    def on(t):   # points of the ellipse at eccentric anomalies t, image px
        x, y = e.a * np.cos(t), e.b * np.sin(t)
        return np.column_stack([e.cx + c * x - s * y, e.cy + s * x + c * y])

    bin_w = 2 * math.pi / 36
    assert _arc_fraction(e, on(np.linspace(-math.pi, math.pi, 400))) == 1.0
    # half the ellipse (18 whole bins, the points at the bins' centres), then 2/3 (24)
    assert _arc_fraction(e, on(-math.pi + bin_w * (np.arange(18) + 0.5))) == 0.5
    assert _arc_fraction(e, on(-math.pi + bin_w * (np.arange(24) + 0.5))) == pytest.approx(2 / 3)


def test_first_frames_over_a_dark_object_are_measured_once_the_size_is_known():
    from types import SimpleNamespace

    from coinvision.measure.frame import measure_frames

    frames, truth = _coin_over_dark_object()
    idx = sample_indices(len(frames), 12)
    model = estimate_background([frames[i] for i in idx], idx)
    # the clip starts with the coin over the object (frames 9-12): no size is known there
    clip = [SimpleNamespace(index=k, t=k / 500.0, image=frames[k]) for k in range(9, 30)]
    got = measure_frames(clip, MeasureConfig(), background=model)
    start = [m for m in got[:4] if m.reason.startswith("rim seen over")]
    # (4 of 4 on this seeded render; one may fall under unseen_min_arc: the floor is 3)
    assert len(start) >= 3
    for m in start:
        t, e = truth["frames"][m.frame]["rim"], m.rim_mid.ellipse
        assert math.hypot(e.cx - t["cx"], e.cy - t["cy"]) < 0.6     # as in the test above
        assert abs(e.b / e.a - t["b"] / t["a"]) < 0.006


def test_short_seen_arc_widens_the_fits_errors():
    """A frame whose rim is seen over less than ``unseen_widen_below`` of its outline keeps
    its ellipses and has every fit's covariance times ``unseen_se_factor``² (the errors of
    its normal times the factor); the other frames are untouched."""
    from types import SimpleNamespace

    from coinvision.measure.frame import measure_frames

    frames, _ = _coin_over_dark_object()
    idx = sample_indices(len(frames), 12)
    model = estimate_background([frames[i] for i in idx], idx)
    clip = [SimpleNamespace(index=k, t=k / 500.0, image=f) for k, f in enumerate(frames)]
    plain = measure_frames(clip, MeasureConfig(unseen_se_factor=1.0), background=model)
    wide = measure_frames(clip, MeasureConfig(unseen_widen_below=1.0, unseen_se_factor=3.0),
                          background=model)
    n_partial = 0
    for p, w in zip(plain, wide):
        assert (p.rim is None) == (w.rim is None)
        if p.rim is None:
            continue
        assert p.rim.ellipse == w.rim.ellipse
        k = 9.0 if p.reason.startswith("rim seen over") else 1.0
        n_partial += k > 1
        for name in ("rim", "rim_mid", "inner"):
            fp, fw = getattr(p, name), getattr(w, name)
            if fp is not None:
                np.testing.assert_allclose(fw.cov, k * fp.cov, rtol=1e-12)
    assert n_partial >= 7   # the partial frames of the test above (its floor, same reason)


def _coin_clip(scale: float, n: int = 24):
    """A coin tossed across a plain 200 backdrop (the renders of ``_coin_over_dark_object``'s
    toss, no object), at ``scale`` × 64 px across: frames and truth."""
    toss = TossParams(n_frames=n, fps=500.0, velocity_mm_s=(1500.0, 0.0, 0.0), psi=1.0,
                      rev_s=38.0)
    camera = CameraParams(width=240, height=160, scale_px_per_mm=scale * 64.0 / 30.6)
    return render_scene(toss, camera, RenderParams(supersample=2, noise_sigma=1.0,
                                                   background_grey=200.0), seed=3)


def test_whole_frames_off_the_coins_size_are_rejected():
    """A whole outline of another size than the coin's about it is a part of the coin fitted
    (``size_track_tolerance``): it is rejected, and does not pull the size the rims seen
    through dark backdrop are judged against."""
    from types import SimpleNamespace

    from coinvision.measure.frame import measure_frames

    big, _ = _coin_clip(1.0)
    small, _ = _coin_clip(0.6)      # "parts": 0.6 of the coin's size, whole ellipses
    idx = sample_indices(len(big), 12)
    model = estimate_background([big[i] for i in idx], idx)
    pick = [small[k] if k in (8, 9, 10, 16) else big[k] for k in range(len(big))]
    clip = [SimpleNamespace(index=k, t=k / 500.0, image=f) for k, f in enumerate(pick)]
    got = measure_frames(clip, MeasureConfig(), background=model)
    off = [m.frame for m in got if m.reason.startswith("coin's face-plane semi-major axis")]
    assert off == [8, 9, 10, 16]
    assert all(m.rim is None and "occluded_or_poor_fit" in m.flags for m in got if m.frame in off)
    assert all(m.usable for m in got if m.frame not in off and "edge_on" not in m.flags)
    # without the test every frame is measured
    free = measure_frames(clip, MeasureConfig(size_track_tolerance=0.0), background=model)
    assert all(free[k].usable for k in off)


def test_size_mode_follows_the_whole_outlines_not_the_parts():
    from coinvision.measure.frame import _size_mode

    # desk seed 19's whole-outline sizes, px: the coin's 53.5-55.3 and the parts fitted
    # where it crosses dark clutter near edge-on (the majority; their median is 29.5)
    sizes = [53.6, 53.5, 37.4, 55.3, 27.5, 28.9, 55.1, 35.1, 12.9, 22.3, 26.0, 52.2, 29.5]
    assert float(np.median(sizes)) < 36.0
    assert 53.5 <= _size_mode(sizes) <= 55.3
    assert _size_mode([40.0, 41.0]) == 40.5    # two: their median


def test_coin_crossing_mid_grey_clutter_is_measured_from_its_clear_edge():
    """Two pens and a round object of grey 100 on the coin's path on a 185 desk
    (``clutter_level``): in front
    of it the coin's grey rim band has little contrast, the outline cuts into the coin or
    follows the pen, and without the clutter pass those frames are rejected; with it they
    are measured from the edge points clear of the pen, as accurately as from a whole
    outline."""

    import cv2


    vv, uu = np.mgrid[0:160, 0:240].astype(float)
    # two pens 16 px wide, slanted, and a round object (r = 16 px) across the coin's path
    pen1 = np.abs((uu - 118.0) * math.cos(1.2) + (vv - 74.0) * math.sin(1.2)) < 8.0
    pen2 = np.abs((uu - 60.0) * math.cos(2.0) + (vv - 74.0) * math.sin(2.0)) < 8.0
    cap = np.hypot(uu - 165.0, vv - 70.0) < 16.0
    desk = cv2.GaussianBlur(np.where(pen1 | pen2 | cap, 100.0, 185.0), (0, 0), 0.7)
    got, off, truth, model = _with_and_without(desk, clutter_level=0.0)
    # the clutter (grey 100: 0.54 of the desk) is over unseen_level, under clutter_level
    assert not model.unseen(0.4).any() and model.unseen(0.8).any()
    regained = [m for m in got if m.usable and not off[m.frame].usable]
    # frames rejected without the pass and measured with it (measured: 3 of 30 on this
    # seeded render, 13, 24 and 25; the floor leaves room for one)
    assert len(regained) >= 2
    for m in regained:
        assert m.reason.startswith("rim seen over")
        t, e = truth["frames"][m.frame]["rim"], m.rim_mid.ellipse
        # as the dark object's partial frames above (same render, same bounds)
        assert math.hypot(e.cx - t["cx"], e.cy - t["cy"]) < 0.6
        assert abs(e.a - t["a"]) < 0.5
        assert abs(e.b / e.a - t["b"] / t["a"]) < 0.006
    # no frame measured without the pass is lost with it
    assert all(got[m.frame].usable for m in off if m.usable)


def test_whole_outline_along_a_dark_object_is_fitted_clear_of_it():
    """A frame measured whole whose rim's edge points run along the dark object
    (``unseen_touch``) is measured through it instead: those points are the object's edge
    or a blend with the coin's, and fitted clear of them its ellipse is nearer the truth."""
    from types import SimpleNamespace

    from coinvision.measure.frame import measure_frames

    frames, truth = _coin_over_dark_object()
    idx = sample_indices(len(frames), 12)
    model = estimate_background([frames[i] for i in idx], idx)
    clip = [SimpleNamespace(index=k, t=k / 500.0, image=f) for k, f in enumerate(frames)]
    # (the frames whose outline runs along the object have 4-29 % of their points there,
    # most under the default 0.1: the test sets 0.02 to refit them all)
    got = measure_frames(clip, MeasureConfig(unseen_touch=0.02), background=model)
    whole = measure_frames(clip, MeasureConfig(unseen_touch=0.0), background=model)
    both = [(g, w) for g, w in zip(got, whole) if g.usable and w.usable and
            g.reason.startswith("rim seen over") and not w.reason.startswith("rim seen over")]
    # (4 such frames on this seeded render: 6, 7, 20, 22)
    assert len(both) >= 3

    def ratio_err(m):
        t, e = truth["frames"][m.frame]["rim"], m.rim_mid.ellipse
        return abs(e.b / e.a - t["b"] / t["a"])

    # measured: mean |Δ(b/a)| 0.0016 clear of the object against 0.0025 whole
    assert np.mean([ratio_err(g) for g, _ in both]) < np.mean([ratio_err(w) for _, w in both])
    assert all(ratio_err(g) < 0.006 for g, _ in both)     # the bound of the partial frames


def test_unseen_near_is_the_dilation_of_any_crop_about_a_pixel():
    """``BackgroundModel.unseen_near`` (the unseen mask dilated once per clip) gives at every
    pixel what dilating a crop that holds the pixel's neighbourhood gives, as the rim's
    touch test did per frame; None where no backdrop is that dark."""
    import cv2

    from coinvision.measure.background import BackgroundModel

    rng = np.random.default_rng(3)
    bg = np.where(rng.random((40, 50)) < 0.02, 20.0, 180.0).astype(np.float32)
    model = BackgroundModel(bg, 180.0, (0,))
    k = 3
    near = model.unseen_near(0.4, k)
    hid = model.unseen(0.4)
    disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))
    for v, u in [(0, 0), (5, 7), (20, 25), (39, 49), (3, 46)]:
        v0, u0 = max(v - k, 0), max(u - k, 0)
        crop = cv2.dilate(hid[v0:v + k + 1, u0:u + k + 1], disk)
        assert near[v, u] == crop[v - v0, u - u0]
    assert near.any() and np.count_nonzero(near) > np.count_nonzero(hid)
    assert model.unseen_near(0.05, k) is None      # nothing under 9 grey levels


def test_size_gate_keeps_a_clip_within_its_tolerance_and_rejects_a_part():
    """The size gate's shortcut (sizes within the smaller tolerance: nothing off) and its
    test agree: a clip whose sizes spread 2 % keeps every frame, one frame 20 % smaller
    among them is rejected (a part of the coin fitted)."""
    from coinvision.geometry.ellipse import Ellipse, EllipseFit
    from coinvision.measure.frame import _reject_off_size
    from coinvision.measure.types import FrameMeasurement

    cfg = MeasureConfig()

    def clip(sizes):
        out = [FrameMeasurement(k, k / 500.0, rim=EllipseFit(Ellipse(50.0, 40.0, a, 0.6 * a, 0.3),
                                                             0.1, np.eye(5), 40, "direct"))
               for k, a in enumerate(sizes)]
        _reject_off_size(out, [(k, a, True) for k, a in enumerate(sizes)], cfg)
        return out

    sizes = list(30.0 * (1.0 + 0.02 * np.linspace(0.0, 1.0, 12)))
    assert all(m.rim is not None for m in clip(sizes))
    sizes[6] = 24.0
    got = clip(sizes)
    assert got[6].rim is None and "occluded_or_poor_fit" in got[6].flags
    assert all(m.rim is not None for k, m in enumerate(got) if k != 6)


def test_coin_in_front_of_clutter_as_dark_as_its_face_is_read_in_either_sign():
    """A coin crossing a grey-35 disk larger than itself (its face is 30, the unlit side of
    its rim band 35, the lit side brighter than the disk): no dark outline finds it there,
    the pass through unseen backdrop sees only what sticks out; read in either sign, the
    frames in front of the disk are measured, near their truth, with their errors widened
    (``either_sign_se_factor``), and no frame measured without the pass is lost with it."""

    import cv2


    vv, uu = np.mgrid[0:160, 0:240]
    desk = cv2.GaussianBlur(np.where(np.hypot(uu - 118, vv - 80) < 46, 35.0, 190.0),
                            (0, 0), 0.7)
    got, off, truth, _ = _with_and_without(desk, either_sign=False)
    regained = [m for m in got if m.usable and not off[m.frame].usable]
    # measured: 8 of 30 on this seeded render (frames 9-20); the floor leaves room for a few
    assert len(regained) >= 3
    for m in regained:
        assert m.reason.startswith("rim read in either sign")
        t, e = truth["frames"][m.frame]["rim"], m.rim_mid.ellipse
        # bounds: the scenes study's desk seed 19 frames read so (b/a within 0.008, the
        # size gate's 3 %, the centre within 1 px), with room for this smaller coin
        assert math.hypot(e.cx - t["cx"], e.cy - t["cy"]) < 1.5
        assert abs(e.a / t["a"] - 1.0) < 0.03
        assert abs(e.b / e.a - t["b"] / t["a"]) < 0.015
    assert all(got[m.frame].usable for m in off if m.usable)
