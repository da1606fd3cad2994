"""Cameras for the renderer: projection, rays, and the exact images of circles (ellipses).

Camera frame (docs/conventions.md §1): X = +u, Y = −v, Z toward the viewer. The camera looks along
−Z at
its *target point* T = (0, 0, −distance_mm); scene positions are given relative to T.

- Orthographic: (X, Y, Z) → (u, v) = (u₀ + s·X, v₀ − s·k·Y), s in px/mm, k the pixel aspect
  (the v scale over the u scale; 1 for square pixels).
- Perspective (pinhole at the origin): (u, v) = (u₀ + f·X/(−Z), v₀ − f·k·Y/(−Z)), f in px.

The image of a circle is an ellipse. Under orthographic projection it is the image of the
unit circle by a 2×2 linear map; under perspective it is the conic Q = adj(H)ᵀ·diag(1, 1, −1)·
adj(H), with H the homography from the circle's plane to the image, converted to an ellipse
in the convention of docs/conventions.md §1 (centre, a ≥ b, θ ∈ [0, π) from +u toward +v).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from coinvision.camera.conics import _plane_basis
from coinvision.camera.lens import Intrinsics
from coinvision.geometry.ellipse import Ellipse

DEFAULT_SCALE_PX_PER_MM = 80.0 / 30.6
"""Default orthographic scale: a US half dollar (30.6 mm) is 80 px across."""


@dataclass(frozen=True)
class CameraParams:
    """A camera. Lengths in mm, angles in rad, image quantities in px.

    Parameters
    ----------
    width, height : int
        Image size, px.
    projection : {"orthographic", "perspective"}
    scale_px_per_mm : float
        Orthographic scale s (u direction), px/mm.
    focal_px : float or None
        Perspective focal length f (u direction), px. None: ``scale_px_per_mm·distance_mm``,
        so that the coin at the target point has the same size as under the orthographic
        camera.
    distance_mm : float
        Distance from the camera centre to the target point, mm (perspective; the scene's
        depth order under orthographic).
    principal_point : tuple of float or None
        (u₀, v₀), px. None: the image centre ((W − 1)/2, (H − 1)/2).
    pixel_aspect : float
        v scale over u scale (1: square pixels).
    roll : float
        Camera roll, rad: the lab's up appears turned counter-clockwise on screen by ``roll``,
        K = (−sin roll, cos roll, 0) in the camera frame.
    dist_coeffs : tuple of float or None
        OpenCV lens distortion (k1, k2, p1, p2[, k3[, k4, k5, k6]]) in the normalised
        coordinates of the matrix [[f, 0, u₀], [0, f·k, v₀], [0, 0, 1]] (f = :attr:`focal`, also
        under orthographic projection, where it is the lens's nominal focal length):
        :mod:`coinvision.camera.lens`. The images of circles (:meth:`circle_ellipse`, the
        truth's ellipses) are then those of the *ideal* image (undistorted, square pixels of
        focal length f), the coordinates the pipeline fits in.
    rolling_shutter_readout_s : float
        Time from the first to the last row's exposure, s (0: global shutter); row v is seen
        at the frame's time + readout·v/(H − 1).
    """

    width: int = 320
    height: int = 240
    projection: Literal["orthographic", "perspective"] = "orthographic"
    scale_px_per_mm: float = DEFAULT_SCALE_PX_PER_MM
    focal_px: float | None = None
    distance_mm: float = 500.0
    principal_point: tuple[float, float] | None = None
    pixel_aspect: float = 1.0
    roll: float = 0.0
    dist_coeffs: tuple[float, ...] | None = None
    rolling_shutter_readout_s: float = 0.0

    def __post_init__(self) -> None:
        if int(self.width) != self.width or int(self.height) != self.height \
                or self.width < 8 or self.height < 8:
            raise ValueError(f"image size must be integers >= 8, got {self.width}x{self.height}")
        if self.projection not in ("orthographic", "perspective"):
            raise ValueError(f"unknown projection {self.projection!r}")
        for name in ("scale_px_per_mm", "distance_mm", "pixel_aspect"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name} must be positive, got {value!r}")
        if self.focal_px is not None and not (self.focal_px > 0 and math.isfinite(self.focal_px)):
            raise ValueError(f"focal_px must be positive, got {self.focal_px!r}")
        if self.dist_coeffs is not None:
            object.__setattr__(self, "dist_coeffs", tuple(float(c) for c in self.dist_coeffs))
            self.lens  # validates  # noqa: B018
            if any(self.dist_coeffs) and self.pixel_aspect != 1.0:
                raise ValueError("a lens distortion needs square pixels (pixel_aspect 1)")
        if not (self.rolling_shutter_readout_s >= 0 and math.isfinite(
                self.rolling_shutter_readout_s)):
            raise ValueError(f"rolling_shutter_readout_s must be >= 0, got "
                             f"{self.rolling_shutter_readout_s!r}")

    @property
    def lens(self) -> Intrinsics | None:
        """The lens model (:class:`~coinvision.camera.lens.Intrinsics`: fx = f, fy = f·k,
        the principal point, the distortion), None without distortion."""
        if not self.dist_coeffs or not any(self.dist_coeffs):
            return None
        u0, v0 = self.centre_px
        f = self.focal
        return Intrinsics(f, f * self.pixel_aspect, u0, v0, tuple(self.dist_coeffs))

    @property
    def camera_matrix(self) -> list[list[float]]:
        """OpenCV's K of this camera: [[f, 0, u₀], [0, f·k, v₀], [0, 0, 1]]."""
        u0, v0 = self.centre_px
        f = self.focal
        return [[f, 0.0, u0], [0.0, f * self.pixel_aspect, v0], [0.0, 0.0, 1.0]]
    @property
    def perspective(self) -> bool:
        """True for the pinhole camera."""
        return self.projection == "perspective"

    @property
    def focal(self) -> float:
        """The focal length in px actually used (perspective)."""
        return self.focal_px if self.focal_px is not None else \
            self.scale_px_per_mm * self.distance_mm

    @property
    def centre_px(self) -> tuple[float, float]:
        """The principal point (u₀, v₀), px."""
        if self.principal_point is not None:
            return (float(self.principal_point[0]), float(self.principal_point[1]))
        return ((self.width - 1) / 2.0, (self.height - 1) / 2.0)

    @property
    def target(self) -> np.ndarray:
        """The target point T = (0, 0, −distance), mm, camera frame."""
        return np.array([0.0, 0.0, -self.distance_mm])

    @property
    def roll_matrix(self) -> np.ndarray:
        """Rotation from the lab frame (x right, y up, z to camera) to the camera frame."""
        c, s = math.cos(self.roll), math.sin(self.roll)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict[str, object]:
        """The parameters with the derived values filled in (for truth.json)."""
        return {
            "width": int(self.width), "height": int(self.height),
            "projection": self.projection,
            "scale_px_per_mm": float(self.scale_px_per_mm),
            "focal_px": float(self.focal) if self.perspective else None,
            "distance_mm": float(self.distance_mm),
            "principal_point": list(self.centre_px),
            "pixel_aspect": float(self.pixel_aspect),
            "roll": float(self.roll),
            "camera_matrix": self.camera_matrix,
            "dist_coeffs": list(self.dist_coeffs) if self.dist_coeffs else None,
            "rolling_shutter_readout_s": float(self.rolling_shutter_readout_s),
        }

    # ------------------------------------------------------------------------ projection
    def project(self, x: np.ndarray) -> np.ndarray:
        """Image positions (u, v), px, of camera-frame points ``x`` (mm), shape (..., 2),
        through the lens (its distortion, if any)."""
        uv = self.project_ideal(x)
        lens = self.lens
        if lens is None:
            return uv
        return lens.distort(uv.reshape(-1, 2)).reshape(uv.shape)

    def project_ideal(self, x: np.ndarray) -> np.ndarray:
        """:meth:`project` without the lens distortion (the ideal image), px."""
        x = np.asarray(x, dtype=float)
        u0, v0 = self.centre_px
        k = self.pixel_aspect
        if self.perspective:
            f = self.focal
            depth = -x[..., 2]
            return np.stack([u0 + f * x[..., 0] / depth, v0 - f * k * x[..., 1] / depth], -1)
        s = self.scale_px_per_mm
        return np.stack([u0 + s * x[..., 0], v0 - s * k * x[..., 1]], -1)

    def px_per_mm_at(self, x: np.ndarray) -> float:
        """Largest image scale (px/mm) at camera-frame point ``x``."""
        k = max(1.0, self.pixel_aspect)
        if self.perspective:
            return self.focal * k / max(-float(np.asarray(x)[2]), 1e-9)
        return self.scale_px_per_mm * k

    def rays(self, u: np.ndarray, v: np.ndarray,
             reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Rays through pixel positions (u, v): origins and directions, camera frame.

        Parameters
        ----------
        u, v : numpy.ndarray, shape (n,)
            Image positions, px.
        reference : numpy.ndarray, shape (3,)
            A scene point (mm); orthographic ray origins are put on its far side from the
            scene, ``reference_z + 1000 mm``.

        Returns
        -------
        origins, directions : numpy.ndarray
            Shape (n, 3) or (1, 3) (broadcastable); directions point into the scene (−Z).
        """
        u0, v0 = self.centre_px
        k = self.pixel_aspect
        lens = self.lens
        if lens is not None:  # to the ideal image (square pixels of focal length f)
            ideal = lens.undistort(np.column_stack((np.ravel(u), np.ravel(v))))
            u, v = ideal[:, 0].reshape(np.shape(u)), ideal[:, 1].reshape(np.shape(v))
        if self.perspective:
            f = self.focal
            d = np.stack([(u - u0) / f, -(v - v0) / (f * k), -np.ones_like(u)], -1)
            return np.zeros((1, 3)), d
        s = self.scale_px_per_mm
        o = np.stack([(u - u0) / s, -(v - v0) / (s * k),
                      np.full_like(u, float(reference[2]) + 1000.0)], -1)
        return o, np.array([[0.0, 0.0, -1.0]])

    def toward_camera(self, x: np.ndarray) -> np.ndarray:
        """Unit vector from camera-frame point ``x`` toward the camera (+Z if orthographic)."""
        if self.perspective:
            x = np.asarray(x, dtype=float)
            return -x / np.linalg.norm(x)
        return np.array([0.0, 0.0, 1.0])

    # ------------------------------------------------------------------- images of circles
    def circle_ellipse(self, centre: np.ndarray, normal: np.ndarray, radius: float) -> Ellipse:
        """The image of a circle (camera frame, mm) as an ellipse (docs/conventions.md §1
        convention).

        Exact: the linear image of the circle (orthographic) or the conic projection
        (perspective). An exactly edge-on circle gives b = 0 (a segment). With a lens
        distortion, the ellipse of the ideal image (class docstring).
        """
        centre = np.asarray(centre, dtype=float)
        n = np.asarray(normal, dtype=float).reshape(3)
        e1, e2 = (e[0] for e in _plane_basis((n / np.linalg.norm(n))[None]))
        if self.perspective:
            h = self._homography(centre, e1, e2, radius)
            ell = _conic_to_ellipse(_circle_conic(h))
            if ell is not None:
                return Ellipse(*ell)
            # Degenerate (the plane through the camera centre): local linear image instead.
            jac = self._jacobian(centre)
        else:
            jac = self._jacobian(centre)
        p = radius * jac @ np.column_stack([e1, e2])
        u, v = self.project_ideal(centre)
        return Ellipse(*_normalise(float(u), float(v), *_linear_ellipse(p)))

    def _jacobian(self, x: np.ndarray) -> np.ndarray:
        """d(u, v)/d(X, Y, Z) at camera-frame point x, shape (2, 3)."""
        k = self.pixel_aspect
        if self.perspective:
            f = self.focal
            depth = -x[2]
            return np.array([[f / depth, 0.0, f * x[0] / depth**2],
                             [0.0, -f * k / depth, -f * k * x[1] / depth**2]])
        s = self.scale_px_per_mm
        return np.array([[s, 0.0, 0.0], [0.0, -s * k, 0.0]])

    def _homography(self, centre: np.ndarray, e1: np.ndarray, e2: np.ndarray,
                    radius: float) -> np.ndarray:
        """H mapping circle-plane coordinates (cos t, sin t, 1) to homogeneous (u, v, 1)."""
        u0, v0 = self.centre_px
        f, k = self.focal, self.pixel_aspect
        pm = np.array([[f, 0.0, -u0], [0.0, -f * k, -v0], [0.0, 0.0, -1.0]])
        return pm @ np.column_stack([radius * e1, radius * e2, centre])


def _normalise(cx: float, cy: float, a: float, b: float,
               theta: float) -> tuple[float, float, float, float, float]:
    """Put ellipse parameters into the convention of docs/conventions.md §1: a ≥ b ≥ 0, θ ∈ [0,
    π)."""
    if b > a:
        a, b, theta = b, a, theta + 0.5 * math.pi
    theta = math.fmod(theta, math.pi)
    if theta < 0.0:
        theta += math.pi
    if theta >= math.pi:
        theta = 0.0
    return cx, cy, a, max(b, 0.0), theta


def _linear_ellipse(p: np.ndarray) -> tuple[float, float, float]:
    """Semi-axes and angle of the image of the unit circle by the 2×2 map p (rows u, v)."""
    m = p @ p.T
    w, vec = np.linalg.eigh(m)
    a = math.sqrt(max(w[1], 0.0))
    b = math.sqrt(max(w[0], 0.0))
    theta = math.atan2(vec[1, 1], vec[0, 1])
    return a, b, theta


def _circle_conic(h: np.ndarray) -> np.ndarray:
    """Image conic (3×3 symmetric) of the unit circle under the homography h, via adj(h)."""
    h1, h2, h3 = h[:, 0], h[:, 1], h[:, 2]
    adj = np.stack([np.cross(h2, h3), np.cross(h3, h1), np.cross(h1, h2)])  # ∝ h⁻¹
    q = adj.T @ np.diag([1.0, 1.0, -1.0]) @ adj
    return q / np.linalg.norm(q)


def _conic_to_ellipse(q: np.ndarray) -> tuple[float, float, float, float, float] | None:
    """Ellipse (cx, cy, a, b, θ) of the symmetric conic matrix q, or None if not an ellipse.

    Private stand-in for :meth:`Ellipse.from_conic` (to be shared by the geometry core).
    """
    m2 = q[:2, :2]
    d = q[:2, 2]
    det = m2[0, 0] * m2[1, 1] - m2[0, 1] ** 2
    if not det > 1e-14 * float(np.sum(m2 * m2)):
        return None
    c = -np.linalg.solve(m2, d)
    k = -(q[2, 2] + float(d @ c))  # (x − c)ᵀ m2 (x − c) = k on the curve
    w, vec = np.linalg.eigh(m2 / k) if k != 0 else (np.array([-1.0, -1.0]), None)
    if vec is None or not (w[0] > 0 and w[1] > 0):
        return None
    a, b = 1.0 / math.sqrt(w[0]), 1.0 / math.sqrt(w[1])
    theta = math.atan2(vec[1, 0], vec[0, 0])
    return _normalise(float(c[0]), float(c[1]), a, b, theta)
