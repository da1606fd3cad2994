"""Accuracy on the renderer's footage (issue 5's acceptance, in small): regression tests.

Each test renders a short toss (orthographic, US half dollar) with a fixed seed and checks a
stage against the renderer's truth: the marker detection against ``marker_uv`` and
``visible_face``; the normals against ``normal``; ψ against ``motion.psi``. The bigger sweep
is marked ``slow``.
"""

from __future__ import annotations

import functools
import math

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
