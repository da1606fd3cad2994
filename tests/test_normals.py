"""Candidate normals per frame: ellipse choice, thickness model, cues, delta-method errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq
from test_normals_synth import make_toss

from coinvision.geometry.disk_normals import project_disk
from coinvision.geometry.ellipse import Ellipse, EllipseFit
from coinvision.ingest.metadata import TossMeta
from coinvision.measure.types import FrameMeasurement
from coinvision.normals.candidates import NormalsConfig, frame_normals, rim_tilt

META = TossMeta()
K = 0.5 * META.coin_thickness_mm / (META.coin_diameter_mm / 2)


def _normal(beta: float, az: float) -> np.ndarray:
    return np.array([math.sin(beta) * math.cos(az), math.sin(beta) * math.sin(az),
                     math.cos(beta)])


def _fit(e: Ellipse, cov: np.ndarray | None = None) -> EllipseFit:
    return EllipseFit(e, rms=0.2, cov=np.diag([1e-4] * 5) if cov is None else cov,
                      n_points=100, method="test")


def _meas(n: np.ndarray, *, rad: float = 60.0, inner: bool = True, thick: bool = True,
          heads: bool | None = None) -> FrameMeasurement:
    s = rad / (META.coin_diameter_mm / 2)
    e = project_disk(n, rad, (100.0, 100.0))
    beta = math.acos(abs(n[2]))
    c_rim = math.cos(beta) + (K * math.sin(beta) if thick else 0.0)
    a, b, th = rad, rad * c_rim, e.theta
    if b > a:
        a, b, th = b, a, (th + math.pi / 2) % math.pi
    rim = _fit(Ellipse(e.cx, e.cy, a, b, th))
    inn = None
    if inner:
        off = 0.5 * META.coin_thickness_mm * s * np.array([n[0], -n[1]])
        inn = _fit(project_disk(n, rad * META.inner_disk_ratio, (100 + off[0], 100 + off[1])))
    return FrameMeasurement(frame=0, t=0.0, rim=rim, inner=inn, heads_visible=heads)


def _min_err(cands: np.ndarray, n: np.ndarray) -> float:
    return float(np.min(np.arccos(np.clip(cands @ n, -1, 1))))


@pytest.mark.parametrize("theta_deg", [0, 30, 60, 90, 120, 150, 179.9])
@pytest.mark.parametrize("beta_deg", [0.0, 5.0, 30.0, 60.0, 85.0, 90.0])
def test_inner_candidates_contain_truth(theta_deg, beta_deg):
    """Noise-free inner disk: one candidate is the true normal (θ sweep, face-on to edge-on)."""
    n = _normal(math.radians(beta_deg), math.radians(theta_deg))
    fn = frame_normals(_meas(n), META)
    assert fn.source == "inner"
    if beta_deg == 0.0:
        assert _min_err(fn.candidates, n) < 1e-6
        assert "face_on" in fn.flags
    else:
        assert _min_err(fn.candidates, n) < 1e-7
    if beta_deg >= 85:
        assert "edge_on" in fn.flags


def test_rim_tilt_inverts_the_silhouette_model():
    """rim_tilt solves cos β + k sin β = c (checked by a bracketing root finder)."""
    for c in np.linspace(0.08, 0.999, 40):
        beta, deriv = rim_tilt(float(c), K)
        ref = brentq(lambda b, c=c: math.cos(b) + K * math.sin(b) - c, 2 * math.atan(K),
                     math.pi / 2)
        assert beta == pytest.approx(ref, abs=1e-10)
        h = 1e-6
        num = (rim_tilt(float(c) + h, K)[0] - rim_tilt(float(c) - h, K)[0]) / (2 * h)
        assert deriv == pytest.approx(num, rel=1e-4)


@pytest.mark.parametrize("beta_deg", [20.0, 45.0, 70.0, 85.0, 90.0])
@pytest.mark.parametrize("theta_deg", [0.0, 75.0, 160.0])
def test_rim_with_thickness_model(beta_deg, theta_deg):
    """Rim only: modelling the thickness recovers β; ignoring it is off by degrees."""
    n = _normal(math.radians(beta_deg), math.radians(theta_deg))
    m = _meas(n, inner=False)
    fn = frame_normals(m, META)
    assert fn.source == "rim"
    assert _min_err(fn.candidates, n) < 1e-7
    naive = frame_normals(m, META, config=NormalsConfig(model_thickness=False))
    assert math.degrees(_min_err(naive.candidates, n)) > 1.0


def test_face_cue_restricts_to_the_visible_face():
    n = _normal(0.8, 2.0)
    fn = frame_normals(_meas(n, heads=True), META, config=NormalsConfig(tilt_cue=False))
    assert set(np.nonzero(fn.allowed)[0]) == {0, 1}
    assert _min_err(fn.candidates[fn.allowed], n) < 1e-7
    fn = frame_normals(_meas(-n, inner=False, heads=False), META)
    assert set(np.nonzero(fn.allowed)[0]) == {2, 3}
    assert _min_err(fn.candidates[fn.allowed], -n) < 1e-7


@pytest.mark.parametrize("beta_deg", [20.0, 40.0, 60.0, 80.0])
def test_tilt_cue_fixes_sigma1_in_one_frame(beta_deg):
    """The inner/rim centre offset picks the right σ₁σ₂; with the face cue a single normal."""
    for az in np.linspace(0, 2 * math.pi, 13)[:-1]:
        n = _normal(math.radians(beta_deg), az)
        fn = frame_normals(_meas(n, heads=True, rad=45.0), META)
        assert "tilt_cue" in fn.flags
        assert fn.allowed.sum() == 1
        assert _min_err(fn.candidates[fn.allowed], n) < 1e-7
        fn = frame_normals(_meas(n, heads=None, rad=45.0), META,
                           face_rule="none")  # σ₂ unknown: ±N remain
        assert fn.allowed.sum() == 2
        assert np.allclose(fn.candidates[fn.allowed][0], -fn.candidates[fn.allowed][1])


def test_tilt_cue_with_noise_is_right_where_used(rng):
    """Noisy toss: every frame the tilt cue fixed has the true normal; most heads frames do."""
    n_used = n_heads = 0
    for _ in range(4):
        meas, truth = make_toss(rng, n_outliers=0, radius_px=45.0)
        for m in meas:
            fn = frame_normals(m, truth.meta)
            if "tilt_cue" in fn.flags:
                n_used += 1
                assert fn.allowed.sum() == 1
                err = _min_err(fn.candidates[fn.allowed], truth.normals[m.frame])
                # right: the allowed candidate is the nearest of the four (a wrong σ₁ is 2β
                # off), and within its errors (se reaches 2–3° at small β, so not "< 5°")
                assert err == pytest.approx(_min_err(fn.candidates, truth.normals[m.frame]))
                assert err < max(math.radians(5.0), 4 * fn.se)
            if m.inner is not None and fn.tilt > math.radians(25):
                n_heads += 1
    assert n_heads > 20
    assert n_used >= 0.8 * n_heads


@pytest.mark.parametrize(("source", "beta_deg"), [("inner", 30.0), ("inner", 70.0),
                                                  ("rim", 40.0), ("rim", 80.0)])
def test_se_matches_monte_carlo(rng, source, beta_deg):
    """Delta-method se_tilt / se_azimuth agree with the scatter of perturbed ellipses."""
    n = _normal(math.radians(beta_deg), 0.7)
    base = _meas(n, inner=source == "inner")
    fit = base.inner if source == "inner" else base.rim
    e = fit.ellipse
    sd = np.array([0.05, 0.05, 0.05, 0.002 * e.a, math.radians(0.3)])
    cov = np.diag(sd**2)
    # the delta method alone: no floor, no systematic term of the outline (which the
    # perturbed fits' noise does not model; tests/test_face_on_errors.py checks it)
    cfg = NormalsConfig(se_floor=0.0, silhouette_systematic_px=0.0)
    ref = frame_normals(FrameMeasurement(0, 0.0, rim=_fit(base.rim.ellipse, cov),
                                         inner=None if base.inner is None
                                         else _fit(base.inner.ellipse, cov)), META, config=cfg)
    dev_t, dev_a = [], []
    n_true = ref.candidates[np.argmin(np.linalg.norm(ref.candidates - n, axis=1))]
    az_dir = np.cross([0, 0, 1.0], n_true)
    az_dir /= np.linalg.norm(az_dir)
    tilt_dir = np.cross(az_dir, n_true)
    for _ in range(1500):
        d = rng.normal(size=5) * sd
        pe = Ellipse(e.cx + d[0], e.cy + d[1], e.a + d[2], e.b + d[3], e.theta + d[4])
        mm = FrameMeasurement(0, 0.0, rim=_fit(pe if source == "rim" else base.rim.ellipse),
                              inner=_fit(pe) if source == "inner" else None)
        c = frame_normals(mm, META, config=cfg).candidates
        cn = c[np.argmin(np.linalg.norm(c - n_true, axis=1))]
        dev_t.append(cn @ tilt_dir)
        dev_a.append(cn @ az_dir)
    assert np.std(dev_t) == pytest.approx(ref.se_tilt, rel=0.1)
    assert np.std(dev_a) == pytest.approx(ref.se_azimuth, rel=0.1)


def test_unusable_frame_has_no_candidates():
    m = FrameMeasurement(frame=3, t=0.1, rim=None, flags=frozenset({"no_coin"}))
    fn = frame_normals(m, META)
    assert not fn.has_candidates and not fn.allowed.any()
