"""The pinhole camera (square pixels, no skew) in the camera frame of ``docs/conventions.md`` §1.

Conventions (docs/conventions.md §1)
------------------------------------
Image: pixel coordinates (u, v), u right, v down, origin at the top-left pixel's centre.
Camera frame: X = +u, Y = −v, Z toward the viewer; the camera centre is the origin and it looks
along −Z, so a point at depth D in front of the camera has Z = −D. Pinhole projection:

    u = u0 + f·X/(−Z),   v = v0 − f·Y/(−Z),

i.e. (u, v, 1)ᵀ ∝ P·(X, Y, Z)ᵀ with P = K·diag(1, −1, −1) and K = [[f, 0, u0], [0, f, v0],
[0, 0, 1]] the usual intrinsic matrix (which acts on the "computer-vision" frame x right, y
down, z forward). For a point at (X, Y, −D) this is u = u0 + (f/D)·X, v = v0 − (f/D)·Y: the
orthographic projection of docs/conventions.md §1 with s = f/D, which the pinhole tends to
as D → ∞ with f/D fixed.

Conics are symmetric 3×3 matrices C in pixel homogeneous coordinates, pᵀCp = 0 with
p = (u, v, 1); they are scaled to unit Frobenius norm with the sign making the inside of an
ellipse negative. Ellipses are :class:`~coinvision.geometry.ellipse.Ellipse` (centre px,
a ≥ b > 0 px, θ ∈ [0, π) from +u toward +v). A line l = (l1, l2, l3) is the set l·p = 0.

"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from coinvision.camera.conics import (
    _FLIP,
    ConicLike,
    _plane_basis,
    _unit,
    conic_matrix,
    ellipse_from_conic,
)
from coinvision.geometry.ellipse import Ellipse

log = logging.getLogger(__name__)

__all__ = ["PinholeCamera"]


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
        z forward; use :attr:`P` for the camera frame of docs/conventions.md §1)."""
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
        conic, valid = _circle_conics(self.P, c[None], n[None], radius)
        if not valid[0]:
            raise ValueError("the circle's image is degenerate (its homography is singular)")
        return conic_matrix(conic[0])

    def ellipse_of_circle(self, centre: np.ndarray, normal: np.ndarray,
                          radius: float) -> Ellipse:
        """:meth:`image_of_circle` as an Ellipse (px, a ≥ b, θ from +u toward +v)."""
        return ellipse_from_conic(self.image_of_circle(centre, normal, radius))

    def cone(self, conic: ConicLike) -> np.ndarray:
        """The back-projected cone Q = Pᵀ·C·P (camera frame; Xᵀ·Q·X = 0), unit norm."""
        q = self.P.T @ conic_matrix(conic) @ self.P
        q = 0.5 * (q + q.T)
        return q / np.linalg.norm(q)


def _circle_conics(p: np.ndarray, centres: np.ndarray, normals: np.ndarray,
                   radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Image conics (k, 3, 3), unnormalised, of circles of the given radius (centres (k, 3),
    mm, unit normals (k, 3), camera frame) under the 3×4 projection ``p``:
    C = H⁻ᵀ·diag(1, 1, −1)·H⁻¹ with H = p·[R·e1, R·e2, c] (e1, e2 the plane basis of
    :func:`coinvision.camera.conics._plane_basis`), and a mask (k,) of the regular H (the
    one-circle call, :meth:`PinholeCamera.image_of_circle`, is k = 1)."""
    e1, e2 = _plane_basis(np.ascontiguousarray(normals, dtype=np.float64))
    h = np.einsum("ij,kjl->kil", p, np.stack((radius * e1, radius * e2, centres), axis=2))
    det = np.linalg.det(h)
    valid = np.isfinite(det) & (det != 0)
    hinv = np.linalg.inv(np.where(valid[:, None, None], h, np.eye(3)))
    return np.einsum("kji,j,kjl->kil", hinv, np.array([1.0, 1.0, -1.0]), hinv), valid
