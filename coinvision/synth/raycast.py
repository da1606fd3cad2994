"""The renderer's ray caster: one pose of the coin drawn, anti-aliased, into a pixel box.

The coin is a cylinder (radius ρ, thickness h) ray-cast in its body frame (heads face at
+h/2 along body e₃, docs/conventions.md §1 for the camera frame); pixel centres are cast once,
pixels where the surface label changes within a 3×3 neighbourhood and features thinner than a
pixel are supersampled (:mod:`coinvision.synth.render` describes the drawing). Units: mm in
the body and camera frames, px in the image.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import cv2
import numpy as np

from coinvision.geometry.ellipse import Ellipse
from coinvision.physics.coin import Coin
from coinvision.synth.camera import CameraParams

if TYPE_CHECKING:  # pragma: no cover - typing only (render imports this module)
    from coinvision.synth.render import RenderParams

# Surface labels of the ray caster.
_MISS, _BAND, _HEADS, _HEADS_DISK, _MARKER, _TAILS, _TAILS_DISK = range(7)
_K3 = np.ones((3, 3), np.uint8)


def _shade(o: np.ndarray, d: np.ndarray, coin: Coin, rp: RenderParams,
           light_b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ray-cast the cylinder in its body frame.

    Parameters
    ----------
    o, d : numpy.ndarray, shape (n, 3) or (1, 3)
        Ray origins and directions, body frame (mm).
    coin : Coin
    rp : RenderParams
    light_b : numpy.ndarray, shape (3,) or (n, 3)
        Unit direction toward the light, body frame (per ray under a rolling shutter).

    Returns
    -------
    grey, hit, label : numpy.ndarray, shape (n,)
        Grey level of the first surface hit (0 where missed), whether the ray hits, and the
        surface label.
    """
    rho, hh = coin.radius_mm, 0.5 * coin.thickness_mm
    n = max(o.shape[0], d.shape[0])
    ox, oy, oz = (np.broadcast_to(o[:, i], (n,)) for i in range(3))
    dx, dy, dz = (np.broadcast_to(d[:, i], (n,)) for i in range(3))
    with np.errstate(divide="ignore", invalid="ignore"):
        flat = np.abs(dz) < 1e-15
        dz_s = np.where(flat, 1.0, dz)
        t1 = (hh - oz) / dz_s
        t2 = (-hh - oz) / dz_s
        tz_in = np.minimum(t1, t2)
        tz_out = np.maximum(t1, t2)
        if flat.any():
            inside = np.abs(oz) <= hh
            tz_in = np.where(flat, np.where(inside, -np.inf, np.inf), tz_in)
            tz_out = np.where(flat, np.where(inside, np.inf, -np.inf), tz_out)
        qa = dx * dx + dy * dy
        qb = 2.0 * (ox * dx + oy * dy)
        qc = ox * ox + oy * oy - rho * rho
        disc = qb * qb - 4.0 * qa * qc
        axial = qa < 1e-30
        sq = np.sqrt(np.maximum(disc, 0.0))
        qa2 = np.where(axial, 1.0, 2.0 * qa)
        tc_in = (-qb - sq) / qa2
        tc_out = (-qb + sq) / qa2
        if axial.any():
            inside = qc <= 0
            tc_in = np.where(axial, np.where(inside, -np.inf, np.inf), tc_in)
            tc_out = np.where(axial, np.where(inside, np.inf, -np.inf), tc_out)
        t_in = np.maximum(tz_in, tc_in)
        hit = (t_in <= np.minimum(tz_out, tc_out)) & ((disc >= 0) | axial) & np.isfinite(t_in)
    face = tz_in >= tc_in
    t_hit = np.where(hit, t_in, 0.0)
    px = ox + t_hit * dx
    py = oy + t_hit * dy
    r2 = px * px + py * py
    heads = face & (dz < 0)
    tails = face & ~heads
    band = ~face
    in_disk = r2 < (rp.inner_disk_ratio * rho) ** 2
    label = np.full(n, _MISS, np.uint8)
    grey = np.zeros(n)
    label[heads] = _HEADS
    grey[heads] = rp.face_grey
    hd = heads & in_disk
    label[hd] = _HEADS_DISK
    grey[hd] = rp.inner_grey
    if rp.marker:
        mo, mr = rp.marker_offset_ratio * rho, rp.marker_radius_ratio * rho
        mk = heads & ((px - mo) ** 2 + py * py < mr * mr)
        label[mk] = _MARKER
        grey[mk] = rp.marker_grey
    label[tails] = _TAILS
    grey[tails] = rp.face_grey
    if rp.tails == "painted":
        td = tails & in_disk
        label[td] = _TAILS_DISK
        grey[td] = rp.inner_grey
    if band.any():
        with np.errstate(divide="ignore", invalid="ignore"):
            lb = np.broadcast_to(light_b, (n, 3))[band]
            lam = (px[band] * lb[:, 0] + py[band] * lb[:, 1]) / rho
        grey[band] = rp.rim_ambient + (rp.rim_grey - rp.rim_ambient) * np.clip(lam, 0.0, 1.0)
        label[band] = _BAND
    label[~hit] = _MISS
    grey[~hit] = 0.0
    return grey, hit, label


