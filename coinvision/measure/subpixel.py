"""Sub-pixel edge localisation along ellipse normals (pure numerics, vectorised).

Pixel-level contours of a thresholded image are the centres of the boundary pixels: they sit
about half a pixel inside the true edge (docs/conventions.md §6), which shrinks both axes and biases
b/a.
Here every contour point is moved along the outward normal of a first ellipse fit to where
the grey profile crosses the half level between the two sides' grey levels (linear
interpolation between bilinear samples taken with ``cv2.remap``). For a symmetric blur the
half-level crossing of a straight step edge is the edge itself; on a curved edge the bias is
of order σ²/(2R) (σ the blur, R the radius of curvature), a few thousandths of a pixel here.

Coordinates follow docs/conventions.md §1: (u, v) px, origin at the top-left pixel's centre, so a
sample
at (u, v) is ``image[v, u]`` for integer u, v.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from coinvision.geometry.ellipse import Ellipse


def ellipse_normals(ellipse: Ellipse, points: np.ndarray) -> np.ndarray:
    """Outward unit normals of the ellipse's level sets at ``points``.

    Parameters
    ----------
    ellipse : Ellipse
        docs/conventions.md §1 convention (θ from +u toward +v).
    points : numpy.ndarray, shape (n, 2)
        (u, v) px.

    Returns
    -------
    numpy.ndarray, shape (n, 2)
        Unit vectors (du, dv), the gradient direction of (x/a)² + (y/b)² in the ellipse's own
        frame mapped back to the image: perpendicular to the ellipse through each point's
        confocal-like level set, pointing away from the centre.
    """
    # the gradient R·diag(1/a², 1/b²)·Rᵀ·(p − c) (R the rotation by θ), as one 2×2 product
    c, s = math.cos(ellipse.theta), math.sin(ellipse.theta)
    ia2, ib2 = 1.0 / (ellipse.a * ellipse.a), 1.0 / (ellipse.b * ellipse.b)
    m = np.array([[c * c * ia2 + s * s * ib2, c * s * (ia2 - ib2)],
                  [c * s * (ia2 - ib2), s * s * ia2 + c * c * ib2]])
    g = (points - (ellipse.cx, ellipse.cy)) @ m
    norm = np.sqrt(np.einsum("ij,ij->i", g, g))
    norm[norm == 0] = 1.0
    g /= norm[:, None]
    return g


def ellipse_residuals(ellipse: Ellipse, points: np.ndarray) -> np.ndarray:
    """Approximate signed orthogonal distances (px) of ``points`` from ``ellipse``.

    The first-order (Sampson) distance F/|∇F| with F = ((x/a)² + (y/b)² − 1)/2, positive
    outside. Exact on the axes' ends to first order; good to a few percent for points within a
    pixel of an ellipse with b ≥ a few px, which is what a residual test needs.
    """
    c, s = np.cos(ellipse.theta), np.sin(ellipse.theta)
    du = points[:, 0] - ellipse.cx
    dv = points[:, 1] - ellipse.cy
    x = c * du + s * dv
    y = -s * du + c * dv
    a2, b2 = ellipse.a * ellipse.a, ellipse.b * ellipse.b
    f = 0.5 * (x * x / a2 + y * y / b2 - 1.0)
    g = np.hypot(x / a2, y / b2)
    g[g == 0] = np.inf
    return f / g


def refine_edge_points(
    image: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    inside_level: float | np.ndarray,
    outside_level: float | np.ndarray | None = None,
    *,
    half_width: float = 2.5,
    step: float = 0.5,
    min_contrast: float = 20.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Move edge points along their normals to the half-level crossing of the grey profile.

    Parameters
    ----------
    image : numpy.ndarray, float32, 2-D
        Grey image (any scale); rows are v, columns u (docs/conventions.md §1).
    points : numpy.ndarray, shape (n, 2)
        Starting points (u, v), px, e.g. pixel-level contour points.
    normals : numpy.ndarray, shape (n, 2)
        Unit normals pointing from the ``inside`` region to the ``outside`` region.
    inside_level : float or array (n,)
        Grey level of the inside region.
    outside_level : float or array (n,) or None
        Grey level of the outside region; None: a local level per point, the mean of two
        extra samples at half_width + 1 and + 1.5 px outside (clear of a blur of σ ≲ 1.3 px;
        robust to uneven light outside).
    half_width, step : float
        Profiles are sampled at offsets −half_width … +half_width px in steps of ``step``.
    min_contrast : float
        Points whose |outside − inside| level difference is below this are dropped.

    Returns
    -------
    refined : numpy.ndarray, shape (m, 2)
        The crossings (u, v), px, for the m ≤ n points where one was found.
    keep : numpy.ndarray of bool, shape (n,)
        Which input points produced a crossing.
    """
    offsets = profile_offsets(half_width, step)
    n_off = len(offsets)
    if outside_level is None:
        samples = np.concatenate((offsets, np.float32([half_width + 1.0, half_width + 1.5])))
    else:
        samples = offsets
    pts = points.astype(np.float32, copy=False)
    nrm = normals.astype(np.float32, copy=False)
    prof = sample_profiles(image, pts, nrm, samples)
    if outside_level is None:
        outside = 0.5 * (prof[:, -1] + prof[:, -2])
        prof = prof[:, :n_off]
    else:
        outside = np.broadcast_to(np.asarray(outside_level, np.float32), (len(pts),))
    pos, keep = half_level_crossings(prof, offsets, inside_level, outside,
                                     min_contrast=min_contrast)
    refined = pts + nrm * pos[:, None]
    return refined[keep].astype(np.float64), keep


