"""How far orthographic (Lemma-1) normals are from the perspective ones.

Conventions: those of :mod:`coinvision.camera.conics` (image, camera frame, conics,
ellipses; docs/conventions.md §1). Units: px, mm, rad.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np

from coinvision.camera.batched import _batch_cone_normals, _batch_normalise, _batch_params_conic
from coinvision.camera.conics import ConicLike, conic_matrix, ellipse_from_conic
from coinvision.camera.pinhole import PinholeCamera
from coinvision.camera.poses import circle_poses, concentric_pose
from coinvision.geometry.disk_normals import normal_candidates_array
from coinvision.geometry.ellipse import Ellipse

log = logging.getLogger(__name__)

__all__ = ["orthographic_bias_deg"]


# ===================================================================== orthographic bias
def _angle_deg(u: np.ndarray, v: np.ndarray) -> float:
    """Angle between unit vectors, degrees (stable for small angles)."""
    return math.degrees(2.0 * math.atan2(float(np.linalg.norm(u - v)),
                                         float(np.linalg.norm(u + v))))


def _nearest_candidate_deg(ell: Ellipse, normal: np.ndarray) -> float:
    cands = normal_candidates_array(ell.b / ell.a, ell.theta)[0]
    return min(_angle_deg(c, normal) for c in cands)


def orthographic_bias_deg(camera: PinholeCamera, outers: Sequence[ConicLike],
                          inners: Sequence[ConicLike | None] | None = None, *,
                          ratio: float = 0.5) -> np.ndarray:
    """How far the orthographic Lemma-1 normals are from the perspective ones, per frame.

    Parameters
    ----------
    camera : PinholeCamera
    outers : sequence of ConicLike
        The rim's image per frame (the ellipse the orthographic pipeline uses), px.
    inners : sequence of ConicLike or None, optional
        The inner disk's image per frame (None where not seen).
    ratio : float, keyword-only
        Inner/outer radius ratio.

    Returns
    -------
    numpy.ndarray
        (n,) degrees. With the pair: the angle between the concentric-pair perspective normal
        and the nearest of the four orthographic candidates of the rim's ellipse
        (docs/conventions.md §2),
        i.e. the bias even when the tilt and face are chosen right. Without it (or where the
        pair is inconsistent): the larger of the two such angles of the two-fold single-conic
        poses (:func:`circle_poses`), a bound.

    Raises
    ------
    ValueError
        If a rim conic is not a real ellipse (the frame is named).
    """
    out = np.empty(len(outers))
    rest: list[int] = []
    for k, outer in enumerate(outers):
        inner = inners[k] if inners is not None else None
        if inner is None:
            rest.append(k)
            continue
        try:
            ell = ellipse_from_conic(conic_matrix(outer))
        except ValueError as exc:
            raise ValueError(f"frame {k}: rim conic: {exc}") from exc
        try:
            pose = concentric_pose(outer, inner, camera, radius_outer=1.0, ratio=ratio)
            out[k] = _nearest_candidate_deg(ell, pose.normal)
            continue
        except ValueError as exc:
            log.debug("frame %d: concentric pose failed (%s); using the rim alone", k, exc)
        out[k] = max(_nearest_candidate_deg(ell, p.normal)
                     for p in circle_poses(outer, camera, 1.0))
    if rest:
        out[rest] = _rim_bias_deg(camera, [outers[k] for k in rest], rest)
    return out


def _rim_bias_deg(camera: PinholeCamera, outers: Sequence[ConicLike],
                  frames: Sequence[int]) -> np.ndarray:
    """The rim-only bound of :func:`orthographic_bias_deg` for all `outers` at once: the
    larger over the two poses (:func:`circle_poses`) of the angle to the nearest Lemma-1
    candidate. The poses' orientation does not matter (the four candidates are closed under
    N → −N), so only the cone's two circle normals are needed. Frames whose conic is not a
    real ellipse are passed to the one-frame construction, which names the problem."""
    ells = [o.ellipse if hasattr(o, "ellipse") else o for o in outers]
    if all(isinstance(e, Ellipse) and e.b > 0 for e in ells):
        params = np.array([e.params for e in ells], dtype=float)
        conics = _batch_normalise(_batch_params_conic(params))
        ratio_ba, theta = params[:, 3] / params[:, 2], params[:, 4]
    else:
        conics, ratio_ba, theta = np.empty((len(ells), 3, 3)), np.empty(len(ells)), \
            np.empty(len(ells))
        for j, outer in enumerate(outers):
            try:
                conics[j] = conic_matrix(outer)
                ell = ellipse_from_conic(conics[j])
            except ValueError as exc:
                raise ValueError(f"frame {frames[j]}: rim conic: {exc}") from exc
            ratio_ba[j], theta[j] = ell.b / ell.a, ell.theta
    p = camera.P
    q = np.einsum("ji,mjk,kl->mil", p, conics, p)
    q = q / np.linalg.norm(q, axis=(1, 2), keepdims=True)
    normals, valid = _batch_cone_normals(q)
    valid &= np.all(np.isfinite(normals), axis=(1, 2))
    out = np.empty(len(ells))
    for j in np.nonzero(~valid)[0]:          # the one-frame path raises with the reason
        out[j] = max(_nearest_candidate_deg(ellipse_from_conic(conic_matrix(outers[j])),
                                            pose.normal)
                     for pose in circle_poses(outers[j], camera, 1.0))
    if not np.any(valid):
        return out
    n = normals[valid] / np.linalg.norm(normals[valid], axis=2, keepdims=True)  # (v, 2, 3)
    cands = normal_candidates_array(np.minimum(ratio_ba[valid], 1.0), theta[valid])  # (v, 4, 3)
    d = n[:, :, None, :] - cands[:, None, :, :]
    s_ = n[:, :, None, :] + cands[:, None, :, :]
    ang = 2.0 * np.arctan2(np.linalg.norm(d, axis=3), np.linalg.norm(s_, axis=3))  # (v, 2, 4)
    out[valid] = np.degrees(np.max(np.min(ang, axis=2), axis=1))
    return out


