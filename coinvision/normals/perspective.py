"""Per-frame candidate normals under a pinhole camera (issue 7).

The orthographic normals stage (:mod:`coinvision.normals.candidates`) gives each frame four
Lemma-1 candidates. With a known pinhole camera (:class:`~coinvision.camera.
PinholeCamera`) this module replaces them, in the same 4-row layout, by the exact perspective
poses, and fixes the tilt in one frame where both circles are seen.

Conventions: docs/conventions.md §1 (image (u, v) px, u right, v down; camera frame X = +u,
Y = −v, Z toward the viewer, the camera looking along −Z; N the *heads* normal). Candidate
rows follow :data:`coinvision.geometry.disk_normals.SIGN_PATTERNS`, (σ₁, σ₂) = (+,+), (−,+),
(+,−), (−,−): with p₊, p₋ the two poses of the face seen (the normal toward the camera,
ordered like the orthographic σ₁ = +1, −1 candidates, :func:`~coinvision.camera.circle_poses`),
the rows are (p₊, p₋, −p₋, −p₊): rows 0–1 are "heads seen", rows 2–3 "tails seen".

The geometry of the painted coin's two circles (the tilt in one frame from the disk's
thickness offset, the concentric pair for the focal length, which pose carries the normal) is
:mod:`coinvision.camera.pairs`'s; this module only applies it frame by frame.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from coinvision.camera.pairs import (
    DEFAULT_PERSPECTIVE,
    PairTilt,
    PerspectiveConfig,
    pair_tilt,
    pose_se_floors,
    rim_fit,
)
from coinvision.camera.pinhole import PinholeCamera
from coinvision.camera.poses import circle_poses
from coinvision.ingest.metadata import TossMeta
from coinvision.measure.types import FrameMeasurement
from coinvision.normals.candidates import FrameNormals

__all__ = ["perspective_frame_normals", "perspective_normals_for_toss"]

log = logging.getLogger(__name__)


# ======================================================================== candidates per frame
def _rows(p_plus: np.ndarray, p_minus: np.ndarray) -> np.ndarray:
    return np.stack((p_plus, p_minus, -p_minus, -p_plus))


def perspective_frame_normals(fn: FrameNormals, m: FrameMeasurement, camera: PinholeCamera,
                              meta: TossMeta | None = None, *,
                              config: PerspectiveConfig = DEFAULT_PERSPECTIVE,
                              inner_trusted: bool | None = None) -> FrameNormals:
    """One frame's candidates replaced by the perspective poses (module docstring).

    Parameters
    ----------
    fn : FrameNormals
        The orthographic normals of the frame (its face cue and standard errors are kept).
    m : FrameMeasurement
        The frame's measurement.
    camera : PinholeCamera
    meta : TossMeta, optional
        Coin dimensions and ``inner_disk_ratio`` (default: US half dollar, 0.5).
    config : PerspectiveConfig, keyword-only
    inner_trusted : bool, optional, keyword-only
        Whether the disk may be used; default: ``fn.source == "inner"`` (the normals stage
        trusted it).

    Returns
    -------
    FrameNormals
        Candidates (4, 3) in the layout of the module docstring, ``allowed_no_face`` from the
        tilt where fixed (flags ``perspective``, and ``tilt_cue`` + ``pair_tilt`` where the
        pair fixed it), then the frame's face cue (``face_sign``) applied to the rows.
        Unchanged if the frame has no candidates or no usable rim.
    """
    if not fn.has_candidates:
        return fn
    meta = meta or TossMeta()
    radius = 0.5 * meta.coin_diameter_mm
    h = meta.coin_thickness_mm
    k = meta.inner_disk_ratio
    use_inner = fn.source == "inner" if inner_trusted is None else inner_trusted
    use_inner = use_inner and m.inner is not None and bool(m.inner)
    rim = rim_fit(m)
    flags = set(fn.flags) - {"tilt_cue", "pair_tilt"}
    tilt: PairTilt | None = None
    try:
        if rim is not None:
            if use_inner:
                tilt = pair_tilt(rim, m.inner, camera, radius_mm=radius, thickness_mm=h,
                                 ratio=k, config=config)
                rim_poses = tilt.poses
            else:
                rim_poses = tuple(circle_poses(rim.ellipse, camera, radius))
        elif use_inner:
            rim_poses = None
        else:
            return fn
        if use_inner and config.use_inner:
            inner_poses = circle_poses(m.inner.ellipse, camera, k * radius)
            if rim_poses is not None:  # order like the rim's
                if inner_poses[0].normal @ rim_poses[0].normal < \
                        inner_poses[1].normal @ rim_poses[0].normal:
                    inner_poses.reverse()
            poses = inner_poses
        else:
            poses = list(rim_poses)  # type: ignore[arg-type]
    except (ValueError, np.linalg.LinAlgError) as exc:
        log.debug("frame %d: perspective poses failed (%s); orthographic candidates kept",
                  fn.frame, exc)
        return fn
    cands = _rows(poses[0].normal, poses[1].normal)
    allowed = np.ones(4, dtype=bool)
    z = float("nan")
    if tilt is not None:
        z = tilt.z
        if config.tilt_fix and tilt.confident:
            allowed = np.array([tilt.index == 0, tilt.index == 1, tilt.index == 1,
                                tilt.index == 0])
            flags |= {"tilt_cue", "pair_tilt"}
    flags.add("perspective")
    # (the silhouette's normals were ≈ 2.5° short of edge-on on renders: pose_se_floors)
    kind = "inner" if use_inner and config.use_inner else (
        "mid" if rim is not None and rim is m.rim_mid else "silhouette")
    floor_t, floor_a = pose_se_floors(kind, poses[0], rim.ellipse.a if kind == "mid" else 0.0,
                                      0.5 * h / radius, config)
    se_t, se_a = math.hypot(fn.se_tilt, floor_t), math.hypot(fn.se_azimuth, floor_a)
    return _apply_face(replace(fn, candidates=cands, allowed=allowed.copy(),
                               allowed_no_face=allowed, flags=frozenset(flags),
                               tilt_offset_z=z, se_tilt=se_t, se_azimuth=se_a,
                               se=math.hypot(se_t, se_a)))


def _apply_face(fn: FrameNormals) -> FrameNormals:
    """The frame's face cue (``fn.face_sign``, set by the normals stage's face rule) on the
    perspective rows: +1 (heads seen) allows rows 0–1, −1 rows 2–3. Under perspective
    "seen" means facing the camera centre, which is not N_Z > 0 for a coin off the axis and
    nearly edge-on, so the orthographic rule's N_Z test is not used."""
    base = fn.allowed_no_face if fn.allowed_no_face is not None else np.ones(4, bool)
    flags = set(fn.flags) - {"face_cue"}
    allowed = base.copy()
    sign = int(fn.face_sign)
    if sign:
        face_ok = np.array([sign > 0, sign > 0, sign < 0, sign < 0])
        if np.any(allowed & face_ok):
            allowed &= face_ok
            flags.add("face_cue")
        else:
            sign = 0
    if not np.any(allowed):
        allowed[:] = True
    return replace(fn, allowed=allowed, face_sign=sign, flags=frozenset(flags))


def perspective_normals_for_toss(fns: Sequence[FrameNormals],
                                 measurements: Sequence[FrameMeasurement],
                                 camera: PinholeCamera, meta: TossMeta | None = None, *,
                                 config: PerspectiveConfig = DEFAULT_PERSPECTIVE
                                 ) -> list[FrameNormals]:
    """:func:`perspective_frame_normals` of every frame (``fns`` from
    :func:`~coinvision.normals.candidates.normals_for_toss`, matched by frame index)."""
    by_frame = {int(m.frame): m for m in measurements}
    out = []
    for fn in fns:
        m = by_frame.get(int(fn.frame))
        out.append(fn if m is None else
                   perspective_frame_normals(fn, m, camera, meta, config=config))
    n_fixed = sum("pair_tilt" in f.flags for f in out)
    log.debug("perspective normals: tilt fixed by the pair in %d of %d frames", n_fixed,
              sum(f.has_candidates for f in out))
    return out
