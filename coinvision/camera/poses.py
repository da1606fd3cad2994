"""Poses of circles under a pinhole camera: one circle, a concentric pair, the tilt.

Normals
-------
The pose functions return the normal of the face that looks at the camera: n·(O − centre) > 0
with O the camera centre (under perspective this is not the same as n_Z > 0 for a coin far off
the axis and nearly edge-on). That is the heads normal N of docs/conventions.md §1 when the
heads face is
seen (``heads_visible=True``, the default), and its opposite otherwise; pass
``heads_visible=False`` to get −n. In the orthographic limit "toward the camera" is n_Z > 0:
σ₂ = +1 of docs/conventions.md §2.

Constructions
-------------
- One circle, known camera and radius (:func:`circle_poses`): the back-projected cone
  Q = Pᵀ·C·P has eigenvalues λ1 ≥ λ2 > 0 > λ3 (eigenvectors e1, e2, e3); then
  Q − λ2·I = (a·X)(b·X) with a, b = √(λ1−λ2)·e1 ∓ √(λ2−λ3)·e3, so a plane b·X = const cuts the
  cone in a sphere ∩ plane, a circle. The two circle normals are ∝ ±√(λ1−λ2)·e1 + √(λ2−λ3)·e3
  (they coincide when λ1 = λ2: the circle squarely faces the camera). The distance along the
  normal follows from the known radius. The two solutions are genuinely ambiguous: both
  reproduce the conic exactly.
- Two concentric coplanar circles, radii R and ρR (:func:`pencil_of_pair`): in the plane's
  coordinates they are diag(1, 1, −R²) and diag(1, 1, −ρ²R²), so the pencil C_out − μ·C_in has
  a double eigenvalue μ_d (where it degenerates to the doubled line at infinity: its image is
  the vanishing line l, the rank-1 part of C_out − μ_d·C_in) and a single one μ_c = μ_d/ρ²
  (where it degenerates to the imaginary line pair through the centre: its vertex, the
  null vector, is the image of the common centre, which is also the pole of l with respect
  to both conics). The eigenvalues are those of C_in⁻¹·C_out; μ_d/μ_c = ρ² is a projective
  invariant, used to tell the two apart and to check the pair. Neither l nor the centre's
  image depends on the camera.
- Pose of the pair (:func:`concentric_pose`): the vanishing points P·d of directions d in the
  plane lie on l, so lᵀ·P·d = 0 for all d ⊥ n: n ∝ Pᵀ·l (the "polar normal"). Exact, but with
  fitted ellipses its error is degrees (the vanishing line lies far outside the image), so
  the normal returned is the two-fold solution of the outer conic whose centre's image (the
  pole of its vanishing line w.r.t. the conic) is nearer the pair's measured one.
  **Sensitivity to f**: with l shifted to the principal point, the polar normal is
  ∝ (f·l1, −f·l2, −l3'), so a relative focal-length error δ = df/f moves it by
  dγ = ½·sin 2γ·δ rad (γ its angle from the optical axis) and leaves its azimuth about the
  axis unchanged: up to δ/2 rad. The two-fold normal moves less (median 0.07°, max 0.3° for
  δ = 1 % in the benchmark).
- Focal length (:func:`estimate_focal_length`): the perspective offset of the centre's image
  from the ellipse centre scales like 1/f; f is fitted so that the offsets predicted by the
  two-fold poses match the measured ones over all frames. 1/f = 0 is the orthographic
  limit, so 1/f is the parameter tested for "orthographic". (The classic alternative, the
  images of the circular points — the vanishing line ∩ the conic — on the image of the
  absolute conic, is exact too but far noisier, for the same reason as the polar normal.)
- Tilt (:func:`resolve_tilt`): the offset of the centre's image along the minor axis gives
  σ₁ of docs/conventions.md §2 in one frame, camera-free.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from coinvision.camera.batched import (
    _as_ellipse_and_cov,
    _batch_centre_on,
    _batch_cone_normals,
    _batch_measure,
    _batch_place,
    _batch_poles_and_normals,
    _central_jacobian,
    _perturbations,
)
from coinvision.camera.conics import (
    ConicLike,
    _is_ellipse,
    _unit,
    conic_matrix,
    ellipse_from_conic,
)
from coinvision.camera.pinhole import PinholeCamera
from coinvision.camera.settings import DEFAULT_FOCAL_CONFIG, FocalLengthConfig
from coinvision.geometry.disk_normals import normal_candidates_array
from coinvision.geometry.ellipse import Ellipse

log = logging.getLogger(__name__)

__all__ = ["CirclePose", "ConcentricPose", "PairPencil", "TiltResolution", "circle_poses",
           "concentric_pose", "pencil_of_pair", "resolve_tilt"]


# ================================================================================ one circle
@dataclass(frozen=True)
class CirclePose:
    """A circle's pose in the camera frame; unpacks as ``normal, centre = pose``.

    Parameters
    ----------
    normal : numpy.ndarray
        (3,) unit normal (module docstring: toward the camera unless ``heads_visible=False``).
    centre : numpy.ndarray
        (3,) centre, mm (Z < 0).
    """

    normal: np.ndarray
    centre: np.ndarray

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter((self.normal, self.centre))


def _place(q: np.ndarray, n: np.ndarray, radius: float,
           heads_visible: bool) -> CirclePose:
    """Place the circle of the given radius, normal ∥ n, on the cone q, in front of the camera
    (:func:`coinvision.camera.batched._batch_place` with one cone and one normal)."""
    normals, centres, valid = _batch_place(q[None], _unit(n)[None, None], radius)
    if not valid[0, 0]:
        raise ValueError("the plane does not cut the cone in an ellipse")
    normal = normals[0, 0] if heads_visible else -normals[0, 0]
    return CirclePose(normal=normal, centre=centres[0, 0])


def _cone_normals(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two (unoriented) unit normals of the planes cutting the cone Xᵀ·q·X = 0 in circles
    (:func:`coinvision.camera.batched._batch_cone_normals` with one cone; module docstring).
    """
    normals, valid = _batch_cone_normals(np.ascontiguousarray(q, dtype=np.float64)[None])
    if not valid[0]:
        raise ValueError("the back-projected cone is degenerate (conic not an ellipse)")
    return _unit(normals[0, 0]), _unit(normals[0, 1])


