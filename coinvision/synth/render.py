"""The footage renderer: grayscale frames of the simulated coin, with their exact truth.

The coin is a cylinder (radius ρ, thickness h) ray-cast in its body frame: the heads face
(body +e₃, at +h/2) is black with a concentric white disk (radius ``inner_disk_ratio``·ρ) and
an optional mid-grey orientation marker (radius 0.1ρ, centred at 0.75ρ along the body's e₁);
the tails face is black or painted like heads (white disk, no marker); the rim band is dark grey
with Lambert shading under a fixed light, so that it shows near edge-on. Pixel centres are
ray-cast once; pixels where the surface label changes within a 3×3 neighbourhood (which
finds every pixel a straight edge crosses), and features thinner than about a pixel, are
supersampled on an n×n rank-1 lattice shifted per pixel by a hash of its position
(``supersample``, default 6: 36 samples a pixel). Only the coin's bounding box is worked on.

Then: a light background (flat, gradient or textured, ~170–230), motion blur (the average of
sub-frame renders over the exposure, spaced ≤ ``blur_step_px`` of motion apart), an optional
hand-like occluder (grey ~140) entering the frame, Gaussian sensor noise, and quantisation to
uint8 (or uint16, ×257, for 16-bit output). Everything random is drawn from ``seed``: the same
seed gives byte-identical frames.

:func:`render_toss` returns ``(frames, truth)``: the frames and a JSON-ready dictionary whose
fields are documented in :mod:`coinvision.synth.footage` (and docs/truth-json.md).
"""

from __future__ import annotations

import functools
import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any, Literal

import cv2
import numpy as np

from coinvision.geometry.ellipse import Ellipse
from coinvision.physics.coin import Coin
from coinvision.synth.camera import CameraParams
from coinvision.synth.simulate import G_MM_S2, RigidMotion, TossParams, simulate

log = logging.getLogger(__name__)

TRUTH_FORMAT = "coinvision-truth"
TRUTH_VERSION = 1

# Surface labels of the ray caster.
_MISS, _BAND, _HEADS, _HEADS_DISK, _MARKER, _TAILS, _TAILS_DISK = range(7)
_K3 = np.ones((3, 3), np.uint8)


