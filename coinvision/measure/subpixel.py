"""Sub-pixel edge localisation along ellipse normals (compiled kernels).

Pixel-level contours of a thresholded image are the centres of the boundary pixels: they sit
about half a pixel inside the true edge (docs/conventions.md §6), which shrinks both axes and
biases b/a. Here every contour point is moved along the outward normal of a first ellipse fit
to where the grey profile crosses the half level between the two sides' grey levels (linear
interpolation between bilinear samples). For a symmetric blur the half-level crossing of a
straight step edge is the edge itself; on a curved edge the bias is of order σ²/(2R) (σ the
blur, R the radius of curvature), a few thousandths of a pixel here.

One pass over a contour is one call of the compiled kernel :func:`_edge_crossings`
(sampling, the two sides' levels, the crossing, the moved point), in float32 as the
samples are. The bilinear sample (:func:`_bilinear`) is the exact bilinear interpolation
with the border replicated, each of its three linear steps rounded once to float32: the
numbers ``cv2.remap`` with float maps gives in OpenCV 5.1 (older versions round the sample
positions to 1/32 px first).

Coordinates follow docs/conventions.md §1: (u, v) px, origin at the top-left pixel's centre,
so a sample at (u, v) is ``image[v, u]`` for integer u, v.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from coinvision.geometry.ellipse import Ellipse
from coinvision.jit import kernel


@kernel
def _bilinear(image: np.ndarray, u: np.float32, v: np.float32) -> np.float32:
    """Bilinear grey sample of a float32 image at (u, v) px, border replicated.

    Each lerp p0 + f·(p1 − p0) is rounded once to float32 (a fused multiply-add)."""
    h, w = image.shape
    iu, iv = int(u), int(v)      # truncation; then down to the floor
    if u < iu:
        iu -= 1
    if v < iv:
        iv -= 1
    fx = np.float32(u - np.float32(iu))
    fy = np.float32(v - np.float32(iv))
    if 0 <= iu < w - 1 and 0 <= iv < h - 1:
        p00, p01 = image[iv, iu], image[iv, iu + 1]
        p10, p11 = image[iv + 1, iu], image[iv + 1, iu + 1]
    else:
        u0, u1 = min(max(iu, 0), w - 1), min(max(iu + 1, 0), w - 1)
        v0, v1 = min(max(iv, 0), h - 1), min(max(iv + 1, 0), h - 1)
        p00, p01 = image[v0, u0], image[v0, u1]
        p10, p11 = image[v1, u0], image[v1, u1]
    r0 = np.float32(np.float64(fx) * np.float64(np.float32(p01 - p00)) + np.float64(p00))
    r1 = np.float32(np.float64(fx) * np.float64(np.float32(p11 - p10)) + np.float64(p10))
    return np.float32(np.float64(fy) * np.float64(np.float32(r1 - r0)) + np.float64(r0))


@kernel
def _profiles(image: np.ndarray, points: np.ndarray, normals: np.ndarray,
              samples: np.ndarray, out: np.ndarray) -> None:
    """out[i, j] = bilinear sample at points[i] + samples[j]·normals[i] (all float32)."""
    for i in range(points.shape[0]):
        for j in range(samples.shape[0]):
            u = np.float32(points[i, 0] + np.float32(normals[i, 0] * samples[j]))
            v = np.float32(points[i, 1] + np.float32(normals[i, 1] * samples[j]))
            out[i, j] = _bilinear(image, u, v)


@kernel
def _crossing(prof: np.ndarray, first: int, offsets: np.ndarray, weights: np.ndarray,
              inside: np.float32, outside: np.float32, min_contrast: np.float32
              ) -> tuple[np.float32, bool]:
    """Offset (px) of the up-crossing nearest the centre of the half level between
    ``inside`` and ``outside`` in prof[first:first + k] (k = len(offsets)), and whether there
    is one with |outside − inside| ≥ min_contrast.

    Among the inside → outside steps between samples j and j + 1 the one of the largest
    ``weights[j]`` is taken (the first of equal ones); the crossing is interpolated linearly.
    """
    k = offsets.shape[0]
    contrast = np.float32(outside - inside)
    level = np.float32(np.float32(0.5) * np.float32(inside + outside))
    sgn = np.float32(1.0) if contrast > 0 else (np.float32(-1.0) if contrast < 0
                                                else np.float32(0.0))
    best, best_w = 0, np.float32(0.0)
    prev = np.float32((prof[first] - level) * sgn) >= 0
    for j in range(k - 1):
        cur = np.float32((prof[first + j + 1] - level) * sgn) >= 0
        if cur and not prev and weights[j] > best_w:
            best, best_w = j, weights[j]
        prev = cur
    keep = best_w > 0 and abs(contrast) >= min_contrast
    d0 = np.float32((prof[first + best] - level) * sgn)
    d1 = np.float32((prof[first + best + 1] - level) * sgn)
    denom = np.float32(d0 - d1)
    if denom == 0:
        denom = np.float32(-1.0)
    step = np.float32(offsets[1] - offsets[0]) if k > 1 else np.float32(1.0)
    return np.float32(offsets[best] + np.float32(np.float32(d0 / denom) * step)), keep


@kernel
def _edge_crossings(image: np.ndarray, points: np.ndarray, normals: np.ndarray,
                    samples: np.ndarray, n_inside: int, n_off: int, weights: np.ndarray,
                    inside: np.ndarray, outside: np.ndarray, local_outside: bool,
                    dark: np.float32, band_min_step: np.float32, min_contrast: np.float32,
                    refined: np.ndarray, keep: np.ndarray) -> int:
    """One sub-pixel pass: every point's profile, its two sides' levels and its crossing.

    ``samples`` (float32, px along the normal): ``n_inside`` (0 or 2) samples inside the
    edge, the ``n_off`` profile offsets, then (with ``local_outside``) three outside at
    half-width + 1, + 1.25, + 1.5. The outside level is the mean of the first and last of
    those (else ``outside[i]``; ``inside`` and ``outside`` have n entries or one for all).
    With two inside samples the inside level is their mean where it exceeds ``dark`` by
    more than ``band_min_step`` of |sample(+1.25) − dark| (a shaded rim band), else
    ``dark``; without, ``inside[i]``. Writes ``keep`` and, in its first rows, ``refined``
    (float64 (n, 2)): each kept point moved to its crossing (in float32); returns the
    number kept.
    """
    n = points.shape[0]
    m = samples.shape[0]
    prof = np.empty(m, np.float32)
    offsets = samples[n_inside:n_inside + n_off]
    half = np.float32(0.5)
    kept = 0
    for i in range(n):
        for j in range(m):
            u = np.float32(points[i, 0] + np.float32(normals[i, 0] * samples[j]))
            v = np.float32(points[i, 1] + np.float32(normals[i, 1] * samples[j]))
            prof[j] = _bilinear(image, u, v)
        lo = outside[min(i, outside.shape[0] - 1)]
        if local_outside:
            lo = np.float32(half * np.float32(prof[m - 3] + prof[m - 1]))
        li = inside[min(i, inside.shape[0] - 1)]
        if n_inside == 2:
            li = np.float32(half * np.float32(prof[0] + prof[1]))
            band = np.float32(li - dark) > np.float32(
                band_min_step * abs(np.float32(prof[m - 2] - dark)))
            li = max(li, dark) if band else dark
        p, ok = _crossing(prof, n_inside, offsets, weights, li, lo, min_contrast)
        keep[i] = ok
        if ok:
            refined[kept, 0] = np.float32(points[i, 0] + np.float32(normals[i, 0] * p))
            refined[kept, 1] = np.float32(points[i, 1] + np.float32(normals[i, 1] * p))
            kept += 1
    return kept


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


def profile_offsets(half_width: float, step: float) -> np.ndarray:
    """Offsets −half_width … +half_width in steps of ``step`` (float32), px."""
    return np.arange(-half_width, half_width + 0.5 * step, step, dtype=np.float32)


def crossing_weights(offsets: np.ndarray) -> np.ndarray:
    """Preference (float32, > 0) of the step between offsets j and j + 1 as the crossing:
    larger nearer the profile's centre (symmetric, so of two equally near the inner wins)."""
    step = float(offsets[1] - offsets[0]) if len(offsets) > 1 else 1.0
    return ((1.0 + float(offsets[-1] - offsets[0]))
            - np.abs(offsets[:-1] + 0.5 * step)).astype(np.float32)


