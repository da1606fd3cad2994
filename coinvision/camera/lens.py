"""A real camera's intrinsics: the matrix K, OpenCV's lens distortion, the rolling shutter.

OpenCV's conventions. A point of the scene in the computer-vision frame (x right, y down, z
forward; the camera frame of ``docs/conventions.md`` §1 with Y and Z flipped) has normalised
coordinates (x, y) = (X/(−Z), −Y/(−Z)); the lens moves them to

    x_d = x·(1 + k1 r² + k2 r⁴ + k3 r⁶)/(1 + k4 r² + k5 r⁴ + k6 r⁶) + 2 p1 x y + p2 (r² + 2x²)
    y_d = y·(same radial factor) + p1 (r² + 2y²) + 2 p2 x y,        r² = x² + y²,

and the pixel is (u, v) = (fx·x_d + cx, fy·y_d + cy). ``dist_coeffs`` are (k1, k2, p1, p2[, k3
[, k4, k5, k6]]) in OpenCV's order.

The **ideal image** is the one a distortion-free pinhole camera with square pixels of focal
length fx and the same principal point would take: (u', v') = (fx·x + cx, fx·y + cy). The
measure stage moves its edge points there (:meth:`Intrinsics.undistort`) before fitting
ellipses; the frames themselves are never resampled. Everything downstream (the camera
decision, the normals) works in the ideal image with the pinhole camera
(:meth:`Intrinsics.pinhole`: f = fx, principal point (cx, cy)).

**Rolling shutter**: the rows are read one after another, the first (v = 0) at the frame's
time t_k and the last (v = H − 1) ``readout_s`` later; a point of row v was seen at
t_k + readout_s·v/(H − 1) (v is the *distorted* image row, the
sensor's).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from coinvision.camera.pinhole import PinholeCamera
from coinvision.ingest.metadata import TossMeta

__all__ = ["Intrinsics", "RollingShutter", "distort_normalised", "intrinsics_from_meta"]

_DIST_LENGTHS = (4, 5, 8)
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)


def distort_normalised(x: np.ndarray, y: np.ndarray, dist: Sequence[float]
                       ) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's radial-tangential model (module docstring) on normalised coordinates.

    Parameters
    ----------
    x, y : numpy.ndarray
        Undistorted normalised coordinates (x right, y down), any shape.
    dist : sequence of float
        (k1, k2, p1, p2[, k3[, k4, k5, k6]]).

    Returns
    -------
    x_d, y_d : numpy.ndarray
        The distorted normalised coordinates.
    """
    d = np.zeros(8)
    d[:len(dist)] = np.asarray(dist, dtype=float)
    k1, k2, p1, p2, k3, k4, k5, k6 = d
    r2 = x * x + y * y
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return xd, yd


