"""The camera_ball study's edge locators on synthetic balls of known size (issue 12).

The study argues that ``ball_12bit.mraw``'s radius trend is the ball's, from where the edge is
at several grey levels and directions (``edge_evidence``) and from a constant-size control
(``constant_ball``). Both are checked here against balls drawn with a known radius per frame.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from scipy.special import erf

TOP = 4095.0


def _study():
    return importlib.import_module("pipelines.studies.camera_ball")


def _balls(growth: float, n: int = 15) -> list[np.ndarray]:
    """Dark balls (level 500) on a backlight clipped at full scale (true level 6000), blur
    σ 1 px, radius 40 + growth·k px, moving 2.65 px a frame down, 12-bit ``uint16``."""
    vv, uu = np.mgrid[:160, :160]
    out = []
    for k in range(n):
        d = np.hypot(uu - 80.3 - 0.013 * k, vv - 60.2 - 2.65 * k) - (40.0 + growth * k)
        img = 500.0 + 5500.0 * 0.5 * (1.0 + erf(d / np.sqrt(2.0)))
        out.append(np.clip(np.rint(img), 0, TOP).astype(np.uint16))
    return out


@pytest.fixture(scope="module")
def study():
    return _study()


@pytest.mark.parametrize("growth", [0.0, 0.01])
def test_edge_evidence_and_measurement_follow_the_true_radius(study, growth):
    imgs = _balls(growth)
    frames = [study._Frame(k, k / 30000.0, im, 12) for k, im in enumerate(imgs)]
    ells = study.measured_ellipses(frames)
    assert len(ells) == len(imgs)
    ev = study.edge_evidence(imgs, ells, TOP)
    # every level's trend follows the rigid growth: over the whole outline the bilinear
    # samples' pixel-phase error averages out (measured ≤ 8e-4 px/frame); a quarter of the
    # outline keeps some of it (the top and bottom edges change phase by 0.65 px a frame:
    # measured ≤ 3e-3 px/frame), which bounds what the directions can tell apart
    assert np.allclose(ev["level_trend"][:, 0], growth, atol=1.5e-3)
    assert np.allclose(ev["level_trend"][:, 1:], growth, atol=4e-3)
    # the steepest point's sub-pixel place (a parabola through three gradient samples) carries
    # more of that phase error than a level crossing: on a quarter outline up to 4.3e-3
    # px/frame (OpenCV 4.14's remap); 6e-3 still tells 0 from the 0.01 px/frame growth
    assert abs(ev["gradmax_trend"][0] - growth) < 1.5e-3
    assert np.allclose(ev["gradmax_trend"][1:], growth, atol=6e-3)
    assert abs(ev["width_trend"]) < 1e-3
    assert np.all(ev["frames"]["background_at_top"] > 0.99)
    r = study.measured(frames)
    assert r["radius_trend_px_per_frame"] == pytest.approx(growth, abs=1e-3)


def test_constant_ball_control_has_constant_radius(study):
    """Drawn from a growing ball's first frame, the control's radius has no trend."""
    imgs = _balls(0.01)
    frames = [study._Frame(k, 0.0, im, 12) for k, im in enumerate(imgs)]
    ells = study.measured_ellipses(frames)
    ctl = study.constant_ball(imgs, ells, TOP, noise_sd=0.0)
    r = study.measured([study._Frame(k, 0.0, im, 12) for k, im in enumerate(ctl)])
    assert r["frames"] == len(imgs)
    # the real growth is 0.01 px/frame: the control must lose it (to the locator's ~1e-3)
    assert abs(r["radius_trend_px_per_frame"]) < 1.5e-3
