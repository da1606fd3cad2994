"""Sign resolution: global (Viterbi + precession model) vs the paper's greedy rule."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import numpy as np
import pytest
from test_normals_synth import make_toss

from coinvision.normals.candidates import NormalsConfig, normals_for_toss
from coinvision.normals.signs import _viterbi, estimate_omega, resolve_signs

ROT_PI_Z = np.diag([-1.0, -1.0, 1.0])  # −R_z: rotation by π about the line of sight


def _errors_deg(sr, truth, transform=None):
    out = []
    for f, n, k in zip(sr.frames, sr.normals, sr.kept):
        if k:
            ref = truth.normals[int(f)] if transform is None else transform @ truth.normals[int(f)]
            out.append(math.degrees(math.acos(min(1.0, float(n @ ref)))))
    return np.array(out)


def test_viterbi_matches_brute_force(rng):
    for _ in range(20):
        m = int(rng.integers(2, 6))
        unary = rng.random((1, m, 4))
        pair = rng.random((1, m - 1, 4, 4))
        best = min(itertools.product(range(4), repeat=m),
                   key=lambda p: sum(unary[0, k, p[k]] for k in range(m))
                   + sum(pair[0, k, p[k], p[k + 1]] for k in range(m - 1)))
        path, cost = _viterbi(unary, pair)
        assert tuple(path[0]) == best
        ref = (sum(unary[0, k, best[k]] for k in range(m))
               + sum(pair[0, k, best[k], best[k + 1]] for k in range(m - 1)))
        assert cost[0] == pytest.approx(ref)


def test_omega_from_sign_free_invariants(rng):
    for _ in range(5):
        meas, truth = make_toss(rng)
        fns = [f for f in normals_for_toss(meas, truth.meta) if f.has_candidates]
        om = estimate_omega(np.stack([f.candidates for f in fns]), np.array([f.t for f in fns]),
                            np.array([f.se for f in fns]), np.stack([f.allowed for f in fns]))
        assert om == pytest.approx(truth.omega_n, rel=2e-3)


def test_global_resolves_every_kept_frame(rng):
    """Default cues: kept normals match the truth (median ≤ 0.5°; none off by more than both
    5° and 5 of its standard errors). A toss whose heads face never turns toward the camera
    (≈ 1 in 8 of make_toss's) has no tilt cue in any frame under orthographic projection: the
    result may be the truth's −R_z image, and must say the tilt is unresolved."""
    n_tilt = 0
    for _ in range(8):
        meas, truth = make_toss(rng)
        fns = normals_for_toss(meas, truth.meta)
        sr = resolve_signs(fns)
        has_tilt = any("tilt_cue" in f.flags for f in fns if f.has_candidates)
        n_tilt += has_tilt
        se = {f.frame: f.se for f in fns if f.has_candidates}
        err = _errors_deg(sr, truth)
        if not has_tilt:
            assert [u.split(":")[0] for u in sr.unresolved] == ["tilt"]
            err = np.minimum(err, _errors_deg(sr, truth, ROT_PI_Z))
        else:
            assert sr.unresolved == ()
        z = np.radians(err) / np.array([se[int(f)] for f, k in zip(sr.frames, sr.kept) if k])
        assert np.median(err) <= 0.5
        # a wrong sign moves a normal by ≥ 2β, far beyond its errors except face-on, where
        # the thick rim's fold leaves β ≲ 8° undetermined (se ≈ 4.6°)
        assert not np.any((err > 5.0) & (z > 5.0))
        assert sr.counts["frames_in"] == len(meas)
        assert sr.counts["kept"] >= 0.9 * sr.counts["with_candidates"]
        assert not any(int(f) in truth.outliers for f, k in zip(sr.frames, sr.kept) if k)
    assert n_tilt >= 4  # P(≥ 5 of 8 without the tilt cue) ≈ 1e-3


def test_without_tilt_cue_only_the_rotation_about_z_is_ambiguous(rng):
    """Face cue only: the result is the truth or its rotation by π about Z (−R_z), and the
    resolution says the tilt is unresolved."""
    n_ok = 0
    for _ in range(6):
        meas, truth = make_toss(rng)
        sr = resolve_signs(normals_for_toss(meas, truth.meta,
                                            config=NormalsConfig(tilt_cue=False)))
        e0 = np.median(_errors_deg(sr, truth))
        e1 = np.median(_errors_deg(sr, truth, ROT_PI_Z))
        n_ok += min(e0, e1) <= 0.5
        assert any(u.startswith("tilt") for u in sr.unresolved)
    assert n_ok >= 5


def test_paper2007_rule_is_measurably_worse(rng):
    """On the paper's inputs (rim only, thickness ignored) the greedy rule scrambles frames
    that the global method gets right up to the −R_z symmetry."""
    cfg = NormalsConfig(source="rim", model_thickness=False)
    frac_bad = {"global": [], "paper2007": []}
    for _ in range(8):
        meas, truth = make_toss(rng)
        fns = normals_for_toss(meas, truth.meta, config=cfg)
        for method in frac_bad:
            sr = resolve_signs(fns, method=method)
            e = np.minimum(_errors_deg(sr, truth), _errors_deg(sr, truth, ROT_PI_Z))
            bad = min(np.mean(_errors_deg(sr, truth) > 15),
                      np.mean(_errors_deg(sr, truth, ROT_PI_Z) > 15))
            frac_bad[method].append(bad)
            assert len(e)
    assert np.mean(frac_bad["paper2007"]) > 2 * np.mean(frac_bad["global"]) + 0.05


def test_face_cue_breaks_the_global_sign_flip(rng):
    meas, truth = make_toss(rng)
    sr = resolve_signs(normals_for_toss(meas, truth.meta))
    assert np.median(_errors_deg(sr, truth)) < 1.0
    assert np.median(_errors_deg(sr, truth, -np.eye(3))) > 90.0


def test_bad_method_raises():
    with pytest.raises(ValueError, match="method"):
        resolve_signs([], method="nope")


def test_outlier_test_drops_a_frame_by_its_true_error(rng):
    """Issue 13 (frames measured but not used): the outlier test's residual is the frame's
    true error in its stated standard errors, so one frame's rim tilted by 1.5 σ_tilt is
    kept and the same frame tilted by 30 σ_tilt is dropped, every other frame unchanged.
    (On textured-background renders the dropped tails frames are off by 5–265 σ, truth.)"""
    meas, truth = make_toss(rng, psi=1.0, n_outliers=0, gaps=False, n_frames=90, fps=800.0)
    fns = normals_for_toss(meas, truth.meta)
    base = resolve_signs(fns)
    assert base.kept.all()
    # a frame tilted well away from face-on and edge-on, away from the ends
    nz = np.array([abs(truth.normals[m.frame][2]) for m in meas])
    i = int(np.argmin(np.abs(nz[10:-10] - 0.6))) + 10
    f = next(x for x in fns if x.frame == meas[i].frame)
    ee = meas[i].rim.ellipse
    beta = math.acos(nz[i])
    for k, keep in ((1.5, True), (30.0, False)):
        # cos β ≈ b/a: a tilt of k·σ_tilt moves b by k·σ_tilt·a·sin β (to first order)
        bent = replace(ee, b=ee.b - k * f.se_tilt * ee.a * math.sin(beta))
        m2 = list(meas)
        m2[i] = replace(meas[i], rim=replace(meas[i].rim, ellipse=bent))
        sr = resolve_signs(normals_for_toss(m2, truth.meta))
        j = int(np.nonzero(sr.frames == meas[i].frame)[0][0])
        assert bool(sr.kept[j]) is keep
        # the residual is the shift, to the frame's own noise (≈ 1–2 σ) and first order in k
        assert abs(sr.residuals[j] - k) <= 3.0 + 0.1 * k
        others = np.arange(len(sr.frames)) != j
        assert sr.kept[others].all()


def test_frame_with_a_misread_face_is_kept_with_the_models_sign(rng):
    """Issue 13: a heads frame read as tails (its painted disk not found on a textured
    backdrop) has only the wrong-side candidates allowed; the model, fitted under every
    frame's face cue, puts it on the other side. It is kept, with its antipode, within 5 of
    its standard errors of the truth (a wrong sign moves it by ≥ 2β, hundreds of them)."""
    meas, truth = make_toss(rng, psi=1.0, n_outliers=0, gaps=False, n_frames=90, fps=800.0)
    heads = [i for i, m in enumerate(meas) if m.heads_visible and m.inner is not None
             and 0.3 < truth.normals[m.frame][2] < 0.8][:3]
    assert len(heads) == 3
    m2 = list(meas)
    for i in heads:
        m2[i] = replace(meas[i], inner=None, marker_uv=None, heads_visible=False,
                        flags=meas[i].flags | {"inner_missing"})
    fns = normals_for_toss(m2, truth.meta)
    for i in heads:
        f = next(x for x in fns if x.frame == meas[i].frame)
        assert f.face_sign == -1 and not any(f.allowed & (f.candidates[:, 2] > 0))
    sr = resolve_signs(fns)
    assert sr.kept.all()
    for i in heads:
        j = int(np.nonzero(sr.frames == meas[i].frame)[0][0])
        f = next(x for x in fns if x.frame == meas[i].frame)
        err = math.acos(min(1.0, float(sr.normals[j] @ truth.normals[meas[i].frame])))
        assert err <= 5 * f.se
