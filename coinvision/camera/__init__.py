"""The camera of a toss: its model, its decision and its estimation, in one place.

The toss flows ingest → measure → **camera** → normals → estimate. This package knows how
points of the scene become pixels and back; nothing here depends on the normals or estimate
stages.

The small interface
-------------------
- :class:`PinholeCamera` (:mod:`~coinvision.camera.pinhole`): ``project`` (camera-frame
  points, mm → pixels), ``rays`` (back-project pixels → unit viewing directions),
  ``image_of_circle``.
- Pose from an ellipse pair: :func:`circle_poses` (one circle), :func:`concentric_pose` and
  :func:`pair_tilt` (the rim and the painted disk, :mod:`~coinvision.camera.pairs`).
- The camera decision and estimation: :func:`decide_camera` (orthographic or pinhole; focal
  length given or estimated, :func:`estimate_focal_length`) and :func:`refine_focal_length`
  (:mod:`~coinvision.camera.decide`).

Modules: :mod:`~coinvision.camera.conics` (conic matrices), :mod:`~coinvision.camera.pinhole`,
:mod:`~coinvision.camera.poses`, :mod:`~coinvision.camera.pairs`,
:mod:`~coinvision.camera.focal` (+ :mod:`~coinvision.camera.batched`,
:mod:`~coinvision.camera.settings`), :mod:`~coinvision.camera.bias`,
:mod:`~coinvision.camera.decide`. Conventions: ``docs/conventions.md`` §1 (image (u, v) px, u
right, v down; camera frame X = +u, Y = −v, Z toward the viewer; the camera looks along −Z).
"""

from coinvision.camera.bias import orthographic_bias_deg
from coinvision.camera.conics import conic_matrix, ellipse_from_conic
from coinvision.camera.decide import (
    CAMERA_MODES,
    CameraConfig,
    CameraModel,
    calibration_with_camera,
    decide_camera,
    refine_focal_length,
)
from coinvision.camera.focal import FocalLengthEstimate, estimate_focal_length
from coinvision.camera.pairs import PerspectiveConfig, concentric_pairs, midplane_inner, pair_tilt
from coinvision.camera.pinhole import PinholeCamera
from coinvision.camera.poses import CirclePose, circle_poses, concentric_pose, resolve_tilt
from coinvision.camera.settings import FocalLengthConfig

__all__ = [
    "CAMERA_MODES",
    "CameraConfig",
    "CameraModel",
    "CirclePose",
    "FocalLengthConfig",
    "FocalLengthEstimate",
    "PerspectiveConfig",
    "PinholeCamera",
    "calibration_with_camera",
    "circle_poses",
    "concentric_pairs",
    "concentric_pose",
    "conic_matrix",
    "decide_camera",
    "ellipse_from_conic",
    "estimate_focal_length",
    "midplane_inner",
    "orthographic_bias_deg",
    "pair_tilt",
    "refine_focal_length",
    "resolve_tilt",
]
