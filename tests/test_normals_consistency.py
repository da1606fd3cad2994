"""Issue 13's misleading frames: the edge-on silhouette's size from the track, the marker that
contradicts the missing disk, and a few frames' wrong face cues against continuity."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from test_normals_synth import make_toss

from coinvision.geometry.disk_normals import project_disk
from coinvision.geometry.ellipse import Ellipse, EllipseFit
from coinvision.ingest.metadata import TossMeta
from coinvision.measure.types import FrameMeasurement
from coinvision.normals.candidates import NormalsConfig, frame_normals, normals_for_toss
from coinvision.normals.signs import SignsConfig, resolve_signs

META = TossMeta()


def _angle_deg(cands: np.ndarray, n: np.ndarray) -> float:
    return math.degrees(float(np.min(np.arccos(np.clip(cands @ n, -1.0, 1.0)))))


def _thick_toss(rng: np.random.Generator, overshoot: float):
    """Noise-free synthetic toss whose open frames carry the mid-plane ellipse (a = ρ·s) and
    whose near-edge-on frames (|N_Z| < 0.12) have the silhouette only, its a too long by
    ``overshoot`` (as an ellipse fitted to the rounded bar of an edge-on coin is)."""
    meas, truth = make_toss(rng, noise=False, gaps=False, n_outliers=0, psi=1.2,
                            radius_px=40.0)
    out, edge = [], []
    for m in meas:
        n = truth.normals[m.frame]
        e = m.rim.ellipse
        if abs(n[2]) < 0.12:
            rim = EllipseFit(Ellipse(e.cx, e.cy, e.a * (1 + overshoot), e.b, e.theta),
                             rms=0.2, cov=m.rim.cov, n_points=200, method="synthetic")
            out.append(replace(m, rim=rim, inner=None, marker_uv=None, heads_visible=None,
                               flags=frozenset({"inner_missing"})))
            edge.append(m.frame)
        else:
            mid = EllipseFit(project_disk(n, 40.0, (e.cx, e.cy)), rms=0.2, cov=m.rim.cov,
                             n_points=200, method="synthetic")
            out.append(replace(m, rim_mid=mid))
    return out, truth, edge


def test_edge_on_silhouette_takes_its_size_from_the_track(rng):
    """Near edge-on, β from b/a with a overshooting by 40% errs by degrees; with a = ρ·s from
    the neighbouring frames' mid-plane ellipses it is exact (noise-free: ≤ 0.01°, the
    rounding of the thick-rim relation's inverse)."""
    meas, truth, edge = _thick_toss(rng, overshoot=0.4)
    assert len(edge) >= 3
    for cfg, ok in ((NormalsConfig(), True), (NormalsConfig(rim_track_frames=0), False)):
        by = {f.frame: f for f in normals_for_toss(meas, META, config=cfg)}
        errs = [_angle_deg(by[k].candidates, truth.normals[k]) for k in edge
                if by[k].has_candidates]
        assert len(errs) >= 3
        if ok:
            assert max(errs) <= 0.01
        else:  # the silhouette's own a: the fix is what makes the difference
            assert max(errs) > 0.5


def test_silhouette_b_offset_is_calibrated_on_frames_with_both_fits(rng, monkeypatch):
    """A silhouette whose b sits 0.3 px outside the thick-coin relation on every frame (the
    half-level edge of a blurred step): the offset, measured on the frames with a mid-plane
    fit, is taken off the edge-on frames' b (their error ≤ 0.02°); without the calibration
    0.3 px of a 40 px radius is ≈ 0.4° of β."""
    from coinvision.normals import candidates

    meas, truth, edge = _thick_toss(rng, overshoot=0.3)
    shifted = []
    for m in meas:
        e = m.rim.ellipse
        rim = EllipseFit(Ellipse(e.cx, e.cy, e.a, e.b + 0.3, e.theta), rms=0.2, cov=m.rim.cov,
                         n_points=200, method="synthetic")
        shifted.append(replace(m, rim=rim))

    def worst() -> float:
        by = {f.frame: f for f in normals_for_toss(shifted, META)}
        errs = [_angle_deg(by[k].candidates, truth.normals[k]) for k in edge
                if by[k].has_candidates]
        assert len(errs) >= 3
        return max(errs)

    assert worst() <= 0.02
    monkeypatch.setattr(candidates, "_silhouette_calibration", lambda g, ch, meta: (0.0, 0.0))
    assert worst() > 0.2


