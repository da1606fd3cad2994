"""Sub-pixel edge localisation along ellipse normals (compiled kernels).

Pixel-level contours of a thresholded image are the centres of the boundary pixels: they sit
about half a pixel inside the true edge (docs/conventions.md §6), which shrinks both axes and
biases b/a. Here every contour point is moved along the outward normal of a first ellipse fit
to where the grey profile crosses the half level between the two sides' grey levels (linear
interpolation between bilinear samples). For a symmetric blur the half-level crossing of a
straight step edge is the edge itself; on a curved edge the bias is of order σ²/(2R) (σ the
blur, R the radius of curvature): a few thousandths of a pixel on a round outline, but near
edge-on the ends of the major axis have R = b²/a (0.6 px for a = 14, b = 3 px), where the
crossings fall 0.05–0.2 px inside, and the pixel outline's points bias the crossings on the
sides by ~0.01–0.03 px, depending on the axes' angle to the rows: b/a up to 0.004 high on a
56 px coin's painted disk (0.1–0.3° of tilt). The **edge model** takes that out: the same
measurement is run on the image an ideal sensor takes of the fitted outline
(:func:`silhouette_coverage`: exact pixel areas), and each point is moved back by the error
of its nearest model point (:func:`model_shifts`; ``MeasureConfig.edge_model_passes``,
:func:`coinvision.measure.inner._edge_model_correction`,
:func:`coinvision.measure.rim._rim_edge_model`). The model is the sensor's pixel area
only: a lens's blur or motion blur beyond it is not modelled.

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


# -- the edge model: a sensor's image of an ideal ellipse, and the measurement's own bias --

@kernel
def _segment_in_circle(ax: float, ay: float, bx: float, by: float) -> float:
    """Signed area of the unit circle ∩ the triangle (origin, A, B): the triangle's where the
    piece of AB lies inside the circle, the circular sector's where it lies outside."""
    dx, dy = bx - ax, by - ay
    q2 = dx * dx + dy * dy
    t1, t2 = 1.0, 1.0           # the cut points 0 < t1 ≤ t2 < 1 (1: none), in no array:
    nt = 2                      # the break points 0, [t1, [t2,]] 1
    if q2 > 0.0:
        hb = ax * dx + ay * dy
        disc = hb * hb - q2 * (ax * ax + ay * ay - 1.0)
        if disc > 0.0:
            sq = math.sqrt(disc)
            for t in ((-hb - sq) / q2, (-hb + sq) / q2):
                if 0.0 < t < 1.0:
                    if nt == 2:
                        t1 = t
                    else:
                        t2 = t
                    nt += 1
    area = 0.0
    for k in range(nt - 1):
        ta = 0.0 if k == 0 else (t1 if k == 1 else t2)
        tb = t1 if k == 0 else (t2 if k == 1 else 1.0)
        px, py = ax + ta * dx, ay + ta * dy
        qx, qy = ax + tb * dx, ay + tb * dy
        mx, my = 0.5 * (px + qx), 0.5 * (py + qy)
        cr = px * qy - py * qx
        if mx * mx + my * my < 1.0:
            area += 0.5 * cr
        else:
            area += 0.5 * math.atan2(cr, px * qx + py * qy)
    return area


@kernel
def _clip(xs: np.ndarray, ys: np.ndarray, n: int, nx: float, ny: float, c: float,
          ox: np.ndarray, oy: np.ndarray) -> int:
    """The convex polygon (xs, ys)[:n] cut to the half-plane nx·x + ny·y ≤ c, into (ox, oy);
    returns its number of vertices (Sutherland–Hodgman)."""
    m = 0
    for k in range(n):
        x0, y0 = xs[k], ys[k]
        x1, y1 = xs[(k + 1) % n], ys[(k + 1) % n]
        d0, d1 = nx * x0 + ny * y0 - c, nx * x1 + ny * y1 - c
        if d0 <= 0.0:
            ox[m], oy[m] = x0, y0
            m += 1
        if (d0 < 0.0 < d1) or (d1 < 0.0 < d0):
            t = d0 / (d0 - d1)
            ox[m], oy[m] = x0 + t * (x1 - x0), y0 + t * (y1 - y0)
            m += 1
    return m


@kernel
def _in_half_ellipse(xs: np.ndarray, ys: np.ndarray, n: int, a: float, b: float,
                     y0: float) -> float:
    """Area of the polygon (xs, ys)[:n] ∩ the ellipse x²/a² + (y − y0)²/b² ≤ 1."""
    area = 0.0
    for k in range(n):
        k1 = (k + 1) % n
        area += _segment_in_circle(xs[k] / a, (ys[k] - y0) / b, xs[k1] / a, (ys[k1] - y0) / b)
    return abs(area) * a * b


