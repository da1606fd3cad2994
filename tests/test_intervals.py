"""The pose-misfit term's degrees of freedom (``coinvision.estimate.methods.spread_dof``) and
the 95% interval on a short rendered clip (docs/conventions.md §4, "Intervals")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coinvision.estimate.methods import pose_misfit, spread_dof
from coinvision.normals.model import axis_basis


def _phases(n: int, revs: float) -> np.ndarray:
    return np.linspace(0.0, 2 * math.pi * revs, n)


def test_spread_dof_of_white_noise_counts_the_frames():
    """Deviations that do not follow the pose: ν near n − 3, whatever the revolutions.

    Reference (independent of the code's steps): for white noise each harmonic's SS is
    σ²χ²₂ (E[SS²]/2 = 4σ⁴) and the remainder's σ²χ²_d (E[SS²]/d = (d + 2)σ⁴), so
    ν ≈ (n − 3)² / (4(H − 1) + d + 2), a ratio of expectations, not the expectation of the
    ratio: the median of 100 draws lies above it by 12% (n = 45) and 7% (n = 100), with a
    spread of 2.3% and 0.9% (measured over 20 sets of 100 draws); the bound is that bias plus
    4 sd. ν never exceeds n − 3 (Cauchy–Schwarz).
    """
    for n, revs in ((45, 2.2), (100, 5.0)):
        h = int((n / revs) // 2)
        d = n - 1 - 2 * h
        ref = (n - 3) ** 2 / (4 * (h - 1) + d + 2)
        nus = [spread_dof(np.random.default_rng(s).normal(0.0, 1e-3, n), _phases(n, revs),
                          frames_per_rev=n / revs) for s in range(100)]
        assert max(nus) <= n - 3 + 1e-9
        assert np.median(nus) == pytest.approx(ref, rel=0.22)
        assert np.median(nus) > 10 * (revs - 1)  # the revolutions-1 count it replaces


def test_spread_dof_of_a_misfit_that_follows_the_pose():
    """All the variance in one pose harmonic: ν = 2 (its two dimensions); two harmonics of
    equal power: ν = 4. (A noise floor of 10⁻³ of the misfit moves ν by < 1%.)"""
    n, revs = 45, 2.2
    th = _phases(n, revs)
    noise = 1e-3 * np.random.default_rng(1).normal(size=n)
    one = spread_dof(np.cos(2 * th + 0.3) + noise, th, frames_per_rev=n / revs)
    two = spread_dof(np.cos(2 * th + 0.3) + np.sin(3 * th) + noise, th,
                     frames_per_rev=n / revs)
    assert one == pytest.approx(2.0, rel=0.01)
    assert two == pytest.approx(4.0, rel=0.02)


def test_pose_misfit_dof_on_two_revolutions_of_noise():
    """On a clip of ~2 revolutions whose deviations are noise, the term's degrees of freedom
    are those of ~40 frames, not revolutions − 1 = 1 (which made t₀.₉₇₅ = 12.7)."""
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    g1, g2 = axis_basis(axis)
    psi, n = 1.2, 45
    t = np.arange(n) / 800.0
    ph = 2 * math.pi * 38.0 * t  # 2.1 revolutions
    ang = psi + np.random.default_rng(3).normal(0.0, 1e-3, n)
    nv = (np.cos(ang)[:, None] * axis + np.sin(ang)[:, None]
          * (np.cos(ph)[:, None] * g1 + np.sin(ph)[:, None] * g2))
    se, dof = pose_misfit(nv, t, axis, psi)
    assert dof > 15
    assert dof <= n - 3
    # the scale: the spread itself, to 4 sd of a MAD of 45 draws (relative sd 0.18, measured
    # over 1000 draws); how the scale goes with revolutions is tested on 400 frames in
    # test_estimate_registry, where the precision tells σ from σ/√revolutions
    assert se == pytest.approx(1e-3, rel=0.7)


@pytest.mark.slow
def test_short_rendered_clip_interval_covers_and_is_not_wide(tmp_path):
    """A 0.06 s clip (2.3 revolutions, 41 frames at 680 fps; the intervals study's short draw,
    seed 0): the interval covers the truth, is narrower than ±0.005 rad (the largest half
    width on the study's 30 short draws, 0.0042, plus 0.0008; the revolutions − 1 count gave
    this toss ±0.0079), and its width does not make
    the toss ``uncertain`` (this render has both faces painted and no marker, so it is
    uncertain for its face cue alone)."""
    from coinvision.ingest.toss import open_toss
    from coinvision.pipeline import analyse_toss
    from coinvision.pipeline_config import load_pipeline
    from coinvision.synth.footage import toss_meta, write_toss
    from coinvision.synth.render import render_toss
    from pipelines.studies.intervals import short_toss

    frames, truth = render_toss(*short_toss(0), seed=0)
    write_toss(tmp_path / "toss", frames, truth, toss_meta(truth))
    an = analyse_toss(open_toss(tmp_path / "toss"), load_pipeline("default"))
    est = an.estimate
    assert est is not None, an.error
    psi = truth["motion"]["psi"]
    lo, hi = est.psi_ci95
    assert lo <= psi <= hi or lo <= math.pi - psi <= hi
    assert 0.5 * (hi - lo) <= 0.005
    assert not any("interval" in r for r in an.uncertain), an.uncertain
    assert any(r.startswith("heads and tails") for r in an.uncertain)
