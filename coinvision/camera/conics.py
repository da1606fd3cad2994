"""Conics in pixel homogeneous coordinates: matrices, ellipses, small vector helpers.

Pure numerics, no images, no I/O.

Conventions
-----------
Image: pixel coordinates (u, v), u right, v down, origin at the top-left pixel's centre.
Camera frame: X = +u, Y = −v, Z toward the viewer; the camera centre is the origin and it looks
along −Z (see :mod:`coinvision.camera.pinhole`). Conics are symmetric 3×3 matrices in pixel
homogeneous coordinates, normalised as in :func:`coinvision.camera.conics.conic_matrix`;
ellipses have a ≥ b > 0 px and θ ∈ [0, π) from +u toward +v. Units: px, mm, rad.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence

import numpy as np

from coinvision.geometry.ellipse import Ellipse
from coinvision.jit import kernel

log = logging.getLogger(__name__)

__all__ = ["ConicLike", "conic_matrix", "ellipse_from_conic"]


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
        An ellipse (docs/conventions.md §1), a fit (its ellipse is used), coefficients
        (A, B, C, D, E, F) of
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
    """The ellipse (docs/conventions.md §1 convention) of a 3×3 conic matrix.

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


@kernel
def _plane_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal bases (e1, e2) (k, 3) of the planes ⊥ unit normals n (k, 3), with
    e1 × e2 = n: e1 ∝ h × n with h = x̂, or ŷ where |n_x| ≥ 0.9 (compiled; one normal:
    k = 1)."""
    k = n.shape[0]
    e1 = np.empty((k, 3))
    e2 = np.empty((k, 3))
    for i in range(k):
        n0, n1, n2 = n[i, 0], n[i, 1], n[i, 2]
        if abs(n0) < 0.9:                  # x̂ × n
            a0, a1, a2 = 0.0, -n2, n1
        else:                              # ŷ × n
            a0, a1, a2 = n2, 0.0, -n0
        s = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        a0, a1, a2 = a0 / s, a1 / s, a2 / s
        e1[i, 0], e1[i, 1], e1[i, 2] = a0, a1, a2
        e2[i, 0] = n1 * a2 - n2 * a1
        e2[i, 1] = n2 * a0 - n0 * a2
        e2[i, 2] = n0 * a1 - n1 * a0
    return e1, e2