@dataclass(frozen=True)
class Intrinsics:
    """A camera's intrinsic matrix, lens distortion and rolling-shutter readout.

    Parameters
    ----------
    fx, fy : float
        Focal lengths, px (> 0).
    cx, cy : float
        Principal point, px (image convention of ``docs/conventions.md`` §1).
    dist : tuple of float
        OpenCV distortion coefficients (module docstring); () or all zero: none.
    source : str
        Where the intrinsics came from (``"toss.json"``, a calibration file's path, …).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    dist: tuple[float, ...] = ()
    source: str = ""

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value!r}")
            object.__setattr__(self, name, value)
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"focal lengths must be > 0, got fx={self.fx!r}, fy={self.fy!r}")
        dist = tuple(float(c) for c in self.dist)
        if dist and len(dist) not in _DIST_LENGTHS:
            raise ValueError(f"dist_coeffs must have 4, 5 or 8 numbers, got {len(dist)}")
        if not all(math.isfinite(c) for c in dist):
            raise ValueError("dist_coeffs must be finite")
        object.__setattr__(self, "dist", dist)

    @classmethod
    def from_matrix(cls, camera_matrix: Sequence[Sequence[float]] | np.ndarray,
                    dist: Sequence[float] | None = None, **kw: object) -> Intrinsics:
        """From OpenCV's 3×3 ``camera_matrix`` [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]."""
        k = np.asarray(camera_matrix, dtype=float)
        if k.shape != (3, 3):
            raise ValueError(f"camera_matrix must be 3×3, got shape {k.shape}")
        return cls(k[0, 0], k[1, 1], k[0, 2], k[1, 2], tuple(dist or ()), **kw)  # type: ignore[arg-type]

    @property
    def K(self) -> np.ndarray:
        """OpenCV's camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def K_ideal(self) -> np.ndarray:
        """The ideal image's matrix [[fx, 0, cx], [0, fx, cy], [0, 0, 1]] (square pixels)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fx, self.cy], [0.0, 0.0, 1.0]])

    @property
    def distorts(self) -> bool:
        """True if the measured points must be moved to the ideal image (a lens distortion
        or non-square pixels)."""
        return any(c != 0.0 for c in self.dist) or self.fy != self.fx

    def pinhole(self) -> PinholeCamera:
        """The pinhole camera of the ideal image: f = fx, principal point (cx, cy)."""
        return PinholeCamera(self.fx, self.cx, self.cy)

    def undistort(self, uv: np.ndarray) -> np.ndarray:
        """Image points (n, 2), px, moved to the ideal image (module docstring), px.

        OpenCV's iterative inversion (``cv2.undistortPointsIter``, in OpenCV 5
        ``cv2.undistortPoints``, to 1e-12 in normalised
        coordinates); the identity where :attr:`distorts` is False.
        """
        p = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        if not self.distorts or len(p) == 0:
            return p.copy()
        d = np.asarray(self.dist if self.dist else (0.0, 0.0, 0.0, 0.0), dtype=np.float64)
        src = p.reshape(-1, 1, 2)
        if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4: the iteration's own entry point
            out = cv2.undistortPointsIter(src, self.K, d, None, self.K_ideal,
                                          _UNDISTORT_CRITERIA)
        else:  # OpenCV 5 folded it into undistortPoints
            out = cv2.undistortPoints(src, self.K, d, None, self.K_ideal,
                                      criteria=_UNDISTORT_CRITERIA)
        return out.reshape(-1, 2).astype(np.float64)

    def distort(self, uv_ideal: np.ndarray) -> np.ndarray:
        """Ideal-image points (n, 2), px, moved to where the lens images them, px (the
        inverse of :meth:`undistort`; closed form)."""
        p = np.asarray(uv_ideal, dtype=np.float64).reshape(-1, 2)
        x = (p[:, 0] - self.cx) / self.fx
        y = (p[:, 1] - self.cy) / self.fx
        xd, yd = distort_normalised(x, y, self.dist) if self.dist else (x, y)
        return np.column_stack((self.fx * xd + self.cx, self.fy * yd + self.cy))

    def to_dict(self) -> dict[str, object]:
        """JSON-ready: camera_matrix, dist_coeffs, source."""
        return {"camera_matrix": self.K.tolist(), "dist_coeffs": list(self.dist),
                "source": self.source}


@dataclass(frozen=True)
class RollingShutter:
    """Row times of a rolling shutter (module docstring).

    Parameters
    ----------
    readout_s : float
        Time from the first to the last row, s (0: a global shutter).
    height : int
        Image height, px.
    """

    readout_s: float
    height: int

    def __post_init__(self) -> None:
        if not (math.isfinite(self.readout_s) and self.readout_s >= 0):
            raise ValueError(f"rolling-shutter readout must be >= 0 s, got {self.readout_s!r}")

    def row_time(self, v: np.ndarray | float) -> np.ndarray:
        """Time after the frame's time at which sensor row ``v`` (px) was read, s."""
        v = np.asarray(v, dtype=float)
        if self.readout_s == 0 or self.height < 2:
            return np.zeros_like(v)
        return self.readout_s * v / (self.height - 1)


def intrinsics_from_meta(meta: TossMeta, image_size: tuple[int, int]) -> Intrinsics | None:
    """The intrinsics toss.json gives (None if it gives no focal length).

    ``camera_matrix`` (and ``dist_coeffs``), read from toss.json or its ``calibration`` file;
    else ``focal_length_px`` as fx = fy with the principal point at the image centre
    ((W − 1)/2, (H − 1)/2), with ``dist_coeffs`` if given.
    """
    if meta.camera_matrix is not None:
        return Intrinsics.from_matrix(meta.camera_matrix, meta.dist_coeffs,
                                      source=meta.calibration or "toss.json")
    if meta.focal_length_px is not None:
        w, h = image_size
        f = float(meta.focal_length_px)
        return Intrinsics(f, f, 0.5 * (w - 1), 0.5 * (h - 1), tuple(meta.dist_coeffs or ()),
                          source="toss.json")
    return None
