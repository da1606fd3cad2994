"""Accuracy on the renderer's footage (issue 5's acceptance, in small): regression tests.

Each test renders a short toss (orthographic, US half dollar) with a fixed seed and checks a
stage against the renderer's truth: the marker detection against ``marker_uv`` and
``visible_face``; the normals against ``normal``; ψ against ``motion.psi``. The bigger sweep
is marked ``slow``.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest

from coinvision.measure import MeasureConfig, measure_frame
from coinvision.physics.coin import US_HALF_DOLLAR
from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams

H_RHO = US_HALF_DOLLAR.thickness_ratio


@functools.lru_cache(maxsize=8)
def _render(psi: float, rev_s: float, m_azimuth: float, spin0: float, fps: float, n: int,
            scale: float, marker: bool, tails: str, noise: float, blur: float, seed: int):
    toss = TossParams(psi=psi, rev_s=rev_s, m_azimuth=m_azimuth, spin0=spin0, fps=fps,
                      n_frames=n)
    camera = CameraParams(scale_px_per_mm=scale)
    render = RenderParams(marker=marker, tails=tails, background="gradient",
                          noise_sigma=noise, blur=blur)
    return render_toss(toss, camera, render, seed=seed)


# toss001 of the study (seed 1): psi 0.654, tails black, marker on; the black tails face with
# its grey shaded rim band faces the camera in every frame
TOSS001 = dict(psi=0.6542507856100082, rev_s=43.38, m_azimuth=1.959, spin0=2.66, fps=707.0,
               n=24, scale=3.58, marker=True, tails="black", noise=1.9, blur=0.01, seed=1)
# the same coin flipped over so both faces show, with the marker
TOSS_BOTH = dict(psi=1.2, rev_s=38.0, m_azimuth=0.7, spin0=0.3, fps=600.0, n=30, scale=3.0,
                 marker=True, tails="black", noise=2.5, blur=0.15, seed=7)


@pytest.mark.parametrize("spec", [TOSS001, TOSS_BOTH], ids=["tails-only", "both-faces"])
def test_marker_not_found_on_rim_band(spec):
    """The rim band (grey up to 110) is not taken for the marker (grey 128) on the tails face;
    the marker is found, within 0.5 px, on heads frames not near edge-on."""
    frames, truth = _render(**spec)
    cfg = MeasureConfig(coin_thickness_ratio=H_RHO)
    n_tails = n_heads = 0
    for img, tf in zip(frames, truth["frames"]):
        m = measure_frame(img, cfg)
        if not m.usable:
            continue
        if tf["visible_face"] == "tails":
            n_tails += 1
            assert m.marker_uv is None, (tf["frame"], m.marker_uv)
            assert m.heads_visible is not True, tf["frame"]
        elif tf["visible_face"] == "heads" and abs(tf["cos_view"]) > 0.25:
            n_heads += 1
            assert m.marker_uv is not None, tf["frame"]
            err = math.hypot(m.marker_uv[0] - tf["marker_uv"][0],
                             m.marker_uv[1] - tf["marker_uv"][1])
            assert err < 0.5, (tf["frame"], err)
            assert m.heads_visible is True
    assert n_tails >= 5
    if spec is TOSS_BOTH:
        assert n_heads >= 5


def _analyse(frames, truth, tmp_path, pipeline="default"):
    from coinvision.ingest.toss import open_toss
    from coinvision.pipeline import analyse_toss
    from coinvision.pipeline_config import load_pipeline
    from coinvision.synth.footage import toss_meta, write_toss

    d = tmp_path / "toss"
    write_toss(d, frames, truth, toss_meta(truth))
    return analyse_toss(open_toss(d), load_pipeline(pipeline))


def _folded_err(est, truth):
    psi = truth["motion"]["psi"]
    return abs(est.psi_folded - min(psi, math.pi - psi))


def _covers(est, truth):
    psi = truth["motion"]["psi"]
    lo, hi = est.psi_ci95
    return lo <= psi <= hi or lo <= math.pi - psi <= hi


# psi close to pi/2 with both faces painted: the sign-free invariants fit 2·omega_N as well
# as omega_N (study toss004); and a painted tails face whose disk is no face cue
TOSS_HALF_PI = dict(psi=1.5446, rev_s=33.0, m_azimuth=2.5, spin0=0.4, fps=966.0, n=90,
                    scale=3.53, marker=False, tails="painted", noise=2.7, blur=0.16, seed=4)


@pytest.mark.parametrize("spec", [TOSS001, TOSS_HALF_PI], ids=["tails-only", "half-pi-painted"])
def test_psi_on_renders(spec, tmp_path):
    """ψ (folded) within 0.002 rad of the truth (the README's whole-pipeline max, 0.0012 rad,
    plus a 0.0008 margin for one toss of 60 frames), the 95% interval covering it; omega_N
    right; per-frame normals (up to the symmetries reported unresolved) within 0.5° median
    (the README's 0.06°; 0.5° is the issue-5 acceptance bound this test guards)."""
    frames, truth = _render(**{**spec, "n": max(spec["n"], 60)})
    an = _analyse(frames, truth, tmp_path)
    est = an.estimate
    assert est is not None, an.error
    assert _folded_err(est, truth) <= 0.002
    assert _covers(est, truth)
    assert est.omega_n_rev_s == pytest.approx(truth["motion"]["omega_n_rev_s"], rel=0.01)
    true_n = {f["frame"]: np.array(f["normal"]) for f in truth["frames"]}
    n_est = est.normals[est.used]
    ref = np.array([true_n[int(f)] for f in est.frames[est.used]])
    maps = [np.eye(3)]
    syms = {"face": -np.eye(3), "mirror": np.diag([1.0, 1.0, -1.0]),
            "tilt": np.diag([-1.0, -1.0, 1.0])}
    for u in est.sign_resolution["unresolved"]:
        g = syms[u.split(":", 1)[0]]
        maps = maps + [g @ m for m in maps]
    err = min(np.median(np.degrees(np.arccos(np.clip(np.sum((n_est @ g.T) * ref, 1), -1, 1))))
              for g in maps)
    assert err <= 0.5


def test_face_rule_from_the_footage(tmp_path):
    """One face painted: the disk marks heads (rule 'heads'); both painted without a marker:
    the disk is no face cue (rule 'none', the heads/tails labelling reported unresolved)."""
    from coinvision.normals.candidates import decide_face_rule, normals_for_toss

    for spec, rule in ((TOSS_BOTH, "heads"), (TOSS_HALF_PI, "none")):
        frames, _ = _render(**spec)
        cfg = MeasureConfig(coin_thickness_ratio=H_RHO)
        ms = [measure_frame(img, cfg, frame=k, t=k / spec["fps"]) for k, img in enumerate(frames)]
        assert decide_face_rule(normals_for_toss(ms))[0] == rule


def _study_toss(seed: int) -> dict:
    """A toss of issue 5's acceptance distribution (as pipelines/studies/accuracy.py)."""
    r = np.random.default_rng(seed)
    fps = float(r.uniform(400, 1000))
    n = int(r.integers(60, min(150, int(0.2 * fps)) + 1))
    return dict(psi=float(r.uniform(0.5, 1.57)), rev_s=float(r.uniform(32, 44)),
                m_azimuth=float(r.uniform(0, 2 * math.pi)),
                spin0=float(r.uniform(0, 2 * math.pi)), fps=fps, n=n,
                scale=float(r.uniform(60, 120) / 30.6), marker=bool(r.integers(2)),
                tails="painted" if r.integers(2) else "black", noise=float(r.uniform(0.5, 3.0)),
                blur=float(r.uniform(0.0, 0.3)), seed=seed)


@pytest.mark.slow
def test_acceptance_sweep_on_renders(tmp_path):
    """Eight rendered tosses of the accuracy study's distribution, the README's claims plus a
    stated margin: median |Δψ| ≤ 0.0005 rad (claim 0.0002 over 20 tosses; + 0.0003, as the
    median of 8 scatters more), max ≤ 0.002 (claim 0.0012; + 0.0008), 95% intervals cover in
    ≥ 7 of 8 (the intervals study's 92%); paper2007 measurably worse."""
    errs, cover, errs_paper = [], [], []
    for seed in range(200, 208):
        spec = _study_toss(seed)
        frames, truth = _render(**spec)
        est = _analyse(frames, truth, tmp_path / f"d{seed}").estimate
        errs.append(_folded_err(est, truth))
        cover.append(_covers(est, truth))
        paper = _analyse(frames, truth, tmp_path / f"p{seed}", "paper2007").estimate
        errs_paper.append(_folded_err(paper, truth))
    assert np.median(errs) <= 0.0005
    assert max(errs) <= 0.002
    assert sum(cover) >= 7
    assert np.median(errs_paper) > 5 * np.median(errs)