_NO_LEVEL = np.zeros(1, np.float32)


def _levels_per_point(level: float | np.ndarray | None, n: int) -> np.ndarray:
    """A level (float32): one for all points, or n; a placeholder for None."""
    if level is None:
        return _NO_LEVEL
    lv = np.ascontiguousarray(level, dtype=np.float32).reshape(-1)
    if len(lv) not in (1, n):
        raise ValueError(f"expected one level or {n}, got {len(lv)}")
    return lv


@functools.lru_cache(maxsize=32)
def _pass_samples(half_width: float, step: float, inside_offset: float | None
                  ) -> tuple[np.ndarray, int, int, np.ndarray]:
    """(samples, number inside, number of profile offsets, crossing weights) of a pass
    (:func:`_edge_crossings`), cached per setting (not to be written to)."""
    offsets = profile_offsets(half_width, step)
    inner = (np.float32([-inside_offset, -inside_offset - 0.5]) if inside_offset is not None
             else np.empty(0, np.float32))
    outer = np.float32([half_width + 1.0, half_width + 1.25, half_width + 1.5])
    samples = np.concatenate((inner, offsets, outer))
    return samples, len(inner), len(offsets), crossing_weights(offsets)


def edge_pass(image: np.ndarray, points: np.ndarray, normals: np.ndarray,
              inside_level: float | np.ndarray | None, outside_level: float | np.ndarray | None,
              *, half_width: float, step: float, min_contrast: float,
              inside_offset: float | None = None, dark: float = 0.0,
              band_min_step: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """One compiled sub-pixel pass (:func:`_edge_crossings`): (the kept points moved to
    their crossings, (m, 2) float64; which points were kept, (n,) bool).

    ``inside_offset``: sample the inside level at that depth (and ½ px deeper) inside each
    point, replacing ``dark`` where it is a brighter band (:func:`_edge_crossings`); else
    ``inside_level``. ``outside_level`` None: the local level beyond the profile.
    """
    samples, n_in, n_off, weights = _pass_samples(half_width, step, inside_offset)
    pts = np.ascontiguousarray(points, dtype=np.float32)
    nrm = np.ascontiguousarray(normals, dtype=np.float32)
    n = len(pts)
    refined = np.empty((n, 2))
    keep = np.empty(n, np.bool_)
    kept = _edge_crossings(np.ascontiguousarray(image, dtype=np.float32), pts, nrm, samples,
                           n_in, n_off, weights, _levels_per_point(inside_level, n),
                           _levels_per_point(outside_level, n), outside_level is None,
                           np.float32(dark), np.float32(band_min_step),
                           np.float32(min_contrast), refined, keep)
    return refined[:kept], keep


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
    return edge_pass(image, points, normals, inside_level, outside_level,
                     half_width=half_width, step=step, min_contrast=min_contrast)


def sample_profiles(image: np.ndarray, points: np.ndarray, normals: np.ndarray,
                    samples: np.ndarray) -> np.ndarray:
    """Bilinear grey samples at ``points + samples·normals``: an (n, k) float32 array.

    Outside the image the border is replicated (:func:`_bilinear`). ``points`` (n, 2) and
    ``normals`` (n, 2) in (u, v) px (docs/conventions.md §1), ``samples`` (k,) px.
    """
    pts = np.ascontiguousarray(points, dtype=np.float32)
    nrm = np.ascontiguousarray(normals, dtype=np.float32)
    smp = np.ascontiguousarray(samples, dtype=np.float32).ravel()
    out = np.empty((len(pts), len(smp)), np.float32)
    _profiles(np.ascontiguousarray(image, dtype=np.float32), pts, nrm, smp, out)
    return out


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
    prof = np.ascontiguousarray(profiles, dtype=np.float32)
    off = np.ascontiguousarray(offsets, dtype=np.float32)
    n = len(prof)
    inside = np.broadcast_to(_levels_per_point(inside_level, n), (n,))
    outside = np.broadcast_to(_levels_per_point(outside_level, n), (n,))
    weights = crossing_weights(off)
    pos = np.empty(n, np.float32)
    keep = np.empty(n, np.bool_)
    mc = np.float32(min_contrast)
    for i in range(n):   # the kernel's own crossing, row by row (a test and study helper)
        pos[i], keep[i] = _crossing(prof[i], 0, off, weights, inside[i], outside[i], mc)
    return pos, keep
