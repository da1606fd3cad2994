"""Which ψ is reported when the three estimates do not all agree (estimate_toss, auto)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from coinvision.ingest.toss import open_toss
from coinvision.pipeline import analyse_toss
from coinvision.pipeline_config import load_pipeline
from coinvision.synth.footage import toss_meta, write_toss
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams


def test_near_half_pi_no_wrong_sign_normals_pull_the_plane_fit(tmp_path):
    # The paper's Table 2 value no. 23 as rendered by pipelines/studies/paper_tables.py. Near
    # ψ = π/2 a few wrong-sign normals used to pull the (non-robust) plane fit 0.09 rad away
    # (0.029 once the global sign resolution compared its starts on one scale), while the
    # robust model fit and the independent Berry phase agreed with the truth. Since the
    # edge-on silhouettes take their size from the track and ω's sub-harmonic is searched
    # (issue 13) those normals are right: all three estimates agree with the truth (0.002
    # rad: the per-frame spread over ~90 frames), the model is reported and its interval
    # covers. The rule for estimates that disagree is tested below on its own.
    psi, seed = 1.5176, 2007 + 23
    rng = np.random.default_rng(seed)
    toss = TossParams(psi=psi, rev_s=float(rng.uniform(35, 41)),
                      m_azimuth=float(rng.uniform(0, 2 * math.pi)),
                      spin0=float(rng.uniform(0, 2 * math.pi)), n_frames=100)
    render = RenderParams(marker=True, noise_sigma=2.0, blur=0.15, background="gradient")
    frames, truth = render_toss(toss, render=render, seed=seed)
    write_toss(tmp_path / "toss23", frames, truth, toss_meta(truth))
    # the plain threshold's segmentation, pinned: the situation is the estimate stage's, and
    # the clip's choice of segmentation (a tie here) would change the frames it is built on
    base = load_pipeline("default")
    pipe = replace(base, measure={**base.measure, "background": "off"})
    est = analyse_toss(open_toss(tmp_path / "toss23"), pipe).estimate
    assert est is not None and est.psi_berry is not None
    for value in (est.psi_plane, est.psi_model, est.psi_berry):
        assert abs(value - psi) < 0.002
    assert est.psi_method == "model"
    # the reported interval covers the render's truth and stays informative
    lo, hi = est.psi_ci95
    assert lo <= psi <= hi and hi - lo < 0.01


def _estimate(name: str, psi: float, ok: bool = True):
    from coinvision.estimate.registry import PsiEstimate

    return PsiEstimate(name=name, psi=psi, ci95=(psi - 0.01, psi + 0.01), axis=None, ok=ok)


def test_disagreeing_model_and_plane_the_berry_phase_decides():
    """When the model and plane fits disagree, the model is reported only if the Berry phase
    backs it (with a warning saying so); otherwise the plane fit, and a model that failed is
    never reported."""
    from coinvision.estimate.toss import EstimateConfig, _choose

    results = {"plane": _estimate("plane", 1.40), "model": _estimate("model", 1.48),
               "berry": _estimate("berry", 1.479)}
    cfg = EstimateConfig()
    warnings: list[str] = []
    assert _choose(results, cfg, agree=False, berry_backs_model=True, warnings=warnings) == "model"
    assert any("Berry phase agrees with the model" in w for w in warnings)
    warnings.clear()
    assert _choose(results, cfg, agree=False, berry_backs_model=False,
                   warnings=warnings) == "plane"
    assert any("reporting the plane fit" in w for w in warnings)
    warnings.clear()
    assert _choose(results, cfg, agree=True, berry_backs_model=False, warnings=warnings) == "model"
    assert warnings == []
    failed = {**results, "model": _estimate("model", 1.48, ok=False)}
    assert _choose(failed, cfg, agree=True, berry_backs_model=True, warnings=warnings) == "plane"