@kernel
def _silhouette_coverage(cx: float, cy: float, a: float, b: float, theta: float,
                         half: float, out: np.ndarray) -> None:
    """out[v, u] = the fraction of pixel (u, v) (the unit square about its centre) inside
    the region x²/a² + ((|y| − half)₊)²/b² ≤ 1 (x along the major axis θ, y along the minor,
    about (cx, cy)): the ellipse swept ±half along its minor axis (``half`` = 0: the
    ellipse). Exactly: the pixel, a square in that frame, is cut into its parts with
    y ≥ half, |y| ≤ half and y ≤ −half; the middle part's area inside |x| ≤ a is a polygon's,
    the others' inside the two half-ellipses are summed edge by edge in the frame that maps
    the ellipse to the unit circle (:func:`_segment_in_circle`). Only the pixels of the
    bounding box of the level set r ≤ 1 + reach (the region's level function r, reach its
    change across half a pixel's diagonal), widened by 2 px, are visited: every pixel
    farther out has r > 1 + reach + 2/a, and takes 0 as it would by the test below."""
    c, s = math.cos(theta), math.sin(theta)
    reach = 0.7072 / b          # the region's level function is 1/b-Lipschitz
    t = 1.0 + reach             # {r ≤ t} is the ellipse (t·a, t·b) swept ±half; a point
    ru = t * math.sqrt((a * c) ** 2 + (b * s) ** 2) + half * abs(s) + 2.0   # d px beyond it
    rv = t * math.sqrt((a * s) ** 2 + (b * c) ** 2) + half * abs(c) + 2.0   # has r > t + d/a
    cu = np.array([-0.5, 0.5, 0.5, -0.5])
    cv = np.array([-0.5, -0.5, 0.5, 0.5])
    px, py = np.empty(4), np.empty(4)
    qx, qy = np.empty(8), np.empty(8)
    rx, ry = np.empty(8), np.empty(8)
    h, w = out.shape
    u0, u1, v0, v1 = 0, w, 0, h                 # (not finite: every pixel)
    if cx - ru > 0.0:
        u0 = min(math.floor(cx - ru), w)
    if cx + ru < w:
        u1 = min(max(math.ceil(cx + ru) + 1, u0), w)
    if cy - rv > 0.0:
        v0 = min(math.floor(cy - rv), h)
    if cy + rv < h:
        v1 = min(max(math.ceil(cy + rv) + 1, v0), h)
    out[:, :] = 0.0
    for v in range(v0, v1):
        for u in range(u0, u1):
            du, dv = u - cx, v - cy
            x, y = c * du + s * dv, -s * du + c * dv
            yy = max(abs(y) - half, 0.0)
            r = math.sqrt((x / a) ** 2 + (yy / b) ** 2)
            if r + reach <= 1.0:
                out[v, u] = 1.0
                continue
            if r - reach >= 1.0:
                out[v, u] = 0.0
                continue
            out[v, u] = _pixel_area(u, v, cx, cy, a, b, c, s, half, cu, cv, px, py, qx, qy,
                                    rx, ry)


@kernel(inline="always")
def _pixel_area(u: int, v: int, cx: float, cy: float, a: float, b: float, c: float,
                s: float, half: float, cu: np.ndarray, cv: np.ndarray, px: np.ndarray,
                py: np.ndarray, qx: np.ndarray, qy: np.ndarray, rx: np.ndarray,
                ry: np.ndarray) -> float:
    """The exact fraction of pixel (u, v) inside :func:`_silhouette_coverage`'s region (c,
    s: cos θ, sin θ; cu, cv the pixel's corner offsets; px … ry scratch arrays of 4, 4, 8,
    8, 8, 8), for a pixel its level-function test leaves undecided."""
    for k in range(4):
        du, dv = u + cu[k] - cx, v + cv[k] - cy
        px[k], py[k] = c * du + s * dv, -s * du + c * dv
    area = 0.0
    m = _clip(px, py, 4, 0.0, -1.0, -half, qx, qy)          # y ≥ half
    if m >= 3:
        area += _in_half_ellipse(qx, qy, m, a, b, half)
    m = _clip(px, py, 4, 0.0, 1.0, -half, qx, qy)           # y ≤ −half
    if m >= 3:
        area += _in_half_ellipse(qx, qy, m, a, b, -half)
    if half > 0.0:                                          # |y| < half, |x| ≤ a
        m = _clip(px, py, 4, 0.0, 1.0, half, qx, qy)
        m = _clip(qx, qy, m, 0.0, -1.0, half, rx, ry)
        m = _clip(rx, ry, m, 1.0, 0.0, a, qx, qy)
        m = _clip(qx, qy, m, -1.0, 0.0, a, rx, ry)
        poly = 0.0
        for k in range(m):
            k1 = (k + 1) % m
            poly += rx[k] * ry[k1] - rx[k1] * ry[k]
        area += 0.5 * abs(poly)
    return min(max(area, 0.0), 1.0)


