"""Issue 13: the stated errors of normals from the silhouette (no painted disk) near face-on.

Within ~30° of face-on the silhouette of the unpainted face is nearly a circle: its axes
differ by a fraction of a pixel there, and an outline displaced by a few hundredths of a pixel
(the coin's side band lit or shaded) turns the fitted ellipse and so the normal by degrees,
which the fit's point noise does not see (``NormalsConfig.silhouette_systematic_px``, and the
fold of the thick-rim relation for the mid-plane ellipse). Rendered: the scenes study's plain
seed 2, whose tails face passes within 5° of face-on twice.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_scene_frames import _scene

from coinvision.ingest.metadata import TossMeta
from coinvision.measure.config import MeasureConfig
from coinvision.measure.frame import measure_frames
from coinvision.normals.candidates import NormalsConfig, normals_for_toss


@pytest.fixture(scope="module")
def tails_near_face_on():
    frames, truth = _scene("plain", 2)
    ms = measure_frames(iter(frames), MeasureConfig())
    return ms, truth


def _z_near_face_on(ms, truth, cfg: NormalsConfig) -> np.ndarray:
    """Angle to the true normal over the stated error (quadrature of tilt and azimuth: its
    root mean square is 1 where the errors are honest), silhouette frames within 30°."""
    z = []
    for fn in normals_for_toss(ms, TossMeta(), config=cfg):
        n = np.asarray(truth["frames"][fn.frame]["normal"])
        if fn.source != "rim" or math.degrees(math.acos(abs(n[2]))) > 30.0:
            continue
        ang = float(np.min(np.arccos(np.clip(fn.candidates @ n, -1.0, 1.0))))
        z.append(ang / fn.se)
    return np.array(z)


def test_face_on_silhouette_errors_cover_their_scatter(tails_near_face_on):
    ms, truth = tails_near_face_on
    z = _z_near_face_on(ms, truth, NormalsConfig())
    assert len(z) >= 8
    # honest errors: z² has mean 1 and variance 1 per frame (angle² over se², se the
    # quadrature of two equal directions), so over n ≥ 8 frames mean(z²) < 1 + 3/√8 ≈ 2.1
    # (rms < 1.45) at 3 sigma; the painted disk's well-conditioned errors are themselves
    # understated by ~1.3 on these renders (rms z 1.2-1.7), 1.45 x 1.3 ≈ 1.9 < 2. None may
    # lie beyond the outlier test's 5 sigma (SignsConfig.outlier_z), which would drop it
    assert math.sqrt(np.mean(z ** 2)) < 2.0
    assert z.max() < 5.0


def test_without_the_systematic_term_face_on_errors_are_understated(tails_near_face_on):
    # the failure the term fixes: with it off, the fit's noise alone claims 0.1° where the
    # normals err by degrees, beyond the outlier test's 5 sigma (SignsConfig.outlier_z), so
    # these frames were dropped (as 5-65 sigma outliers)
    ms, truth = tails_near_face_on
    z = _z_near_face_on(ms, truth, NormalsConfig(silhouette_systematic_px=0.0))
    assert math.sqrt(np.mean(z ** 2)) > 5.0
