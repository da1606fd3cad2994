"""A rolling shutter: each edge point's time is its row's time; the outline un-sheared.

A rolling-shutter sensor reads row v at t_k + readout·v/(H − 1) (:class:`~coinvision.camera.
lens.RollingShutter`). A coin turning at 38 rev/s turns ≈ 55° in a 4 ms readout, so its
outline in one frame is not an ellipse: each part of it was seen at a different time.

The correction (:class:`ShutterCorrection`) moves every edge point, seen at its row's time
t_v, to where the same point of the coin was at the frame's reference time t_ref (the time the
row of the coin's centre was read): the coin's normal turns about M̂ at ω_N (``docs/
conventions.md`` §3), and its centre follows its track. Under orthographic projection
(scale s px/mm, J = the rows (1, 0, 0), (0, −1, 0)) a point of the coin's plane through its
centre at x (coordinates in a basis E of the plane at t_ref) is seen at

    p(t) = c(t) + s·J·R(t)·(E·x + o·N_ref),      R(t) = rotation about M̂ by ω_N·(t − t_ref),

with o the point's offset along the normal (h/2 toward the camera for the painted disk, 0
for the rim's mid-plane). Solving for x at t_v and re-imaging at t_ref:

    p' = c(t_ref) + s·J·E·x + s·o·J·N_ref,
    x  = (s·J·R(t_v)·E)⁻¹ · (p − c(t_v) − s·o·J·R(t_v)·N_ref).

M̂, ω_N, each frame's normal and the centre's track come from a first pass over the toss
(:func:`centre_track`, :func:`fit_rotation` with each frame's plane carried to its fixed
point by :func:`refine_plane`, and :func:`resolve_mirror`, which tells Ω from its
orthographic mirror by the painted disk's offset); the pipeline then measures again with the
correction (``coinvision.pipeline``). Frames nearer edge-on than ``min_cos`` are left as
seen (the map is singular there; the pipeline rejects them). The pinhole case uses the same
map with the local scale at the coin (a first-order approximation).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from coinvision.camera.lens import RollingShutter
from coinvision.geometry.ellipse import Ellipse
from coinvision.measure.types import FrameMeasurement

__all__ = ["ShutterCorrection", "centre_row_times", "centre_track", "fit_rotation",
           "midplane_outline", "refine_plane", "resolve_mirror",
           "shutter_correction"]


def _rotations(axis: np.ndarray, angles: np.ndarray) -> np.ndarray:
    """Rotation matrices (n, 3, 3) by ``angles`` (rad) about unit ``axis`` (Rodrigues)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]],
                  [-axis[1], axis[0], 0.0]])
    a = np.asarray(angles, float)[:, None, None]
    return np.eye(3)[None] + np.sin(a) * k[None] + (1 - np.cos(a)) * (k @ k)[None]


def centre_row_times(measurements: Sequence[FrameMeasurement], shutter: RollingShutter
                     ) -> list[FrameMeasurement]:
    """The measurements with ``t`` moved to the time the row of the rim's centre was read
    (unchanged where there is no rim)."""
    from dataclasses import replace

    out = []
    for m in measurements:
        if m.rim is not None and m.rim:
            m = replace(m, t=float(m.t + shutter.row_time(m.rim.ellipse.cy)))
        out.append(m)
    return out