@kernel
def _cos_sin_phi(u: int, v: int, frame: np.ndarray) -> tuple[float, float]:
    """cos φ, sin φ of pixel (u, v)'s parametric angle φ about the ellipse ``frame`` (cx,
    cy, a, b, cos θ, sin θ): (X, Y)/|(X, Y)| of its point's (X, Y) = (x/a, y/b) in the
    ellipse's axes ((1, 0) at the centre)."""
    du, dv = u - frame[0], v - frame[1]
    xa = (frame[4] * du + frame[5] * dv) / frame[2]
    yb = (-frame[5] * du + frame[4] * dv) / frame[3]
    rho = math.sqrt(xa * xa + yb * yb)
    if rho == 0.0:
        return 1.0, 0.0
    return xa / rho, yb / rho


@kernel
def _rim_band_fit(roi: np.ndarray, coverage: np.ndarray, ells: np.ndarray,
                  frame: np.ndarray, dark: float, outside: float, grow: float,
                  shifts: np.ndarray, min_pixels: int, faces: np.ndarray, level: np.ndarray,
                  coef: np.ndarray) -> int:
    """The lit rim band's fit (:func:`coinvision.measure.rim.rim_band`) in one pass over
    the pixels: returns the side k (0: s = +1, 1: s = −1) of least residual, or −1 where a
    side's band has fewer than ``min_pixels`` pixels of at least a quarter band.

    ``roi`` float64. ``ells`` (7, 6): rows the faces s = ±1, the silhouettes grown on each
    band's side, the faces grown there, the silhouette itself; columns cx, cy, a, b, θ,
    half (as :func:`silhouette_coverage` passes them). ``frame``: the mid-plane ellipse's
    cx, cy, a, max(b, 10⁻⁶), cos θ, sin θ (for the parametric angle φ). Only the box of the
    silhouette and the grown ones (:func:`_silhouette_coverage`'s) is visited. Coverages
    take the values :func:`_silhouette_coverage` gives (its test, then
    :func:`_pixel_area`), but only where the silhouette or a grown one covers a pixel, the
    grown faces only on the fitted pixels (either side's band ≥ 0.05, or a grown
    silhouette's change over ``grow`` > 0.05). Writes ``faces`` (2, h, w: the two faces'
    coverages, 0 where no silhouette is), ``coef`` (b₀, b₁, b₂ of the side taken) and
    ``level`` (B(φ) clipped to [min(dark, outside), the brightest fitted pixel] where
    ``coverage`` > 0, else ``dark``). Per side and shift δ the least squares' normal
    equations (+ ε·I, ε = 10⁻⁹) are accumulated in one pass and solved by elimination with
    partial pivoting; the squared residual is |y|² − x·Bᵀy − ε|x|²."""
    h, w = coverage.shape
    cu = np.array([-0.5, 0.5, 0.5, -0.5])
    cv = np.array([-0.5, -0.5, 0.5, 0.5])
    px, py = np.empty(4), np.empty(4)
    qx, qy = np.empty(8), np.empty(8)
    rx, ry = np.empty(8), np.empty(8)
    cs, sn, reach = np.empty(6), np.empty(6), np.empty(6)
    for e in range(6):
        cs[e], sn[e] = math.cos(ells[e, 4]), math.sin(ells[e, 4])
        reach[e] = 0.7072 / ells[e, 3]
    order = np.array([2, 3, 0, 1, 4, 5])   # grown silhouettes, faces, grown faces
    val = np.empty(6)
    # per fitted pixel: grey, coverage, cos φ, sin φ, then per side: face, d_sil, d_face
    data = np.empty((10, h * w))
    counts = np.zeros(2, np.int64)
    n = 0
    top = -np.inf
    faces[:, :, :] = 0.0
    # only pixels within the box of the silhouette (row 6) and the grown ones can be covered
    # (_silhouette_coverage's box: every pixel beyond it takes 0 by the test below)
    u0, u1, v0, v1 = w, 0, h, 0
    for e in (2, 3, 6):
        a, b, half = ells[e, 2], ells[e, 3], ells[e, 5]
        c, s = math.cos(ells[e, 4]), math.sin(ells[e, 4])
        t = 1.0 + 0.7072 / b
        ru = t * math.sqrt((a * c) ** 2 + (b * s) ** 2) + half * abs(s) + 2.0
        rv = t * math.sqrt((a * s) ** 2 + (b * c) ** 2) + half * abs(c) + 2.0
        u0 = min(u0, max(math.floor(ells[e, 0] - ru), 0))
        u1 = max(u1, min(math.ceil(ells[e, 0] + ru) + 1, w))
        v0 = min(v0, max(math.floor(ells[e, 1] - rv), 0))
        v1 = max(v1, min(math.ceil(ells[e, 1] + rv) + 1, h))
    for v in range(v0, v1):
        for u in range(u0, u1):
            cov = coverage[v, u]
            fitted = False
            for t in range(6):
                if t == 2:        # no silhouette here: neither fitted nor counted
                    if cov == 0.0 and val[2] == 0.0 and val[3] == 0.0:
                        break
                if t == 4:
                    faces[0, v, u], faces[1, v, u] = val[0], val[1]
                    w0, w1 = cov - val[0], cov - val[1]
                    if w0 >= 0.25:
                        counts[0] += 1
                    if w1 >= 0.25:
                        counts[1] += 1
                    fitted = (w0 >= 0.05 or w1 >= 0.05 or abs(val[2] - cov) / grow > 0.05
                              or abs(val[3] - cov) / grow > 0.05)
                    if not fitted:
                        break
                e = order[t]
                cx, cy, a, b, half = ells[e, 0], ells[e, 1], ells[e, 2], ells[e, 3], ells[e, 5]
                c, s = cs[e], sn[e]
                du, dv = u - cx, v - cy        # _silhouette_coverage's test, then its area
                x, y = c * du + s * dv, -s * du + c * dv
                yy = max(abs(y) - half, 0.0)
                r = math.sqrt((x / a) ** 2 + (yy / b) ** 2)
                if r + reach[e] <= 1.0:
                    val[e] = 1.0
                elif r - reach[e] >= 1.0:
                    val[e] = 0.0
                else:
                    val[e] = _pixel_area(u, v, cx, cy, a, b, c, s, half, cu, cv, px, py, qx,
                                         qy, rx, ry)
            if not fitted:
                continue
            grey = roi[v, u]
            top = max(top, grey)
            data[0, n], data[1, n] = grey, cov
            data[2, n], data[3, n] = _cos_sin_phi(u, v, frame)
            data[4, n], data[5, n] = val[0], (val[2] - cov) / grow
            data[6, n] = (val[4] - val[0]) / grow
            data[7, n], data[8, n] = val[1], (val[3] - cov) / grow
            data[9, n] = (val[5] - val[1]) / grow
            n += 1
    if min(counts[0], counts[1]) < min_pixels:
        return -1
    g = np.empty((3, 4))
    x = np.empty(3)
    eps = 1e-9
    best, best_k = np.inf, 0
    for k in range(2):
        r0 = 4 + 3 * k
        for j in range(shifts.shape[0]):
            d = shifts[j]
            g[:, :] = 0.0
            yy = 0.0
            for i in range(n):
                cd = min(max(data[1, i] + d * data[r0 + 1, i], 0.0), 1.0)
                cf = min(max(data[r0, i] + d * data[r0 + 2, i], 0.0), cd)
                wk = cd - cf
                y = data[0, i] - outside * (1.0 - cd) - dark * cf
                b0, b1, b2 = wk, wk * data[2, i], wk * data[3, i]
                g[0, 0] += b0 * b0
                g[0, 1] += b0 * b1
                g[0, 2] += b0 * b2
                g[1, 1] += b1 * b1
                g[1, 2] += b1 * b2
                g[2, 2] += b2 * b2
                g[0, 3] += b0 * y
                g[1, 3] += b1 * y
                g[2, 3] += b2 * y
                yy += y * y
            g[1, 0], g[2, 0], g[2, 1] = g[0, 1], g[0, 2], g[1, 2]
            rhs0, rhs1, rhs2 = g[0, 3], g[1, 3], g[2, 3]
            for q in range(3):      # a δ whose band is empty: no singular solve
                g[q, q] += eps
            for q in range(3):      # elimination, partial pivoting
                p = q
                for t in range(q + 1, 3):
                    if abs(g[t, q]) > abs(g[p, q]):
                        p = t
                if p != q:
                    for t in range(4):
                        g[q, t], g[p, t] = g[p, t], g[q, t]
                for t in range(q + 1, 3):
                    f = g[t, q] / g[q, q]
                    for z in range(q, 4):
                        g[t, z] -= f * g[q, z]
            for q in range(2, -1, -1):
                acc = g[q, 3]
                for t in range(q + 1, 3):
                    acc -= g[q, t] * x[t]
                x[q] = acc / g[q, q]
            # the squared residual |y − Bx|² = |y|² − x·Bᵀy − ε|x|² at (BᵀB + εI)x = Bᵀy
            ss = (yy - (x[0] * rhs0 + x[1] * rhs1 + x[2] * rhs2)
                  - eps * (x[0] * x[0] + x[1] * x[1] + x[2] * x[2]))
            if ss < best:
                best, best_k = ss, k
                coef[0], coef[1], coef[2] = x[0], x[1], x[2]
    lo = min(dark, outside)
    level[:, :] = dark
    for v in range(v0, v1):
        for u in range(u0, u1):
            if coverage[v, u] > 0.0:
                cp, sp = _cos_sin_phi(u, v, frame)
                level[v, u] = min(max(coef[0] + coef[1] * cp + coef[2] * sp, lo), top)
    return best_k


