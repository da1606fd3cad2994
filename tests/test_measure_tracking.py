"""The measurement's fast paths: the tracking hint, Otsu's levels, the mid-plane iteration, the
sub-pixel crossings and which fits are refined — each against an independent computation or
against the slow path it replaces."""

from __future__ import annotations

import math
import re
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from coinvision.geometry.ellipse import Ellipse, fit_ellipse
from coinvision.measure import MeasureConfig, measure_frame, measure_frames
from coinvision.measure.frame import _predict, midplane_points
from coinvision.measure.levels import _otsu_hist
from coinvision.measure.rim import _first_ellipse, _midplane_ellipse
from coinvision.measure.subpixel import half_level_crossings, profile_offsets
from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams
from tests.test_measure import draw_coin

THIN = MeasureConfig(coin_thickness_ratio=0.0)


def _same(m1, m2):
    """Two FrameMeasurements are equal field by field (ellipses exactly)."""
    assert m1.flags == m2.flags and m1.reason == m2.reason
    assert m1.heads_visible == m2.heads_visible and m1.marker_uv == m2.marker_uv
    for name in ("rim", "inner", "rim_mid"):
        f1, f2 = getattr(m1, name), getattr(m2, name)
        assert (f1 is None) == (f2 is None), name
        if f1 is not None:
            np.testing.assert_array_equal(f1.ellipse.params, f2.ellipse.params)
            np.testing.assert_array_equal(f1.cov, f2.cov)
            assert f1.method == f2.method


@pytest.fixture(scope="module")
def clip():
    """A rendered toss (thick coin, marker, textured background) at 320x240."""
    frames, truth = render_toss(TossParams(n_frames=24, fps=500.0),
                                CameraParams(width=320, height=240, scale_px_per_mm=2.4),
                                RenderParams(noise_sigma=2.0, blur=0.1, marker=True,
                                             background="textured"), seed=11)
    return [SimpleNamespace(index=i, t=i / 500.0, image=im, truth=tf)
            for i, (im, tf) in enumerate(zip(frames, truth["frames"]))]


def _close(m1, m2):
    """The same findings, ellipses within one standard error of each other (the tracked
    frame's levels come from the crop around the coin, so its pixel outline — where the
    sub-pixel profiles start — may differ by a pixel here and there; reasons may quote a
    grey level one apart)."""
    assert m1.flags == m2.flags
    assert re.sub(r"[0-9.]+", "#", m1.reason) == re.sub(r"[0-9.]+", "#", m2.reason)
    assert m1.heads_visible == m2.heads_visible
    assert (m1.marker_uv is None) == (m2.marker_uv is None)
    if m1.marker_uv is not None:
        np.testing.assert_allclose(m1.marker_uv, m2.marker_uv, atol=1e-3)
    for name in ("rim", "inner", "rim_mid"):
        f1, f2 = getattr(m1, name), getattr(m2, name)
        assert (f1 is None) == (f2 is None), name
        if f1 is not None:
            assert f1.method == f2.method
            d = np.subtract(f1.ellipse.params, f2.ellipse.params)
            d[4] = math.remainder(d[4], math.pi)
            se = np.sqrt(np.diag(f1.cov) + np.diag(f2.cov))
            keep = np.isfinite(se)
            assert np.all(np.abs(d[keep]) <= se[keep]), (name, d, se)


def test_tracking_gives_the_same_measurements(clip):
    tracked = measure_frames(clip, MeasureConfig())
    alone = measure_frames(clip, MeasureConfig(), track=False)
    assert sum(m.usable for m in tracked) >= 20
    for m1, m2 in zip(tracked, alone):
        _close(m1, m2)


@pytest.mark.parametrize("shift", [(0.0, 0.0), (3.0, -2.0), (60.0, 0.0), (0.0, 90.0),
                                   (-150.0, -110.0)])
@pytest.mark.parametrize("scale", [1.0, 0.3, 2.5])
def test_a_wrong_hint_falls_back_to_the_whole_frame(rng, shift, scale):
    img = draw_coin(cx=150.0, cy=110.0, a=40.0, b=22.0, theta=0.8, rng=rng)
    ref = measure_frame(img, THIN)
    hint = Ellipse(150.0 + shift[0], 110.0 + shift[1], 40.0 * scale, 22.0 * scale, 0.8)
    _same(measure_frame(img, THIN, hint=hint), ref)


