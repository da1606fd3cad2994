"""Perspective geometry of circles: pinhole camera, circle poses, concentric pairs (issue 7).

Pure numerics on conics and ellipses; no images, no I/O.

Conventions (GUIDE §1)
----------------------
Image: pixel coordinates (u, v), u right, v down, origin at the top-left pixel's centre.
Camera frame: X = +u, Y = −v, Z toward the viewer; the camera centre is the origin and it looks
along −Z, so a point at depth D in front of the camera has Z = −D. Pinhole projection:

    u = u0 + f·X/(−Z),   v = v0 − f·Y/(−Z),

i.e. (u, v, 1)ᵀ ∝ P·(X, Y, Z)ᵀ with P = K·diag(1, −1, −1) and K = [[f, 0, u0], [0, f, v0],
[0, 0, 1]] the usual intrinsic matrix (which acts on the "computer-vision" frame x right, y
down, z forward). For a point at (X, Y, −D) this is u = u0 + (f/D)·X, v = v0 − (f/D)·Y: the
orthographic projection of GUIDE §1 with s = f/D, which the pinhole tends to as D → ∞ with f/D
fixed.

Conics are symmetric 3×3 matrices C in pixel homogeneous coordinates, pᵀCp = 0 with
p = (u, v, 1); they are scaled to unit Frobenius norm with the sign making the inside of an
ellipse negative. Ellipses are :class:`~coinvision.geometry.ellipse.Ellipse` (centre px,
a ≥ b > 0 px, θ ∈ [0, π) from +u toward +v). A line l = (l1, l2, l3) is the set l·p = 0.

Normals
-------
The pose functions return the normal of the face that looks at the camera: n·(O − centre) > 0
with O the camera centre (under perspective this is not the same as n_Z > 0 for a coin far off
the axis and nearly edge-on). That is the heads normal N of GUIDE §1 when the heads face is
seen (``heads_visible=True``, the default), and its opposite otherwise; pass
``heads_visible=False`` to get −n. In the orthographic limit "toward the camera" is n_Z > 0:
σ₂ = +1 of GUIDE §2.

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
  σ₁ of GUIDE §2 in one frame, camera-free.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from coinvision.geometry.disk_normals import normal_candidates_array
from coinvision.geometry.ellipse import Ellipse

log = logging.getLogger(__name__)

__all__ = [
    "CirclePose",
    "ConcentricPose",
    "FocalLengthConfig",
    "FocalLengthEstimate",
    "PairPencil",
    "PinholeCamera",
    "TiltResolution",
    "circle_poses",
    "concentric_pose",
    "conic_matrix",
    "ellipse_from_conic",
    "estimate_focal_length",
    "orthographic_bias_deg",
    "pencil_of_pair",
    "resolve_tilt",
]

ConicLike = Ellipse | np.ndarray | Sequence[float]
"""An Ellipse, an EllipseFit (its ``.ellipse``), 6 coefficients (A, B, C, D, E, F) or a 3×3
symmetric conic matrix in pixel homogeneous coordinates."""

_FLIP = np.diag([1.0, -1.0, -1.0])   # camera frame (X, Y, Z) → computer-vision (x, y, z)


# ================================================================================== conics
def conic_matrix(conic: ConicLike) -> np.ndarray:
    """The 3×3 symmetric conic matrix of an ellipse or conic, normalised.

    Parameters
    ----------
    conic : Ellipse, EllipseFit, array_like (6,) or (3, 3)
        An ellipse (GUIDE §1), a fit (its ellipse is used), coefficients (A, B, C, D, E, F) of
        A u² + B uv + C v² + D u + E v + F = 0, or a symmetric matrix.

    Returns
    -------
    numpy.ndarray
        (3, 3) symmetric, unit Frobenius norm, sign such that the 2×2 block has positive
        trace (for an ellipse: negative inside).

    Raises
    ------
    ValueError
        If the input is not finite, all zero, or of the wrong shape.
    """
    if hasattr(conic, "ellipse"):
        conic = conic.ellipse
    if isinstance(conic, Ellipse):
        if not conic.b > 0:
            raise ValueError(f"ellipse with b = {conic.b!r} (a segment) has no proper conic")
        coeffs = np.asarray(conic.to_conic(), dtype=float)
        m = _coeffs_to_matrix(coeffs)
    else:
        arr = np.asarray(conic, dtype=float)
        if arr.shape == (6,):
            m = _coeffs_to_matrix(arr)
        elif arr.shape == (3, 3):
            m = 0.5 * (arr + arr.T)
        else:
            raise ValueError(f"a conic needs 6 coefficients or a 3×3 matrix, got {arr.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError("conic not finite")
    norm = float(np.linalg.norm(m))
    if norm == 0.0:
        raise ValueError("conic all zero")
    m = m / norm
    if m[0, 0] + m[1, 1] < 0.0:
        m = -m
    return m


def ellipse_from_conic(conic: np.ndarray) -> Ellipse:
    """The ellipse (GUIDE §1 convention) of a 3×3 conic matrix.

    Raises
    ------
    ValueError
        If the conic is not a real, non-degenerate ellipse (the reason is named).
    """
    m = conic_matrix(conic)
    coeffs = np.array([m[0, 0], 2 * m[0, 1], m[1, 1], 2 * m[0, 2], 2 * m[1, 2], m[2, 2]])
    return Ellipse.from_conic(coeffs)


def _coeffs_to_matrix(c: np.ndarray) -> np.ndarray:
    A, B, C, D, E, F = (float(x) for x in c)
    return np.array([[A, B / 2, D / 2], [B / 2, C, E / 2], [D / 2, E / 2, F]])


def _is_ellipse(m: np.ndarray) -> bool:
    """True if the normalised conic m is a real non-degenerate ellipse."""
    m2 = m[:2, :2]
    det2 = float(m2[0, 0] * m2[1, 1] - m2[0, 1] ** 2)
    if not det2 > 1e-14 * float(np.trace(m2)) ** 2:
        return False
    centre = -np.linalg.solve(m2, m[:2, 2])
    f0 = float(m[2, 2] + m[:2, 2] @ centre)
    return f0 < 0.0


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    if not (n > 0 and math.isfinite(n)):
        raise ValueError(f"cannot normalise vector {v!r}")
    return v / n


def _plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """An orthonormal basis (e1, e2) of the plane ⊥ unit n, with e1 × e2 = n."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = _unit(np.cross(helper, n))
    e2 = np.cross(n, e1)
    return e1, e2