@dataclass(frozen=True)
class RenderParams:
    """How the coin and its scene are drawn. Grey levels on the 8-bit scale (0–255).

    Parameters
    ----------
    inner_disk_ratio : float
        Radius of the painted white disk over the coin's radius (the paper's coin: 0.5).
    marker : bool
        Paint the orientation marker on the heads face.
    marker_radius_ratio, marker_offset_ratio : float
        The marker's radius and its centre's distance from the face centre, over ρ.
    tails : {"black", "painted"}
        Tails face black, or painted like heads (white disk; no marker).
    face_grey, inner_grey, marker_grey : float
        Black face (~30), white disk (~235), marker (~128).
    rim_ambient, rim_grey : float
        The rim band's grey: ``rim_ambient + (rim_grey − rim_ambient)·max(0, n·L)``.
    light : tuple of float
        Direction toward the light, camera frame (normalised here).
    background : {"flat", "gradient", "textured"}
    background_grey, background_range : float
        Mean background grey and its total spread (gradient, texture).
    noise_sigma : float
        Standard deviation of the Gaussian sensor noise, grey levels.
    blur : float
        Exposure time as a fraction of the frame interval, in [0, 1] (0: no motion blur).
    blur_step_px : float
        Largest motion, px, between two sub-frames of the exposure.
    supersample : int
        n, for n×n samples on edge pixels (1: no anti-aliasing).
    occluder : bool
        A hand-like grey blob enters the frame from the right.
    occluder_start, occluder_duration : float
        When it starts moving in and how long it takes, as fractions of the clip.
    occluder_grey : float
    bit_depth : {8, 16}
        uint8 frames, or uint16 frames with grey levels ×257.
    """

    inner_disk_ratio: float = 0.5
    marker: bool = False
    marker_radius_ratio: float = 0.1
    marker_offset_ratio: float = 0.75
    tails: Literal["black", "painted"] = "black"
    face_grey: float = 30.0
    inner_grey: float = 235.0
    marker_grey: float = 128.0
    rim_ambient: float = 35.0
    rim_grey: float = 110.0
    light: tuple[float, float, float] = (-0.4, 0.6, 0.7)
    background: Literal["flat", "gradient", "textured"] = "flat"
    background_grey: float = 200.0
    background_range: float = 50.0
    noise_sigma: float = 0.0
    blur: float = 0.0
    blur_step_px: float = 0.5
    supersample: int = 6
    occluder: bool = False
    occluder_start: float = 0.6
    occluder_duration: float = 0.25
    occluder_grey: float = 140.0
    bit_depth: int = 8

    def __post_init__(self) -> None:
        if not 0.0 < self.inner_disk_ratio < 1.0:
            raise ValueError(f"inner_disk_ratio must be in (0, 1), got {self.inner_disk_ratio!r}")
        if self.tails not in ("black", "painted"):
            raise ValueError(f"tails must be 'black' or 'painted', got {self.tails!r}")
        if self.background not in ("flat", "gradient", "textured"):
            raise ValueError(f"unknown background {self.background!r}")
        if not self.noise_sigma >= 0:
            raise ValueError(f"noise_sigma must be >= 0, got {self.noise_sigma!r}")
        if not 0.0 <= self.blur <= 1.0:
            raise ValueError(f"blur must be in [0, 1], got {self.blur!r}")
        if not self.blur_step_px > 0:
            raise ValueError(f"blur_step_px must be positive, got {self.blur_step_px!r}")
        if int(self.supersample) != self.supersample or not 1 <= self.supersample <= 16:
            raise ValueError(f"supersample must be an integer in 1..16, got {self.supersample!r}")
        if self.bit_depth not in (8, 16):
            raise ValueError(f"bit_depth must be 8 or 16, got {self.bit_depth!r}")


# ------------------------------------------------------------------------------ ray casting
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


