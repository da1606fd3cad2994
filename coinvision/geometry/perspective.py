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
- Plane normal from the vanishing line (:func:`concentric_pose`): the vanishing points P·d of
  directions d in the plane lie on l, so lᵀ·P·d = 0 for all d ⊥ n: n ∝ Pᵀ·l.
  **Sensitivity to f**: with l shifted to the principal point, n ∝ (f·l1, −f·l2, −l3'), so a
  relative focal-length error δ = df/f moves the normal by dγ = ½·sin 2γ·δ rad (γ the angle
  between the normal and the optical axis) and leaves its azimuth about the axis unchanged:
  up to δ/2 rad at γ = 45° (a 10 % error in f costs up to 2.9°).
- Focal length (:func:`estimate_focal_length`): the vanishing line meets the outer conic in
  the images I, J = Ī of the circular points, which lie on the image of the absolute conic;
  with square pixels and the principal point known, in coordinates x = (u − u0)/L,
  y = (v − v0)/L that is x² + y² + (f/L)²·w² = 0: for I = (x, y, w), one complex, i.e. two
  real, linear equations κ·z + w² = 0 in κ = (L/f)², z = x² + y² (Kim, Kim & Kweon 2005).
  κ = 0 is the orthographic limit (the vanishing line at infinity), so κ is the natural
  parameter for deciding between the models.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterator, Sequence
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
    lam, vec = np.linalg.eigh(q)          # ascending
    if lam[1] < 0:                        # signature (+, −, −): flip to (+, +, −)
        lam, vec = -lam[::-1], vec[:, ::-1]
    l3, l2, l1 = lam                      # l1 ≥ l2 > 0 > l3
    e3, e1 = vec[:, 0], vec[:, 2]
    if not (l2 > 0 > l3):
        raise ValueError("the back-projected cone is degenerate (conic not an ellipse)")
    s1, s3 = math.sqrt(max(l1 - l2, 0.0)), math.sqrt(l2 - l3)
    poses = [_place(q, s * s1 * e1 + s3 * e3, radius, heads_visible) for s in (1.0, -1.0)]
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
    a_out = conic_matrix(t.T @ c_out @ t)
    a_in = conic_matrix(t.T @ c_in @ t)
    mu = np.linalg.eigvals(np.linalg.solve(a_in, a_out))
    idx = _single_eigenvalue(mu, ratio)
    others = [j for j in range(3) if j != idx]
    mu_c = float(mu[idx].real)
    mu_d = float(np.mean(mu[others]).real)
    if not (abs(mu[idx].imag) <= 1e-9 * abs(mu[idx]) and mu_c != 0.0):
        raise ValueError("the pencil of the two conics has no real single eigenvalue")
    measured_ratio = math.sqrt(mu_d / mu_c) if mu_d / mu_c > 0 else 0.0
    # the vertex of the degenerate conic at μ_c: the centre's image
    _, _, vt = np.linalg.svd(a_out - mu_c * a_in)
    pc = vt[-1]
    if abs(pc[2]) < 1e-12 * np.linalg.norm(pc):
        raise ValueError("the image of the common centre is at infinity")
    pc = pc / pc[2]
    # the rank-1 part of the degenerate conic at μ_d: the vanishing line (doubled)
    w, v = np.linalg.eigh(a_out - mu_d * a_in)
    line = v[:, int(np.argmax(np.abs(w)))]
    line_px = np.linalg.solve(t.T, line)      # l_px = T⁻ᵀ·l̃
    line_px = line_px / np.linalg.norm(line_px)
    pc_px = t @ pc
    if line_px @ pc_px < 0:
        line_px = -line_px
    return PairPencil(centre_uv=pc_px[:2] / pc_px[2], vanishing_line=line_px,
                      measured_ratio=measured_ratio)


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
        (3,) unit normal, camera frame (toward the camera unless ``heads_visible=False``).
    centre : numpy.ndarray
        (3,) common centre, mm, camera frame (Z < 0); scaled by the outer radius.
    projected_centre_uv : numpy.ndarray
        (2,) image of the common centre, px (camera-free).
    vanishing_line : numpy.ndarray
        (3,) vanishing line of the coin's plane, px homogeneous (camera-free; see
        :class:`PairPencil`).
    measured_ratio : float
        Radius ratio implied by the conics (a consistency check).
    circularity : float
        Ratio of the semi-axes of the outer cone's section by the plane found (1 when the
        camera, the conics and the plane agree; < 1 measures the disagreement).
    """

    normal: np.ndarray
    centre: np.ndarray
    projected_centre_uv: np.ndarray
    vanishing_line: np.ndarray
    measured_ratio: float = field(default=math.nan)
    circularity: float = field(default=math.nan)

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
    The normal is Pᵀ·l normalised (module docstring); its error from a relative error δ of
    the focal length is ½·sin 2γ·δ rad, γ its angle from the optical axis.

    Raises
    ------
    ValueError
        If a conic is not an ellipse or the pair is inconsistent (no real single eigenvalue,
        the plane found does not cut the outer cone in an ellipse).
    """
    if not radius_outer > 0:
        raise ValueError(f"radius_outer must be > 0, got {radius_outer!r}")
    pencil = pencil_of_pair(conic_outer, conic_inner, ratio=ratio)
    n = _unit(camera.P.T @ pencil.vanishing_line)
    q = camera.cone(conic_outer)
    c1, r1, circ = _section(q, n)
    centre = (radius_outer / r1) * c1
    if centre[2] > 0:
        centre = -centre
    if n @ centre > 0:
        n = -n
    if not heads_visible:
        n = -n
    return ConcentricPose(normal=n, centre=centre, projected_centre_uv=pencil.centre_uv,
                          vanishing_line=pencil.vanishing_line,
                          measured_ratio=pencil.measured_ratio, circularity=circ)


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
    use_inner : bool
        Also use the inner conic's circular points (two more equations per frame).
    outlier_z : float
        Frames whose standardised residual exceeds this (against a robust scale) are rejected.
    max_iter : int
        Most rounds of outlier rejection.
    ratio_tolerance : float
        Frames whose measured radius ratio (:class:`PairPencil`) is off the known one by more
        than this are rejected as inconsistent pairs.
    orthographic_z : float
        κ = (L/f)² not significantly above 0 (κ̂ < orthographic_z·se) ⇒ "orthographic":
        f is reported as ``inf`` with the lower bound L/√(max(κ̂, 0) + orthographic_z·se).
    min_frames : int
        Fewest usable frames for an estimate.
    """

    centre_sigma_px: float = 0.05
    axis_sigma_px: float = 0.05
    ratio_sigma: float = 0.001
    use_inner: bool = True
    outlier_z: float = 3.5
    max_iter: int = 10
    ratio_tolerance: float = 0.05
    orthographic_z: float = 2.0
    min_frames: int = 3


DEFAULT_FOCAL_CONFIG = FocalLengthConfig()


@dataclass(frozen=True)
class FocalLengthEstimate:
    """Focal length from imaged concentric pairs (:func:`estimate_focal_length`).

    Parameters
    ----------
    f_px : float
        Estimated focal length, px; ``inf`` when ``orthographic``.
    se_f_px : float
        Its standard error, px, from the frame-to-frame spread (``inf`` when orthographic).
    f_lower_bound_px : float
        f is above this at the ``orthographic_z`` level (one-sided).
    orthographic : bool
        κ = (L/f)² is not significantly above 0: the data cannot tell the pinhole from the
        orthographic model.
    kappa, se_kappa : float
        κ̂ = (L/f)² and its standard error (the quantity actually estimated).
    scale_px : float
        L, px: the normalising length of κ.
    frame_f_px : numpy.ndarray
        (n,) per-frame estimates L/√κ_k, px (``inf`` where κ_k ≤ 0 or the frame is unusable).
    frame_se_kappa : numpy.ndarray
        (n,) per-frame standard errors of κ_k (delta method; ``inf`` where unusable).
    residuals : numpy.ndarray
        (n,) standardised residuals (κ_k − κ̂)/se_k (``inf`` where unusable).
    used : numpy.ndarray
        (n,) bool: the frame entered the final estimate.
    reasons : tuple of str
        Per frame: "" if used, else why not (e.g. "outlier", "ratio 0.61 ≠ 0.5").
    """

    f_px: float
    se_f_px: float
    f_lower_bound_px: float
    orthographic: bool
    kappa: float
    se_kappa: float
    scale_px: float
    frame_f_px: np.ndarray = field(repr=False)
    frame_se_kappa: np.ndarray = field(repr=False)
    residuals: np.ndarray = field(repr=False)
    used: np.ndarray = field(repr=False)
    reasons: tuple[str, ...] = field(repr=False)

    def __iter__(self) -> Iterator[object]:
        """Unpacks as ``f, se_f, residuals = estimate``."""
        return iter((self.f_px, self.se_f_px, self.residuals))

    @property
    def n_used(self) -> int:
        """Number of frames in the final estimate."""
        return int(np.count_nonzero(self.used))


def _as_ellipse_and_cov(x: ConicLike, cfg: FocalLengthConfig) -> tuple[Ellipse, np.ndarray]:
    """An ellipse and a 5×5 covariance of (cx, cy, a, b, θ) (its own or the nominal one)."""
    cov = getattr(x, "cov", None)
    ell = x.ellipse if hasattr(x, "ellipse") else (
        x if isinstance(x, Ellipse) else ellipse_from_conic(np.asarray(x, dtype=float)
                                                            if np.asarray(x).shape == (3, 3)
                                                            else conic_matrix(x)))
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


def _delta_se(func, p: np.ndarray, cov: np.ndarray) -> float:
    """Standard error of func(p) by the delta method (central differences)."""
    sig = np.sqrt(np.maximum(np.diag(cov), 0.0))
    grad = np.zeros(p.size)
    for i in range(p.size):
        h = 1e-3 * sig[i] if sig[i] > 0 else 0.0
        if h == 0.0:
            continue
        dp = np.zeros(p.size)
        dp[i] = h
        grad[i] = (func(p + dp) - func(p - dp)) / (2 * h)
    return math.sqrt(max(float(grad @ cov @ grad), 0.0))


def _circular_points(line: np.ndarray, conic: np.ndarray) -> np.ndarray:
    """One of the two complex intersections of a line with a conic, unit norm.

    Raises ValueError if the line meets the conic in real points (it cannot be a vanishing
    line of the circle's plane).
    """
    _, _, vt = np.linalg.svd(line.reshape(1, 3))
    p0, q = vt[1], vt[2]                 # orthonormal basis of the line's points
    alpha, beta, gamma = q @ conic @ q, p0 @ conic @ q, p0 @ conic @ p0
    disc = alpha * gamma - beta * beta
    if not disc > 0:
        raise ValueError("the vanishing line meets the conic in real points")
    if abs(alpha) >= abs(gamma):
        pt = p0 + ((-beta + 1j * math.sqrt(disc)) / alpha) * q
    else:
        pt = ((-beta + 1j * math.sqrt(disc)) / gamma) * p0 + q
    return pt / np.linalg.norm(pt)


def _frame_kappa(c_out: np.ndarray, c_in: np.ndarray, ratio: float, use_inner: bool) -> float:
    """Per-frame least-squares κ from the circular points (conics in normalised coordinates)."""
    pencil = pencil_of_pair(c_out, c_in, ratio=ratio)
    line = pencil.vanishing_line
    num = den = 0.0
    for conic in ((c_out, c_in) if use_inner else (c_out,)):
        pt = _circular_points(line, conic)
        z = pt[0] ** 2 + pt[1] ** 2
        w2 = pt[2] ** 2
        num += float((np.conj(z) * w2).real)
        den += float(abs(z) ** 2)
    if not den > 0:
        raise ValueError("no information on f (the circular points are the ideal ones)")
    return -num / den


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
    Per frame: the vanishing line (:func:`pencil_of_pair`) meets the conics in the images of
    the circular points I; with x, y = (u − u0)/L, (v − v0)/L and L the distance from the
    principal point to the farthest ellipse centre (at least 1 px), I lies on x² + y² + w²/κ = 0,
    κ = (L/f)², two real equations linear in κ (four with the inner conic). The per-frame
    least-squares κ_k gets a delta-method standard error se_k from the ellipses' covariances;
    κ̂ is their inverse-variance weighted mean, with frames rejected whose standardised
    residual exceeds ``outlier_z`` times a robust (MAD) scale; se(κ̂) comes from the spread of
    the retained frames (the weighted residual variance, floored at 1 — the delta-method
    value). f = L/√κ̂, se_f = L·se_κ/(2κ̂^{3/2}). When κ̂ < orthographic_z·se_κ the result is
    "orthographic": f = inf and only a lower bound is given.

    Raises
    ------
    ValueError
        If fewer than ``min_frames`` frames are usable, or `ratio` is outside (0, 1).
    """
    cfg = config or DEFAULT_FOCAL_CONFIG
    if not 0 < ratio < 1:
        raise ValueError(f"ratio must lie in (0, 1), got {ratio!r}")
    u0, v0 = (float(x) for x in principal_point)
    n = len(pairs)
    data = []
    for outer, inner in pairs:
        eo, co = _as_ellipse_and_cov(outer, cfg)
        ei, ci = _as_ellipse_and_cov(inner, cfg)
        data.append((eo, co, ei, ci))
    dist = [math.hypot(eo.cx - u0, eo.cy - v0) for eo, _, _, _ in data]
    scale = max(max(dist, default=1.0), 1.0)
    s = np.array([[scale, 0.0, u0], [0.0, scale, v0], [0.0, 0.0, 1.0]])

    def kappa_of(p: np.ndarray) -> float:
        c_out = conic_matrix(s.T @ conic_matrix(Ellipse(*p[:5])) @ s)
        c_in = conic_matrix(s.T @ conic_matrix(Ellipse(*p[5:])) @ s)
        return _frame_kappa(c_out, c_in, ratio, cfg.use_inner)

    kappa = np.full(n, np.inf)
    se = np.full(n, np.inf)
    reasons = [""] * n
    for k, (eo, co, ei, ci) in enumerate(data):
        try:
            pencil = pencil_of_pair(eo, ei, ratio=ratio)
            if abs(pencil.measured_ratio - ratio) > cfg.ratio_tolerance:
                reasons[k] = f"ratio {pencil.measured_ratio:.3g} ≠ {ratio:.3g}"
                continue
            p = np.concatenate((eo.params, ei.params))
            cov = np.zeros((10, 10))
            cov[:5, :5], cov[5:, 5:] = co, ci
            kappa[k] = kappa_of(p)
            se[k] = _delta_se(kappa_of, p, cov)
        except (ValueError, np.linalg.LinAlgError) as exc:
            reasons[k] = str(exc)
            kappa[k] = se[k] = np.inf
            continue
        if not (math.isfinite(se[k]) and se[k] > 0):
            reasons[k] = "no information on f"
    ok = np.array([r == "" for r in reasons])
    if np.count_nonzero(ok) < cfg.min_frames:
        raise ValueError(f"only {np.count_nonzero(ok)} usable frames for the focal length "
                         f"(need {cfg.min_frames})")
    used = ok.copy()
    k_hat = se_hat = math.nan
    for _ in range(cfg.max_iter):
        w = 1.0 / se[used] ** 2
        k_hat = float(np.sum(w * kappa[used]) / np.sum(w))
        z = (kappa[ok] - k_hat) / se[ok]
        robust = 1.4826 * float(np.median(np.abs((kappa[used] - k_hat) / se[used])))
        thresh = cfg.outlier_z * max(robust, 1.0)
        new_used = ok.copy()
        new_used[ok] = np.abs(z) <= thresh
        if np.count_nonzero(new_used) < cfg.min_frames or np.array_equal(new_used, used):
            break
        used = new_used
    w = 1.0 / se[used] ** 2
    k_hat = float(np.sum(w * kappa[used]) / np.sum(w))
    m = int(np.count_nonzero(used))
    chi2 = float(np.sum(w * (kappa[used] - k_hat) ** 2)) / max(m - 1, 1)
    se_hat = math.sqrt(max(chi2, 1.0) / float(np.sum(w)))
    for k in np.flatnonzero(ok & ~used):
        reasons[k] = "outlier"
    residuals = np.where(ok, (kappa - k_hat) / np.where(ok, se, 1.0), np.inf)
    frame_f = np.where(ok & (kappa > 0), scale / np.sqrt(np.where(kappa > 0, kappa, 1.0)),
                       np.inf)
    z_orth = cfg.orthographic_z
    bound = scale / math.sqrt(max(k_hat, 0.0) + z_orth * se_hat)
    orthographic = not k_hat > z_orth * se_hat
    if orthographic:
        f, se_f = math.inf, math.inf
        log.info("focal length: orthographic-compatible (kappa %.3g ± %.3g, f > %.0f px)",
                 k_hat, se_hat, bound)
    else:
        f = scale / math.sqrt(k_hat)
        se_f = scale * se_hat / (2.0 * k_hat ** 1.5)
    return FocalLengthEstimate(
        f_px=f, se_f_px=se_f, f_lower_bound_px=bound, orthographic=orthographic,
        kappa=k_hat, se_kappa=se_hat, scale_px=scale, frame_f_px=frame_f,
        frame_se_kappa=np.where(ok, se, np.inf), residuals=residuals, used=used,
        reasons=tuple(reasons))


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
    for k, outer in enumerate(outers):
        inner = inners[k] if inners is not None else None
        try:
            ell = ellipse_from_conic(conic_matrix(outer))
        except ValueError as exc:
            raise ValueError(f"frame {k}: rim conic: {exc}") from exc
        if inner is not None:
            try:
                pose = concentric_pose(outer, inner, camera, radius_outer=1.0, ratio=ratio)
                out[k] = _nearest_candidate_deg(ell, pose.normal)
                continue
            except ValueError as exc:
                log.debug("frame %d: concentric pose failed (%s); using the rim alone", k, exc)
        poses = circle_poses(outer, camera, 1.0)
        out[k] = max(_nearest_candidate_deg(ell, p.normal) for p in poses)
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

    def offset(p: np.ndarray) -> float:
        e_out = Ellipse(*p[:5])
        pencil = pencil_of_pair(e_out, Ellipse(*p[5:]), ratio=ratio)
        return float((pencil.centre_uv - np.array([e_out.cx, e_out.cy])) @ m_uv)

    p = np.concatenate((eo.params, ei.params))
    cov = np.zeros((10, 10))
    cov[:5, :5], cov[5:, 5:] = co, ci
    d = offset(p)
    se = _delta_se(offset, p, cov)
    z = d / se if se > 0 else (math.copysign(math.inf, d) if d != 0 else 0.0)
    sigma1 = int(np.sign(d))
    visible_row = 0 if sigma1 >= 0 else 1
    index = visible_row if heads_visible else 3 - visible_row
    return TiltResolution(sigma1=sigma1, offset_px=d, se_offset_px=se, z=float(z),
                          confident=bool(abs(z) >= min_z), candidate_index=index)
