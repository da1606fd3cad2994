"""Ellipses in the image: the result types and the fits (GUIDE §1, §6).

Convention (GUIDE §1): pixel coordinates (u, v), u right, v down, origin at the top-left
pixel's centre; centre (cx, cy) in px; semi-axes a ≥ b > 0 in px; angle θ ∈ [0, π) of the
major axis, measured from +u toward +v (clockwise on screen).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Ellipse:
    """An ellipse in image coordinates (GUIDE §1).

    Parameters
    ----------
    cx, cy : float
        Centre, px.
    a, b : float
        Semi-major and semi-minor axes, px, a ≥ b > 0.
    theta : float
        Angle of the major axis in [0, π), rad, from +u toward +v.
    """

    cx: float
    cy: float
    a: float
    b: float
    theta: float

    @property
    def axis_ratio(self) -> float:
        """b/a (1 for a circle, → 0 edge-on)."""
        return self.b / self.a


@dataclass(frozen=True)
class EllipseFit:
    """A successful ellipse fit: the ellipse, its residual and its uncertainty.

    Parameters
    ----------
    ellipse : Ellipse
        The fitted ellipse (GUIDE §1 convention).
    rms : float
        RMS orthogonal distance of the points from the ellipse, px.
    cov : numpy.ndarray
        5×5 covariance of (cx, cy, a, b, theta), px² / px·rad / rad².
    n_points : int
        Number of points fitted.
    method : str
        Which fit produced it (e.g. ``"direct"``, ``"refined"``).
    """

    ellipse: Ellipse
    rms: float
    cov: np.ndarray = field(repr=False)
    n_points: int
    method: str

    def __bool__(self) -> bool:
        return True


@dataclass(frozen=True)
class FitFailure:
    """A failed fit: falsy, and carries its reason (e.g. ``"hyperbola"``, ``"too few points"``)."""

    reason: str

    def __bool__(self) -> bool:
        return False