# ------------------------------------------------------------------------------ the scene
def make_background(camera: CameraParams, rp: RenderParams, rng: np.random.Generator) -> np.ndarray:
    """The static background, float grey levels, shape (height, width)."""
    h, w = camera.height, camera.width
    base = np.full((h, w), float(rp.background_grey))
    if rp.background == "flat":
        return base
    half = 0.5 * rp.background_range
    if rp.background == "gradient":
        ang = math.radians(30.0)
        vv, uu = np.mgrid[0:h, 0:w].astype(float)
        proj = (uu - (w - 1) / 2) * math.cos(ang) + (vv - (h - 1) / 2) * math.sin(ang)
        return base + half * proj / np.abs(proj).max()
    field_ = np.zeros((h, w))
    for cell, weight in ((24, 0.75), (6, 0.25)):
        coarse = rng.standard_normal((h // cell + 3, w // cell + 3))
        up = cv2.resize(coarse, (w + 2 * cell, h + 2 * cell), interpolation=cv2.INTER_CUBIC)
        up = up[cell:cell + h, cell:cell + w]
        field_ += weight * up / max(np.abs(up).max(), 1e-9)
    return base + half * field_ / max(np.abs(field_).max(), 1e-9)


def _capsule_sdf(u: np.ndarray, v: np.ndarray, p: tuple[float, float], q: tuple[float, float],
                 r: float) -> np.ndarray:
    du, dv = q[0] - p[0], q[1] - p[1]
    t = np.clip(((u - p[0]) * du + (v - p[1]) * dv) / max(du * du + dv * dv, 1e-12), 0.0, 1.0)
    return np.hypot(u - p[0] - t * du, v - p[1] - t * dv) - r


def _hand_segments(px: float, py: float, r: float) -> list[tuple[tuple[float, float],
                                                               tuple[float, float], float]]:
    """A hand pointing left (−u): palm, four fingers, thumb and arm, as capsules (px)."""
    segs = [((px, py), (px + 0.2 * r, py), 1.0 * r),            # palm
            ((px, py), (px + 8.0 * r, py + 0.4 * r), 0.85 * r)]  # arm, off to the right
    for oy, length in ((-0.65, 1.0), (-0.22, 1.3), (0.22, 1.25), (0.62, 1.0)):
        a = (px - 0.6 * r, py + oy * r)
        segs.append((a, (a[0] - length * r, a[1] + 0.08 * oy * r), 0.2 * r))
    segs.append(((px - 0.2 * r, py + 0.8 * r), (px - 1.0 * r, py + 1.4 * r), 0.24 * r))  # thumb
    return segs


HAND_REACH = 1.9
"""How far left of the palm centre the fingertips reach, in coin image radii."""


def _draw_occluder(img: np.ndarray, palm: tuple[float, float], r: float,
                   grey: float) -> tuple[tuple[int, int, int, int], np.ndarray] | None:
    """Composite the hand onto ``img`` in place; return its box and coverage (or None)."""
    h, w = img.shape
    segs = _hand_segments(palm[0], palm[1], r)
    umin = min(min(a[0], b[0]) - rr for a, b, rr in segs)
    vmin = min(min(a[1], b[1]) - rr for a, b, rr in segs)
    vmax = max(max(a[1], b[1]) + rr for a, b, rr in segs)
    x0, y0 = max(0, math.floor(umin) - 1), max(0, math.floor(vmin) - 1)
    x1, y1 = w, min(h, math.ceil(vmax) + 2)
    if x1 <= x0 or y1 <= y0:
        return None
    vv, uu = np.mgrid[y0:y1, x0:x1].astype(float)
    sdf = np.full(uu.shape, np.inf)
    for a, b, rr in segs:
        sdf = np.minimum(sdf, _capsule_sdf(uu, vv, a, b, rr))
    cov = np.clip(0.5 - sdf, 0.0, 1.0)
    if not cov.any():
        return None
    shade = grey + 6.0 * np.tanh((vv - palm[1]) / (2.0 * r))  # a little roundness
    region = img[y0:y1, x0:x1]
    region += cov * (shade - region)
    return (x0, y0, x1, y1), cov


# ------------------------------------------------------------------------------ truth
def _ellipse_dict(e: Ellipse) -> dict[str, float]:
    return {"cx": e.cx, "cy": e.cy, "a": e.a, "b": e.b, "theta": e.theta}


def pose_truth(gamma: np.ndarray, centre_mm: np.ndarray, *, coin: Coin, camera: CameraParams,
               render: RenderParams) -> dict[str, Any]:
    """Truth of one instant (camera frame): the normal, the centre and the analytic ellipses.

    Parameters
    ----------
    gamma : numpy.ndarray, shape (3, 3)
        Body-to-camera rotation (columns e₁, e₂, e₃ = heads normal).
    centre_mm : numpy.ndarray, shape (3,)
        Coin centre, camera frame, mm (the target point is (0, 0, −distance)).

    Returns
    -------
    dict
        The per-frame truth fields that do not depend on the clip (see docs/truth-json.md):
        ``normal``, ``body_e1``, ``centre_mm``, ``centre_px``, ``cos_view``, ``rim``,
        ``rim_heads``, ``rim_tails``, ``inner``, ``inner_tails``, ``marker_uv``,
        ``visible_face``, ``in_frame``, ``visible``. Ellipses in the convention of
        docs/conventions.md §1
        (px, a ≥ b, θ ∈ [0, π) from +u toward +v).
    """
    gamma = np.asarray(gamma, dtype=float)
    c = np.asarray(centre_mm, dtype=float)
    n, e1 = gamma[:, 2], gamma[:, 0]
    rho, hh = coin.radius_mm, 0.5 * coin.thickness_mm
    pose = _make_pose(gamma, c, coin, camera)
    rim = camera.circle_ellipse(c, n, rho)
    inner = camera.circle_ellipse(c + hh * n, n, render.inner_disk_ratio * rho)
    inner_t = camera.circle_ellipse(c - hh * n, n, render.inner_disk_ratio * rho) \
        if render.tails == "painted" else None
    marker_pt = c + hh * n + render.marker_offset_ratio * rho * e1
    cos_view = float(np.dot(n, camera.toward_camera(c)))
    sin_view = math.sqrt(max(0.0, 1.0 - cos_view * cos_view))
    if abs(cos_view) < 0.02 or math.pi * rho * abs(cos_view) < 2.0 * coin.thickness_mm * sin_view:
        face = "edge"
    else:
        face = "heads" if cos_view > 0 else "tails"
    u0, v0, u1, v1 = _silhouette_bounds(pose)
    w, h = camera.width, camera.height
    in_frame = u0 >= -0.5 and v0 >= -0.5 and u1 <= w - 0.5 and v1 <= h - 0.5
    visible = u1 > -0.5 and v1 > -0.5 and u0 < w - 0.5 and v0 < h - 0.5
    return {
        "normal": n.tolist(),
        "body_e1": e1.tolist(),
        "centre_mm": c.tolist(),
        "centre_px": camera.project_ideal(c).tolist(),
        "cos_view": cos_view,
        "rim": _ellipse_dict(rim),
        "rim_heads": _ellipse_dict(pose.heads_face),
        "rim_tails": _ellipse_dict(pose.tails_face),
        "inner": _ellipse_dict(inner),
        "inner_tails": _ellipse_dict(inner_t) if inner_t is not None else None,
        "marker_uv": camera.project_ideal(marker_pt).tolist() if render.marker else None,
        "visible_face": face,
        "in_frame": bool(in_frame),
        "visible": bool(visible),
    }


def render_pose(gamma: np.ndarray, centre_mm: np.ndarray, *, coin: Coin, camera: CameraParams,
                render: RenderParams, background: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
    """One noise-free, unblurred, unquantised image of the coin in one pose.

    Parameters
    ----------
    gamma, centre_mm : see :func:`pose_truth`.
    background : numpy.ndarray or None
        Float background (height, width); None: flat ``render.background_grey``.

    Returns
    -------
    image, alpha : numpy.ndarray, shape (height, width), float
        Grey levels (8-bit scale) and the coin's coverage of each pixel in [0, 1].
    """
    gamma = np.asarray(gamma, dtype=float)
    c = np.asarray(centre_mm, dtype=float)
    img = np.full((camera.height, camera.width), float(render.background_grey)) \
        if background is None else np.array(background, dtype=float)
    alpha = np.zeros_like(img)
    pose = _make_pose(gamma, c, coin, camera)
    box = _pixel_box(_silhouette_bounds(pose), camera.width, camera.height)
    x0, y0, x1, y1 = box
    if x1 > x0 and y1 > y0:
        p, a = _render_layer(pose, box, coin, camera, render)
        img[y0:y1, x0:x1] = p + (1.0 - a) * img[y0:y1, x0:x1]
        alpha[y0:y1, x0:x1] = a
    return img, alpha


# ------------------------------------------------------------------------------ a toss
def camera_motion(toss: TossParams, camera: CameraParams) -> RigidMotion:
    """The toss's motion in the camera frame (lab turned by the roll; centres about T)."""
    return simulate(toss).rotated(camera.roll_matrix)


def leaving_toss(toss: TossParams, camera: CameraParams, *,
                 exit_fraction: float = 0.75) -> TossParams:
    """``toss`` changed so that the coin starts near the image centre and drifts right
    (along the lab's horizontal), wholly out of the frame by ``exit_fraction`` of the clip."""
    duration = max((toss.n_frames - 1) / toss.fps, 1e-9)
    scale = camera.scale_px_per_mm if not camera.perspective else camera.focal / camera.distance_mm
    reach_mm = 0.5 * camera.width / scale + 1.2 * toss.coin.radius_mm
    vx = reach_mm / (exit_fraction * duration)
    base = simulate(replace(toss, velocity_mm_s=(0.0, 0.0, 0.0)))
    apex = base.apex_mm + np.array([vx * 0.5 * duration - toss.clip_centre_s * vx, 0.0, 0.0])
    return replace(toss, velocity_mm_s=(vx, 0.0, 0.0), apex_mm=tuple(apex.tolist()))


def frames_in_view(toss: TossParams, camera: CameraParams) -> np.ndarray:
    """Per frame, whether the whole coin is inside the image (cheap: no rendering)."""
    motion = camera_motion(toss, camera)
    t = motion.clip_flight_times(toss.clip_times)
    rot, centres = motion.rotation(t), motion.centre(t) + camera.target
    out = np.empty(len(t), bool)
    w, h = camera.width, camera.height
    for k in range(len(t)):
        u0, v0, u1, v1 = _silhouette_bounds(_make_pose(rot[k], centres[k], toss.coin, camera))
        out[k] = u0 >= -0.5 and v0 >= -0.5 and u1 <= w - 0.5 and v1 <= h - 0.5
    return out


def _n_subframes(motion: RigidMotion, t: float, camera: CameraParams, rp: RenderParams,
                 centre: np.ndarray, exposure: float) -> int:
    if exposure <= 0:
        return 1
    omega = float(np.linalg.norm(motion.angular_velocity(t)))
    speed = omega * motion.coin.radius_mm + float(np.linalg.norm(motion.velocity(t)))
    disp = speed * exposure * camera.px_per_mm_at(centre)
    return int(min(64, max(2, math.ceil(disp / rp.blur_step_px))))


def _quantise(img: np.ndarray, bit_depth: int) -> np.ndarray:
    if bit_depth == 16:
        return np.clip(np.rint(img * 257.0), 0, 65535).astype(np.uint16)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _plain(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def params_from_truth(truth: dict[str, Any]) -> tuple[TossParams, CameraParams, RenderParams,
                                                      int]:
    """The (toss, camera, render, seed) that made ``truth``: ``render_toss`` of them redraws
    the same frames."""
    def tup(v: Any) -> Any:
        return tuple(v) if isinstance(v, list) else v

    c = truth["coin"]
    toss = TossParams(**{k: tup(v) for k, v in truth["toss"].items()},
                      coin=Coin(c["radius_mm"], c["thickness_mm"], c["mass_g"]))
    cam = dict(truth["camera"])
    cam.pop("camera_matrix", None)   # derived
    if cam["projection"] != "perspective":
        cam["focal_px"] = None
    camera = CameraParams(**{k: tup(v) for k, v in cam.items()})
    render = RenderParams(**{k: tup(v) for k, v in truth["render"].items()})
    return toss, camera, render, int(truth["seed"])


def _rows_pose(motion: RigidMotion, t: float, readout: float, camera: CameraParams
               ) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """Rows → the coin's rotations and centres (camera frame) at the rows' read-out times
    t + readout·v/(H − 1) (a rolling shutter, first row at the frame's time)."""
    def at_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        tr = t + readout * np.asarray(rows, float) / max(camera.height - 1, 1)
        return motion.rotation(tr), motion.centre(tr) + camera.target
    return at_rows


def coin_layer(poses: Sequence[Any], box: tuple[int, int, int, int], coin: Any,
               camera: Any, render: RenderParams, *,
               rows_pose: Callable[[int], Any] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The coin over one exposure, inside ``box`` (x0, y0, x1, y1) px: its premultiplied grey
    and its coverage (0..1), each the mean over the exposure's sub-frame ``poses``.

    Sub-frames share the anti-aliasing: with more than one, each gets fewer samples, on
    lattices shifted by the golden-ratio sequence. ``rows_pose(j)``, if given, is sub-frame
    j's pose per image row (rolling shutter).
    """
    x0, y0, x1, y1 = box
    nsub = len(poses)
    acc_p = np.zeros((y1 - y0, x1 - x0))
    acc_a = np.zeros_like(acc_p)
    nss = render.supersample if nsub == 1 else max(2, round(render.supersample / math.sqrt(nsub)))
    for j, p in enumerate(poses):
        shift = (0.0, 0.0) if nsub == 1 else ((j * 0.6180339887) % 1.0, (j * 0.7548776662) % 1.0)
        lp, la = _render_layer(p, box, coin, camera, render, supersample=nss, shift=shift,
                               rows_pose=None if rows_pose is None else rows_pose(j))
        acc_p += lp
        acc_a += la
    return acc_p / nsub, acc_a / nsub


def render_toss(toss: TossParams | None = None, camera: CameraParams | None = None,
                render: RenderParams | None = None, *,
                seed: int = 0) -> tuple[list[np.ndarray], dict[str, Any]]:
    """Render a toss: its frames and their truth (trackpy ``artificial`` style).

    Parameters
    ----------
    toss, camera, render : TossParams, CameraParams, RenderParams
        The motion and clip, the camera, the drawing (defaults: a natural toss, ψ = 1.48,
        38 rev/s, 100 frames at 600 fps, orthographic 320×240, coin ≈ 80 px across).
    seed : int
        Seed of everything random (background texture, sensor noise).

    Returns
    -------
    frames : list of numpy.ndarray
        ``toss.n_frames`` grayscale images (height, width), uint8 (uint16 if
        ``render.bit_depth == 16``).
    truth : dict
        JSON-ready: every parameter and, per frame, the clip time, the true heads normal
        (camera frame), centre, the analytic ellipses (docs/conventions.md §1), the marker's image,
        the
        face seen, in_frame and occluded. Fields: docs/truth-json.md.
    """
    toss = toss or TossParams()
    camera = camera or CameraParams()
    render = render or RenderParams()
    coin = toss.coin
    motion = camera_motion(toss, camera)
    target = camera.target
    ss_bg, ss_noise = np.random.SeedSequence(int(seed)).spawn(2)
    background = make_background(camera, render, np.random.default_rng(ss_bg))
    noise_rng = np.random.default_rng(ss_noise)
    if camera.perspective:
        zmax = float(np.max(motion.centre(motion.clip_flight_times(toss.clip_times))[:, 2]))
        if zmax + target[2] > -2.0 * coin.radius_mm:
            raise ValueError("the coin passes behind or too close to the perspective camera")
    exposure = render.blur / toss.fps
    readout = float(camera.rolling_shutter_readout_s)
    frames: list[np.ndarray] = []
    records: list[dict[str, Any]] = []
    n = toss.n_frames
    r_img = coin.radius_mm * camera.px_per_mm_at(target)
    for k, t_clip in enumerate(toss.clip_times):
        t = float(motion.clip_flight_times(t_clip))
        centre = motion.centre(t) + target
        nsub = _n_subframes(motion, t, camera, render, centre, exposure)
        times = [t] if nsub == 1 else \
            [t + exposure * ((j + 0.5) / nsub - 0.5) for j in range(nsub)]
        poses = [_make_pose(motion.rotation(tj), motion.centre(tj) + target, coin, camera)
                 for tj in times]
        bounds = np.array([_silhouette_bounds(p) for p in poses] + [
            _silhouette_bounds(_make_pose(motion.rotation(tj + dt), motion.centre(tj + dt)
                                          + target, coin, camera))
            for tj in (times[0], times[-1]) for dt in readout * np.linspace(0, 1, 9)[1:]])
        box = _pixel_box((bounds[:, 0].min(), bounds[:, 1].min(), bounds[:, 2].max(),
                          bounds[:, 3].max()), camera.width, camera.height)
        img = background.copy()
        x0, y0, x1, y1 = box
        alpha = None
        if x1 > x0 and y1 > y0:
            rows = None if not readout else \
                (lambda j, ts=times: _rows_pose(motion, ts[j], readout, camera))
            acc_p, alpha = coin_layer(poses, box, coin, camera, render, rows_pose=rows)
            img[y0:y1, x0:x1] = acc_p + (1.0 - alpha) * img[y0:y1, x0:x1]
        occluded = False
        if render.occluder and n > 1:
            progress = (k / (n - 1) - render.occluder_start) / max(render.occluder_duration, 1e-9)
            if progress > 0:
                progress = min(progress, 1.0)
                cu, cv = camera.project(centre)
                cu = min(max(cu, 0.0), camera.width - 1.0)
                cv = min(max(cv, 0.0), camera.height - 1.0)
                start_x = camera.width + HAND_REACH * r_img + 2.0
                end_x = cu + HAND_REACH * r_img
                palm = (start_x + progress * (end_x - start_x), cv - 0.2 * r_img)
                drawn = _draw_occluder(img, palm, r_img, render.occluder_grey)
                if drawn is not None and alpha is not None:
                    (hx0, hy0, hx1, hy1), cov = drawn
                    ix0, iy0, ix1, iy1 = max(x0, hx0), max(y0, hy0), min(x1, hx1), min(y1, hy1)
                    if ix1 > ix0 and iy1 > iy0:
                        a_sub = alpha[iy0 - y0:iy1 - y0, ix0 - x0:ix1 - x0]
                        c_sub = cov[iy0 - hy0:iy1 - hy0, ix0 - hx0:ix1 - hx0]
                        occluded = bool(np.any((a_sub > 0) & (c_sub > 0)))
        if render.noise_sigma > 0:
            img += render.noise_sigma * noise_rng.standard_normal(img.shape)
        frames.append(_quantise(img, render.bit_depth))
        rec = {"frame": k, "t": float(t_clip), "t_flight": t}
        rec.update(pose_truth(motion.rotation(t), centre, coin=coin, camera=camera,
                              render=render))
        rec["alpha"] = float(motion.alpha(t))
        rec["occluded"] = occluded
        rec["n_subframes"] = nsub
        records.append(rec)
    truth = _plain({
        "format": TRUTH_FORMAT,
        "version": TRUTH_VERSION,
        "seed": int(seed),
        "fps": float(toss.fps),
        "n_frames": int(n),
        "width": int(camera.width),
        "height": int(camera.height),
        "coin": {"radius_mm": coin.radius_mm, "thickness_mm": coin.thickness_mm,
                 "mass_g": coin.mass_g, "i1_kg_m2": coin.i1, "i3_kg_m2": coin.i3,
                 "inertia_factor": coin.inertia_factor},
        "motion": {
            "psi": motion.psi,
            "psi_folded": min(motion.psi, math.pi - motion.psi),
            "phi": motion.phi,
            "m_hat": motion.m_hat,
            "up": motion.up,
            "omega_n_rad_s": motion.omega_n,
            "omega_n_rev_s": motion.omega_n / (2.0 * math.pi),
            "omega_pr_rad_s": motion.omega_pr,
            "berry_phase_per_rev": -2.0 * math.pi * coin.inertia_factor * math.cos(motion.psi),
            "gravity_mm_s2": G_MM_S2,
            "t_apex": motion.t_apex,
            "clip_start": motion.clip_start,
            "apex_mm": motion.apex_mm + target,
            "velocity_mm_s": motion.velocity_mm_s,
        },
        "toss": {k: v for k, v in asdict(toss).items() if k != "coin"},
        "camera": camera.to_dict(),
        "render": asdict(render),
        "frames": records,
    })
    return frames, truth