def _open_frame(*, marker: bool, inner: bool) -> FrameMeasurement:
    n = np.array([math.sin(1.0) * 0.6, math.sin(1.0) * 0.8, math.cos(1.0)])  # b/a ≈ 0.54
    rad = 50.0
    s = rad / (META.coin_diameter_mm / 2)
    k = 0.5 * META.coin_thickness_mm / (META.coin_diameter_mm / 2)
    e = project_disk(n, rad, (100.0, 100.0))
    rim = EllipseFit(Ellipse(e.cx, e.cy, rad, rad * (n[2] + k * math.sin(1.0)), e.theta),
                     rms=0.2, cov=np.diag([1e-4] * 5), n_points=100, method="test")
    inn = None
    if inner:
        off = 0.5 * META.coin_thickness_mm * s * np.array([n[0], -n[1]])
        inn = EllipseFit(project_disk(n, rad * META.inner_disk_ratio,
                                      (100 + off[0], 100 + off[1])),
                         rms=0.2, cov=np.diag([1e-4] * 5), n_points=100, method="test")
    return FrameMeasurement(frame=0, t=0.0, rim=rim, inner=inn,
                            marker_uv=(110.0, 95.0) if marker else None,
                            heads_visible=True if (marker or inner) else False,
                            flags=frozenset() if inner else frozenset({"inner_missing"}))


@pytest.mark.parametrize(("marker", "inner", "sign"),
                         [(True, True, 1), (False, True, 1), (False, False, -1),
                          (True, False, 0)])
def test_marker_without_the_disk_in_an_open_view_is_no_face_cue(marker, inner, sign):
    """Under the one-face-painted rule: disk ⇒ heads, neither ⇒ tails, and a 'marker' where
    the disk should be seen but is not (the rim's grey band beside a black face) ⇒ no cue."""
    fn = frame_normals(_open_frame(marker=marker, inner=inner), META, face_rule="heads")
    assert fn.face_sign == sign
    if sign == 0:
        assert "face_cue" not in fn.flags and fn.allowed.all()


def _corrupt_face_cues(fns, frames: set[int]):
    """The frames' allowed candidates replaced by their antipodes (row i ↔ 3 − i): a face
    cue read the wrong way round."""
    return [replace(f, allowed=f.allowed[::-1].copy()) if f.frame in frames else f
            for f in fns]


def test_isolated_wrong_face_cues_are_overruled_by_continuity(rng):
    """One frame in ten of the face-cued ones has its cue the wrong way round (it leaves only
    the antipodes), as where a textured backdrop's grey rim band passes for the marker next
    to a thin view of the disk: the default cue penalty lets continuity overrule each, so
    every such frame is chosen right and kept, no kept normal is off by more than 5° and ψ is
    right to 0.01 rad. The former near-hard penalty (10³) can only break continuity there
    (the Viterbi path takes the antipodes); since issue 13's far-side step, a frame left on
    the model's far side takes its antipode even against its cue, so those frames are kept
    and right under that penalty too."""
    meas, truth = make_toss(rng, psi=1.0, n_outliers=0, gaps=False, n_frames=90,
                            axis=np.array([0.9, 0.3, 0.2]))  # both faces well in view
    fns = normals_for_toss(meas, truth.meta)
    cued = [f.frame for f in fns if "face_cue" in f.flags and "edge_on" not in f.flags]
    bad = set(cued[5::10])
    assert len(bad) >= 4
    fns_bad = _corrupt_face_cues(fns, bad)
    outcomes = {}
    for label, cfg in (("default", SignsConfig()), ("hard", SignsConfig(cue_penalty=1e3))):
        sr = resolve_signs(fns_bad, config=cfg)
        err = {int(f): math.degrees(math.acos(min(1.0, float(n @ truth.normals[int(f)]))))
               for f, n, k in zip(sr.frames, sr.normals, sr.kept) if k}
        outcomes[label] = (max(err.values()), sum(f in err for f in bad),
                           abs(sr.model.psi - truth.psi) if sr.model else math.inf)
    worst, n_bad_kept, dpsi = outcomes["default"]
    assert worst <= 5.0 and dpsi <= 0.01 and n_bad_kept == len(bad)
    # before the far-side step took antipodes against the cue, the hard penalty lost them
    assert outcomes["hard"][0] <= 5.0 and outcomes["hard"][1] == len(bad)