# ================================================================================== camera
@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera with square pixels and no skew (module conventions).

    Parameters
    ----------
    f_px : float
        Focal length, px (> 0).
    u0, v0 : float
        Principal point, px.
    """

    f_px: float
    u0: float
    v0: float

    def __post_init__(self) -> None:
        for name in ("f_px", "u0", "v0"):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
            object.__setattr__(self, name, value)
        if not self.f_px > 0:
            raise ValueError(f"f_px must be > 0, got {self.f_px!r}")

    @classmethod
    def centred(cls, f_px: float, width: int, height: int) -> PinholeCamera:
        """The camera with its principal point at the image centre ((W − 1)/2, (H − 1)/2)."""
        return cls(f_px, 0.5 * (width - 1), 0.5 * (height - 1))

    @property
    def K(self) -> np.ndarray:
        """Intrinsic matrix [[f, 0, u0], [0, f, v0], [0, 0, 1]] (acts on x right, y down,
        z forward; use :attr:`P` for the camera frame of GUIDE §1)."""
        return np.array([[self.f_px, 0.0, self.u0], [0.0, self.f_px, self.v0], [0.0, 0.0, 1.0]])

    @property
    def P(self) -> np.ndarray:
        """K·diag(1, −1, −1): (u, v, 1) ∝ P·(X, Y, Z) for a point in the camera frame."""
        return self.K @ _FLIP

    def project(self, points: np.ndarray) -> np.ndarray:
        """Image (u, v), px, shape (n, 2), of camera-frame points (n, 3) in mm (Z < 0).

        Raises
        ------
        ValueError
            If a point is not in front of the camera (Z ≥ 0).
        """
        x = np.asarray(points, dtype=float).reshape(-1, 3)
        depth = -x[:, 2]
        if not np.all(depth > 0):
            raise ValueError("points must lie in front of the camera (Z < 0)")
        return np.column_stack((self.u0 + self.f_px * x[:, 0] / depth,
                                self.v0 - self.f_px * x[:, 1] / depth))

    def rays(self, uv: np.ndarray) -> np.ndarray:
        """Unit viewing directions (n, 3), camera frame, of image points (n, 2); Z < 0."""
        p = np.asarray(uv, dtype=float).reshape(-1, 2)
        d = np.column_stack(((p[:, 0] - self.u0) / self.f_px, -(p[:, 1] - self.v0) / self.f_px,
                             -np.ones(len(p))))
        return d / np.linalg.norm(d, axis=1, keepdims=True)

    def image_of_circle(self, centre: np.ndarray, normal: np.ndarray,
                        radius: float) -> np.ndarray:
        """The image conic of a circle: C = H⁻ᵀ·diag(1, 1, −1)·H⁻¹, H = P·[R·e1, R·e2, c].

        Parameters
        ----------
        centre : array_like (3,)
            Circle centre, camera frame, mm.
        normal : array_like (3,)
            Normal of the circle's plane (any length, any sign).
        radius : float
            Radius, mm.

        Returns
        -------
        numpy.ndarray
            The 3×3 conic matrix (normalised as in :func:`conic_matrix`).

        Raises
        ------
        ValueError
            If the circle is not entirely in front of the camera, or its plane passes through
            the camera centre (exactly edge-on: the image is a segment).
        """
        c = np.asarray(centre, dtype=float).reshape(3)
        n = _unit(np.asarray(normal, dtype=float).reshape(3))
        if not radius > 0:
            raise ValueError(f"radius must be > 0, got {radius!r}")
        zmax = c[2] + radius * math.sqrt(max(0.0, 1.0 - n[2] ** 2))
        if not zmax < 0.0:
            raise ValueError("the circle is not entirely in front of the camera (Z < 0)")
        if abs(float(n @ c)) <= 1e-12 * float(np.linalg.norm(c)):
            raise ValueError("the circle's plane passes through the camera centre "
                             "(exactly edge-on): its image is a segment")
        e1, e2 = _plane_basis(n)
        h = self.P @ np.column_stack((radius * e1, radius * e2, c))
        hinv = np.linalg.inv(h)
        return conic_matrix(hinv.T @ np.diag([1.0, 1.0, -1.0]) @ hinv)

    def ellipse_of_circle(self, centre: np.ndarray, normal: np.ndarray,
                          radius: float) -> Ellipse:
        """:meth:`image_of_circle` as an Ellipse (GUIDE §1: px, a ≥ b, θ from +u toward +v)."""
        return ellipse_from_conic(self.image_of_circle(centre, normal, radius))

    def cone(self, conic: ConicLike) -> np.ndarray:
        """The back-projected cone Q = Pᵀ·C·P (camera frame; Xᵀ·Q·X = 0), unit norm."""
        q = self.P.T @ conic_matrix(conic) @ self.P
        q = 0.5 * (q + q.T)
        return q / np.linalg.norm(q)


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


def _section(q: np.ndarray, n: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Cut the cone Xᵀ·q·X = 0 by the plane n·X = 1 (n unit).

    Returns the section's centre (3,), its radius (geometric mean of the semi-axes) and its
    circularity (ratio of the semi-axes, ≤ 1; 1 for a circle).

    Raises
    ------
    ValueError
        If the section is not an ellipse (the plane is parallel to a ruling, or worse).
    """
    e1, e2 = _plane_basis(n)
    b = np.column_stack((e1, e2, n))
    g = b.T @ q @ b
    a2, g1, g0 = g[:2, :2], g[:2, 2], g[2, 2]
    if np.trace(a2) < 0:
        a2, g1, g0 = -a2, -g1, -g0
    lam = np.linalg.eigvalsh(a2)
    if not lam[0] > 1e-14 * lam[1]:
        raise ValueError("the plane does not cut the cone in an ellipse")
    p0 = -np.linalg.solve(a2, g1)
    k = float(p0 @ a2 @ p0 - g0)
    if not k > 0:
        raise ValueError("the plane's section of the cone is empty")
    radius = math.sqrt(k / math.sqrt(lam[0] * lam[1]))
    return p0[0] * e1 + p0[1] * e2 + n, radius, math.sqrt(lam[0] / lam[1])


def _place(q: np.ndarray, n: np.ndarray, radius: float,
           heads_visible: bool) -> CirclePose:
    """Place the circle of the given radius, normal ∥ n, on the cone q, in front of the camera."""
    n = _unit(n)
    c1, r1, _ = _section(q, n)
    centre = (radius / r1) * c1
    if centre[2] > 0:
        centre = -centre
    if n @ centre > 0:
        n = -n
    if not heads_visible:
        n = -n
    return CirclePose(normal=n, centre=centre)


