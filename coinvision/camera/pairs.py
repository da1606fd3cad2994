"""The painted coin's two circles under a camera: tilt in one frame, concentric pairs.

The rim's mid-plane circle (radius ρ; ``FrameMeasurement.rim_mid``, else the silhouette
``rim``) and the painted disk (radius k·ρ, k = ``inner_disk_ratio``) are concentric but **not
coplanar**: the disk lies on the face seen, h/2 along the normal toward the camera. So:

- **Tilt in one frame** (:func:`pair_tilt`): each of the rim's two poses (n_i, C_i) predicts
  the disk's image exactly, the image of the circle (C_i + (h/2)·n_i, n_i, k·ρ). The two
  predicted centres differ by ≈ 2·(h/2)·s·sin β (the thickness offset, s px/mm) plus the
  perspective offset ≈ a²(1 − k²)·sin 2β/(2f); the measured disk centre picks one. The tilt
  is fixed where the difference of the two distances exceeds ``tilt_z`` standard errors.
- **Concentric pair for the focal length** (:func:`midplane_inner`): the disk is carried to
  the mid-plane by the homography H = P·A_mid·A_face⁻¹·P⁻¹ (A = [e₁, e₂, centre] of the
  plane, P the camera matrix), the image of the translation by −(h/2)·n, so that the rim and
  the carried disk are a coplanar concentric pair for
  :func:`~coinvision.camera.focal.estimate_focal_length`. Without a camera
  (``camera=None``) the orthographic limit is used: a translation of the image by
  −(h/2)·s·(n_X, −n_Y).

Conventions (docs/conventions.md §1): image (u, v) px, u right, v down; camera frame X = +u,
Y = −v, Z toward the viewer, the camera looking along −Z; N the *heads* normal.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from coinvision.camera.batched import (
    _batch_circle_image_centres,
    _batch_cone_normals,
    _batch_normalise,
    _batch_params_conic,
    _batch_place,
)
from coinvision.camera.conics import conic_matrix, ellipse_from_conic
from coinvision.camera.pinhole import PinholeCamera
from coinvision.camera.poses import CirclePose, circle_poses
from coinvision.geometry.disk_normals import normal_candidates_array
from coinvision.geometry.ellipse import Ellipse, EllipseFit
from coinvision.ingest.metadata import TossMeta
from coinvision.measure.types import FrameMeasurement

__all__ = ["DEFAULT_PERSPECTIVE", "FLOOR_SE_MAX", "PairTilt", "PerspectiveConfig",
           "concentric_pairs", "midplane_inner", "pair_tilt", "pose_se_floors", "rim_fit",
           "rim_floor"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class PerspectiveConfig:
    """Settings of the perspective normals (keyword-only).

    Parameters
    ----------
    tilt_fix : bool
        Fix the tilt in frames where both circles are seen (:func:`pair_tilt`); False leaves
        every tilt to continuity (for comparisons).
    tilt_z : float
        The wrong pose's predicted disk centre must be farther from the measured one than
        the right pose's by this many standard errors.
    centre_floor_px : float
        Model error of the predicted disk centre, px, added in quadrature to the ellipses'
        centre errors (the silhouette's centre is biased by a few tenths of a px by the
        shading of the rim band).
    max_residual_px : float
        The chosen pose's predicted disk centre must lie within this (plus 4 standard errors)
        of the measured one; otherwise the pair is inconsistent and the tilt is left open.
    use_inner : bool
        Take the normal from the disk's perspective poses where the disk is trusted.
    rim_floor_px : float
        Model error of the rim's mid-plane ellipse (``FrameMeasurement.rim_mid``), px: a
        displacement of its outline of this size that does not average out over its points
        (the shading of the rim band; a lit band narrower than the depth the edge's inside
        level is read at, which pulls the edge up to ≈ ½ px inside the silhouette near
        face-on; the thickness model). It enters each such normal's errors through the
        ellipse's geometry (:func:`rim_floor`): tilt (δ/a)/sin β, azimuth
        (δ/a)·sin β/(1 − cos β), added in quadrature to ``se_tilt`` and ``se_azimuth``. The
        default, 0.25 px, is ``rim_se_floor`` at edge-on on a coin 90 px across
        (δ/a = 0.25/45 = 0.3°); near face-on, where a − b is a pixel or two, the floor grows
        as the normal's sensitivity to the outline does.
    rim_se_floor, inner_se_floor : float
        Flat angular standard-error floors, rad, added in quadrature to the frame's
        ``se_tilt`` and ``se_azimuth`` for normals from the silhouette itself (no mid-plane
        ellipse: near edge-on; the silhouette's fit is biased by a few tenths of a px,
        ≈ 0.3° for a coin 90 px across; its tilt's floor is also raised by atan(h/2ρ), since
        its b/a exceeds cos β by up to h/2ρ, ``coinvision.normals.perspective``) and from the
        disk (biased by a few hundredths). Without the floors the sign resolution's whitened
        costs saturate and cannot tell the candidates apart.
    """

    tilt_fix: bool = True
    tilt_z: float = 4.0
    centre_floor_px: float = 0.25
    max_residual_px: float = 1.5
    use_inner: bool = True
    rim_floor_px: float = 0.25
    rim_se_floor: float = math.radians(0.3)
    inner_se_floor: float = math.radians(0.05)

    def __post_init__(self) -> None:
        if not (self.tilt_z > 0 and self.centre_floor_px >= 0 and self.max_residual_px > 0
                and self.rim_floor_px >= 0 and self.rim_se_floor >= 0
                and self.inner_se_floor >= 0):
            raise ValueError(f"invalid PerspectiveConfig: {self}")


#: The largest angular standard error a floor gives, rad (as ``NormalsConfig.se_max``): a
#: normal known no better than this carries no direction.
FLOOR_SE_MAX = 1.0


def rim_floor(pose: CirclePose, a_px: float, floor_px: float) -> tuple[float, float]:
    """The angular errors (tilt, azimuth), rad, of a rim normal from a model error of
    ``floor_px`` in its ellipse's outline (``PerspectiveConfig.rim_floor_px``).

    β is the angle between the pose's normal and the line of sight to its centre
    (cos β = |n·ĉ|, ĉ the unit vector from the circle's centre to the camera); a the
    ellipse's semi-major axis, px. Locally the camera sees the circle as an orthographic
    ellipse with b/a = cos β (docs/conventions.md §2):

    - a displacement δ of the outline at the minor axis changes b/a by δ/a, hence the tilt
      by (δ/a)/sin β;
    - rotating the ellipse by dθ moves its outline by (a − b)·dθ at most, so δ turns θ by
      δ/(a − b) = (δ/a)/(1 − cos β), which moves the normal by sin β times that.

    Both are capped at :data:`FLOOR_SE_MAX` (exactly face-on the azimuth is undefined).
    """
    if floor_px <= 0:
        return 0.0, 0.0
    c = np.asarray(pose.centre, float)
    sight = -c / float(np.linalg.norm(c))
    cos_b = min(abs(float(np.asarray(pose.normal, float) @ sight)), 1.0)
    sin_b = math.sqrt(max(1.0 - cos_b * cos_b, 0.0))
    r = floor_px / a_px
    tilt = r / sin_b if r < FLOOR_SE_MAX * sin_b else FLOOR_SE_MAX
    az = r * sin_b / (1.0 - cos_b) if r * sin_b < FLOOR_SE_MAX * (1.0 - cos_b) else FLOOR_SE_MAX
    return tilt, az


DEFAULT_PERSPECTIVE = PerspectiveConfig()


def pose_se_floors(kind: str, pose: CirclePose | None, a_px: float, fold: float,
                   config: PerspectiveConfig) -> tuple[float, float]:
    """The (tilt, azimuth) error floors, rad, that a perspective normal adds to its frame's
    orthographic errors, by where its pose came from (``kind``):

    - ``"inner"``: the painted disk's conic, ``inner_se_floor`` flat;
    - ``"mid"``: the mid-plane ellipse (``pose``, semi-major ``a_px``): its outline's model
      error through the geometry (:func:`rim_floor`);
    - ``"silhouette"``: the silhouette (near edge-on) taken as the circle's image: its b/a
      exceeds cos β by up to ``fold`` = h/(2ρ), so its tilt is uncertain by up to
      atan(fold) (≈ 4° for the half dollar); its θ is not (``rim_se_floor``).
    """
    if kind == "inner":
        return config.inner_se_floor, config.inner_se_floor
    if kind == "mid":
        return rim_floor(pose, a_px, config.rim_floor_px)
    return math.hypot(config.rim_se_floor, math.atan(fold)), config.rim_se_floor


def rim_fit(m: FrameMeasurement) -> EllipseFit | None:
    """The rim's mid-plane fit if measured, else the silhouette's (None if unusable)."""
    if not m.usable:
        return None
    for fit in (m.rim_mid, m.rim):
        if fit is not None and fit and fit.ellipse.a > 0 and fit.ellipse.b > 0:
            return fit
    return None


def _centre_var(fit: EllipseFit | Ellipse, direction: np.ndarray) -> float:
    cov = getattr(fit, "cov", None)
    if cov is not None:
        c = np.asarray(cov, dtype=float)[:2, :2]
        if np.all(np.isfinite(c)):
            return float(direction @ c @ direction)
    return 0.05 ** 2


def _ellipse(x: EllipseFit | Ellipse) -> Ellipse:
    return x.ellipse if hasattr(x, "ellipse") else x


# ============================================================================= tilt, one frame
@dataclass(frozen=True)
class PairTilt:
    """Which of the rim's two perspective poses the painted disk selects, in one frame.

    Parameters
    ----------
    poses : tuple of CirclePose
        The rim's two poses (normal toward the camera, centre mm), σ₁ = +1-like first.
    predicted_uv : numpy.ndarray
        (2, 2) the disk centre's image predicted by each pose, px.
    distances_px : numpy.ndarray
        (2,) distance of the measured disk centre from each prediction, px.
    index : int
        The nearer pose (0 or 1).
    z : float
        (far − near distance) / its standard error: the confidence of the choice.
    confident : bool
        z ≥ ``tilt_z`` and the near distance is plausible (``max_residual_px``).
    """

    poses: tuple[CirclePose, CirclePose]
    predicted_uv: np.ndarray
    distances_px: np.ndarray
    index: int
    z: float
    confident: bool


def pair_tilt(rim: EllipseFit | Ellipse, inner: EllipseFit | Ellipse, camera: PinholeCamera,
              *, radius_mm: float, thickness_mm: float, ratio: float,
              config: PerspectiveConfig = DEFAULT_PERSPECTIVE) -> PairTilt:
    """Fix the tilt of one frame from the rim's two poses and the painted disk's centre.

    Parameters
    ----------
    rim : EllipseFit or Ellipse
        The rim's mid-plane ellipse (docs/conventions.md §1: px, a ≥ b, θ from +u toward +v).
    inner : EllipseFit or Ellipse
        The painted disk's ellipse (on the face seen).
    camera : PinholeCamera
    radius_mm, thickness_mm : float, keyword-only
        Coin radius ρ and thickness h, mm.
    ratio : float, keyword-only
        Disk radius over ρ.
    config : PerspectiveConfig, keyword-only

    Returns
    -------
    PairTilt

    Raises
    ------
    ValueError
        If an ellipse is not a proper ellipse or a pose cannot be imaged.
    """
    poses = circle_poses(_ellipse(rim), camera, radius_mm)
    half = 0.5 * thickness_mm
    normals = np.array([p.normal for p in poses])
    pred, ok = _batch_circle_image_centres(
        camera, np.array([p.centre for p in poses]) + half * normals, normals,
        ratio * radius_mm)
    if not np.all(ok):
        raise ValueError("a pose's painted disk cannot be imaged")
    ie = _ellipse(inner)
    meas = np.array([ie.cx, ie.cy])
    dist = np.linalg.norm(pred - meas, axis=1)
    index = int(np.argmin(dist))
    sep = pred[1 - index] - pred[index]
    norm = float(np.linalg.norm(sep))
    direction = sep / norm if norm > 0 else np.array([1.0, 0.0])
    var = (_centre_var(rim, direction) + _centre_var(inner, direction)
           + config.centre_floor_px ** 2)
    se = math.sqrt(var)
    z = float((dist[1 - index] - dist[index]) / se)
    plausible = dist[index] <= config.max_residual_px + 4.0 * se
    return PairTilt(poses=(poses[0], poses[1]), predicted_uv=pred, distances_px=dist,
                    index=index, z=z, confident=bool(z >= config.tilt_z and plausible))


# ================================================================ the pair for the focal length
def midplane_inner(inner: EllipseFit | Ellipse, pose: CirclePose | tuple[np.ndarray, float],
                   camera: PinholeCamera | None, *, thickness_mm: float) -> Ellipse:
    """The disk's image carried from the face seen to the coin's mid-plane.

    Parameters
    ----------
    inner : EllipseFit or Ellipse
        The painted disk's image, px (docs/conventions.md §1).
    pose : CirclePose, or (normal, scale) for ``camera=None``
        The rim's pose: normal toward the camera and centre (mm, camera frame); orthographic:
        the normal and the scale s, px/mm.
    camera : PinholeCamera or None
        None: orthographic (the image is translated by −(h/2)·s·(n_X, −n_Y)).
    thickness_mm : float, keyword-only
        Coin thickness h, mm (the face lies h/2 from the mid-plane).

    Returns
    -------
    Ellipse
        The image of the disk's circle moved by −(h/2)·n (module docstring).
    """
    ie = _ellipse(inner)
    half = 0.5 * thickness_mm
    if camera is None:
        n, scale = pose  # type: ignore[misc]
        du, dv = -half * scale * float(n[0]), half * scale * float(n[1])
        return Ellipse(ie.cx + du, ie.cy + dv, ie.a, ie.b, ie.theta)
    assert isinstance(pose, CirclePose)
    n, c = pose.normal, pose.centre
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(helper, n)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    a_mid = np.column_stack((e1, e2, c))
    a_face = np.column_stack((e1, e2, c + half * n))
    p = camera.P
    h = p @ a_mid @ np.linalg.inv(a_face) @ np.linalg.inv(p)
    h_inv = np.linalg.inv(h)
    return ellipse_from_conic(h_inv.T @ conic_matrix(ie) @ h_inv)


def _orthographic_pick(rim: Ellipse, inner: Ellipse, scale: float, thickness_mm: float
                       ) -> tuple[Ellipse, float]:
    """The disk carried to the mid-plane orthographically with the tilt whose carried centre
    is nearer the rim's, and the other tilt's distance minus this one's (px)."""
    cands = normal_candidates_array(min(rim.b / rim.a, 1.0), rim.theta)[0][:2]
    out = [midplane_inner(inner, (n, scale), None, thickness_mm=thickness_mm) for n in cands]
    d = [math.hypot(e.cx - rim.cx, e.cy - rim.cy) for e in out]
    i = int(np.argmin(d))
    return out[i], d[1 - i] - d[i]


def concentric_pairs(measurements: Sequence[FrameMeasurement], meta: TossMeta,
                     camera: PinholeCamera | None = None, *,
                     min_separation_px: float = 1.0
                     ) -> tuple[list[int], list[tuple[EllipseFit, EllipseFit]]]:
    """The coplanar concentric pairs (rim, disk carried to the mid-plane) of a toss.

    Parameters
    ----------
    measurements : sequence of FrameMeasurement
    meta : TossMeta
        Coin radius and thickness, ``inner_disk_ratio``.
    camera : PinholeCamera or None
        The camera used to carry the disk (None: orthographic; the carried disk depends on
        the camera only weakly, so a first estimate is good enough).
    min_separation_px : float, keyword-only
        Frames whose two tilts are not told apart by this (px) are left out.

    Returns
    -------
    frames : list of int
        Frame indices of the pairs.
    pairs : list of (EllipseFit, EllipseFit)
        The rim's fit and the carried disk (with the disk fit's covariance), px.
    """
    radius = 0.5 * meta.coin_diameter_mm
    h = meta.coin_thickness_mm
    todo: list[tuple[FrameMeasurement, EllipseFit]] = []
    for m in measurements:
        rim = rim_fit(m)
        if rim is None or m.inner is None or not m.inner or "edge_on" in m.flags:
            continue
        re, ie = rim.ellipse, m.inner.ellipse
        if abs(ie.a - meta.inner_disk_ratio * re.a) > 0.2 * meta.inner_disk_ratio * re.a:
            continue
        todo.append((m, rim))
    if not todo:
        return [], []
    rims = np.array([rim.ellipse.params for _, rim in todo])
    inners = np.array([m.inner.ellipse.params for m, _ in todo])
    if camera is None:
        carried, margin, valid = _orthographic_picks(rims, inners, radius, h)
    else:
        carried, margin, valid = _perspective_picks(rims, inners, camera, radius, h,
                                                    meta.inner_disk_ratio)
    frames: list[int] = []
    pairs: list[tuple[EllipseFit, EllipseFit]] = []
    for j, (m, rim) in enumerate(todo):
        try:
            if not valid[j]:     # the one-frame construction (it raises with the reason)
                ell, sep = _pick_one(rim, m.inner, camera, meta, radius, h)
            elif camera is None:
                ell, sep = carried[j], float(margin[j])
            else:
                ell, sep = ellipse_from_conic(carried[j]), float(margin[j])
        except (ValueError, np.linalg.LinAlgError) as exc:
            log.debug("frame %d: no concentric pair (%s)", m.frame, exc)
            continue
        if sep < min_separation_px:
            continue
        fit = EllipseFit(ellipse=ell, rms=m.inner.rms, cov=np.asarray(m.inner.cov),
                         n_points=m.inner.n_points, method=m.inner.method)
        frames.append(int(m.frame))
        pairs.append((rim, fit))
    return frames, pairs


def _pick_one(rim: EllipseFit, inner: EllipseFit, camera: PinholeCamera | None,
              meta: TossMeta, radius: float, h: float) -> tuple[Ellipse, float]:
    """One frame of :func:`concentric_pairs`: the carried disk and the margin, px."""
    if camera is None:
        return _orthographic_pick(rim.ellipse, inner.ellipse, rim.ellipse.a / radius, h)
    tilt = pair_tilt(rim, inner, camera, radius_mm=radius, thickness_mm=h,
                     ratio=meta.inner_disk_ratio)
    carried = midplane_inner(inner.ellipse, tilt.poses[tilt.index], camera, thickness_mm=h)
    return carried, float(tilt.distances_px[1 - tilt.index] - tilt.distances_px[tilt.index])


def _orthographic_picks(rims: np.ndarray, inners: np.ndarray, radius: float, h: float
                        ) -> tuple[list[Ellipse | None], np.ndarray, np.ndarray]:
    """:func:`_orthographic_pick` of all frames at once (ellipse parameter rows (m, 5)):
    the carried disks, the margins (px) and a validity mask."""
    cands = normal_candidates_array(np.minimum(rims[:, 3] / rims[:, 2], 1.0),
                                    rims[:, 4])[:, :2]                  # (m, 2, 3)
    scale = rims[:, 2] / radius
    half = 0.5 * h
    du = -half * scale[:, None] * cands[..., 0]                         # (m, 2)
    dv = half * scale[:, None] * cands[..., 1]
    d = np.hypot(inners[:, None, 0] + du - rims[:, None, 0],
                 inners[:, None, 1] + dv - rims[:, None, 1])
    i = np.argmin(d, axis=1)
    rows = np.arange(len(rims))
    margin = d[rows, 1 - i] - d[rows, i]
    valid = np.all(np.isfinite(d), axis=1)
    carried: list[Ellipse | None] = [
        Ellipse(float(inners[j, 0] + du[j, i[j]]), float(inners[j, 1] + dv[j, i[j]]),
                float(inners[j, 2]), float(inners[j, 3]), float(inners[j, 4]))
        if valid[j] else None for j in rows]
    return carried, margin, valid


def _perspective_picks(rims: np.ndarray, inners: np.ndarray, camera: PinholeCamera,
                       radius: float, h: float, ratio: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`pair_tilt` and :func:`midplane_inner` of all frames at once (ellipse parameter
    rows (m, 5)): the carried disks' conics (m, 3, 3), the margins (px: the far pose's
    predicted disk centre's distance minus the near one's) and a validity mask (False where
    a one-frame step would raise; those frames are redone one at a time)."""
    m = len(rims)
    p_cam = camera.P
    c_rim = _batch_normalise(_batch_params_conic(rims))
    q = np.einsum("ji,mjk,kl->mil", p_cam, c_rim, p_cam)
    q = q / np.linalg.norm(q, axis=(1, 2), keepdims=True)
    cone_n, valid = _batch_cone_normals(q)
    n, c, ok = _batch_place(q, cone_n, radius)                          # (m, 2, 3)
    valid &= np.all(ok, axis=1)
    half = 0.5 * h
    uv, ok = _batch_circle_image_centres(camera, (c + half * n).reshape(-1, 3),
                                         n.reshape(-1, 3), ratio * radius)
    valid &= np.all(ok.reshape(m, 2), axis=1)
    dist = np.linalg.norm(uv.reshape(m, 2, 2) - inners[:, None, :2], axis=2)
    i = np.argmin(dist, axis=1)
    rows = np.arange(m)
    margin = dist[rows, 1 - i] - dist[rows, i]
    # the homography carrying the face to the mid-plane, inverted in closed form:
    # H⁻¹ = P·(I + (h/2)·n·nᵀ/(n·c))·P⁻¹ (module docstring; A_mid·A_face⁻¹ = I − (h/2)·n·wᵀ)
    n_i, c_i = n[rows, i], c[rows, i]
    nc = np.einsum("mi,mi->m", n_i, c_i)
    valid &= np.isfinite(nc) & (nc != 0)
    beta = half / np.where(valid, nc, 1.0)
    pn = n_i @ p_cam.T                                                   # P·n
    pin = n_i @ np.linalg.inv(p_cam)                                     # P⁻ᵀ·n
    h_inv = np.eye(3)[None] + beta[:, None, None] * pn[:, :, None] * pin[:, None, :]
    c_in = _batch_params_conic(inners)
    carried = np.einsum("mji,mjk,mkl->mil", h_inv, c_in, h_inv)
    valid &= np.all(np.isfinite(carried), axis=(1, 2)) & np.all(np.isfinite(margin)[:, None],
                                                                 axis=1)
    return carried, margin, valid
