"""The batched normals stage (normals_for_frames / normals_for_toss) against the per-frame path.

A rendered toss (orthographic 320×240, coin ≈ 80 px across, marker, black tails, so that it
has inner-disk and rim frames, tilt and face cues, frames showing the unpainted face) is
measured once; every FrameNormals field of the batch must equal that of frame_normals on the
frame alone, bit for bit, under several configurations and with the frames shuffled and
unusable frames mixed in (a frame's result must not depend on its neighbours).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from coinvision.geometry.ellipse import Ellipse, EllipseFit
from coinvision.ingest.metadata import TossMeta
from coinvision.measure import MeasureConfig
from coinvision.measure.frame import measure_frames
from coinvision.measure.types import FrameMeasurement
from coinvision.normals.candidates import (
    NormalsConfig,
    apply_face_rule,
    decide_face_rule,
    frame_normals,
    normals_for_frames,
    normals_for_toss,
    ratio_se_from_fit,
)
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams

META = TossMeta()


def _fields() -> list[str]:
    from coinvision.normals.candidates import FrameNormals
    return [f.name for f in dataclasses.fields(FrameNormals)]


@pytest.fixture(scope="module")
def measured() -> list[FrameMeasurement]:
    toss = TossParams(n_frames=48, fps=600.0)
    frames, _ = render_toss(toss, None, RenderParams(noise_sigma=1.5, marker=True,
                                                     tails="black"), seed=17)
    objs = [SimpleNamespace(index=i, t=i / 600.0, image=im) for i, im in enumerate(frames)]
    ms = measure_frames(objs, MeasureConfig(coin_thickness_ratio=META.coin.thickness_ratio))
    # unusable frames mixed in: no coin at all, and a rim-less frame with only a disk fit
    inner = next(m.inner for m in ms if m.inner)
    ms.append(FrameMeasurement(frame=100, t=100 / 600.0, flags=frozenset({"no_coin"})))
    ms.append(FrameMeasurement(frame=101, t=101 / 600.0, inner=inner,
                               flags=frozenset({"occluded_or_poor_fit"})))
    return ms


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)
                and a.shape == b.shape and a.dtype == b.dtype
                and np.array_equal(a, b, equal_nan=a.dtype.kind == "f"))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a):
        return math.isnan(b)
    return type(a) is type(b) and a == b


def _assert_equal(batch, single) -> None:
    assert len(batch) == len(single)
    for fb, fs in zip(batch, single):
        for name in _fields():
            assert _same(getattr(fb, name), getattr(fs, name)), (fb.frame, name)


def test_render_exercises_every_branch(measured):
    """The render has what the comparisons below need (else they would prove little)."""
    fns = normals_for_toss(measured, META)
    src = [f.source for f in fns]
    assert src.count("inner") >= 5 and src.count("rim") >= 3 and src.count("none") >= 1
    assert sum("tilt_cue" in f.flags for f in fns) >= 3
    assert sum("face_cue" in f.flags for f in fns) >= 10
    assert sum(f.disk_seen is False for f in fns) >= 3
    assert sum(f.marker_seen for f in fns) >= 3
    assert any(f.face_sign < 0 for f in fns) and any(f.face_sign > 0 for f in fns)


@pytest.mark.parametrize("cfg", [
    NormalsConfig(),
    NormalsConfig(face_rule="marker"),
    NormalsConfig(face_cue=False, tilt_cue=False),
    NormalsConfig(source="inner"),
    NormalsConfig(source="rim", model_thickness=False),
    NormalsConfig(model_thickness=False, tilt_cue_z=2.0, face_cue_min_ratio=0.6),
], ids=["default", "marker", "no-cues", "inner", "paper2007", "variant"])
def test_batch_equals_per_frame(measured, cfg, rng):
    """normals_for_toss == frame_normals of each frame (same rule), all fields, bitwise."""
    batch = normals_for_toss(measured, META, config=cfg)
    rule, _ = decide_face_rule(batch, cfg)
    if cfg.face_rule != "auto":
        rule = cfg.face_rule
    if not cfg.face_cue:
        rule = "none"
    assert {f.face_rule for f in batch} == {rule}
    order = sorted(measured, key=lambda m: (m.t, m.frame))
    _assert_equal(batch, [frame_normals(m, META, config=cfg, face_rule=rule) for m in order])
    # any order, any neighbours: the shuffled batch, frame by frame
    perm = rng.permutation(len(measured))
    shuffled = [measured[i] for i in perm]
    _assert_equal(normals_for_frames(shuffled, META, config=cfg, face_rule=rule),
                  [frame_normals(m, META, config=cfg, face_rule=rule) for m in shuffled])


@pytest.mark.parametrize("rule", ["heads", "marker", "none"])
def test_apply_face_rule_equals_batch_rule(measured, rule):
    """Re-resolving a batch's frames under another rule == the batch made with that rule."""
    base = normals_for_frames(measured, META, face_rule="none")
    _assert_equal([apply_face_rule(f, rule) for f in base],
                  normals_for_frames(measured, META, face_rule=rule))


def test_empty_and_bad_rule():
    assert normals_for_toss([], META) == []
    with pytest.raises(ValueError, match="face rule"):
        normals_for_frames([], META, face_rule="auto")


def test_duck_typed_fit_uses_its_own_errors(measured):
    """A fit that is not an EllipseFit (no se_* properties) takes the covariance route of
    ratio_se_from_fit, in the batch as alone; an EllipseFit subclass with its own
    se_axis_ratio is honoured too."""
    m = next(m for m in measured if m.inner and m.rim)
    f = m.inner

    class OwnSe(EllipseFit):
        @property
        def se_axis_ratio(self) -> float:
            return 0.02

        @property
        def se_theta(self) -> float:
            return 0.01

    duck = SimpleNamespace(ellipse=f.ellipse, rms=f.rms, cov=f.cov)
    own = OwnSe(f.ellipse, f.rms, f.cov, f.n_points, f.method)
    for fit, want in ((duck, ratio_se_from_fit(duck)), (own, (0.02, 0.01))):
        mm = replace(m, inner=fit)
        one = frame_normals(mm, META)
        assert one.source == "inner"
        beta = one.tilt
        se_tilt = math.hypot(want[0] / math.sin(beta), NormalsConfig().se_floor)
        assert one.se_tilt == pytest.approx(se_tilt, rel=1e-12)
        _assert_equal(normals_for_frames([measured[0], mm, measured[-1]], META,
                                         face_rule="heads")[1:2], [one])


def test_default_covariance_where_missing():
    """No usable covariance: the configured default standard errors (independent formula)."""
    e = Ellipse(50.0, 50.0, 40.0, 20.0, 0.3)
    bad = EllipseFit(e, 0.2, np.full((5, 5), np.inf), 100, "test")
    cfg = NormalsConfig(model_thickness=False, silhouette_systematic_px=0.0)  # defaults only
    fn = frame_normals(FrameMeasurement(frame=0, t=0.0, rim=bad), META, config=cfg)
    beta = math.acos(0.5)
    assert fn.tilt == pytest.approx(beta, abs=1e-15)
    assert fn.se_tilt == pytest.approx(math.hypot(cfg.default_se_ratio / math.sin(beta),
                                                  cfg.se_floor), rel=1e-12)
    assert fn.se_azimuth == pytest.approx(math.hypot(math.sin(beta) * cfg.default_se_theta,
                                                     cfg.se_floor), rel=1e-12)
