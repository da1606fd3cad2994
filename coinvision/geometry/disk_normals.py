"""One ellipse → four candidate disk normals (docs/conventions.md §2, the paper's Lemma 1
corrected).

Conventions (docs/conventions.md §1)
----------------------
Image: pixel coordinates (u, v), u right, v down. Camera frame: X = +u, Y = −v, Z toward the
viewer; orthographic projection (X, Y, Z) → (u, v) = (u0 + X, v0 − Y) with lengths in px.
Ellipse: semi-axes a ≥ b > 0 (px), angle θ ∈ [0, π) of the major axis from +u toward +v.

With c = b/a, s = √(1 − c²), the major-axis unit vector Â = (cos θ, −sin θ, 0) and the
minor-axis unit vector m̂ = (sin θ, cos θ, 0) (camera frame), a disk whose orthographic image is
the ellipse has one of the four unit normals

    N = (σ₁·s·m̂_X, σ₁·s·m̂_Y, σ₂·c),  σ₁, σ₂ ∈ {+1, −1}.

These are the paper's sign patterns with ε₁ = −ε₂; its other four are not perpendicular to the
major axis (which lies in the disk's plane), so no disk with that image has them as normal.
σ₂ says which face looks at the camera (N_Z > 0: the face whose normal is N); σ₁ is the tilt
ambiguity, not observable in one orthographic frame. The tilt angle is β = arccos c.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coinvision.geometry.ellipse import Ellipse

__all__ = [
    "EDGE_ON_RATIO",
    "FACE_ON_RATIO",
    "SIGN_PATTERNS",
    "NormalCandidates",
    "candidates_from_ellipse",
    "normal_candidates",
    "normal_candidates_array",
    "normal_se",
    "project_disk",
]

FACE_ON_RATIO = 0.97
"""Default: b/a above this is flagged face-on (β < 14°; the tilt direction is ill-defined)."""

EDGE_ON_RATIO = 0.12
"""Default: b/a below this is flagged edge-on (β > 83°; the visible face is unreliable and the
rim's minor axis is biased by the coin's thickness, docs/conventions.md §2)."""

SIGN_PATTERNS = np.array([(+1, +1), (-1, +1), (+1, -1), (-1, -1)], dtype=float)
"""Row order (σ₁, σ₂) of the four candidates: (+,+), (−,+), (+,−), (−,−)."""


@dataclass(frozen=True)
class NormalCandidates:
    """The four candidate unit normals of a disk seen as one ellipse (docs/conventions.md §2).

    Parameters
    ----------
    normals : numpy.ndarray
        (4, 3) unit vectors in the camera frame (X = +u, Y = −v, Z toward the viewer), rows in
        the order (σ₁, σ₂) = (+1, +1), (−1, +1), (+1, −1), (−1, −1) of
        ``N = (σ₁·s·m̂_X, σ₁·s·m̂_Y, σ₂·c)``. Rows 0–1 have N_Z ≥ 0 (that face toward the
        camera), rows 2–3 have N_Z ≤ 0; row 3 = −row 0 and row 2 = −row 1.
    tilt : float
        β = arccos(b/a) in rad, the angle between the normal and the line of sight, in [0, π/2].
    face_on : bool
        b/a above the face-on threshold: the tilt direction (σ₁, and θ) is ill-conditioned.
    edge_on : bool
        b/a below the edge-on threshold: the face (σ₂) is unreliable.
    """

    normals: np.ndarray
    tilt: float
    face_on: bool
    edge_on: bool


def _check_ratio_theta(axis_ratio: np.ndarray, theta: np.ndarray) -> None:
    if not (np.all(np.isfinite(axis_ratio)) and np.all(np.isfinite(theta))):
        raise ValueError("axis_ratio and theta must be finite")
    if np.any(axis_ratio < 0) or np.any(axis_ratio > 1 + 1e-9):
        raise ValueError(f"axis_ratio b/a must lie in [0, 1], got {axis_ratio!r}")


def normal_candidates_array(axis_ratio: np.ndarray | float,
                            theta: np.ndarray | float) -> np.ndarray:
    """Vectorised :func:`normal_candidates`: the (n, 4, 3) candidate normals.

    Parameters
    ----------
    axis_ratio : array_like, shape (n,)
        b/a of each ellipse, in [0, 1] (values up to 1 + 1e-9 are clipped to 1).
    theta : array_like, shape (n,)
        Major-axis angle of each ellipse, rad, from +u toward +v (any real; only θ mod π
        matters).

    Returns
    -------
    numpy.ndarray
        (n, 4, 3) unit normals, camera frame, rows per ellipse in the order of
        :data:`SIGN_PATTERNS`.
    """
    c = np.atleast_1d(np.asarray(axis_ratio, dtype=float))
    th = np.atleast_1d(np.asarray(theta, dtype=float))
    c, th = np.broadcast_arrays(c, th)
    _check_ratio_theta(c, th)
    c = np.clip(c, 0.0, 1.0)
    s = np.sqrt(np.maximum(0.0, 1.0 - c * c))
    mx, my = np.sin(th), np.cos(th)
    sig1 = SIGN_PATTERNS[:, 0][None, :]
    sig2 = SIGN_PATTERNS[:, 1][None, :]
    out = np.empty((*c.shape, 4, 3))
    out[..., 0] = sig1 * (s * mx)[:, None]
    out[..., 1] = sig1 * (s * my)[:, None]
    out[..., 2] = sig2 * c[:, None]
    return out


def normal_candidates(axis_ratio: float, theta: float, *,
                      face_on_ratio: float = FACE_ON_RATIO,
                      edge_on_ratio: float = EDGE_ON_RATIO) -> NormalCandidates:
    """The four candidate normals of a disk whose orthographic image has ratio b/a and angle θ.

    Parameters
    ----------
    axis_ratio : float
        c = b/a in [0, 1].
    theta : float
        Major-axis angle, rad, from +u toward +v (docs/conventions.md §1).
    face_on_ratio : float, keyword-only
        Flag ``face_on`` when c > this (default 0.97, i.e. β < 14.1°).
    edge_on_ratio : float, keyword-only
        Flag ``edge_on`` when c < this (default 0.12, i.e. β > 83.1°).

    Returns
    -------
    NormalCandidates
    """
    normals = normal_candidates_array(float(axis_ratio), float(theta))[0]
    c = min(max(float(axis_ratio), 0.0), 1.0)
    return NormalCandidates(normals=normals, tilt=float(np.arccos(c)),
                            face_on=bool(c > face_on_ratio), edge_on=bool(c < edge_on_ratio))


def candidates_from_ellipse(ellipse: Ellipse, **kwargs: float) -> NormalCandidates:
    """:func:`normal_candidates` of an :class:`~coinvision.geometry.ellipse.Ellipse`."""
    return normal_candidates(ellipse.b / ellipse.a, ellipse.theta, **kwargs)


def project_disk(normal: np.ndarray, radius_px: float,
                 centre_uv: tuple[float, float] = (0.0, 0.0)) -> Ellipse:
    """The orthographic image of a disk with the given normal (docs/conventions.md §1 conventions).

    Parameters
    ----------
    normal : array_like, shape (3,)
        The disk's normal in the camera frame (need not be unit; its sign does not matter).
    radius_px : float
        The disk's radius, px (the image's semi-major axis).
    centre_uv : (float, float)
        The image of the disk's centre, px.

    Returns
    -------
    Ellipse
        a = radius, b = radius·|N_Z|, θ ∈ [0, π) from +u toward +v. Face-on (b = a) gives
        θ = 0; edge-on gives b = 0 (a segment).

    Notes
    -----
    The disk's points R(cos t·e₁ + sin t·e₂), with (e₁, e₂) an orthonormal basis of its plane,
    project to centre + M·(cos t, sin t) with M the 2×2 image of (e₁, e₂); the ellipse's axes
    are the singular vectors and values of M.
    """
    n = np.asarray(normal, dtype=float)
    norm = float(np.linalg.norm(n))
    if n.shape != (3,) or not np.isfinite(norm) or norm == 0.0:
        raise ValueError(f"normal must be a non-zero finite 3-vector, got {normal!r}")
    if not radius_px > 0:
        raise ValueError(f"radius_px must be > 0, got {radius_px!r}")
    n = n / norm
    helper = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(n, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    # camera (X, Y) → image (u, v) = (X, −Y)
    m = radius_px * np.array([[e1[0], e2[0]], [-e1[1], -e2[1]]])
    uu, sv, _ = np.linalg.svd(m)
    a, b = float(sv[0]), float(sv[1])
    if abs(a - b) <= 1e-12 * a:
        theta = 0.0
        b = a
    else:
        theta = float(np.arctan2(uu[1, 0], uu[0, 0]) % np.pi)
        if theta >= np.pi:  # rounding of the modulo
            theta = 0.0
    return Ellipse(cx=float(centre_uv[0]), cy=float(centre_uv[1]), a=a, b=b, theta=theta)


def normal_se(axis_ratio: float, theta: float, se_axis_ratio: float, se_theta: float) -> float:
    """Angular standard error (rad) of a candidate normal, by the delta method.

    The normal is N = (sin β·m̂(θ), cos β) with β = arccos c. A change dc moves N by
    dβ = −dc / sin β along the meridian; a change dθ turns m̂ about Z and moves N by sin β·dθ
    across it. The two are orthogonal, so the angular error is
    √((se_c / sin β)² + (sin β·se_θ)²).

    Parameters
    ----------
    axis_ratio : float
        c = b/a in [0, 1].
    theta : float
        Major-axis angle, rad (does not enter: the error is isotropic in θ).
    se_axis_ratio, se_theta : float
        Standard errors of b/a (dimensionless) and of θ (rad).

    Returns
    -------
    float
        Angular standard error in rad; ``inf`` face-on (c = 1) if se_axis_ratio > 0, where the
        delta method breaks down (the tilt is then ill-conditioned: docs/conventions.md §2).
    """
    del theta
    c = min(max(float(axis_ratio), 0.0), 1.0)
    sin_b = float(np.sqrt(max(0.0, 1.0 - c * c)))
    if se_axis_ratio < 0 or se_theta < 0:
        raise ValueError("standard errors must be >= 0")
    if sin_b == 0.0:
        return float("inf") if se_axis_ratio > 0 else 0.0
    return float(np.hypot(se_axis_ratio / sin_b, sin_b * se_theta))
