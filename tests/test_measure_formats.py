"""The same toss as PNG, 16-bit TIFF and video gives the same measurements (issue 4)."""

from __future__ import annotations

import numpy as np
import pytest

from coinvision.ingest.toss import open_toss
from coinvision.measure.config import MeasureConfig
from coinvision.measure.frame import measure_frames
from coinvision.synth.footage import toss_meta, write_toss
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams

N_FRAMES = 24


def _ellipses(measurements, which):
    out = []
    for m in measurements:
        fit = getattr(m, which)
        e = fit.ellipse if fit is not None else None
        out.append([np.nan] * 5 if e is None else [e.cx, e.cy, e.a, e.b, e.theta])
    return np.array(out)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    root = tmp_path_factory.mktemp("formats")
    toss = TossParams(psi=1.2, n_frames=N_FRAMES)
    measured = {}
    for fmt, bits in (("png", 8), ("tiff16", 16), ("mp4", 8), ("avi", 8)):
        frames, truth = render_toss(toss, render=RenderParams(noise_sigma=2.0, bit_depth=bits),
                                    seed=3)
        written = write_toss(root / fmt, frames, truth, toss_meta(truth), fmt=fmt)
        t = open_toss(root / fmt if fmt in ("png", "tiff16") else written[0])
        measured[fmt] = measure_frames(t.frames, MeasureConfig())
    return measured


def _compare(a, b, *, centre_tol, axis_tol):
    for which in ("rim", "inner"):
        ea, eb = _ellipses(a, which), _ellipses(b, which)
        both = np.isfinite(ea[:, 0]) & np.isfinite(eb[:, 0])
        assert both.sum() >= N_FRAMES // 3
        centre = np.hypot(ea[both, 0] - eb[both, 0], ea[both, 1] - eb[both, 1])
        axes = np.abs(ea[both, 2:4] - eb[both, 2:4])
        assert np.median(centre) <= centre_tol, which
        assert np.median(axes) <= axis_tol, which


def test_tiff16_matches_png(rendered):
    flags_png = [m.flags for m in rendered["png"]]
    flags_tif = [m.flags for m in rendered["tiff16"]]
    assert sum(a == b for a, b in zip(flags_png, flags_tif)) >= N_FRAMES - 1
    _compare(rendered["png"], rendered["tiff16"], centre_tol=0.005, axis_tol=0.005)


def test_lossless_avi_matches_png(rendered):
    _compare(rendered["png"], rendered["avi"], centre_tol=1e-9, axis_tol=1e-9)


def test_mp4_matches_png_within_codec_loss(rendered):
    _compare(rendered["png"], rendered["mp4"], centre_tol=0.05, axis_tol=0.05)