@pytest.mark.parametrize("cx, cy", [(25.0, 120.0), (160.0, 225.0)])
def test_hint_at_a_coin_cut_by_the_border(rng, cx, cy):
    img = draw_coin(cx=cx, cy=cy, a=40.0, b=30.0, rng=rng)
    m = measure_frame(img, THIN, hint=Ellipse(cx, cy, 40.0, 30.0, 0.3))
    assert m.flags == {"touches_border"} and m.rim is None


def test_hint_picks_the_coin_among_two_dark_objects(rng):
    """Without a hint the largest solid dark object is taken; with one, the one at the hint."""
    img = draw_coin(cx=90.0, cy=120.0, a=30.0, b=18.0, theta=0.2, rng=rng).astype(float)
    yy, xx = np.mgrid[:240, :320]
    img[(xx - 250) ** 2 + (yy - 120) ** 2 <= 45 ** 2] = 30.0      # a bigger dark disk
    img = img.astype(np.uint8)
    assert measure_frame(img, THIN).rim.ellipse.cx == pytest.approx(250.0, abs=1.0)
    m = measure_frame(img, THIN, hint=Ellipse(92.0, 118.0, 30.0, 18.0, 0.2))
    assert m.rim.ellipse.cx == pytest.approx(90.0, abs=0.1)
    assert m.rim.ellipse.cy == pytest.approx(120.0, abs=0.1)


def test_predict_extrapolates_the_last_velocity():
    e0, e1 = Ellipse(10.0, 20.0, 5.0, 3.0, 0.1), Ellipse(14.0, 19.0, 5.0, 2.0, 0.2)
    assert _predict([], 3) is None
    assert _predict([(1, e1)], 3) == e1
    p = _predict([(1, e0), (3, e1)], 4)
    assert (p.cx, p.cy, p.a, p.b) == pytest.approx((16.0, 18.5, 5.0, 2.0))


def test_otsu_against_brute_force(rng):
    """The threshold maximises the between-class variance, found by trying every split."""
    for _ in range(20):
        k = rng.integers(1, 4)
        levels = np.concatenate([rng.normal(rng.uniform(10, 245), rng.uniform(2, 30),
                                            rng.integers(50, 5000)) for _ in range(k + 1)])
        hist = np.bincount(np.clip(np.round(levels), 0, 255).astype(int), minlength=256)
        t, m0, m1 = _otsu_hist(hist.astype(float))
        g = np.arange(256)
        best, best_t = -1.0, -1
        for s in range(255):
            lo, hi = hist[:s + 1], hist[s + 1:]
            if lo.sum() == 0 or hi.sum() == 0:
                continue
            mu0, mu1 = (lo * g[:s + 1]).sum() / lo.sum(), (hi * g[s + 1:]).sum() / hi.sum()
            var = lo.sum() * hi.sum() * (mu0 - mu1) ** 2
            if var > best * (1 + 1e-12):
                best, best_t = var, s
        assert t == best_t
        assert m0 == pytest.approx((hist[:t + 1] * g[:t + 1]).sum() / hist[:t + 1].sum())
        assert m1 == pytest.approx((hist[t + 1:] * g[t + 1:]).sum() / hist[t + 1:].sum())


