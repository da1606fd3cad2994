"""The camera's intrinsics through the pipeline: undistorted edge points, given intrinsics."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from coinvision.ingest.frames import Frame
from coinvision.measure.frame import measure_frames
from coinvision.synth.camera import CameraParams
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams

STUDIES = Path(__file__).resolve().parents[1] / "pipelines" / "studies"


def test_point_map_moves_the_fitted_points_not_the_tracking():
    frames, _ = render_toss(TossParams(n_frames=40),
                            CameraParams(), RenderParams(marker=True), seed=3)
    seq = [Frame(index=k, t=k / 600, image=im, source=f"f{k}")
           for k, im in enumerate(frames) if k >= 30]
    plain = measure_frames(seq)
    moved = measure_frames(seq, point_map=lambda p, k, name: np.add(p, (5.0, -3.0)))
    assert sum(m.rim is not None for m in plain) >= 5
    for a, b in zip(plain, moved):
        assert (a.rim is None) == (b.rim is None)
        if a.rim is None:
            continue
        # the same points shifted: the same fit shifted (to the fit's convergence, 1e-6 px)
        assert (b.rim.ellipse.cx - a.rim.ellipse.cx, b.rim.ellipse.cy - a.rim.ellipse.cy) == \
            pytest.approx((5.0, -3.0), abs=1e-6)
        assert b.rim.ellipse.a == pytest.approx(a.rim.ellipse.a, abs=1e-6)
        if a.marker_uv is not None:
            assert np.allclose(np.subtract(b.marker_uv, a.marker_uv), (5.0, -3.0))


@pytest.mark.slow
def test_barrel_distortion_with_and_without_calibration(tmp_path):
    sys.path.insert(0, str(STUDIES))
    try:
        import lens as study
    finally:
        sys.path.remove(str(STUDIES))
    rows = {r["run"]: r for r in study.run_toss(tmp_path, "barrel", 0)}
    given = rows["given"]
    # calibration given: as accurate as the undistorted render (0.15°), goal 0.2°
    assert given["normal_med_deg"] <= 0.2
    assert given["normal_med_deg"] <= rows["no_distortion"]["normal_med_deg"] + 0.03
    assert given["dpsi"] <= 0.002 and given["swaps"] == 0
    summary = json.loads((tmp_path / "barrel000_given" / "toss.json").read_text())
    assert summary["dist_coeffs"][0] == -0.08 and math.isclose(summary["camera_matrix"][0][0],
                                                               732.0)