@functools.lru_cache(maxsize=16)
def _sample_offsets(n: int) -> np.ndarray:
    """n² sample offsets in (−½, ½)² on the rank-1 lattice with the largest minimum spacing."""
    count = n * n
    i = np.arange(count)
    if count == 1:
        return np.zeros((1, 2))
    best, best_d = None, -1.0
    for g in range(1, count):
        if math.gcd(g, count) != 1:
            continue
        pts = np.stack([(i + 0.5) / count, ((i * g) % count + 0.5) / count], 1)
        diff = pts[:, None, :] - pts[None, :, :]
        diff -= np.round(diff)
        dist = np.hypot(diff[..., 0], diff[..., 1])
        np.fill_diagonal(dist, np.inf)
        if dist.min() > best_d + 1e-12:
            best, best_d = pts, float(dist.min())
    assert best is not None
    return best - 0.5


@dataclass(frozen=True)
class _Pose:
    """One instant: body rotation Γ and centre (camera frame, mm), and derived images."""

    gamma: np.ndarray
    centre: np.ndarray
    heads_face: Ellipse
    tails_face: Ellipse
    bounds: tuple[float, float, float, float] | None = None   # through a distorting lens

    @property
    def normal(self) -> np.ndarray:
        return self.gamma[:, 2]


def _make_pose(gamma: np.ndarray, centre: np.ndarray, coin: Coin, camera: CameraParams) -> _Pose:
    n = gamma[:, 2]
    hh = 0.5 * coin.thickness_mm
    pose = _Pose(gamma, centre,
                 camera.circle_ellipse(centre + hh * n, n, coin.radius_mm),
                 camera.circle_ellipse(centre - hh * n, n, coin.radius_mm))
    lens = camera.lens
    if lens is None:
        return pose
    # the faces' outlines (ideal image) through the lens: the silhouette's bounds, + 1 px
    t = np.linspace(0.0, 2.0 * math.pi, 96, endpoint=False)
    pts = np.concatenate([e.points(t=t) for e in (pose.heads_face, pose.tails_face)])
    d = lens.distort(pts)
    return replace(pose, bounds=(float(d[:, 0].min()) - 1.0, float(d[:, 1].min()) - 1.0,
                                 float(d[:, 0].max()) + 1.0, float(d[:, 1].max()) + 1.0))



def _ellipse_halfwidths(e: Ellipse) -> tuple[float, float]:
    c, s = math.cos(e.theta), math.sin(e.theta)
    return math.hypot(e.a * c, e.b * s), math.hypot(e.a * s, e.b * c)


def _silhouette_bounds(pose: _Pose) -> tuple[float, float, float, float]:
    """(u_min, v_min, u_max, v_max), px, of the coin's image (hull of the two faces)."""
    if pose.bounds is not None:
        return pose.bounds
    lo_u, lo_v, hi_u, hi_v = np.inf, np.inf, -np.inf, -np.inf
    for e in (pose.heads_face, pose.tails_face):
        hu, hv = _ellipse_halfwidths(e)
        lo_u, hi_u = min(lo_u, e.cx - hu), max(hi_u, e.cx + hu)
        lo_v, hi_v = min(lo_v, e.cy - hv), max(hi_v, e.cy + hv)
    return lo_u, lo_v, hi_u, hi_v


def _pixel_box(bounds: tuple[float, float, float, float], width: int,
               height: int) -> tuple[int, int, int, int]:
    """Integer pixel box (x0, y0, x1, y1), ends exclusive, covering ``bounds`` plus 2 px."""
    u0, v0, u1, v1 = bounds
    x0 = max(0, math.floor(u0) - 2)
    y0 = max(0, math.floor(v0) - 2)
    x1 = min(width, math.ceil(u1) + 3)
    y1 = min(height, math.ceil(v1) + 3)
    return x0, y0, max(x0, x1), max(y0, y1)


