"""The focal length's refinement repeated while it moves f by more than its own error
(CameraConfig.refine_passes; docs/camera.md, "The estimated focal length"): the refinement
recomputes only the frames kept at the f it starts from, and a first estimate far off leaves
the painted disk's frames out."""

from __future__ import annotations

import math

import pytest

from coinvision.camera.decide import CameraConfig, CameraModel, refine_moved


def _pin(f: float, se: float) -> CameraModel:
    return CameraModel("pinhole", f, se, 255.5, 191.5, "estimated")


def test_refine_moved():
    """Again only when f moved beyond the refined f's standard error, and only pinhole to
    pinhole (an unchanged camera, or one decided orthographic, ends the rounds)."""
    a = _pin(600.0, 11.0)
    assert refine_moved(a, _pin(858.8, 42.4))
    assert not refine_moved(_pin(858.8, 42.4), _pin(891.3, 42.4))
    assert refine_moved(_pin(858.8, 42.4), _pin(891.3, 5.3))
    assert not refine_moved(a, a)
    ortho = CameraModel("orthographic", math.inf, math.inf, 255.5, 191.5, "estimated")
    assert not refine_moved(a, ortho)
    with pytest.raises(ValueError):
        CameraConfig(refine_passes=0)


@pytest.mark.slow
def test_close_camera_seed4_refined_again(close_seed4):
    """The close study's seed 4 (every frame 79–90° from the line of sight, f = 892.8 px):
    the concentric pairs give 601 px, where the sign resolution keeps 6 of the 26 disk
    frames; one refinement from there gives 858.8 ± 42.4 px (3.8 % off); refined again at
    that f (all disk frames kept) f is within 3 % (the issue's goal) and its 95 % interval
    covers the truth."""
    from coinvision.ingest.toss import open_toss
    from coinvision.pipeline import analyse_toss
    from coinvision.pipeline_config import load_pipeline

    d, truth = close_seed4   # f not given
    f_true = truth["camera"]["focal_px"]
    a = analyse_toss(open_toss(d), load_pipeline("default"))
    assert a.camera.model == "pinhole" and a.camera.source == "estimated"
    # 3 %: issue 14's acceptance for close cameras
    assert abs(a.camera.f_px / f_true - 1) < 0.03, (a.camera.f_px, f_true)
    # one pass (CameraConfig(refine_passes=1), main's behaviour) gives 858.8 ± 42.4 px:
    # 3.8 % off, this test's first bound fails there
    assert abs(a.camera.f_px - f_true) <= 1.96 * a.camera.se_f_px