@pytest.mark.parametrize("psi", [1.533, 1.571])
def test_omega_at_psi_near_half_pi_is_not_its_double(psi):
    """ψ ≈ π/2, no face cue: the sign-free invariants move at 2ω only, so ω and 2ω both fit;
    the true ω's minimum is four times as sharp and the search grid (a tenth of the
    Rayleigh step) can miss its depth. Issue 13's wood seed 19 (42.7 rev/s, 70 frames at
    953 fps, σ ≈ 0.06°): ω came out at 85.4 rev/s, and sign resolution on that model mixed
    N and −N between the edge-on passages. The lowest ω that fits must be found (0.1 %)."""
    from coinvision.geometry.disk_normals import normal_candidates_array
    from coinvision.normals.signs import estimate_omega
    from coinvision.physics.precession import precession_normals

    rng = np.random.default_rng(19)
    omega = 2 * math.pi * 42.7
    t = np.arange(70) / 953.0
    axis = np.array([0.05, 0.99, 0.1])
    axis /= np.linalg.norm(axis)
    normals = precession_normals(t, axis=axis, psi=psi, omega_n=omega, phase=0.3)
    se = np.full(len(t), math.radians(0.06))
    noisy = normals + rng.normal(size=normals.shape) * se[:, None] / math.sqrt(2)
    noisy /= np.linalg.norm(noisy, axis=1)[:, None]
    cos_b = np.abs(noisy[:, 2])
    theta = np.arctan2(-noisy[:, 0], -noisy[:, 1]) % math.pi  # m̂ = (sin θ, cos θ) ⊥ (N_X, N_Y)
    cands = normal_candidates_array(cos_b, theta)
    best = np.max(np.einsum("kij,kj->ki", cands, noisy), axis=1)
    assert np.all(best > math.cos(math.radians(0.01)))  # the truth is among the candidates
    om = estimate_omega(cands, t, se, np.ones((len(t), 4), bool))
    assert om == pytest.approx(omega, rel=1e-3)


def test_silhouette_error_beyond_its_fit_is_measured_against_the_disk(rng):
    """A cast shadow turns every silhouette (and the mid-plane ellipse under it) by 2° while
    the painted disk stays right: with ``silhouette_excess_min`` set (0.2°; off by default)
    the excess, measured on the frames that show both, is added to the errors of the frames
    whose normal comes from the silhouette alone, so their
    claimed standard errors cover their actual errors (median ratio ≤ 2, as for a normal
    variable: 0.67 sd); without it the fits' own errors claim ~0.05° for 1–2° (ratio > 5)."""
    meas, truth = make_toss(rng, noise=False, gaps=False, n_outliers=0, psi=1.0,
                            radius_px=40.0, axis=np.array([0.9, 0.3, 0.2]))
    turn = math.radians(2.0)
    out = []
    for m in meas:
        n = truth.normals[m.frame]
        e = m.rim.ellipse
        mid_e = project_disk(n, 40.0, (e.cx, e.cy))
        mid = EllipseFit(Ellipse(mid_e.cx, mid_e.cy, mid_e.a, mid_e.b,
                                 (mid_e.theta + turn) % math.pi),
                         rms=0.2, cov=np.diag([1e-4, 1e-4, 1e-4, 1e-4, 1e-6]), n_points=200,
                         method="synthetic")
        rim = EllipseFit(Ellipse(e.cx, e.cy, e.a, e.b, (e.theta + turn) % math.pi), rms=0.2,
                         cov=m.rim.cov, n_points=200, method="synthetic")
        out.append(replace(m, rim=rim, rim_mid=mid))
    for cfg, honest in ((NormalsConfig(silhouette_excess_min=math.radians(0.2)), True),
                        (NormalsConfig(), False)):
        ratios = []
        for f in normals_for_toss(out, META, config=cfg):
            n = truth.normals[f.frame]
            if f.has_candidates and f.source == "rim" and math.acos(abs(n[2])) > 0.3:
                ratios.append(math.radians(_angle_deg(f.candidates, n)) / f.se)
        assert len(ratios) >= 5
        if honest:
            assert np.median(ratios) <= 2.0
        else:
            assert np.median(ratios) > 5.0


def test_mid_plane_off_the_tracked_size_gives_no_normal(rng):
    # a cast shadow joined to the outline in every 5th frame: its mid-plane ellipse 10 %
    # too long and 30 % too wide (shadow seed 19 of the scenes study: 6-48 % too long, the
    # normals 1-4° off); whole frames are exact. Those frames give no normal (flag
    # outline_size); with the check off (size_track_frames = 0) they do
    meas, truth = make_toss(rng, noise=False, gaps=False, n_outliers=0, psi=1.2,
                            radius_px=40.0)
    out, bad = [], set()
    for m in meas:
        e = m.rim.ellipse
        mid = project_disk(truth.normals[m.frame], 40.0, (e.cx, e.cy))
        if m.frame % 5 == 0:
            mid = Ellipse(mid.cx, mid.cy, 1.10 * mid.a, 1.3 * mid.b, mid.theta)
            bad.add(m.frame)
        fit = EllipseFit(mid, rms=0.2, cov=m.rim.cov, n_points=200, method="synthetic")
        out.append(replace(m, rim_mid=fit, inner=None, marker_uv=None, heads_visible=None,
                           flags=frozenset({"inner_missing"})))
    fns = normals_for_toss(out, META)
    assert {f.frame for f in fns if "outline_size" in f.flags} == bad
    assert all(f.source == "none" for f in fns if f.frame in bad)
    assert all(f.source == "rim" for f in fns if f.frame not in bad)
    off = normals_for_toss(out, META, config=NormalsConfig(size_track_frames=0))
    assert not any("outline_size" in f.flags for f in off)
    assert all(f.source == "rim" for f in off)