def profile_offsets(half_width: float, step: float) -> np.ndarray:
    """Offsets −half_width … +half_width in steps of ``step`` (float32), px."""
    return np.arange(-half_width, half_width + 0.5 * step, step, dtype=np.float32)


def sample_profiles(image: np.ndarray, points: np.ndarray, normals: np.ndarray,
                    samples: np.ndarray) -> np.ndarray:
    """Bilinear grey samples at ``points + samples·normals``: an (n, k) float32 array.

    One ``cv2.remap`` for all points and offsets; outside the image the border is replicated.
    ``points`` (n, 2) and ``normals`` (n, 2) in (u, v) px (docs/conventions.md §1), ``samples`` (k,)
    px.
    """
    pts = points.astype(np.float32, copy=False)
    nrm = normals.astype(np.float32, copy=False)
    smp = np.asarray(samples, np.float32)[None, :]
    map_u = pts[:, 0:1] + nrm[:, 0:1] * smp
    map_v = pts[:, 1:2] + nrm[:, 1:2] * smp
    return cv2.remap(image, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def half_level_crossings(profiles: np.ndarray, offsets: np.ndarray,
                         inside_level: float | np.ndarray, outside_level: float | np.ndarray,
                         *, min_contrast: float) -> tuple[np.ndarray, np.ndarray]:
    """Where each grey profile crosses the half level between its two sides.

    Parameters
    ----------
    profiles : numpy.ndarray, (n, k)
        Grey samples at ``offsets`` (k,) along each point's normal, inside → outside.
    inside_level, outside_level : float or array (n,)
        The two sides' grey levels.
    min_contrast : float
        Profiles whose |outside − inside| is below this get no crossing.

    Returns
    -------
    pos : numpy.ndarray, (n,)
        Offset of the crossing nearest 0 (linear interpolation between samples), px.
    keep : numpy.ndarray of bool, (n,)
        Which profiles have one (``pos`` is meaningless where not).
    """
    n, k = profiles.shape
    step = float(offsets[1] - offsets[0]) if k > 1 else 1.0
    inside = np.asarray(inside_level, np.float32)
    outside = np.asarray(outside_level, np.float32)
    contrast = outside - inside
    level = 0.5 * (inside + outside)
    # d < 0 on the inside, > 0 outside, whatever the polarity
    d = profiles - (level[:, None] if level.ndim else level)
    if contrast.ndim:
        d *= np.sign(contrast)[:, None]
    elif contrast < 0:
        d = -d
    pos = d >= 0
    up = pos[:, 1:] > pos[:, :-1]                  # inside → outside between j and j + 1
    # the up-crossing nearest the centre: the largest weight, positive where there is one
    weight = (1.0 + float(offsets[-1] - offsets[0])) - np.abs(offsets[:-1] + 0.5 * step)
    j = np.argmax(up * weight, axis=1)
    rows = np.arange(n)
    keep = up[rows, j] & (np.abs(contrast) >= min_contrast)
    flat = rows * k + j
    dr = d.ravel()
    d0, d1 = dr[flat], dr[flat + 1]
    denom = d0 - d1
    denom[denom == 0] = -1.0
    pos_ = offsets[j] + (d0 / denom) * step
    return pos_, np.broadcast_to(keep, (n,)).copy()