def silhouette_coverage(ellipse: Ellipse, half: float, shape: tuple[int, int]) -> np.ndarray:
    """The fraction of each pixel inside ``ellipse`` swept ±``half`` px along its minor axis
    (float64 array of ``shape``, rows v): the image an ideal sensor (each pixel integrating
    its own square, docs/conventions.md §1) takes of a uniformly dark (or bright) region on
    a uniform background; ``half`` = 0: the ellipse itself, else the orthographic silhouette
    of a thick coin whose mid-plane ellipse is ``ellipse`` (:func:`midplane_points`'s
    model, ``half`` = L/2)."""
    out = np.empty(shape)
    _silhouette_coverage(float(ellipse.cx), float(ellipse.cy), float(ellipse.a),
                         max(float(ellipse.b), 1e-6), float(ellipse.theta),
                         max(float(half), 0.0), out)
    return out


def ellipse_coverage(ellipse: Ellipse, shape: tuple[int, int]) -> np.ndarray:
    """:func:`silhouette_coverage` of the ellipse itself (no sweep)."""
    return silhouette_coverage(ellipse, 0.0, shape)


@kernel
def _nearest_errors(points: np.ndarray, model_points: np.ndarray, model_errors: np.ndarray,
                    reach: float, out: np.ndarray) -> None:
    """out[i] = model_errors[j] of the model point j nearest points[i] (the first of equals),
    0 where it is farther than ``reach`` px: all pairs (a few hundred points each side)."""
    r2 = reach * reach
    for i in range(points.shape[0]):
        best, near = math.inf, -1
        for j in range(model_points.shape[0]):
            du = points[i, 0] - model_points[j, 0]
            dv = points[i, 1] - model_points[j, 1]
            d2 = du * du + dv * dv
            if d2 < best:
                best, near = d2, j
        out[i] = model_errors[near] if near >= 0 and best <= r2 else 0.0


