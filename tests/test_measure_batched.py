"""The measurement's fits made for many frames at once: the same as frame by frame, and what
happens when a fit cannot be completed."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import coinvision.measure.frame as frame_mod
from coinvision.geometry.ellipse import FitFailure
from coinvision.measure import MeasureConfig, measure_frame, measure_frames
from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams


@pytest.fixture(scope="module")
def clip():
    frames, _ = render_toss(TossParams(n_frames=16, fps=500.0),
                            CameraParams(width=320, height=240, scale_px_per_mm=2.4),
                            RenderParams(noise_sigma=2.0, blur=0.1, marker=True), seed=5)
    return [SimpleNamespace(index=i, t=i / 500.0, image=im) for i, im in enumerate(frames)]


@pytest.mark.parametrize("cfg", [MeasureConfig(), MeasureConfig(fit_method="direct"),
                                 MeasureConfig(refine_all=True)])
def test_batched_fits_equal_frame_by_frame(clip, cfg):
    """measure_frames completes all frames' fits together; each frame's own measure_frame,
    given the same tracking hint, gives the same numbers."""
    batched = measure_frames(clip, cfg)
    seen = []
    for fr, m in zip(clip, batched):
        hint = frame_mod._predict(seen, fr.index)
        one = measure_frame(fr.image, cfg, frame=fr.index, t=fr.t, hint=hint)
        assert one.flags == m.flags and one.reason == m.reason
        for name in ("rim", "inner", "rim_mid"):
            f1, f2 = getattr(one, name), getattr(m, name)
            assert (f1 is None) == (f2 is None)
            if f1 is not None:
                np.testing.assert_array_equal(f1.ellipse.params, f2.ellipse.params)
                np.testing.assert_array_equal(f1.cov, f2.cov)
                assert f1.method == f2.method
        rim = frame_mod._measure(fr.image, cfg, fr.index, fr.t, hint)[2]   # what it tracks
        if rim is not None:
            seen = [*seen[-1:], (fr.index, rim)]
    assert sum(m.usable for m in batched) >= 12
    methods = {m.inner.method for m in batched if m.inner is not None}
    assert methods == ({"direct"} if cfg.fit_method == "direct" else {"refined"})


def test_a_failed_refinement_keeps_the_algebraic_fit(clip, monkeypatch):
    """Every refinement fails (no Gauss–Newton step, and the one-at-a-time refined fit
    fails too): complete_fits keeps each set's algebraic fit with its errors."""
    import coinvision.geometry.ellipse_batch as batch

    real = batch._odr

    def no_step(pts, off, q0, refine, *args):       # every refinement's step fails
        q, G, Hinv, status = real(pts, off, q0, np.zeros_like(refine), *args)
        status[refine != 0] = batch.FAILED
        return q, G, Hinv, status

    monkeypatch.setattr(batch, "_odr", no_step)
    monkeypatch.setattr(batch, "fit_ellipse", lambda p, **kw: FitFailure("test: no refinement"))
    ms = measure_frames(clip, MeasureConfig())
    inner = [m.inner for m in ms if m.inner is not None]
    assert inner and {f.method for f in inner} == {"ams"}     # the inner disk's AMS fit
    assert all(np.isfinite(f.cov[:4, :4]).all() for f in inner)


def test_a_failed_rim_fit_rejects_the_frame(clip, monkeypatch):
    usable = [m.usable for m in measure_frames(clip[:6], MeasureConfig())]
    assert sum(usable) >= 3

    def fail_rim(points, ellipses, methods, refine, **kw):
        return [FitFailure("test: no fit")] * len(points)

    monkeypatch.setattr(frame_mod, "complete_fits", fail_rim)
    ms = measure_frames(clip[:6], MeasureConfig())
    assert all(not m.usable and "occluded_or_poor_fit" in m.flags for m in ms)
    assert all(m.reason == "rim fit failed: test: no fit" for m, u in zip(ms, usable) if u)
