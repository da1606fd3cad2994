"""The estimated focal length's stated error where the precession model does not refine it
(docs/camera.md, "The estimated focal length"): the concentric pairs' own scatter does not
see a bias the frames share, so an unrefined f carries their model error too
(``FocalLengthEstimate.se_model_f_px``, ``CameraModel.f_refined``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from coinvision.camera.decide import CameraConfig, CameraModel
from coinvision.camera.focal import _Linearisation


def test_shared_bias_bound_is_the_whitened_fits_largest_move():
    """``shared_bias_g``: the largest move of the whitened least-squares ĝ when every used
    frame's residual is displaced by δ px, against an independent computation (the
    linearised fit r_k = j_k·g + b_k solved by numpy's lstsq, for the worst b_k and for
    random ones of the same length)."""
    rng = np.random.default_rng(14)
    m, delta = 40, 0.25
    j = rng.normal(size=(m, 2)) * 800.0                     # ∂r_k/∂g, px per unit g
    w = np.linalg.inv(np.linalg.cholesky(                    # whitening of random covariances
        np.array([a @ a.T + 0.01 * np.eye(2) for a in rng.normal(size=(m, 2, 2)) * 0.1])))
    used = rng.random(m) > 0.2
    wj = np.einsum("mij,mj->mi", w, j)
    jb = np.linalg.norm(np.einsum("mji,mj->mi", w, wj), axis=1)
    jj = float(np.sum(wj[used] ** 2))
    lin = _Linearisation(np.zeros((m, 2)), np.sum(wj ** 2, 1), np.zeros(m), np.zeros(m), jj,
                         0.0, 1.0, jb)
    bound = lin.shared_bias_g(used, delta)

    def moved(b: np.ndarray) -> float:   # ĝ of the whitened fit to residuals b (g = 0 true)
        a = wj[used].reshape(-1, 1)
        y = np.einsum("mij,mj->mi", w, b)[used].reshape(-1)
        return float(np.linalg.lstsq(a, y, rcond=None)[0][0])

    worst = np.einsum("mji,mj->mi", w, wj)
    worst = delta * worst / np.linalg.norm(worst, axis=1)[:, None]
    assert moved(worst) == pytest.approx(bound, rel=1e-9)    # attained by the worst b
    for _ in range(20):                                      # and never exceeded
        u = rng.normal(size=(m, 2))
        assert abs(moved(delta * u / np.linalg.norm(u, axis=1)[:, None])) <= bound * (1 + 1e-9)


def test_camera_model_states_whether_f_was_refined():
    """summary.json's ``camera.f_refined``: true/false for an estimated f under the pinhole
    model, null for a given one and for an orthographic decision."""
    est = CameraModel("pinhole", 727.0, 150.0, 255.5, 191.5, "estimated")
    assert est.to_dict()["f_refined"] is False
    assert CameraModel("pinhole", 893.0, 2.0, 255.5, 191.5, "estimated",
                       f_refined=True).to_dict()["f_refined"] is True
    assert CameraModel("pinhole", 732.0, 0.0, 255.5, 191.5, "toss.json").to_dict()[
        "f_refined"] is None
    assert CameraModel("orthographic", math.inf, math.inf, 255.5, 191.5,
                       "estimated").to_dict()["f_refined"] is None
    assert CameraModel("orthographic", 34226.0, 4e5, 255.5, 191.5,   # decided by the bias
                       "estimated").to_dict()["f_refined"] is None


@pytest.mark.slow
def test_close_seed4_unrefined_error_covers_the_truth(close_seed4):
    """The close study's seed 4 (every frame 79–90° from the line of sight, f = 892.8 px)
    with the refinement off (what a failed refinement reports): the concentric pairs give
    600.7 px. Their own error, ± 11.6 px (main's se_f_px), put the truth 25 of them away;
    with their model error (0.25 px of a bias the frames share) the 95 % interval covers
    it. Refined (the default) the same toss states ``f_refined``."""
    from coinvision.ingest.toss import open_toss
    from coinvision.pipeline import analyse_toss, summary_dict
    from coinvision.pipeline_config import load_pipeline

    d, truth = close_seed4
    f_true = truth["camera"]["focal_px"]
    a = analyse_toss(open_toss(d), load_pipeline("default"),
                     camera_config=CameraConfig(refine=False))
    cam = a.camera
    assert cam.model == "pinhole" and cam.source == "estimated" and not cam.f_refined
    assert summary_dict(a)["camera"]["f_refined"] is False
    est = cam.estimate
    assert est is not None and abs(est.f_px - f_true) > 10 * est.se_f_px   # the pairs' own
    assert cam.se_f_px == pytest.approx(math.hypot(est.se_f_px, est.se_model_f_px))
    assert abs(cam.f_px - f_true) <= 1.96 * cam.se_f_px, (cam.f_px, cam.se_f_px, f_true)