@dataclass(frozen=True)
class ShutterCorrection:
    """The rolling-shutter map of one toss (module docstring); call it as a measure
    ``point_map``: ``(points (n, 2) px, frame, fit name) -> points (n, 2) px``.

    Parameters
    ----------
    shutter : RollingShutter
    axis : numpy.ndarray
        (3,) unit M̂, camera frame.
    omega : float
        ω_N, rad/s.
    frame_t : dict of int to float
        Each frame's time t_k (first row), s.
    centre_poly : numpy.ndarray
        (2, 3) quadratic coefficients (highest first) of the centre's (u, v), px, in t, s.
    normals : dict of int to numpy.ndarray
        Each frame's normal toward the camera at its reference time (camera frame).
    scale_px_per_mm : float
    half_thickness_mm : float
    min_cos : float
        Frames whose normal is nearer edge-on than this (|N_Z|) are left unmapped.
    """

    shutter: RollingShutter
    axis: np.ndarray
    omega: float
    frame_t: dict[int, float]
    centre_poly: np.ndarray
    normals: dict[int, np.ndarray] = field(repr=False)
    scale_px_per_mm: float
    half_thickness_mm: float
    min_cos: float = 0.15

    def centre(self, t: np.ndarray) -> np.ndarray:
        """The centre's image (n, 2), px, at times t (s)."""
        t = np.asarray(t, float)
        return np.column_stack((np.polyval(self.centre_poly[0], t),
                                np.polyval(self.centre_poly[1], t)))

    def ref_time(self, frame: int) -> float:
        """t_ref of a frame: when the row of the coin's centre was read, s."""
        t_k = self.frame_t[int(frame)]
        t = t_k
        for _ in range(3):       # the centre moves while the rows are read
            t = t_k + float(self.shutter.row_time(self.centre(np.array([t]))[0, 1]))
        return t

    def corrects(self, frame: int) -> bool:
        """Whether frame's points are carried (False: left as seen, near edge-on or no
        plane)."""
        n_ref = self.normals.get(int(frame))
        return n_ref is not None and abs(n_ref[2]) >= self.min_cos and \
            int(frame) in self.frame_t

    def __call__(self, points: np.ndarray, frame: int, name: str) -> np.ndarray:
        p = np.asarray(points, float).reshape(-1, 2)
        if not self.corrects(frame):
            return p.copy()
        n_ref = self.normals[int(frame)]
        t_k = self.frame_t[int(frame)]
        t_ref = self.ref_time(frame)
        t_v = t_k + self.shutter.row_time(p[:, 1])
        ang = self.omega * (t_v - t_ref)
        c, sn = np.cos(ang)[:, None], np.sin(ang)[:, None]
        k = np.asarray(self.axis, float)

        def turned(e: np.ndarray) -> np.ndarray:     # R(t_v)·e (Rodrigues), (n, 3)
            return e * c + np.cross(k, e) * sn + k * (float(k @ e) * (1.0 - c))

        helper = np.array([1.0, 0.0, 0.0]) if abs(n_ref[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        e1 = np.cross(helper, n_ref)
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(n_ref, e1)
        s = self.scale_px_per_mm
        off = self.half_thickness_mm if name == "inner" else 0.0
        r1, r2 = turned(e1), turned(e2)
        # A_v = s·J·R(t_v)·E, J = rows (1, 0, 0), (0, −1, 0): solved by Cramer's rule
        a11, a12, a21, a22 = s * r1[:, 0], s * r2[:, 0], -s * r1[:, 1], -s * r2[:, 1]
        rhs = p - self.centre(t_v)
        if off:
            rn = turned(np.asarray(n_ref, float))
            rhs = rhs - s * off * np.column_stack((rn[:, 0], -rn[:, 1]))
        det = a11 * a22 - a12 * a21
        if np.any(np.abs(det) < 1e-12 * s * s):
            raise np.linalg.LinAlgError("the coin's plane is edge-on at a row's time")
        x1 = (a22 * rhs[:, 0] - a12 * rhs[:, 1]) / det
        x2 = (a11 * rhs[:, 1] - a21 * rhs[:, 0]) / det
        c_ref = self.centre(np.array([t_ref]))[0]
        je = np.array([[e1[0], e2[0]], [-e1[1], -e2[1]]])
        return (c_ref + s * np.column_stack((x1, x2)) @ je.T
                + s * off * np.array([n_ref[0], -n_ref[1]]))


def centre_track(measurements: Sequence[FrameMeasurement], radius_mm: float, *,
                 reject_sigma: float = 4.0, floor_px: float = 1.0
                 ) -> tuple[np.ndarray, float]:
    """Quadratic fits (2, 3) of the rim centre's (u, v), px, against ``t`` (s), and the
    median orthographic scale (rim semi-major axis over the radius), px/mm.

    The fit is robust: frames whose centre is more than ``reject_sigma`` robust standard
    deviations (1.4826·MAD of the distances from the track, at least ``floor_px``) from the
    track are left out and the track refitted, until none is. A rolling shutter's first pass
    (residual tests widened) can take another object for the coin in a frame, and one such
    centre, 150 px away, moves an unweighted quadratic by 10 px; the sheared outlines' own
    centres scatter by 1–4 px about the track.

    Raises
    ------
    ValueError
        Fewer than 3 usable frames.
    """
    rims = [(m.t, m.rim.ellipse) for m in measurements if m.usable]
    if len(rims) < 3:
        raise ValueError("fewer than 3 frames with a rim")
    tt = np.array([r[0] for r in rims])
    uv = np.array([(r[1].cx, r[1].cy) for r in rims])
    keep = np.ones(len(tt), bool)
    for _ in range(len(tt)):
        poly = np.array([np.polyfit(tt[keep], uv[keep, 0], 2),
                         np.polyfit(tt[keep], uv[keep, 1], 2)])
        dist = np.hypot(uv[:, 0] - np.polyval(poly[0], tt), uv[:, 1] - np.polyval(poly[1], tt))
        sigma = max(1.4826 * float(np.median(np.abs(dist[keep] - np.median(dist[keep])))),
                    floor_px)
        new = dist <= reject_sigma * sigma + float(np.median(dist[keep]))
        if np.array_equal(new, keep) or new.sum() < 3:
            break
        keep = new
    a = np.array([r[1].a for r in rims])
    return poly, float(np.median(a[keep])) / radius_mm


def shutter_correction(measurements: Sequence[FrameMeasurement], frame_t: dict[int, float],
                       frames: np.ndarray, t: np.ndarray, normals: np.ndarray,
                       used: np.ndarray, axis: Sequence[float], omega: float, *,
                       shutter: RollingShutter, radius_mm: float,
                       half_thickness_mm: float) -> ShutterCorrection:
    """The correction from a first pass over the toss.

    Parameters
    ----------
    measurements : sequence of FrameMeasurement
        The first pass's (``t`` at the centre rows, :func:`centre_row_times`).
    frame_t : dict of int to float
        Each frame's own time t_k (first row), s.
    frames, t, normals, used : numpy.ndarray
        The first pass's resolved normals (camera frame) and their frames and times.
    axis, omega : M̂ and ω_N (rad/s) of the first pass.
    shutter : RollingShutter, keyword-only
    radius_mm, half_thickness_mm : float, keyword-only
        The coin's.

    Raises
    ------
    ValueError
        Fewer than 3 frames with a rim, or no resolved normal.
    """
    poly, scale = centre_track(measurements, radius_mm)
    m_hat = np.asarray(axis, float) / np.linalg.norm(axis)
    ok = np.asarray(used, bool) & np.all(np.isfinite(normals), axis=1)
    if not ok.any():
        raise ValueError("no resolved normal in the first pass")
    t_ok, n_ok = np.asarray(t, float)[ok], np.asarray(normals, float)[ok]
    corr = ShutterCorrection(shutter, m_hat, float(omega), dict(frame_t), poly, {}, scale,
                             half_thickness_mm)
    out: dict[int, np.ndarray] = {}
    for k in frame_t:
        t_ref = corr.ref_time(k)
        j = int(np.argmin(np.abs(t_ok - t_ref)))
        n = _rotations(m_hat, np.array([omega * (t_ref - t_ok[j])]))[0] @ n_ok[j]
        out[int(k)] = n if n[2] >= 0 else -n
    if not math.isfinite(scale):
        raise ValueError("no rim scale")
    return ShutterCorrection(shutter, m_hat, float(omega), dict(frame_t), poly, out, scale,
                             half_thickness_mm)


def _conic_rms(p: np.ndarray) -> float:
    """RMS Sampson distance, px, of points (n, 2) from their least-squares conic."""
    c = p.mean(axis=0)
    q = p - c
    s = float(np.sqrt(np.mean(np.sum(q * q, axis=1))))
    if not s > 0 or len(p) < 6:
        return math.inf
    x, y = (q / s).T
    d = np.column_stack((x * x, x * y, y * y, x, y, np.ones_like(x)))
    w = np.linalg.svd(d, full_matrices=False)[2][-1]
    gx = 2 * w[0] * x + w[1] * y + w[3]
    gy = w[1] * x + 2 * w[2] * y + w[4]
    r2 = (d @ w) ** 2 / np.maximum(gx * gx + gy * gy, 1e-30)
    return s * float(np.sqrt(np.mean(r2)))


def _fibonacci_sphere(n: int) -> np.ndarray:
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = math.pi * (1 + 5 ** 0.5) * i
    r = np.sqrt(1 - z * z)
    return np.column_stack((r * np.cos(phi), r * np.sin(phi), z))


def _mapped(points: np.ndarray, name: str, k: int, t_k: float, plane: np.ndarray,
            axis: np.ndarray, omega: float, centre_poly: np.ndarray, shutter: RollingShutter,
            scale_px_per_mm: float, half_thickness_mm: float) -> np.ndarray:
    """Frame k's points mapped by the correction of rotation ``omega``·``axis`` with the
    coin's plane ``plane`` (normal toward the camera) at the reference time."""
    corr = ShutterCorrection(shutter, axis, omega, {k: t_k}, centre_poly, {k: plane},
                             scale_px_per_mm, half_thickness_mm, min_cos=0.0)
    return corr(points, k, name)


def refine_plane(points: np.ndarray, name: str, k: int, t_k: float, plane: np.ndarray,
                 axis: np.ndarray, omega: float, centre_poly: np.ndarray, *,
                 shutter: RollingShutter, scale_px_per_mm: float, half_thickness_mm: float,
                 iterations: int = 4) -> tuple[np.ndarray, float]:
    """The coin's plane at frame k's reference time, made consistent with its un-sheared
    outline, and that outline's RMS distance from its conic, px.

    The correction needs the plane (it carries each point within the plane), and the plane
    read off the sheared outline is off by degrees; an error δ of the plane moves the
    carried points by about δ·r·|R(t_v) − I| (r the radius in px: ≈ 0.5 px per degree for
    a 55 px coin turned 27° between rows), which is the error the normals then show. The
    true plane is a fixed point of map → fit the ellipse → its candidate normal nearest the
    plane, and the iteration contracts by about |R(t_v) − I| < 1 per step.
    """
    from coinvision.geometry.disk_normals import normal_candidates_array

    n = np.asarray(plane, float)
    for _ in range(iterations):
        try:
            e = _fit_ellipse(_mapped(points, name, k, t_k, n, axis, omega, centre_poly, shutter,
                                     scale_px_per_mm, half_thickness_mm))
        except np.linalg.LinAlgError:
            break
        if e is None or not e.a > 0:
            break
        cand = normal_candidates_array(min(e.b / e.a, 1.0), e.theta)[0][:2]
        nxt = cand[int(np.argmax(np.abs(cand @ n)))]
        nxt = nxt if nxt[2] >= 0 else -nxt
        done = float(np.linalg.norm(nxt - n)) < 1e-7
        n = nxt
        if done:
            break
    try:
        rms = _conic_rms(_mapped(points, name, k, t_k, n, axis, omega, centre_poly, shutter,
                                 scale_px_per_mm, half_thickness_mm))
    except np.linalg.LinAlgError:
        rms = math.inf
    return n, rms


def fit_rotation(points: dict[int, tuple[np.ndarray, str]], frame_t: dict[int, float],
                 centre_poly: np.ndarray, plane_candidates: dict[int, np.ndarray],
                 omega0: float, *, shutter: RollingShutter, scale_px_per_mm: float,
                 half_thickness_mm: float, max_frames: int = 24, n_directions: int = 96,
                 plane_iterations: int = 2) -> tuple[np.ndarray, float, dict[int, np.ndarray]]:
    """The coin's rotation vector Ω = ω_N·M̂ (rad/s) that un-shears the outlines best.

    Each frame's edge points (its painted disk's, else its rim's mid-plane points, as seen)
    are mapped by the correction of Ω (module docstring) with each of the frame's two
    candidate planes (the tilt ambiguity; ``plane_candidates`` (2, 3) normals toward the
    camera); the cost is the sum over frames of the smaller RMS distance, px, of the mapped
    points from their least-squares conic (capped at 5 px a frame). Ω's direction is searched
    on a grid of the sphere at |Ω| = ``omega0``; then each frame's plane is made consistent
    with its un-sheared outline (:func:`refine_plane`; the sheared outline's planes are off
    by degrees, and so would the map and the axis be) and the direction refined
    (Nelder–Mead) with the planes so refined (``plane_iterations`` steps from the grid's,
    at every Ω tried). Needs no sign resolution, no face cue and no tilt cue, which sheared
    outlines corrupt.

    Returns
    -------
    axis, omega, normals
        M̂ (unit), ω_N (rad/s, > 0) and each frame's plane normal at its reference time
        (toward the camera), refined at the fitted Ω.
    """
    from scipy.optimize import minimize

    every = sorted(k for k in points if k in plane_candidates and k in frame_t)
    keys = every
    if len(keys) > max_frames:
        keys = [keys[i] for i in np.linspace(0, len(keys) - 1, max_frames).round().astype(int)]
    if len(keys) < 3:
        raise ValueError("fewer than 3 frames to fit the rotation")
    kw = {"shutter": shutter, "scale_px_per_mm": scale_px_per_mm,
          "half_thickness_mm": half_thickness_mm}

    def unit(omega_vec: np.ndarray) -> tuple[np.ndarray, float]:
        w = float(np.linalg.norm(omega_vec))
        return (omega_vec / w if w > 0 else np.array([0.0, 0.0, 1.0])), w

    def frame_costs(omega_vec: np.ndarray, ks: list[int] = keys) -> list[tuple[float, int]]:
        axis, w = unit(omega_vec)
        out = []
        for k in ks:
            pts, name = points[k]
            best = (math.inf, 0)
            for j, n in enumerate(plane_candidates[k]):
                try:
                    rms = _conic_rms(_mapped(pts, name, k, frame_t[k], n, axis, w,
                                             centre_poly, shutter, scale_px_per_mm,
                                             half_thickness_mm))
                except np.linalg.LinAlgError:
                    rms = math.inf
                best = min(best, (rms, j))
            out.append(best)
        return out

    def direction(x: np.ndarray) -> np.ndarray:
        st, ct = math.sin(x[0]), math.cos(x[0])
        return np.array([st * math.cos(x[1]), st * math.sin(x[1]), ct])

    grid = _fibonacci_sphere(n_directions)
    costs = [float(sum(min(c, 5.0) for c, _ in frame_costs(omega0 * g))) for g in grid]
    g0 = grid[int(np.argmin(costs))]
    axis0, w0 = unit(omega0 * g0)
    start = {k: refine_plane(points[k][0], points[k][1], k, frame_t[k], plane_candidates[k][j],
                             axis0, w0, centre_poly, iterations=2 * plane_iterations, **kw)[0]
             for k, (_, j) in zip(every, frame_costs(omega0 * g0, every))}

    def cost(x: np.ndarray) -> float:
        axis, w = unit(omega0 * direction(x))
        return float(sum(min(refine_plane(points[k][0], points[k][1], k, frame_t[k], start[k],
                                          axis, w, centre_poly, iterations=plane_iterations,
                                          **kw)[1], 5.0) for k in keys))

    x0 = np.array([math.acos(float(np.clip(g0[2], -1, 1))), math.atan2(g0[1], g0[0])])
    res = minimize(cost, x0, method="Nelder-Mead",
                   options={"xatol": 1e-4, "fatol": 1e-5, "maxiter": 300,
                            "initial_simplex": x0 + 0.15 * np.vstack((np.zeros(2), np.eye(2)))})
    axis, w = direction(np.asarray(res.x, float)), float(omega0)
    chosen = {k: refine_plane(points[k][0], points[k][1], k, frame_t[k], start[k], axis, w,
                              centre_poly, iterations=4 * plane_iterations, **kw)[0]
              for k in every}
    return axis, w, chosen


def resolve_mirror(axis: np.ndarray, omega: float, normals: dict[int, np.ndarray],
                   inner: dict[int, np.ndarray], silhouette: dict[int, np.ndarray],
                   frame_t: dict[int, float], centre_poly: np.ndarray, *,
                   shutter: RollingShutter, scale_px_per_mm: float, half_thickness_mm: float,
                   min_tilt_sin: float = 0.3) -> tuple[np.ndarray, dict[int, np.ndarray], float]:
    """Choose between the fitted rotation and its orthographic mirror by the tilt cue.

    Under orthographic projection Ω and its mirror (−Ω_X, −Ω_Y, Ω_Z), with each frame's
    plane mirrored likewise, make the same images of the rim's mid-plane, so the outlines'
    conic fit (:func:`fit_rotation`) cannot tell them apart; but the mirror puts the painted
    disk on the far face, and the map carrying the near face's disk is then wrong (on a
    55 px coin turned ≈ 12° across its rows: normals 1.5° off, worse than no correction).
    The painted disk on the face toward the camera is displaced from the silhouette's centre
    by s·(h/2)·J·N: each hypothesis carries the frames' disk and silhouette points and
    scores Σ (c_disk − c_silhouette)·(J·N) over the frames tilted by more than
    ``min_tilt_sin`` (|N_XY|); the right one scores ≈ +s·(h/2)·Σ|N_XY|², the mirror the
    opposite.

    Parameters
    ----------
    axis, omega, normals : the fitted rotation (:func:`fit_rotation`).
    inner, silhouette : dict of int to numpy.ndarray
        Each frame's painted-disk and silhouette edge points (n, 2) px, as seen.
    frame_t, centre_poly : as for :func:`fit_rotation`.

    Returns
    -------
    axis, normals, score
        The chosen hypothesis's M̂ and planes, and its score (px; 0 when no frame has both
        outlines, in which case the fitted one is kept).
    """
    kw = {"shutter": shutter, "scale_px_per_mm": scale_px_per_mm,
          "half_thickness_mm": half_thickness_mm}
    flip = np.array([-1.0, -1.0, 1.0])
    keys = [k for k in normals if k in inner and k in silhouette and k in frame_t]

    def score(ax: np.ndarray, planes: dict[int, np.ndarray]) -> float:
        total = 0.0
        for k in keys:
            n = planes[k]
            if math.hypot(n[0], n[1]) < min_tilt_sin:
                continue
            try:
                ei = _fit_ellipse(_mapped(inner[k], "inner", k, frame_t[k], n, ax, omega,
                                          centre_poly, shutter, scale_px_per_mm,
                                          half_thickness_mm))
                es = _fit_ellipse(_mapped(silhouette[k], "rim", k, frame_t[k], n, ax, omega,
                                          centre_poly, shutter, scale_px_per_mm,
                                          half_thickness_mm))
            except np.linalg.LinAlgError:
                continue
            if ei is None or es is None:
                continue
            total += (ei.cx - es.cx) * n[0] - (ei.cy - es.cy) * n[1]
        return total

    axis = np.asarray(axis, float)
    s_fit = score(axis, normals)
    m_axis = axis * flip
    m_normals = {k: refine_plane(inner[k], "inner", k, frame_t[k], normals[k] * flip, m_axis,
                                 omega, centre_poly, iterations=8, **kw)[0]
                 if k in inner else normals[k] * flip for k in normals}
    s_mirror = score(m_axis, m_normals)
    if s_mirror > s_fit:
        return m_axis, m_normals, s_mirror
    return axis, dict(normals), s_fit


def _fit_ellipse(p: np.ndarray) -> Ellipse | None:
    """The least-squares conic of points (n, 2), px, as an ellipse (None if it is not one)."""
    c = p.mean(axis=0)
    x, y = (p - c).T
    d = np.column_stack((x * x, x * y, y * y, x, y, np.ones_like(x)))
    w = np.linalg.svd(d, full_matrices=False)[2][-1]
    try:
        e = Ellipse.from_conic(w)
    except ValueError:
        return None
    return Ellipse(e.cx + c[0], e.cy + c[1], e.a, e.b, e.theta)


def midplane_outline(silhouette: np.ndarray, half_thickness_ratio: float, *,
                     iterations: int = 12) -> np.ndarray:
    """The mid-plane points of a thick coin's silhouette (un-sheared first), by the
    fixed-point iteration of the measure stage (:func:`coinvision.measure.frame.
    midplane_points`): the rim's mid-plane under a rolling shutter is made from the
    corrected silhouette, not from the sheared one."""
    from coinvision.measure.frame import midplane_points

    e = _fit_ellipse(silhouette)
    if e is None:
        return silhouette
    c = e.axis_ratio
    half = half_thickness_ratio * e.a * math.sqrt(max(1.0 - c * c, 0.0))
    e = Ellipse(e.cx, e.cy, e.a, max(e.b - half, 0.5 * e.b), e.theta)
    for _ in range(iterations):
        e1 = _fit_ellipse(midplane_points(silhouette, e, half_thickness_ratio))
        if e1 is None:
            break
        e = e1
    return midplane_points(silhouette, e, half_thickness_ratio)