def _cone_normals(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The two (unoriented) unit normals of the planes cutting the cone Xᵀ·q·X = 0 in circles.

    With eigenvalues λ1 ≥ λ2 > 0 > λ3 (eigenvectors e1, e2, e3; q or −q):
    n ∝ ±√(λ1 − λ2)·e1 + √(λ2 − λ3)·e3 (module docstring).
    """
    lam, vec = np.linalg.eigh(q)          # ascending
    if lam[1] < 0:                        # signature (+, −, −): flip to (+, +, −)
        lam, vec = -lam[::-1], vec[:, ::-1]
    l3, l2, l1 = lam                      # l1 ≥ l2 > 0 > l3
    if not (l2 > 0 > l3):
        raise ValueError("the back-projected cone is degenerate (conic not an ellipse)")
    e3, e1 = vec[:, 0], vec[:, 2]
    s1, s3 = math.sqrt(max(l1 - l2, 0.0)), math.sqrt(l2 - l3)
    n_plus, n_minus = s1 * e1 + s3 * e3, -s1 * e1 + s3 * e3
    return n_plus / np.linalg.norm(n_plus), n_minus / np.linalg.norm(n_minus)


def _predicted_poles(c_px: np.ndarray, g: float, u0: float, v0: float
                     ) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """For the camera f = 1/g: the images (2, 2) of the centres of the two circles whose
    image is c_px (the poles of their vanishing lines), and the two normals (camera frame).

    Computed in the coordinates x = (u − u0)·g, y = (v − v0)·g (the cone is then diag(1, −1,
    −1)ᵀ·C'·diag(1, −1, −1) with C' the conic in those coordinates), which stay well
    conditioned as f grows.
    """
    s = np.array([[1.0 / g, 0.0, u0], [0.0, 1.0 / g, v0], [0.0, 0.0, 1.0]])
    c_n = s.T @ c_px @ s
    c_n = c_n / np.linalg.norm(c_n)
    q = _FLIP @ c_n @ _FLIP
    normals = _cone_normals(q)
    poles = np.empty((2, 2))
    for i, n in enumerate(normals):
        line = _FLIP @ n                  # l ∝ P⁻ᵀ·n in normalised coordinates
        pole = np.linalg.solve(c_n, line)
        if abs(pole[2]) < 1e-300:
            raise ValueError("the centre's image is at infinity")
        poles[i] = (s @ (pole / pole[2]))[:2]
    return poles, normals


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
        candidates of GUIDE §2: the first is nearer to σ₁ = +1 (row 0 of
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
    poses = [_place(q, n, radius, heads_visible) for n in _cone_normals(q)]
    # order like the orthographic candidates (σ₁ = +1 first)
    ell = ellipse_from_conic(m)
    cands = normal_candidates_array(ell.b / ell.a, ell.theta)[0][:2]
    sign = 1.0 if heads_visible else -1.0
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


# ============================================================================= focal length
@dataclass(frozen=True, kw_only=True)
class FocalLengthConfig:
    """Tuning of :func:`estimate_focal_length` and :func:`resolve_tilt` (keyword-only).

    Parameters
    ----------
    centre_sigma_px : float
        Nominal standard error of an ellipse's centre coordinates, px, used where no
        covariance is given (an :class:`~coinvision.geometry.ellipse.EllipseFit` brings its
        own).
    axis_sigma_px : float
        Nominal standard error of the semi-major axis a, px; θ gets axis_sigma_px / a rad.
    ratio_sigma : float
        Nominal standard error of b/a.
    f_range : (float, float)
        Search range of f in units of L (the largest distance of an ellipse centre from the
        principal point); above its upper end the camera counts as orthographic.
    grid_points : int
        Log-spaced values of f tried before the bounded refinement.
    outlier_z : float
        Frames whose standardised residual √χ² exceeds this (times a robust scale, at least 1)
        are rejected.
    max_iter : int
        Most rounds of outlier rejection.
    ratio_tolerance : float
        Frames whose measured radius ratio (:class:`PairPencil`) is off the known one by more
        than this are rejected as inconsistent pairs.
    orthographic_z : float
        1/f not significantly above 0 (ĝ < orthographic_z·se(ĝ), g = 1/f) ⇒ "orthographic":
        f is reported as ``inf`` with the lower bound 1/(max(ĝ, 0) + orthographic_z·se).
    tilt_z : float
        Only frames whose tilt the pair resolves (|z| ≥ tilt_z, :func:`resolve_tilt`) enter
        the estimate, the pose being chosen by that tilt; with fewer than ``min_frames`` such
        frames the perspective is not detectable: "orthographic".
    min_frames : int
        Fewest usable frames for an estimate.
    """

    centre_sigma_px: float = 0.05
    axis_sigma_px: float = 0.05
    ratio_sigma: float = 0.001
    f_range: tuple[float, float] = (0.2, 300.0)
    grid_points: int = 24
    outlier_z: float = 3.5
    max_iter: int = 5
    ratio_tolerance: float = 0.05
    orthographic_z: float = 2.0
    tilt_z: float = 3.0
    min_frames: int = 3


DEFAULT_FOCAL_CONFIG = FocalLengthConfig()


@dataclass(frozen=True)
class FocalLengthEstimate:
    """Focal length from imaged concentric pairs (:func:`estimate_focal_length`).

    Unpacks as ``f, se_f, residuals = estimate``.

    Parameters
    ----------
    f_px : float
        Estimated focal length, px; ``inf`` when ``orthographic``.
    se_f_px : float
        Its standard error, px (``inf`` when orthographic).
    f_lower_bound_px : float
        f is above this at the ``orthographic_z`` level (one-sided).
    orthographic : bool
        1/f is not significantly above 0: the data cannot tell the pinhole from the
        orthographic model (the two agree within the measurement error).
    inverse_f, se_inverse_f : float
        ĝ = 1/f̂, 1/px, and its standard error (the quantity actually estimated; ĝ may be
        ≤ 0 when orthographic).
    frame_f_px : numpy.ndarray
        (n,) per-frame estimates 1/g_k, px, one Gauss–Newton step from ĝ on that frame alone
        (``inf`` where g_k ≤ 0 or the frame is unusable).
    residuals : numpy.ndarray
        (n,) per-frame standardised residuals √χ²_k (2 d.o.f.) at f̂ (``inf`` where unusable).
    residuals_px : numpy.ndarray
        (n, 2) measured minus predicted image of the centre at f̂, px (0 where unusable).
    used : numpy.ndarray
        (n,) bool: the frame entered the final estimate.
    reasons : tuple of str
        Per frame: "" if used, else why not (e.g. "outlier", "ratio 0.61 ≠ 0.5").
    """

    f_px: float
    se_f_px: float
    f_lower_bound_px: float
    orthographic: bool
    inverse_f: float
    se_inverse_f: float
    frame_f_px: np.ndarray = field(repr=False)
    residuals: np.ndarray = field(repr=False)
    residuals_px: np.ndarray = field(repr=False)
    used: np.ndarray = field(repr=False)
    reasons: tuple[str, ...] = field(repr=False)

    def __iter__(self) -> Iterator[object]:
        return iter((self.f_px, self.se_f_px, self.residuals))

    @property
    def n_used(self) -> int:
        """Number of frames in the final estimate."""
        return int(np.count_nonzero(self.used))


def _as_ellipse_and_cov(x: ConicLike, cfg: FocalLengthConfig) -> tuple[Ellipse, np.ndarray]:
    """An ellipse and a 5×5 covariance of (cx, cy, a, b, θ) (its own or the nominal one)."""
    cov = getattr(x, "cov", None)
    if hasattr(x, "ellipse"):
        ell = x.ellipse
    elif isinstance(x, Ellipse):
        ell = x
    else:
        ell = ellipse_from_conic(conic_matrix(x))
    if cov is not None:
        cov = np.array(cov, dtype=float)
        if cov.shape == (5, 5) and np.all(np.isfinite(cov[:4, :4])):
            if not math.isfinite(cov[4, 4]):
                cov[4, :4] = cov[:4, 4] = 0.0
                cov[4, 4] = (cfg.axis_sigma_px / ell.a) ** 2
            return ell, cov
    r = ell.b / ell.a
    sa, sr = cfg.axis_sigma_px, cfg.ratio_sigma
    cov = np.zeros((5, 5))
    cov[0, 0] = cov[1, 1] = cfg.centre_sigma_px ** 2
    cov[2, 2] = sa ** 2
    cov[3, 3] = (r * sa) ** 2 + (ell.a * sr) ** 2
    cov[2, 3] = cov[3, 2] = r * sa ** 2
    cov[4, 4] = (sa / ell.a) ** 2
    return ell, cov


def _batch_params_conic(p: np.ndarray) -> np.ndarray:
    """Conic matrices (m, 3, 3), unnormalised, of ellipse parameter rows (m, 5)."""
    cx, cy, a, b, th = p.T
    c, s = np.cos(th), np.sin(th)
    m = p.shape[0]
    t = np.zeros((m, 3, 3))
    t[:, 0, 0], t[:, 0, 1], t[:, 0, 2] = c, s, -(c * cx + s * cy)
    t[:, 1, 0], t[:, 1, 1], t[:, 1, 2] = -s, c, s * cx - c * cy
    t[:, 2, 2] = 1.0
    dd = np.stack((1.0 / (a * a), 1.0 / (b * b), -np.ones(m)), axis=1)
    return np.swapaxes(t, 1, 2) @ (dd[:, :, None] * t)                 # tᵀ·d·t


def _batch_normalise(c: np.ndarray) -> np.ndarray:
    c = c / np.linalg.norm(c, axis=(1, 2), keepdims=True)
    sign = np.where(c[:, 0, 0] + c[:, 1, 1] < 0, -1.0, 1.0)
    return c * sign[:, None, None]


def _batch_null_vectors(mat: np.ndarray) -> np.ndarray:
    """Unit null vectors (m, 3) of rank-2 3×3 matrices (m, 3, 3): the largest of the cross
    products of two rows (each ⊥ both rows, so ∝ the null vector; the largest is the best
    conditioned). As the last right singular vector of an SVD, up to sign, for a fraction
    of its cost."""
    r0, r1, r2 = mat[:, 0], mat[:, 1], mat[:, 2]
    cand = np.stack((np.cross(r0, r1), np.cross(r0, r2), np.cross(r1, r2)), axis=1)
    norms = np.linalg.norm(cand, axis=2)
    best = np.argmax(norms, axis=1)
    rows = np.arange(len(mat))
    nv = cand[rows, best]
    return nv / np.where(norms[rows, best] > 0, norms[rows, best], 1.0)[:, None]


def _batch_centres(c_out: np.ndarray, c_in: np.ndarray,
                   ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Images (m, 2) of the common centres of conic pairs (m, 3, 3) (as :func:`_pencil_core`,
    in the coordinates given), a validity mask (m,) and the measured radius ratios (m,)
    (:attr:`PairPencil.measured_ratio`)."""
    a_out, a_in = _batch_normalise(c_out), _batch_normalise(c_in)
    mu = np.linalg.eigvals(np.linalg.solve(a_in, a_out))          # (m, 3) complex
    rest = (mu.sum(axis=1, keepdims=True) - mu) / 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        cost = np.abs(mu / rest - 1.0 / ratio ** 2)
    cost = np.where(np.isfinite(cost), cost, np.inf)
    idx = np.argmin(cost, axis=1)
    mu_c = mu[np.arange(len(mu)), idx]
    valid = (np.abs(mu_c.imag) <= 1e-9 * np.abs(mu_c)) & (mu_c.real != 0)
    mu_d = (rest[np.arange(len(mu)), idx]).real
    with np.errstate(divide="ignore", invalid="ignore"):
        q = np.where(valid, mu_d / np.where(valid, mu_c.real, 1.0), 0.0)
    measured = np.sqrt(np.where(q > 0, q, 0.0))
    pc = _batch_null_vectors(a_out - mu_c.real[:, None, None] * a_in)
    valid &= np.abs(pc[:, 2]) > 1e-12 * np.linalg.norm(pc, axis=1)
    w = np.where(valid, pc[:, 2], 1.0)
    return pc[:, :2] / w[:, None], valid, measured


def _batch_cone_normals(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """As :func:`_cone_normals` for cones (m, 3, 3): the two circle-plane normals (m, 2, 3),
    unnormalised (∝ ±√(λ1 − λ2)·e1 + √(λ2 − λ3)·e3), and a validity mask (m,)."""
    lam, vec = np.linalg.eigh(q)
    flip = lam[:, 1] < 0
    lam = np.where(flip[:, None], -lam[:, ::-1], lam)
    vec = np.where(flip[:, None, None], vec[:, :, ::-1], vec)
    l3, l2, l1 = lam[:, 0], lam[:, 1], lam[:, 2]
    valid = (l2 > 0) & (l3 < 0)
    s1 = np.sqrt(np.maximum(l1 - l2, 0.0))
    s3 = np.sqrt(np.maximum(l2 - l3, 0.0))
    e1, e3 = vec[:, :, 2], vec[:, :, 0]
    normals = np.stack((s1[:, None] * e1 + s3[:, None] * e3,
                        -s1[:, None] * e1 + s3[:, None] * e3), axis=1)
    return normals, valid


def _batch_plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """As :func:`_plane_basis` for unit normals (k, 3): e1, e2 (k, 3), e1 × e2 = n."""
    helper = np.where((np.abs(n[:, 0]) < 0.9)[:, None], np.array([1.0, 0.0, 0.0]),
                      np.array([0.0, 1.0, 0.0]))
    e1 = np.cross(helper, n)
    e1 = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(n, e1)


def _batch_place(q: np.ndarray, normals: np.ndarray,
                 radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """As :func:`_place` (``heads_visible=True``) for cones q (m, 3, 3) and their two circle
    normals (m, 2, 3) (:func:`_batch_cone_normals`): unit normals toward the camera
    (m, 2, 3), centres (m, 2, 3), mm, and a validity mask (m, 2) (False where the one-pose
    construction would raise)."""
    m = q.shape[0]
    norm = np.linalg.norm(normals, axis=2, keepdims=True)
    valid = (norm[..., 0] > 0) & np.all(np.isfinite(normals), axis=2)
    n = (normals / np.where(norm > 0, norm, 1.0)).reshape(-1, 3)
    n = np.where(valid.reshape(-1, 1), n, np.array([0.0, 0.0, 1.0]))
    e1, e2 = _batch_plane_basis(n)
    b = np.stack((e1, e2, n), axis=2)                                    # columns
    g = np.einsum("kji,kjl,kln->kin", b, np.repeat(q, 2, axis=0), b)      # bᵀ·q·b
    sign = np.where(g[:, 0, 0] + g[:, 1, 1] < 0, -1.0, 1.0)
    a2, g1, g0 = (sign[:, None, None] * g[:, :2, :2], sign[:, None] * g[:, :2, 2],
                  sign * g[:, 2, 2])
    lam = np.linalg.eigvalsh(a2)
    ok = lam[:, 0] > 1e-14 * lam[:, 1]
    a2s = np.where(ok[:, None, None], a2, np.eye(2))
    p0 = -np.linalg.solve(a2s, g1[..., None])[..., 0]
    k = np.einsum("ki,kij,kj->k", p0, a2s, p0) - g0
    ok &= k > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        r1 = np.sqrt(np.where(ok, k, 1.0) / np.sqrt(np.where(ok, lam[:, 0] * lam[:, 1], 1.0)))
    c1 = p0[:, :1] * e1 + p0[:, 1:] * e2 + n
    centre = (radius / r1)[:, None] * c1
    centre = np.where(centre[:, 2:] > 0, -centre, centre)
    n = np.where(np.einsum("ki,ki->k", n, centre)[:, None] > 0, -n, n)
    valid &= ok.reshape(m, 2)
    return n.reshape(m, 2, 3), centre.reshape(m, 2, 3), valid


def _batch_conic_centres(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centres (k, 2), px, of conic matrices (k, 3, 3) and a mask (k,) of those that
    :func:`ellipse_from_conic` accepts as real ellipses (the same tests, on the same
    normalised coefficients)."""
    c = c / np.linalg.norm(c, axis=(1, 2), keepdims=True)
    A, B, C = c[:, 0, 0], 2.0 * c[:, 0, 1], c[:, 1, 1]
    D, E, F = 2.0 * c[:, 0, 2], 2.0 * c[:, 1, 2], c[:, 2, 2]
    quad = np.sqrt(A * A + B * B + C * C)
    finite = np.all(np.isfinite(c), axis=(1, 2)) & (quad > 0)
    quad = np.where(finite, quad, 1.0)
    A, B, C, D, E, F = (x / quad for x in (A, B, C, D, E, F))
    det = A * C - 0.25 * B * B
    valid = finite & (det > 1e-12)
    det = np.where(valid, det, 1.0)
    flip = A + C < 0.0
    A, B, C, D, E, F = (np.where(flip, -x, x) for x in (A, B, C, D, E, F))
    cx = (B * E - 2.0 * C * D) / (4.0 * det)
    cy = (B * D - 2.0 * A * E) / (4.0 * det)
    f0 = F + 0.5 * (D * cx + E * cy)
    scale = np.maximum.reduce([np.abs(F), np.abs(0.5 * D * cx), np.abs(0.5 * E * cy),
                               np.full_like(F, 1e-300)])
    valid &= (np.abs(f0) > 32.0 * np.finfo(float).eps * scale) & (f0 < 0.0)
    return np.column_stack((cx, cy)), valid


def _batch_circle_image_centres(camera: PinholeCamera, centres: np.ndarray,
                                normals: np.ndarray,
                                radius: float) -> tuple[np.ndarray, np.ndarray]:
    """As ``camera.ellipse_of_circle(c, n, radius)``'s centre for circles (k, 3), (k, 3)
    (unit normals): image centres (k, 2), px, and a mask (k,) of the circles that method
    images without raising."""
    zmax = centres[:, 2] + radius * np.sqrt(np.maximum(0.0, 1.0 - normals[:, 2] ** 2))
    valid = (zmax < 0.0) & (np.abs(np.einsum("ki,ki->k", normals, centres))
                            > 1e-12 * np.linalg.norm(centres, axis=1))
    e1, e2 = _batch_plane_basis(normals)
    h = np.einsum("ij,kjl->kil", camera.P, np.stack((radius * e1, radius * e2, centres),
                                                     axis=2))
    det = np.linalg.det(h)
    valid &= np.isfinite(det) & (det != 0)
    hinv = np.linalg.inv(np.where(valid[:, None, None], h, np.eye(3)))
    conic = np.einsum("kji,j,kjl->kil", hinv, np.array([1.0, 1.0, -1.0]), hinv)
    uv, ok = _batch_conic_centres(conic)
    return uv, valid & ok


def _batch_predicted_poles(c_px: np.ndarray, g: float | np.ndarray, u0: float,
                           v0: float) -> tuple[np.ndarray, np.ndarray]:
    """As :func:`_predicted_poles` for conics (m, 3, 3): poles (m, 2, 2) and a validity mask.

    ``g`` = 1/f, 1/px: one value, or one per conic (m,)."""
    return _batch_predicted_poles_centred(_batch_centre_on(c_px, u0, v0), g, u0, v0)


def _batch_centre_on(c_px: np.ndarray, u0: float, v0: float) -> np.ndarray:
    """Conics (m, 3, 3) in coordinates centred on the principal point: Tᵀ·C·T with
    T = [[1, 0, u0], [0, 1, v0], [0, 0, 1]] (the part of the normalisation of
    :func:`_predicted_poles` that does not depend on g)."""
    t = np.array([[1.0, 0.0, u0], [0.0, 1.0, v0], [0.0, 0.0, 1.0]])
    return t.T @ c_px @ t


_FLIP_SIGNS = np.outer(np.diag(_FLIP), np.diag(_FLIP))   # F·X·F = X ∘ this (F diagonal)


def _batch_predicted_poles_centred(c_t: np.ndarray, g: float | np.ndarray, u0: float,
                                   v0: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_batch_predicted_poles` of conics already centred on the principal point
    (:func:`_batch_centre_on`): the g-dependent scaling S = diag(1/g, 1/g, 1) is applied
    elementwise (Sᵀ·C_t·S = C_t ∘ w·wᵀ), as are the flips F·X·F."""
    m = c_t.shape[0]
    k = 1.0 / np.broadcast_to(np.asarray(g, dtype=float), (m,))
    w = np.stack((k, k, np.ones(m)), axis=1)
    c_n = _batch_normalise(c_t * w[:, :, None] * w[:, None, :])
    normals, valid = _batch_cone_normals(c_n * _FLIP_SIGNS)                # (m, 2, 3)
    lines = normals * np.diag(_FLIP)                                        # F·n
    poles = np.linalg.solve(c_n[:, None, :, :], lines[..., None])[..., 0]   # (m, 2, 3)
    z = poles[..., 2]
    valid &= np.all(np.abs(z) > 1e-300, axis=1)
    poles = poles / np.where(np.abs(z) > 1e-300, z, 1.0)[..., None]
    out = poles[..., :2] * k[:, None, None] + np.array([u0, v0])
    return out, valid


def _batch_local_conics(q: np.ndarray, ref: np.ndarray,
                        rep: int) -> tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]:
    """Outer and inner conics (k, 3, 3) of pair rows q (k, 10) in the local coordinates of
    :func:`_batch_measure`, and those coordinates' (u_c, v_c, L) per row."""
    cu, cv, L = (np.repeat(ref[:, i], rep) for i in range(3))
    loc_o = np.column_stack(((q[:, 0] - cu) / L, (q[:, 1] - cv) / L, q[:, 2] / L,
                             q[:, 3] / L, q[:, 4]))
    loc_i = np.column_stack(((q[:, 5] - cu) / L, (q[:, 6] - cv) / L, q[:, 7] / L,
                             q[:, 8] / L, q[:, 9]))
    return _batch_params_conic(loc_o), _batch_params_conic(loc_i), (cu, cv, L)


def _batch_pencil_ratio(p: np.ndarray, ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """Measured radius ratios (m,) and pencil validity (m,) of pair rows p (m, 10), as
    :func:`pencil_of_pair` computes them one pair at a time (same local coordinates)."""
    c_out, c_in, _ = _batch_local_conics(p, p[:, :3], 1)
    _, valid, measured = _batch_centres(c_out, c_in, ratio)
    return measured, valid


def _batch_measure(q: np.ndarray, ref: np.ndarray, rep: int,
                   ratio: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Measured centre images (k, 2), outer conics in px (k, 3, 3, normalised) and validity
    (k,) of pair parameter rows q (k, 10) = (outer cx, cy, a, b, θ, inner cx, cy, a, b, θ).

    Row j belongs to reference frame j // rep, whose (cx, cy, a) in `ref` (m, 3) fix the
    well-conditioned local coordinates (centred on the outer ellipse, scaled by its a).
    """
    c_out, c_in, (cu, cv, L) = _batch_local_conics(q, ref, rep)
    pc, valid, _ = _batch_centres(c_out, c_in, ratio)
    pole = np.column_stack((cu + L * pc[:, 0], cv + L * pc[:, 1]))
    tinv = np.zeros((len(q), 3, 3))
    tinv[:, 0, 0] = tinv[:, 1, 1] = 1.0 / L
    tinv[:, 0, 2], tinv[:, 1, 2], tinv[:, 2, 2] = -cu / L, -cv / L, 1.0
    c_px = np.swapaxes(tinv, 1, 2) @ c_out @ tinv
    return pole, _batch_normalise(c_px), valid


def _perturbations(p: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows p ± h_i·e_i (m·20, 10) for central differences, and the steps h (m, 10)."""
    m = p.shape[0]
    h = 1e-3 * np.sqrt(np.maximum(np.einsum("mii->mi", cov), 0.0))
    steps = np.zeros((m, 20, 10))
    for i in range(10):
        steps[:, 2 * i, i], steps[:, 2 * i + 1, i] = h[:, i], -h[:, i]
    return (p[:, None, :] + steps).reshape(-1, 10), h


def _central_jacobian(values: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Jacobian (m, 10, d) from values (m·20, d) at the rows of :func:`_perturbations`."""
    m = h.shape[0]
    v = values.reshape(m, 10, 2, -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(h[:, :, None] > 0, (v[:, :, 0] - v[:, :, 1]) / (2 * h[:, :, None]),
                        0.0)


def _gauss_newton_1d(residuals: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                     whiten: np.ndarray, ok: np.ndarray, sel: np.ndarray, g0: float,
                     lo: float, hi: float, *, xtol: float, max_iter: int = 30) -> float | None:
    """The minimiser of Σ_sel ‖W_k·r_k(g)‖² over g ∈ [lo, hi] by Gauss–Newton from g0.

    ``residuals(gs)`` returns r (G, m, 2) and validity (G, m) at the trial values gs (G,)
    (one batched call per step: g and g ± δ, δ = 1e-4·g, for the central-difference
    Jacobian); ``whiten`` (m, 2, 2). Each step is clipped to [lo, hi] and halved while the
    cost does not decrease. Converged when the step is below ``xtol``: the stationary point
    of the cost, as a bounded scalar minimiser finds it, with a few batched evaluations
    instead of tens of single ones; also converged when the predicted decrease jr²/jj is
    below 1e-12 of the cost (rounding level). None if a selected frame turns invalid or the
    iteration does not converge (the caller then falls back to a bounded scalar
    minimisation).
    """
    def evaluate(g: float) -> tuple[float, float, float] | None:
        dg = 1e-4 * g
        r, valid = residuals(np.array([g, g + dg, g - dg]))
        if not np.all((valid & ok[None, :])[:, sel]):
            return None
        wr = (whiten[sel] @ r[:, sel][..., None])[..., 0]
        wj = (wr[1] - wr[2]) / (2.0 * dg)
        return float(np.sum(wr[0] * wr[0])), float(np.sum(wj * wr[0])), float(np.sum(wj * wj))

    g = min(max(g0, lo), hi)
    cur = evaluate(g)
    if cur is None:
        return None
    for _ in range(max_iter):
        cost, jr, jj = cur
        if not jj > 0:
            return None
        step = -jr / jj
        if jr * jr / jj <= 1e-12 * cost:     # the predicted decrease is at rounding level
            return min(max(g + step, lo), hi)
        for _half in range(30):
            g_new = min(max(g + step, lo), hi)
            if abs(g_new - g) <= xtol:
                return g_new
            new = evaluate(g_new)
            if new is None:
                return None
            if new[0] <= cost * (1.0 + 1e-13):
                break
            step *= 0.5
        else:
            return None
        g, cur = g_new, new
    return None


def estimate_focal_length(pairs: Sequence[tuple[ConicLike, ConicLike]], *,
                          principal_point: tuple[float, float], ratio: float,
                          config: FocalLengthConfig | None = None) -> FocalLengthEstimate:
    """Focal length, px, from many views of the same concentric pair by one camera.

    Parameters
    ----------
    pairs : sequence of (outer, inner)
        Per frame the images of the outer and the inner circle (Ellipse, EllipseFit — whose
        covariance then weights the frame —, 6 coefficients or 3×3 matrix), px.
    principal_point : (float, float), keyword-only
        (u0, v0), px (usually the image centre ((W − 1)/2, (H − 1)/2)).
    ratio : float, keyword-only
        Inner/outer radius ratio ρ ∈ (0, 1).
    config : FocalLengthConfig, optional, keyword-only

    Returns
    -------
    FocalLengthEstimate
        Unpacks as ``f, se_f, residuals``.

    Notes
    -----
    Per frame the pair gives, camera-free, the image of the common centre (the pole of the
    vanishing line, :func:`pencil_of_pair`). For a trial f, the outer conic alone has two
    poses (:func:`circle_poses`), each predicting where the centre is imaged (the pole of its
    vanishing line w.r.t. the conic); the perspective offset of that point from the ellipse
    centre scales like 1/f. The residual r_k(g) — measured minus the nearer prediction, px,
    g = 1/f — is whitened by its delta-method covariance (from the ellipses' covariances,
    evaluated at a first estimate) and Σ‖r_k‖² minimised over g: a log-spaced grid over
    ``f_range`` (its residuals computed once, in one batched call), then Gauss–Newton in g
    inside the grid minimum's bracket (3 trial values per batched call; a bounded scalar
    minimisation only if it fails); frames whose √χ²_k exceeds ``outlier_z`` times a robust
    scale are dropped and the fit repeated (fits memoised per selection of frames).
    se(ĝ) = s/√(Σ‖∂r_k/∂g‖²) with s² the residual variance per degree of freedom (the
    frame-to-frame spread; floored at 1, i.e. never below the delta-method value). The
    vanishing line itself, and with it the classic circular-points equation for f (Kim, Kim
    & Kweon 2005), is too poorly measured with fitted ellipses: in the benchmark it had 4 %
    median and 20 % worst error, against about 1 % here.

    Raises
    ------
    ValueError
        If fewer than ``min_frames`` frames are usable, or `ratio` is outside (0, 1).
    """
    cfg = config or DEFAULT_FOCAL_CONFIG
    if not 0 < ratio < 1:
        raise ValueError(f"ratio must lie in (0, 1), got {ratio!r}")
    u0, v0 = float(principal_point[0]), float(principal_point[1])
    n = len(pairs)
    reasons = [""] * n
    rows, covs, idx = [], [], []
    cand: list[tuple[int, Ellipse, Ellipse, np.ndarray]] = []
    for k, (outer, inner) in enumerate(pairs):
        try:
            eo, co = _as_ellipse_and_cov(outer, cfg)
            ei, ci = _as_ellipse_and_cov(inner, cfg)
        except (ValueError, np.linalg.LinAlgError) as exc:
            reasons[k] = str(exc)
            continue
        cov = np.zeros((10, 10))
        cov[:5, :5], cov[5:, 5:] = co, ci
        cand.append((k, eo, ei, cov))
    # the pencils' consistency, all pairs at once (pencil_of_pair only to name a failure)
    p_all = np.array([np.concatenate((eo.params, ei.params)) for _, eo, ei, _ in cand])
    measured, valid_p = (_batch_pencil_ratio(p_all, ratio) if cand
                         else (np.zeros(0), np.zeros(0, bool)))
    for j, (k, eo, ei, cov) in enumerate(cand):
        rho = float(measured[j])
        if not (valid_p[j] and eo.b > 0 and ei.b > 0):
            try:
                rho = pencil_of_pair(eo, ei, ratio=ratio).measured_ratio
            except (ValueError, np.linalg.LinAlgError) as exc:
                reasons[k] = str(exc)
                continue
        if abs(rho - ratio) > cfg.ratio_tolerance:
            reasons[k] = f"ratio {rho:.3g} ≠ {ratio:.3g}"
            continue
        rows.append(p_all[j])
        covs.append(cov)
        idx.append(k)
    if len(idx) < cfg.min_frames:
        raise ValueError(f"only {len(idx)} usable frames for the focal length "
                         f"(need {cfg.min_frames})")
    p = np.array(rows)                       # (m, 10)
    cov = np.array(covs)                     # (m, 10, 10)
    m = len(idx)
    minor = np.column_stack((np.sin(p[:, 4]), -np.cos(p[:, 4])))   # m̂ in (u, v)

    def measure(q: np.ndarray, rep: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return _batch_measure(q, p[:, :3], rep, ratio)

    def residuals(gs: np.ndarray, pole: np.ndarray, c_t: np.ndarray, centre: np.ndarray,
                  rep: int) -> tuple[np.ndarray, np.ndarray]:
        """Measured minus predicted centre image (G, k, 2) for the trial values gs (G,), the
        prediction being the pose whose offset from the ellipse centre along m̂ has the
        measured offset's sign; validity (G, k). One batched evaluation for all of gs.
        ``c_t``: the outer conics centred on the principal point (:func:`_batch_centre_on`)."""
        gs = np.atleast_1d(np.asarray(gs, dtype=float))
        n_g, k = len(gs), len(c_t)
        pred, valid = _batch_predicted_poles_centred(np.tile(c_t, (n_g, 1, 1)),
                                                     np.repeat(gs, k), u0, v0)
        pred, valid = pred.reshape(n_g, k, 2, 2), valid.reshape(n_g, k)
        d = pole[None, :, None, :] - pred
        off = np.sum((pred - centre[None, :, None, :])
                     * np.repeat(minor, rep, axis=0)[None, :, None, :], axis=3)
        pick = np.argmax(off * np.repeat(sign, rep)[None, :, None], axis=2)
        return np.take_along_axis(d, pick[..., None, None], axis=2)[:, :, 0], valid

    def residual(g: float, pole: np.ndarray, c_t: np.ndarray, centre: np.ndarray,
                 rep: int) -> tuple[np.ndarray, np.ndarray]:
        r, valid = residuals(np.array([g]), pole, c_t, centre, rep)
        return r[0], valid[0]

    pole0, cpx0, valid0 = measure(p, 1)
    centre0 = p[:, :2]
    q, h = _perturbations(p, cov)
    pole_q, cpx_q, valid_q = measure(q, 20)
    ct0, ct_q = _batch_centre_on(cpx0, u0, v0), _batch_centre_on(cpx_q, u0, v0)
    ok = valid0 & np.all(valid_q.reshape(m, 20), axis=1)
    # camera-free tilt: the offset of the centre's image along m̂ and its standard error
    offset0 = np.einsum("mi,mi->m", pole0 - centre0, minor)
    off_q = np.einsum("mi,mi->m", pole_q - q[:, :2], np.repeat(minor, 20, axis=0))
    jac_off = _central_jacobian(off_q[:, None], h)[..., 0]                 # (m, 10)
    se_off = np.sqrt(np.maximum(np.einsum("mp,mpq,mq->m", jac_off, cov, jac_off), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        z_tilt = np.where(se_off > 0, np.abs(offset0) / se_off, 0.0)
    sign = np.where(offset0 >= 0, 1.0, -1.0)
    confident = ok & (z_tilt >= cfg.tilt_z)

    whiten = np.tile(np.eye(2) / max(cfg.centre_sigma_px, 1e-12), (m, 1, 1))

    def chi2_of(r: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Whitened χ² (G, m) of residuals (G, m, 2); 1e12 where not valid or not ok."""
        wr = (whiten @ r[..., None])[..., 0]
        return np.where(valid & ok, np.sum(wr * wr, axis=2), 1e12)

    def chi2(g: float) -> np.ndarray:
        return chi2_of(*residuals(np.array([g]), pole0, ct0, centre0, 1))[0]

    scale = max(float(np.max(np.hypot(centre0[:, 0] - u0, centre0[:, 1] - v0))), 1.0)
    g_lo, g_hi = 1.0 / (cfg.f_range[1] * scale), 1.0 / (cfg.f_range[0] * scale)
    grid = np.geomspace(g_lo, g_hi, cfg.grid_points)
    # the residuals on the grid do not depend on the whitening or the frames selected
    r_grid, valid_grid = residuals(grid, pole0, ct0, centre0, 1)
    chi2_grid: list[np.ndarray] = []
    fits: dict[bytes, float] = {}      # per whitening: the minimiser for each selection

    def fit(sel: np.ndarray, start: float | None = None) -> float:
        key = sel.tobytes()
        if key in fits:
            return fits[key]
        if not chi2_grid:
            chi2_grid.append(chi2_of(r_grid, valid_grid))
        cost = np.sum(chi2_grid[0][:, sel], axis=1)
        i = int(np.argmin(cost))
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        # the grid's bracket as before; Gauss–Newton from the last minimiser if inside it
        g0 = start if start is not None and lo <= start <= hi else float(grid[i])
        g = _gauss_newton_1d(lambda gs: residuals(gs, pole0, ct0, centre0, 1), whiten, ok,
                             sel, g0, lo, hi, xtol=1e-9 * hi)
        if g is None:  # rare: scipy only here, not at import or on every call
            from scipy.optimize import minimize_scalar

            res = minimize_scalar(lambda g: float(np.sum(chi2(g)[sel])), bounds=(lo, hi),
                                  method="bounded", options={"xatol": 1e-9 * hi})
            g = float(res.x)
        fits[key] = g
        return g

    detectable = np.count_nonzero(confident) >= cfg.min_frames
    used = confident.copy() if detectable else ok.copy()
    if np.count_nonzero(used) < cfg.min_frames:
        raise ValueError(f"only {np.count_nonzero(used)} usable frames for the focal length "
                         f"(need {cfg.min_frames})")
    g_hat = fit(used)
    if detectable:
        # select on the *predicted* tilt signal, which does not depend on the noise of the
        # measured offset (selecting on the measured |z| would bias f low on weak frames)
        for _ in range(2):
            pred, _ = _batch_predicted_poles_centred(ct0, g_hat, u0, v0)
            half = 0.5 * np.abs(np.einsum("mi,mi->m", pred[:, 0] - pred[:, 1], minor))
            with np.errstate(divide="ignore", invalid="ignore"):
                z_pred = np.where(se_off > 0, half / se_off, 0.0)
            used = ok & (z_pred >= cfg.tilt_z)
            if np.count_nonzero(used) < cfg.min_frames:
                used = confident.copy()
                break
            g_hat = fit(used, g_hat)
    else:
        z_pred = z_tilt
    # whitening from the delta method at the first estimate
    r_q, valid_r = residual(g_hat, pole_q, ct_q, q[:, :2], 20)
    jac = _central_jacobian(r_q, h)                                        # (m, 10, 2)
    sig_r = np.einsum("mpi,mpq,mqj->mij", jac, cov, jac) + 1e-12 * np.eye(2)
    whiten = np.linalg.inv(np.linalg.cholesky(sig_r))
    chi2_grid.clear()
    fits.clear()
    base = used & np.all(valid_r.reshape(m, 20), axis=1)
    used = base.copy()
    for _ in range(cfg.max_iter):
        g_hat = fit(used, g_hat)
        c2 = chi2(g_hat)
        robust = float(np.median(c2[used])) / (2.0 * math.log(2.0))
        new_used = base & (c2 <= cfg.outlier_z ** 2 * max(robust, 1.0))
        if np.count_nonzero(new_used) < cfg.min_frames or np.array_equal(new_used, used):
            break
        used = new_used
    # linearisation at ĝ: standard error, the unconstrained step, per-frame estimates
    dg = 1e-4 * g_hat
    (r0, rp, rm), _ = residuals(np.array([g_hat, g_hat + dg, g_hat - dg]), pole0, ct0,
                                centre0, 1)
    wr = np.einsum("mij,mj->mi", whiten, r0)
    wj = np.einsum("mij,mj->mi", whiten, (rp - rm) / (2 * dg))
    jj_k, jr_k, c2 = (np.einsum("mi,mi->m", a, b) for a, b in ((wj, wj), (wj, wr), (wr, wr)))
    jj, jr = float(np.sum(jj_k[used])), float(np.sum(jr_k[used]))
    mu = int(np.count_nonzero(used))
    s2 = max(float(np.sum(c2[used])) / max(2 * mu - 1, 1), 1.0)
    se_g = math.sqrt(s2 / jj) if jj > 0 else math.inf
    g_test = g_hat - jr / jj if (jj > 0 and g_hat <= g_lo * (1 + 1e-6)) else g_hat
    z_orth = cfg.orthographic_z
    bound = 1.0 / (max(g_test, 0.0) + z_orth * se_g) if se_g > 0 else math.inf
    orthographic = not (detectable and g_test > z_orth * se_g)
    if orthographic:
        f, se_f = math.inf, math.inf
        log.info("focal length: orthographic-compatible (%d frames with a resolved tilt; "
                 "1/f = %.3g ± %.3g, f > %.0f px)", int(np.count_nonzero(confident)),
                 g_test, se_g, bound)
    else:
        f, se_f = 1.0 / g_test, se_g / g_test ** 2
    # per-frame outputs, in the caller's frame order
    frame_f = np.full(n, np.inf)
    chi = np.full(n, np.inf)
    res_px = np.zeros((n, 2))
    used_all = np.zeros(n, dtype=bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        g_k = np.where(jj_k > 0, g_hat - jr_k / jj_k, -1.0)
    for j, k in enumerate(idx):
        used_all[k] = bool(used[j])
        if not ok[j]:
            reasons[k] = "degenerate pencil under perturbation"
            continue
        chi[k], res_px[k] = math.sqrt(c2[j]), r0[j]
        frame_f[k] = 1.0 / g_k[j] if g_k[j] > 0 else math.inf
        if detectable and not base[j] and not used[j]:
            reasons[k] = f"tilt not resolved in this frame (predicted |z| = {z_pred[j]:.2g})"
        elif not used[j]:
            reasons[k] = "outlier"
    return FocalLengthEstimate(
        f_px=f, se_f_px=se_f, f_lower_bound_px=bound, orthographic=orthographic,
        inverse_f=g_test, se_inverse_f=se_g, frame_f_px=frame_f, residuals=chi,
        residuals_px=res_px, used=used_all, reasons=tuple(reasons))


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
        and the nearest of the four orthographic candidates of the rim's ellipse (GUIDE §2),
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


# ============================================================================ tilt ambiguity
@dataclass(frozen=True)
class TiltResolution:
    """Which orthographic candidate (GUIDE §2) a concentric pair selects, in one frame.

    Parameters
    ----------
    sigma1 : int
        σ₁ ∈ {+1, −1} of the normal of the face toward the camera, from the sign of `offset_px`
        (0 when the offset is exactly zero).
    offset_px : float
        (projected centre − outer ellipse centre)·m̂_uv, px, with m̂_uv = (sin θ, −cos θ) the
        image direction of the minor-axis vector m̂ of GUIDE §2. The nearer half of the coin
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
        Whether the face seen is heads (GUIDE §2 face cue); sets σ₂ of `candidate_index`.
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
