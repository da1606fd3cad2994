"""The focal length's refinement weighs each frame's recomputed pose by the perspective
normals' errors (``coinvision.camera.decide._refine_floors``; issue 14, close seed 4).

Near edge-on no mid-plane ellipse is fitted and the refinement takes the thick coin's
silhouette as the circle's image: its b/a exceeds cos β by up to h/(2ρ), so the pose is
off in tilt by degrees, while the orthographic normals' errors (which model the thickness)
are hundredths of a degree. Here the silhouette of a thick coin seen through a close pinhole
camera is computed exactly (the hull of its two faces' images) and its pose's error is
compared with the error the refinement states.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import cv2
import numpy as np

from coinvision.camera.decide import CameraConfig, CameraModel, _refine_rows
from coinvision.camera.pinhole import PinholeCamera
from coinvision.camera.poses import circle_poses
from coinvision.ingest.metadata import TossMeta
from coinvision.measure.rim import _first_ellipse

META = TossMeta()                      # US half dollar: 30.6 mm, 2.15 mm thick
F, U0, V0 = 892.8, 255.5, 191.5        # the close study's camera (32° field, 512×384)


def _pose(beta_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """A coin 250 mm away, off the axis, its normal β from the line of sight."""
    centre = np.array([25.0, -12.0, -250.0])
    sight = -centre / np.linalg.norm(centre)
    side = np.cross(sight, [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    b = math.radians(beta_deg)
    return centre, math.cos(b) * sight + math.sin(b) * side


def _silhouette(cam: PinholeCamera, centre: np.ndarray, normal: np.ndarray):
    """The ellipse fitted to the exact outline of the thick coin (both faces' rims, 2000
    points each, their convex hull), px."""
    r, h = 0.5 * META.coin_diameter_mm, META.coin_thickness_mm
    e1 = np.cross(normal, [0.0, 0.0, 1.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    phi = np.linspace(0, 2 * math.pi, 2000, endpoint=False)
    ring = r * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    pts = np.concatenate([cam.project(centre + s * 0.5 * h * normal + ring) for s in (-1, 1)])
    hull = cv2.convexHull(pts.astype(np.float32))[:, 0, :].astype(np.float64)
    return _first_ellipse(hull)


def _rows(fit_rim, fit_mid, se: float):
    n = 10
    ms = [SimpleNamespace(frame=k, t=k / 600.0, inner=None, rim=fit_rim, rim_mid=fit_mid)
          for k in range(n)]
    fns = [SimpleNamespace(frame=k, source="rim", se_tilt=se, se_azimuth=se)
           for k in range(n)]
    cam = CameraModel("pinhole", F, 1.0, U0, V0, "estimated")
    return _refine_rows(ms, fns, np.arange(n), np.zeros(n, int), np.ones(n, bool),
                        np.tile([0.0, 0.0, 1.0], (n, 1)), META, CameraConfig(), cam)


def test_silhouette_rows_carry_the_thickness():
    cam = PinholeCamera(F, U0, V0)
    se = math.radians(0.06)            # the orthographic normals' tilt error near edge-on
    for beta in (86.0, 87.5, 89.0):
        centre, normal = _pose(beta)
        sil = _silhouette(cam, centre, normal)
        assert sil.b / sil.a < 0.15    # edge-on: no mid-plane ellipse is fitted
        err = min(math.acos(min(abs(float(p.normal @ normal)), 1.0))
                  for p in circle_poses(sil, cam, 0.5 * META.coin_diameter_mm))
        assert err > 10 * se           # degrees off: far outside the orthographic error
        rows = _rows(SimpleNamespace(ellipse=sil), None, se)
        assert rows is not None
        se_t = rows[0][6]
        # the stated tilt error covers the pose's error (within 2σ), and is no wider than
        # the fold's reach atan(h/2ρ) plus the flat floor (not an arbitrary blanket)
        assert err <= 2.0 * se_t
        assert se_t <= math.hypot(se, math.atan(META.coin_thickness_mm / META.coin_diameter_mm),
                                  math.radians(0.3)) + 1e-12


def test_midplane_rows_keep_their_geometry():
    # the exact mid-plane ellipse: its pose is right, and its floor is the outline's model
    # error through the geometry (0.25 px on a = 55 px: ≈ 0.3° in tilt near edge-on), far
    # below the silhouette's
    cam = PinholeCamera(F, U0, V0)
    centre, normal = _pose(80.0)
    mid = cam.ellipse_of_circle(centre, normal, 0.5 * META.coin_diameter_mm)
    err = min(math.acos(min(abs(float(p.normal @ normal)), 1.0))
              for p in circle_poses(mid, cam, 0.5 * META.coin_diameter_mm))
    assert err < math.radians(0.01)    # the exact conic: only the pose's rounding is left
    rows = _rows(SimpleNamespace(ellipse=mid), SimpleNamespace(ellipse=mid), 0.001)
    se_t = rows[0][6]
    # the floor's order, ≈ 0.3° (a factor ~3 either side: its value depends on the pose's
    # geometry), and far below the silhouette's ≈ 4° above
    assert math.radians(0.1) < se_t < math.radians(1.0)