def model_shifts(points: np.ndarray, model_points: np.ndarray, model_errors: np.ndarray, *,
                 reach: float = 1.0) -> np.ndarray:
    """Each of ``points`` (n, 2) takes the error (px) of its nearest model point (m, 2),
    0 where none is within ``reach`` px (an edge-model correction's per-point shift)."""
    out = np.empty(len(points))
    _nearest_errors(np.ascontiguousarray(points, dtype=np.float64),
                    np.ascontiguousarray(model_points, dtype=np.float64),
                    np.ascontiguousarray(model_errors, dtype=np.float64), float(reach), out)
    return out


def model_image(coverage: np.ndarray, inside: float, outside: float, *,
                band: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """The grey image (float32) of a region of pixel ``coverage`` at level ``inside`` on
    ``outside``, rounded to 1/4096 of a grey level: exactly representable in float32, so
    that the compiled coverage and its plain-Python run (which may differ in the last bit
    of a transcendental function) give the same image.

    ``band`` = (``face``, ``level``): the region is a coin's silhouette of which only the
    part of pixel coverage ``face`` (≤ ``coverage``) is at ``inside``; the rest (the lit rim
    band beside the face) is at ``level`` (an image of the same shape, or a scalar): the
    image is outside + (level − outside)·coverage + (inside − level)·face."""
    if band is not None:
        face, level = band
        g = np.multiply(coverage, np.subtract(level, outside))
        g += outside
        g += np.multiply(face, np.subtract(inside, level))
    else:
        g = np.multiply(coverage, inside - outside)     # outside + (inside − outside)·coverage,
        g += outside                                    # in place
    g *= 4096.0
    np.round(g, out=g)
    g /= 4096.0
    return g.astype(np.float32)