def _predicted_poles(c_px: np.ndarray, g: float, u0: float, v0: float
                     ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """For the camera f = 1/g: the images (2, 2) of the centres of the two circles whose
    image is c_px (the poles of their vanishing lines), and the two unit normals (camera
    frame) (:func:`coinvision.camera.batched._batch_poles_and_normals` with one conic)."""
    poles, valid, normals = _batch_poles_and_normals(_batch_centre_on(c_px[None], u0, v0),
                                                     g, u0, v0)
    if not valid[0]:
        raise ValueError("the conic's cone is degenerate or the centre's image is at "
                         "infinity")
    return poles[0], (_unit(normals[0, 0]), _unit(normals[0, 1]))


def circle_poses(conic: ConicLike, camera: PinholeCamera, radius: float, *,
                 heads_visible: bool = True) -> list[CirclePose]:
    """The two poses of a circle of known radius seen as one conic by a known camera.

    Parameters
    ----------
    conic : ConicLike
        The circle's image (Ellipse, EllipseFit, 6 coefficients or 3×3 matrix), px.
    camera : PinholeCamera
    radius : float
        The circle's radius, mm.
    heads_visible : bool, keyword-only
        True (default): the normals are those of the face toward the camera (= heads normal
        when the heads face is seen); False: their opposites.

    Returns
    -------
    list of CirclePose
        Two poses (normal unit, centre mm, camera frame), ordered like the orthographic
        candidates of docs/conventions.md §2: the first is nearer to σ₁ = +1 (row 0 of
        :func:`~coinvision.geometry.disk_normals.normal_candidates`), the second to σ₁ = −1.
        When the circle squarely faces the camera (λ1 = λ2) the two coincide.

    Raises
    ------
    ValueError
        If the conic is not a real ellipse, or `radius` is not positive.
    """
    if not radius > 0:
        raise ValueError(f"radius must be > 0, got {radius!r}")
    m = conic_matrix(conic)
    if not _is_ellipse(m):
        raise ValueError("the conic is not a real ellipse")
    q = camera.cone(m)
    normals, centres, valid = _batch_place(q[None], np.stack(_cone_normals(q))[None], radius)
    if not np.all(valid):
        raise ValueError("the plane does not cut the cone in an ellipse")
    sign = 1.0 if heads_visible else -1.0
    poses = [CirclePose(normal=sign * normals[0, i], centre=centres[0, i]) for i in range(2)]
    # order like the orthographic candidates (σ₁ = +1 first)
    given = conic.ellipse if hasattr(conic, "ellipse") else conic
    ell = given if isinstance(given, Ellipse) else ellipse_from_conic(m)
    cands = normal_candidates_array(ell.b / ell.a, ell.theta)[0][:2]
    d0 = [float(sign * p.normal @ cands[0]) for p in poses]
    if d0[1] > d0[0]:
        poses.reverse()
    return poses


# ============================================================================ concentric pair
@dataclass(frozen=True)
class PairPencil:
    """Camera-free projective facts of an imaged concentric pair (:func:`pencil_of_pair`).

    Parameters
    ----------
    centre_uv : numpy.ndarray
        (2,) image of the common centre, px.
    vanishing_line : numpy.ndarray
        (3,) the plane's vanishing line l (l·(u, v, 1) = 0), unit norm, sign l·(u_c, v_c, 1) > 0.
    measured_ratio : float
        ρ̂ = √(μ_d/μ_c), the radius ratio implied by the two conics (a projective invariant;
        equals the true ratio for an exact pair).
    """

    centre_uv: np.ndarray
    vanishing_line: np.ndarray
    measured_ratio: float


def pencil_of_pair(conic_outer: ConicLike, conic_inner: ConicLike, *,
                   ratio: float | None = None) -> PairPencil:
    """Image of the common centre and vanishing line of two concentric coplanar circles.

    Parameters
    ----------
    conic_outer, conic_inner : ConicLike
        Images of the outer and the inner circle, px.
    ratio : float, optional, keyword-only
        Inner/outer radius ratio ρ ∈ (0, 1), used to tell the single eigenvalue of the pencil
        from the (noisy) double one; None: the most isolated eigenvalue is taken.

    Returns
    -------
    PairPencil

    Raises
    ------
    ValueError
        If a conic is not a real ellipse, or the pencil has no real single eigenvalue.
    """
    c_out, c_in = conic_matrix(conic_outer), conic_matrix(conic_inner)
    if not (_is_ellipse(c_out) and _is_ellipse(c_in)):
        raise ValueError("both conics must be real ellipses")
    # condition: coordinates centred on the outer ellipse, scaled by its major axis
    e = ellipse_from_conic(c_out)
    t = np.array([[e.a, 0.0, e.cx], [0.0, e.a, e.cy], [0.0, 0.0, 1.0]])
    pc, line, measured_ratio = _pencil_core(t.T @ c_out @ t, t.T @ c_in @ t, ratio)
    line_px = np.linalg.solve(t.T, line)      # l_px = T⁻ᵀ·l̃
    line_px = line_px / np.linalg.norm(line_px)
    pc_px = t @ pc
    if line_px @ pc_px < 0:
        line_px = -line_px
    return PairPencil(centre_uv=pc_px[:2] / pc_px[2], vanishing_line=line_px,
                      measured_ratio=measured_ratio)


def _pencil_core(c_out: np.ndarray, c_in: np.ndarray, ratio: float | None, *,
                 need_centre: bool = True) -> tuple[np.ndarray, np.ndarray, float]:
    """(centre's image (3,), w = 1; vanishing line (3,), unit; measured ratio) of a pair of
    conic matrices, in the (well-conditioned) coordinates they are given in (the centre is
    (0, 0, 1) when not `need_centre`)."""
    a_out = c_out / np.linalg.norm(c_out)
    a_in = c_in / np.linalg.norm(c_in)
    if a_out[0, 0] + a_out[1, 1] < 0:
        a_out = -a_out
    if a_in[0, 0] + a_in[1, 1] < 0:
        a_in = -a_in
    mu = np.linalg.eigvals(np.linalg.solve(a_in, a_out))
    idx = _single_eigenvalue(mu, ratio)
    others = [j for j in range(3) if j != idx]
    mu_c = float(mu[idx].real)
    mu_d = float(np.mean(mu[others]).real)
    if not (abs(mu[idx].imag) <= 1e-9 * abs(mu[idx]) and mu_c != 0.0):
        raise ValueError("the pencil of the two conics has no real single eigenvalue")
    measured_ratio = math.sqrt(mu_d / mu_c) if mu_d / mu_c > 0 else 0.0
    pc = np.array([0.0, 0.0, 1.0])
    if need_centre:  # the vertex of the degenerate conic at μ_c: the centre's image
        _, _, vt = np.linalg.svd(a_out - mu_c * a_in)
        pc = vt[-1]
        if abs(pc[2]) < 1e-12 * np.linalg.norm(pc):
            raise ValueError("the image of the common centre is at infinity")
        pc = pc / pc[2]
    # the rank-1 part of the degenerate conic at μ_d: the vanishing line (doubled)
    w, v = np.linalg.eigh(a_out - mu_d * a_in)
    line = v[:, int(np.argmax(np.abs(w)))]
    return pc, line, measured_ratio


def _single_eigenvalue(mu: np.ndarray, ratio: float | None) -> int:
    """Index of the single eigenvalue μ_c of the pencil (μ_d double, μ_c = μ_d/ρ²)."""
    if ratio is not None:
        if not 0 < ratio < 1:
            raise ValueError(f"ratio must lie in (0, 1), got {ratio!r}")
        target = 1.0 / ratio ** 2
        cost = []
        for i in range(3):
            rest = np.mean([mu[j] for j in range(3) if j != i])
            cost.append(abs(mu[i] / rest - target) if rest != 0 else math.inf)
        return int(np.argmin(cost))
    gaps = [min(abs(mu[i] - mu[j]) for j in range(3) if j != i) for i in range(3)]
    return int(np.argmax(gaps))


@dataclass(frozen=True)
class ConcentricPose:
    """Pose from an imaged concentric pair; unpacks as
    ``normal, centre, projected_centre_uv, vanishing_line = pose``.

    Parameters
    ----------
    normal : numpy.ndarray
        (3,) unit normal, camera frame (toward the camera unless ``heads_visible=False``):
        the one of the two circle poses of the outer conic whose centre's image agrees with
        the pair's.
    centre : numpy.ndarray
        (3,) common centre, mm, camera frame (Z < 0), from the outer conic and radius.
    projected_centre_uv : numpy.ndarray
        (2,) image of the common centre measured from the pair, px (camera-free).
    vanishing_line : numpy.ndarray
        (3,) vanishing line of the coin's plane measured from the pair, px homogeneous
        (camera-free; see :class:`PairPencil`).
    polar_normal : numpy.ndarray
        (3,) the normal Pᵀ·l of the measured vanishing line, oriented like `normal`. Exact
        for exact conics but far noisier than `normal` (the vanishing line lies far outside
        the image): a check, not the estimate.
    measured_ratio : float
        Radius ratio implied by the conics (a consistency check).
    centre_residual_px : float
        Distance between `projected_centre_uv` and the image of the chosen pose's centre, px.
    centre_separation_px : float
        Distance between the images of the two poses' centres, px: how well the pair tells
        them apart (compare with the centre's uncertainty; → 0 face-on and at large f).
    """

    normal: np.ndarray
    centre: np.ndarray
    projected_centre_uv: np.ndarray
    vanishing_line: np.ndarray
    polar_normal: np.ndarray = field(repr=False)
    measured_ratio: float
    centre_residual_px: float
    centre_separation_px: float

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter((self.normal, self.centre, self.projected_centre_uv, self.vanishing_line))


def concentric_pose(conic_outer: ConicLike, conic_inner: ConicLike, camera: PinholeCamera, *,
                    radius_outer: float, ratio: float,
                    heads_visible: bool = True) -> ConcentricPose:
    """The unique pose of two concentric coplanar circles seen by a known camera.

    Parameters
    ----------
    conic_outer, conic_inner : ConicLike
        Images of the outer (rim) and inner (painted disk) circles, px.
    camera : PinholeCamera
    radius_outer : float, keyword-only
        Outer radius, mm (only the centre's distance depends on it).
    ratio : float, keyword-only
        Inner/outer radius ratio ρ ∈ (0, 1).
    heads_visible : bool, keyword-only
        True (default): the normal of the face toward the camera; False: its opposite.

    Returns
    -------
    ConcentricPose

    Notes
    -----
    The pole–polar construction (:func:`pencil_of_pair`) gives the image of the common centre
    and the vanishing line l. The plane's normal Pᵀ·l is exact for exact conics, but with
    fitted ellipses (σ = 0.05 px) its error is degrees (benchmarks/bench_perspective.py): the
    vanishing line is far outside the image and its distance poorly measured. So the normal
    is taken from the two-fold solution of the outer conic (:func:`circle_poses`, as precise
    as the conic), and the pair only chooses between the two: the pole of each solution's
    vanishing line w.r.t. the outer conic is the image of its centre, and the one nearer the
    measured centre image wins. Both agree exactly on exact data.

    Sensitivity to f: a relative focal-length error δ = df/f moves the polar normal by
    ½·sin 2γ·δ rad (γ its angle from the optical axis; module docstring); the two-fold
    normal moves much less, since its tilt is set mostly by b/a (measured in the benchmark).

    Raises
    ------
    ValueError
        If a conic is not an ellipse or the pair is inconsistent (no real single eigenvalue).
    """
    if not radius_outer > 0:
        raise ValueError(f"radius_outer must be > 0, got {radius_outer!r}")
    pencil = pencil_of_pair(conic_outer, conic_inner, ratio=ratio)
    c_out = conic_matrix(conic_outer)
    poles, normals = _predicted_poles(c_out, 1.0 / camera.f_px, camera.u0, camera.v0)
    dist = np.linalg.norm(poles - pencil.centre_uv, axis=1)
    best = int(np.argmin(dist))
    q = camera.cone(c_out)
    pose = _place(q, normals[best], radius_outer, heads_visible)
    polar = _unit(camera.P.T @ pencil.vanishing_line)
    if polar @ pose.normal < 0:
        polar = -polar
    return ConcentricPose(normal=pose.normal, centre=pose.centre,
                          projected_centre_uv=pencil.centre_uv,
                          vanishing_line=pencil.vanishing_line, polar_normal=polar,
                          measured_ratio=pencil.measured_ratio,
                          centre_residual_px=float(dist[best]),
                          centre_separation_px=float(np.linalg.norm(poles[0] - poles[1])))




# ============================================================================ tilt ambiguity
@dataclass(frozen=True)
class TiltResolution:
    """Which orthographic candidate (docs/conventions.md §2) a concentric pair selects, in one
    frame.

    Parameters
    ----------
    sigma1 : int
        σ₁ ∈ {+1, −1} of the normal of the face toward the camera, from the sign of `offset_px`
        (0 when the offset is exactly zero).
    offset_px : float
        (projected centre − outer ellipse centre)·m̂_uv, px, with m̂_uv = (sin θ, −cos θ) the
        image direction of the minor-axis vector m̂ of docs/conventions.md §2. The nearer half
        of the coin
        is imaged larger, so the ellipse centre moves toward it: the projected centre lies
        on the far side, along +σ₁·m̂ (−σ₁·m̂ is the image direction of the nearer half).
    se_offset_px : float
        Its standard error (delta method on the two ellipses' covariances), px.
    z : float
        offset_px / se_offset_px: the confidence (|z| ≥ 3: fixed without continuity).
    confident : bool
        |z| ≥ the threshold given to :func:`resolve_tilt`.
    candidate_index : int
        Row of :func:`~coinvision.geometry.disk_normals.normal_candidates` (order
        (σ₁, σ₂) = (+,+), (−,+), (+,−), (−,−)) of the heads normal: with the heads face seen
        0 (σ₁ = +1) or 1; with the tails face seen 3 or 2 (the heads normal is then minus
        the visible face's).
    """

    sigma1: int
    offset_px: float
    se_offset_px: float
    z: float
    confident: bool
    candidate_index: int


def resolve_tilt(conic_outer: ConicLike, conic_inner: ConicLike, *, ratio: float,
                 heads_visible: bool = True, min_z: float = 3.0,
                 config: FocalLengthConfig | None = None) -> TiltResolution:
    """Fix the tilt sign σ₁ in one frame from a concentric pair (no camera needed).

    Parameters
    ----------
    conic_outer, conic_inner : ConicLike
        Images of the rim and of the inner disk (EllipseFit: its covariance is used).
    ratio : float, keyword-only
        Inner/outer radius ratio.
    heads_visible : bool, keyword-only
        Whether the face seen is heads (docs/conventions.md §2 face cue); sets σ₂ of
        `candidate_index`.
    min_z : float, keyword-only
        |z| needed for ``confident``.
    config : FocalLengthConfig, optional, keyword-only
        Its nominal ellipse uncertainties are used where no covariance is given.

    Returns
    -------
    TiltResolution

    Notes
    -----
    The projected centre (the pole of the vanishing line, :func:`pencil_of_pair`) is a
    projective quantity, independent of the camera. Its offset from the ellipse centre is
    ≈ a·(R/D)·sin β·cos β-sized (R the radius, D the distance, β the tilt): it vanishes
    face-on and edge-on, and in the orthographic limit, where z drops below `min_z` and the
    tilt must be left to continuity. With one conic alone the tilt is not observable even
    under perspective: both poses of :func:`circle_poses` reproduce it exactly.

    Raises
    ------
    ValueError
        If the pair is not two real ellipses with a consistent pencil.
    """
    cfg = config or DEFAULT_FOCAL_CONFIG
    eo, co = _as_ellipse_and_cov(conic_outer, cfg)
    ei, ci = _as_ellipse_and_cov(conic_inner, cfg)
    m_uv = np.array([math.sin(eo.theta), -math.cos(eo.theta)])
    p = np.concatenate((eo.params, ei.params))[None, :]
    cov = np.zeros((1, 10, 10))
    cov[0, :5, :5], cov[0, 5:, 5:] = co, ci
    pole, _, valid = _batch_measure(p, p[:, :3], 1, ratio)
    q, h = _perturbations(p, cov)
    pole_q, _, valid_q = _batch_measure(q, p[:, :3], 20, ratio)
    if not (valid[0] and np.all(valid_q)):
        raise ValueError("the pencil of the two conics has no real single eigenvalue")
    d = float((pole[0] - p[0, :2]) @ m_uv)
    jac = _central_jacobian(((pole_q - q[:, :2]) @ m_uv)[:, None], h)[0, :, 0]
    se = math.sqrt(max(float(jac @ cov[0] @ jac), 0.0))
    z = d / se if se > 0 else (math.copysign(math.inf, d) if d != 0 else 0.0)
    sigma1 = int(np.sign(d))
    visible_row = 0 if sigma1 >= 0 else 1
    index = visible_row if heads_visible else 3 - visible_row
    return TiltResolution(sigma1=sigma1, offset_px=d, se_offset_px=se, z=float(z),
                          confident=bool(abs(z) >= min_z), candidate_index=index)