@pytest.mark.parametrize("nz", [0.95, 0.7, 0.4, 0.2])
@pytest.mark.parametrize("az_deg", [0.0, 45.0, 100.0, 170.0])
def test_midplane_iteration_converges_to_the_midplane_ellipse(nz, az_deg):
    """From the silhouette's direct fit, the iteration reaches the projected mid-plane circle
    of an exactly constructed thick-coin silhouette (hull of the two face circles)."""
    rho, h, s = 15.3, 2.15, 3.0
    az = math.radians(az_deg)
    n = np.array([math.sqrt(1 - nz * nz) * math.cos(az), math.sqrt(1 - nz * nz) * math.sin(az),
                  nz])
    e1 = np.cross(n, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    phi = np.linspace(0, 2 * np.pi, 3000, endpoint=False)

    def circle(z):
        p = z * n + rho * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
        return np.column_stack((100 + s * p[:, 0], 100 - s * p[:, 1]))

    hull = cv2.convexHull(np.vstack((circle(h / 2), circle(-h / 2))).astype(np.float64)
                          .astype(np.float32))[:, 0, :].astype(float)
    # truth: the mid circle's image, an ellipse with axes s·ρ and s·ρ·|n_z|, major along e1
    theta = math.atan2(-e1[1], e1[0]) % math.pi
    truth = Ellipse(100.0, 100.0, s * rho, s * rho * nz, theta)
    cfg = MeasureConfig(midplane_tol_px=1e-4, midplane_iterations=30)
    start = fit_ellipse(hull, method="direct").ellipse
    e = _midplane_ellipse(hull, start, cfg)
    assert math.hypot(e.cx - truth.cx, e.cy - truth.cy) < 2e-3
    assert e.a == pytest.approx(truth.a, abs=5e-3)
    assert e.b / e.a == pytest.approx(nz, abs=2e-4)
    assert abs(math.remainder(e.theta - truth.theta, math.pi)) < 1e-3
    # and it is a fixed point of un-thicken-then-fit
    q = midplane_points(hull, e, h / (2 * rho))
    again = fit_ellipse(q, method="direct").ellipse
    assert np.abs(again.params[:4] - e.params[:4]).max() < 1e-3


def _midplane_by_steps(pts, start, cfg):
    """The mid-plane iteration spelled out with the public steps: un-thicken the outline
    (midplane_points) with the last estimate, fit it (rim._first_ellipse), stop on the
    tolerance."""
    k2 = 0.5 * cfg.coin_thickness_ratio
    c = start.axis_ratio
    half = k2 * start.a * math.sqrt(max(1.0 - c * c, 0.0))
    e = Ellipse(start.cx, start.cy, start.a, max(start.b - half, 0.5 * start.b), start.theta)
    for _ in range(cfg.midplane_iterations):
        e1 = _first_ellipse(midplane_points(pts, e, k2))
        if e1 is None:
            return None
        d_th = abs(math.remainder(e1.theta - e.theta, math.pi)) * e1.a
        moved = max(abs(e1.cx - e.cx), abs(e1.cy - e.cy), abs(e1.a - e.a), abs(e1.b - e.b),
                    d_th)
        e = e1
        if moved < cfg.midplane_tol_px:
            break
    return e


@pytest.mark.parametrize("iterations", [0, 1, 3, 10])
def test_midplane_iteration_is_its_steps_to_the_bit(rng, iterations):
    """_midplane_ellipse (un-thickening into one buffer) is its steps: the same ellipse, to
    the bit, as the steps written out with Ellipse objects, midplane_points and
    _first_ellipse (noisy silhouettes, several tilts; fewer than 6 points: none)."""
    cfg = MeasureConfig(midplane_iterations=iterations)
    for nz in (0.9, 0.5, 0.15):
        sil = Ellipse(60.3, 41.7, 30.2, 30.2 * nz + 1.1, 0.7).points(160)
        sil += rng.normal(0.0, 0.3, sil.shape)
        start = _first_ellipse(sil)
        got = _midplane_ellipse(sil, start, cfg)
        want = _midplane_by_steps(sil, start, cfg)
        assert got.params.tolist() == want.params.tolist()
    if iterations:
        assert _midplane_ellipse(sil[:5], start, cfg) is None


def test_midplane_tolerance_stops_early_and_default_is_tight():
    """Fewer steps with a loose tolerance; the default's error is far below the noise."""
    rho, h, s = 15.3, 2.15, 3.0
    phi = np.linspace(0, 2 * np.pi, 2000, endpoint=False)
    nz = 0.5
    n = np.array([math.sqrt(1 - nz * nz), 0.0, nz])
    e1, e2 = np.array([0.0, 1.0, 0.0]), np.cross(n, [0.0, 1.0, 0.0])

    def circle(z):
        p = z * n + rho * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
        return np.column_stack((100 + s * p[:, 0], 100 - s * p[:, 1]))

    hull = cv2.convexHull(np.vstack((circle(h / 2), circle(-h / 2))).astype(np.float32)
                          )[:, 0, :].astype(float)
    start = fit_ellipse(hull, method="direct").ellipse
    tight = _midplane_ellipse(hull, start, MeasureConfig(midplane_tol_px=1e-6,
                                                         midplane_iterations=50))
    default = _midplane_ellipse(hull, start, MeasureConfig())
    one = _midplane_ellipse(hull, start, MeasureConfig(midplane_iterations=1))
    err = np.abs(default.params[:4] - tight.params[:4]).max()
    assert err < 1e-3
    assert np.abs(one.params[:4] - tight.params[:4]).max() > 10 * err


@pytest.mark.parametrize("polarity", [1.0, -1.0])
def test_half_level_crossings_against_a_dense_search(rng, polarity):
    """Crossings of noisy blurred steps: linear interpolation between the samples bracketing
    the half level nearest the centre, checked by scanning each profile."""
    off = profile_offsets(2.5, 0.5)
    n = 200
    edge = rng.uniform(-2.0, 2.0, n)
    inside = np.full(n, 30.0)
    inside[::3] = 70.0
    outside = 200.0
    prof = inside[:, None] + (outside - inside[:, None]) / (
        1 + np.exp(-(off[None, :] - edge[:, None]) * 2.5))
    prof += rng.normal(0, 2.0, prof.shape)
    prof[::17] = 30.0                                   # no edge
    if polarity < 0:
        prof, inside, outside = 255 - prof, 255 - inside, 255 - outside
    pos, keep = half_level_crossings(prof.astype(np.float32), off, inside.astype(np.float32),
                                     np.float32(outside), min_contrast=40.0)
    for i in range(n):
        lev = 0.5 * (inside[i] + outside)
        d = (prof[i] - lev) * np.sign(outside - inside[i])
        ups = [j for j in range(len(off) - 1) if d[j] < 0 <= d[j + 1]]
        assert keep[i] == bool(ups)
        if ups:
            j = min(ups, key=lambda j: abs(off[j] + 0.25))
            expect = off[j] + d[j] / (d[j] - d[j + 1]) * 0.5
            assert pos[i] == pytest.approx(expect, abs=1e-4)
            assert abs(pos[i] - edge[i]) < 0.5


def test_only_the_normal_carrier_is_refined(rng, clip):
    """Heads: the inner disk refined, the rim and mid-plane direct; tails: the mid-plane ellipse
    refined; refine_all refines all; on full outlines the direct fits agree with the refined
    ones far below the measurement's own error (flat drawn coin; the thick rendered coin)."""
    cfg = MeasureConfig()
    heads = measure_frame(draw_coin(a=45.0, b=25.0, rng=rng), cfg)
    assert heads.inner.method == "refined"
    assert heads.rim.method == "direct" and heads.rim_mid.method == "direct"
    tails = measure_frame(draw_coin(a=45.0, b=25.0, heads=False, rng=rng), cfg)
    assert tails.inner is None and tails.rim_mid.method == "refined"
    assert tails.rim.method == "direct"
    flat = measure_frame(draw_coin(a=45.0, b=25.0, heads=False, rng=rng), THIN)
    assert flat.rim_mid is None and flat.rim.method == "refined"
    img = draw_coin(a=45.0, b=25.0, rng=rng)
    every = measure_frame(img, MeasureConfig(refine_all=True, coin_thickness_ratio=0.0))
    assert {every.rim.method, every.inner.method} == {"refined"}
    some = measure_frame(img, THIN)
    assert some.rim.method == "direct"
    assert np.abs(every.rim.ellipse.params - some.rim.ellipse.params)[:4].max() < 0.005
    # the thick rendered coin: the direct mid-plane fits are as close to the truth (the
    # mid-plane circle's image) as the refined ones
    err: dict[str, list[tuple[float, float]]] = {"direct": [], "refined": []}
    for fr in clip:
        some = measure_frame(fr.image, cfg)
        t = fr.truth["rim"]
        if some.inner is None or some.rim_mid is None or t is None:
            continue
        every = measure_frame(fr.image, MeasureConfig(refine_all=True))
        assert every.rim_mid.method == "refined" and some.rim_mid.method == "direct"
        for key, m in (("direct", some), ("refined", every)):
            e = m.rim_mid.ellipse
            err[key].append((math.hypot(e.cx - t["cx"], e.cy - t["cy"]),
                             abs(e.b / e.a - t["b"] / t["a"])))
    assert len(err["direct"]) >= 5
    med = {k: np.median(np.array(v), axis=0) for k, v in err.items()}
    assert med["direct"][0] <= 1.2 * med["refined"][0] + 0.005
    assert med["direct"][1] <= 1.2 * med["refined"][1] + 1e-4
    paper = measure_frame(img, MeasureConfig(fit_method="direct"))
    assert paper.inner.method == "direct" and paper.rim_mid.method == "direct"


def test_near_edge_on_rim_is_refined(rng):
    m = measure_frame(draw_coin(a=45.0, b=45.0 * 0.12, heads=False, rng=rng), THIN)
    assert "edge_on" in m.flags and m.rim.method == "refined"