def _render_layer(pose: _Pose, box: tuple[int, int, int, int], coin: Coin,
                  camera: CameraParams, rp: RenderParams, *, supersample: int | None = None,
                  shift: tuple[float, float] = (0.0, 0.0),
                  rows_pose: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Premultiplied grey and coverage (alpha) of the coin over ``box`` (noise-free).

    ``supersample`` overrides ``rp.supersample``; ``shift`` moves the sample lattice
    (modulo a pixel), so that the sub-frames of a blurred frame sample different points.
    ``rows_pose`` (a rolling shutter): image rows (m,) → the coin's rotations (m, 3, 3) and
    centres (m, 3) at those rows' times; every sample is cast against its pixel row's pose
    (``pose`` then only sets the edge tests).
    """
    nss = int(rp.supersample if supersample is None else supersample)
    x0, y0, x1, y1 = box
    h, w = y1 - y0, x1 - x0
    premult = np.zeros((h, w))
    alpha = np.zeros((h, w))
    # under a rolling shutter the rows see the coin at other times: the whole box (which
    # covers the readout) is cast, not only the frame-time pose's silhouette
    sub = box if rows_pose is not None else \
        _pixel_box(_silhouette_bounds(pose), camera.width, camera.height)
    sx0, sy0 = max(sub[0], x0), max(sub[1], y0)
    sx1, sy1 = min(sub[2], x1), min(sub[3], y1)
    if sx1 <= sx0 or sy1 <= sy0:
        return premult, alpha
    gamma, centre = pose.gamma, pose.centre
    light = np.asarray(rp.light, dtype=float)
    light_b = (light / np.linalg.norm(light)) @ gamma

    def cast(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        o, d = camera.rays(u, v, centre)
        if rows_pose is None:
            return _shade((o - centre) @ gamma, d @ gamma, coin, rp, light_b)
        rows, inv = np.unique(np.clip(np.rint(v), 0, camera.height - 1), return_inverse=True)
        g_rows, c_rows = rows_pose(rows)
        g, c = g_rows[inv], c_rows[inv]
        n = len(u)
        o_b = np.einsum("ni,nij->nj", np.broadcast_to(o, (n, 3)) - c, g)
        d_b = np.einsum("ni,nij->nj", np.broadcast_to(d, (n, 3)), g)
        l_b = np.einsum("i,nij->nj", light / np.linalg.norm(light), g)
        return _shade(o_b, d_b, coin, rp, l_b)

    uu, vv = np.meshgrid(np.arange(sx0, sx1, dtype=float), np.arange(sy0, sy1, dtype=float))
    grey, hit, label = cast(uu.ravel(), vv.ravel())
    shape = uu.shape
    grey, hit, label = grey.reshape(shape), hit.reshape(shape), label.reshape(shape)
    layer_p = grey * hit
    layer_a = hit.astype(float)
    if nss > 1:
        edge = (cv2.dilate(label, _K3) != cv2.erode(label, _K3)).astype(np.uint8)
        edge = edge.astype(bool)
        _mark_thin_features(edge, pose, (sx0, sy0), coin, camera, rp)
        ys, xs = np.nonzero(edge)
        if ys.size:
            # The lattice is shifted per pixel (a hash of its position) so that the coverage
            # errors of neighbouring edge pixels are independent and average out.
            off = _sample_offsets(nss)[None, :, :] + 0.5 + _pixel_shifts(xs + sx0, ys + sy0,
                                                                        shift)[:, None, :]
            off = np.mod(off, 1.0) - 0.5
            su = (xs[:, None] + sx0 + off[:, :, 0]).ravel()
            sv = (ys[:, None] + sy0 + off[:, :, 1]).ravel()
            g2, h2, _ = cast(su, sv)
            s = off.shape[1]
            layer_p[ys, xs] = (g2 * h2).reshape(-1, s).mean(1)
            layer_a[ys, xs] = h2.reshape(-1, s).mean(1)
    premult[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = layer_p
    alpha[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = layer_a
    return premult, alpha


def _pixel_shifts(x: np.ndarray, y: np.ndarray, shift: tuple[float, float]) -> np.ndarray:
    """Deterministic pseudo-random shifts in [0, 1)² of pixels (x, y): an integer hash."""
    h = (x.astype(np.uint64) * np.uint64(73856093)) ^ (y.astype(np.uint64) * np.uint64(19349663))
    h = (h ^ (h >> np.uint64(13))) * np.uint64(0x5BD1E995) & np.uint64(0xFFFFFFFF)
    h ^= h >> np.uint64(15)
    sx = (h & np.uint64(0xFFFF)).astype(float) / 65536.0
    sy = ((h >> np.uint64(16)) & np.uint64(0xFFFF)).astype(float) / 65536.0
    return np.stack([(sx + shift[0]) % 1.0, (sy + shift[1]) % 1.0], 1)


def _mark_thin_features(edge: np.ndarray, pose: _Pose, origin: tuple[int, int], coin: Coin,
                        camera: CameraParams, rp: RenderParams) -> None:
    """Mark for supersampling the pixels of painted features thinner than about a pixel.

    Pixel-centre sampling can miss a feature whose image is thinner than the pixel spacing
    (near edge-on); its whole neighbourhood is then supersampled.
    """
    b_face = min(pose.heads_face.b, pose.tails_face.b)
    if b_face * rp.inner_disk_ratio < 1.5:
        edge[:, :] = True
        return
    if rp.marker and b_face * rp.marker_radius_ratio < 1.5:
        n = pose.normal
        mpt = pose.centre + 0.5 * coin.thickness_mm * n \
            + rp.marker_offset_ratio * coin.radius_mm * pose.gamma[:, 0]
        u, v = camera.project(mpt)
        r = rp.marker_radius_ratio * coin.radius_mm * camera.px_per_mm_at(mpt) + 2.0
        x0, y0 = origin
        ia, ib = max(0, math.floor(v - r) - y0), max(0, math.ceil(v + r) + 1 - y0)
        ja, jb = max(0, math.floor(u - r) - x0), max(0, math.ceil(u + r) + 1 - x0)
        edge[ia:ib, ja:jb] = True
