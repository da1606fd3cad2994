"""The static camera's background, modelled from the clip itself; the coin is what is not it.

A coin is tossed in front of a camera that does not move, so every pixel shows the same
backdrop in many frames. :func:`estimate_background` takes, per pixel, the ⌈K/3⌉-th
brightest value of a subsample of K frames spread over the clip (``background_frames``,
default 12: the cost does not grow with the clip; the dark coin may cover a pixel in up to
two thirds of them), each frame first divided by its global gain (flicker, auto
exposure: the median of frame / background over a sparse grid of pixels).
:meth:`BackgroundModel.flatten` then divides a frame by its gain and the background and
scales it back to the background's median grey: the backdrop becomes flat, whatever its
texture, vignetting, uneven light or clutter, and the dark coin stays dark (its shadow stays
a mild darkening of the flat level). The measure stage finds the coin and its rim in the
flattened image; the painted disk and the marker, inside the coin, are read in the frame
itself.

:func:`choose_segmentation` decides, per clip, between this model and the plain threshold of
the frame (:mod:`coinvision.measure.frame`): it scores both on the subsample (frames in which
a solid, elliptical coin outline is found, not at the same place as in another of them: a
dark round object of the backdrop stays put). The threshold is kept where it finds the coin
in every sample frame; otherwise the model is taken where it finds the coin in at least as
many. Where the frames differ from the median over more than ``background_max_changed`` of
the image (a moving or shaking camera, a cut) the model is not used, with a warning (a
camera panning over a mostly uniform scene changes few pixels and is not detected; there
the threshold suits). Nor is it where the coin stays put over most of the clip (the background
is then the coin, and the model finds fewer coins).

Pure numerics (no I/O); frames are read through the sequence passed in.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from coinvision.jit import kernel
from coinvision.measure.config import MeasureConfig

#: Spacing of the grid of pixels that measures a frame's global gain, px.
_GAIN_STEP = 8


@dataclass(frozen=True, eq=False)
class BackgroundModel:
    """A static background and what flattens a frame against it.

    Attributes
    ----------
    image : numpy.ndarray, float32 (height, width)
        The background, grey levels on the 8-bit scale (the ⌈K/3⌉-th brightest of the
        K gain-corrected sample frames).
    level : float
        The flattened background's grey (the background's median).
    frames : tuple of int
        The clip's frames the model was estimated from.
    """

    image: np.ndarray
    level: float
    frames: tuple[int, ...]

    def __post_init__(self) -> None:
        b = np.maximum(self.image, 1.0).astype(np.float32)
        object.__setattr__(self, "_inv", (np.float32(self.level) / b).astype(np.float32))
        grid = b[_GAIN_STEP // 2::_GAIN_STEP, _GAIN_STEP // 2::_GAIN_STEP]
        object.__setattr__(self, "_grid_inv",
                           np.ascontiguousarray((1.0 / grid).astype(np.float32)))

    def unseen(self, fraction: float) -> np.ndarray:
        """uint8 mask (the frames' shape), 255 where the background is darker than
        ``fraction`` of its level: backdrop as dark as the coin's black (a dark object on a
        desk), in front of which the coin's edge cannot be seen (computed once per
        fraction)."""
        cache: dict[float, np.ndarray] = self.__dict__.setdefault("_unseen", {})
        m = cache.get(fraction)
        if m is None:
            m = np.where(self.image < fraction * self.level, 255, 0).astype(np.uint8)
            cache[fraction] = m
        return m

    def unseen_near(self, fraction: float, radius: int) -> np.ndarray | None:
        """:meth:`unseen` dilated by the disk of ``radius`` px (OpenCV's elliptical
        structuring element): 255 within ``radius`` px of backdrop darker than ``fraction``
        of its level; None where there is no such backdrop (computed once per fraction and
        radius). At a pixel it is what the dilation of any crop holding the pixel's
        neighbourhood of ``radius`` gives (the dilation reads no further, and outside the
        frame nothing)."""
        cache: dict[tuple[float, int], np.ndarray | None] = \
            self.__dict__.setdefault("_unseen_near", {})
        key = (fraction, radius)
        if key not in cache:
            m = self.unseen(fraction)
            cache[key] = cv2.dilate(m, cv2.getStructuringElement(
                cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))) \
                if cv2.countNonZero(m) else None
        return cache[key]

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) of the frames it models."""
        return self.image.shape  # type: ignore[return-value]

    def gain(self, grey: np.ndarray) -> float:
        """A frame's global gain against the background: the median of frame / background
        over a grid of pixels every 8 px (the coin covers too few of them to move it), at
        least 10⁻³ (:func:`_grid_gain`)."""
        grey = self._checked(grey)
        work = np.empty(self._grid_inv.size, np.float32)
        return float(_grid_gain(grey, self._grid_inv, _GAIN_STEP, work))

    def flatten(self, grey: np.ndarray, *, window: tuple[int, int, int, int] | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """The frame flattened against the background: (8-bit image, float32 image).

        level · frame / (gain · background): the background maps to ``level``, the coin to
        its own grey in proportion to the light behind it. With ``window`` (u0, v0, u1, v1),
        px, only that part of the images is computed (the rest is left undefined: the
        caller reads only inside it); the gain is still the whole frame's. One compiled
        pass (:func:`_flatten_into`): the gain, then per pixel the float32 image
        (s·frame)·(level/background) with s = 1/gain in float32 (OpenCV's
        ``multiply(frame, level/background, scale=1/gain)`` on frames up to ≈ 10⁵ px) and
        the 8-bit image, its absolute value rounded half to even and saturated at 255
        (OpenCV's ``convertScaleAbs``).
        """
        grey = self._checked(grey)
        h, w = grey.shape
        u0, v0, u1, v1 = window if window is not None else (0, 0, w, h)
        g8 = np.empty((h, w), np.uint8)
        flat = np.empty((h, w), np.float32)
        work = np.empty(self._grid_inv.size, np.float32)
        _flatten_into(grey, self._inv, self._grid_inv, _GAIN_STEP, max(u0, 0), max(v0, 0),
                      min(u1, w), min(v1, h), g8, flat, work)
        return g8, flat

    def _checked(self, grey: np.ndarray) -> np.ndarray:
        """``grey`` as a C-contiguous uint8 or float32 image of the model's shape."""
        grey = np.asarray(grey)
        if grey.shape != self.image.shape:
            raise ValueError(f"frame of shape {grey.shape} against a background of shape "
                             f"{self.image.shape}")
        if grey.dtype == np.uint8:
            return np.ascontiguousarray(grey)
        return np.ascontiguousarray(grey, dtype=np.float32)


@kernel
def _grid_gain(grey: np.ndarray, grid_inv: np.ndarray, step: int, work: np.ndarray) -> float:
    """The median of frame · (1/background) over the grid grey[step//2::step,
    step//2::step] (``grid_inv``: the background's reciprocal there, float32), at least
    10⁻³; ``work`` (float32, grid_inv.size) is scratch. Each ratio is one float32 product
    and the median is exact (:func:`numpy.median`'s, to the bit: the middle order statistic,
    or for an even count the float32 mean of the two middle ones); NaN for an empty grid."""
    gh, gw = grid_inv.shape
    n = gh * gw
    if n == 0:
        return np.nan
    o = step // 2
    k = 0
    for i in range(gh):
        for j in range(gw):
            work[k] = np.float32(grey[o + i * step, o + j * step]) * grid_inv[i, j]
            k += 1
    # quickselect of the h-th smallest (Hoare's partition about a median of three): after
    # it work[:h] <= work[h] <= work[h + 1:]
    h = n // 2
    lo, hi = 0, n - 1
    while lo < hi:
        a, b, c = work[lo], work[(lo + hi) // 2], work[hi]
        if a > b:
            a, b = b, a
        if b > c:
            b = c
            if a > b:
                b = a
        i, j = lo, hi
        while i <= j:
            while work[i] < b:
                i += 1
            while work[j] > b:
                j -= 1
            if i <= j:
                t = work[i]
                work[i] = work[j]
                work[j] = t
                i += 1
                j -= 1
        if h <= j:
            hi = j
        elif h >= i:
            lo = i
        else:
            break
    med = work[h]
    if n % 2 == 0:
        m = work[0]
        for q in range(1, h):
            if work[q] > m:
                m = work[q]
        med = (m + med) / np.float32(2.0)
    g = np.float64(med)
    return 1e-3 if 1e-3 > g else g


@kernel
def _flatten_into(grey: np.ndarray, inv: np.ndarray, grid_inv: np.ndarray, step: int,
                  u0: int, v0: int, u1: int, v1: int, out8: np.ndarray, outf: np.ndarray,
                  work: np.ndarray) -> float:
    """:meth:`BackgroundModel.flatten` of rows v0..v1−1, columns u0..u1−1 into ``outf``
    (float32) and ``out8`` (uint8); returns the gain (:func:`_grid_gain`; NaN for a frame
    too small for the grid: the images are then NaN and 0)."""
    gain = _grid_gain(grey, grid_inv, step, work)
    if not gain == gain:        # no grid (a frame under step/2 + 1 px): nothing to divide by
        for v in range(v0, v1):
            outf[v, u0:u1] = np.nan
            out8[v, u0:u1] = 0
        return gain
    s = np.float32(1.0 / gain)
    for v in range(v0, v1):
        # the row's part as 1-D views, indexed from 0 (the loop then vectorises)
        g, iv, f, b = grey[v, u0:u1], inv[v, u0:u1], outf[v, u0:u1], out8[v, u0:u1]
        for u in range(g.size):
            x = (s * np.float32(g[u])) * iv[u]
            f[u] = x
            y = min(abs(x), np.float32(255.0))
            # round half to even: adding and subtracting 1.5·2²³ leaves the nearest integer
            b[u] = np.int32((y + np.float32(12582912.0)) - np.float32(12582912.0))
    return gain


#: The background must be seen at a pixel in at least this fraction of the sample frames
#: (:func:`estimate_background`): the dark coin may cover it in all the others.
_BRIGHT_FRACTION = 1.0 / 3.0


def bright_rank(k: int) -> int:
    """How many of ``k`` samples are at least as bright as the background's (the
    ``bright_rank(k)``-th brightest is taken): ⌈k/3⌉, at least 1."""
    return max(1, math.ceil(k * _BRIGHT_FRACTION - 1e-9))


def _bright_stack(stack: list[np.ndarray]) -> np.ndarray:
    """Per-pixel ``bright_rank(K)``-th brightest of K equally shaped uint8 images: r = ⌈K/3⌉
    bubble passes with OpenCV's min/max, each carrying the brightest of the rest to the
    top (K·r − r(r+1)/2 compare-exchanges instead of a full sort's K(K−1)/2; the last pass
    keeps only its maxima)."""
    a = list(stack)            # cv2.min/max return new images: the inputs are kept
    k, r = len(a), bright_rank(len(a))
    for p in range(r):
        top = k - 1 - p          # this pass's brightest ends here
        for i in range(top):
            hi = cv2.max(a[i], a[i + 1])
            if p < r - 1:
                a[i] = cv2.min(a[i], a[i + 1])
            a[i + 1] = hi
    return a[k - r].astype(np.float32)


def _grey_median(bg: np.ndarray) -> float:
    """``numpy.median`` of an image of whole grey levels 0..255 (a float32 background from
    :func:`_bright_stack`), to the bit, from its histogram: the middle one, or the mean of
    the two middle ones (whole numbers: their mean is exact)."""
    g8 = bg.astype(np.uint8)
    if bg.size == 0 or not np.array_equal(g8, bg):    # not whole grey levels 0..255
        return float(np.median(bg))
    counts = np.cumsum(cv2.calcHist([g8], [0], None, [256], [0, 256]).ravel().astype(np.int64))
    n = int(counts[-1])
    h = n // 2
    hi = int(np.searchsorted(counts, h, side="right"))     # the h-th smallest (from 0)
    if n % 2:
        return float(hi)
    lo = int(np.searchsorted(counts, h - 1, side="right"))
    return 0.5 * (lo + hi)


def sample_indices(n: int, k: int) -> list[int]:
    """``k`` frame indices spread evenly over a clip of ``n`` frames (all if n ≤ k)."""
    if n <= k:
        return list(range(n))
    return sorted({round(float(x)) for x in np.linspace(0, n - 1, k)})


def estimate_background(images: Sequence[np.ndarray], frames: Sequence[int]
                        ) -> BackgroundModel:
    """The background of 8-bit grey frames after a global gain: per pixel, the
    ``bright_rank(K)``-th brightest (⌈K/3⌉-th) of the K frames.

    The coin is darker than what is behind it, so this is the backdrop wherever the backdrop
    is seen in at least a third of the frames: a large coin that moves little may cover a
    pixel in up to two thirds of them (the median, right only below a half, would then be
    the coin and the model would find no coin). The coin's bright parts (the painted disk, a
    highlight) must cover a pixel in fewer than a third. Two passes: the raw frames, each
    frame's gain against their background, then the frames divided by their gains.
    """
    bg = _bright_stack(list(images))
    model = BackgroundModel(bg, _grey_median(bg), tuple(frames))
    gains = [model.gain(im) for im in images]
    if max(gains) - min(gains) > 0.01:
        scaled = [cv2.convertScaleAbs(im, alpha=1.0 / g) for im, g in zip(images, gains)]
        bg = _bright_stack(scaled)
        model = BackgroundModel(bg, _grey_median(bg), tuple(frames))
    return model


def changed_fraction(model: BackgroundModel, g8: np.ndarray, *, rel: float = 0.12,
                     abs_min: float = 10.0) -> float:
    """Fraction of the gain grid's pixels where the frame differs from the background by more
    than ``rel`` of it and ``abs_min`` grey levels (a coin covers a few percent)."""
    return changed_fractions(model, [g8], rel=rel, abs_min=abs_min)[0]


def changed_fractions(model: BackgroundModel, images: Sequence[np.ndarray], *,
                      rel: float = 0.12, abs_min: float = 10.0) -> list[float]:
    """:func:`changed_fraction` of each of the 8-bit ``images``, in one pass over their
    gain grids (each against the background times its own gain, in float32)."""
    s = _GAIN_STEP
    if not images:
        return []
    g = np.stack([im[s // 2::s, s // 2::s] for im in images]).astype(np.float32)
    gains = np.array([model.gain(im) for im in images], np.float32)
    b = model.image[s // 2::s, s // 2::s][None, :, :] * gains[:, None, None]
    d = np.abs(g - b)
    hit = (d > np.float32(rel) * b) & (d > np.float32(abs_min))
    n = hit.shape[1] * hit.shape[2]
    return [float(k) / n for k in np.count_nonzero(hit, axis=(1, 2)).tolist()]


@dataclass(frozen=True)
class SegmentationChoice:
    """How a clip's coin is segmented (summary.json ``segmentation``).

    Attributes
    ----------
    method : {"background", "threshold"}
    model : BackgroundModel or None
        The background model, where it is used.
    reason : str
        Why (one line).
    scores : dict
        Of the subsample's frames, how many gave a solid elliptical coin outline (not at the
        same place as in another sample frame) with each method (``threshold``,
        ``background``), the sample's size (``frames``) and the median
        fraction of the image that differs from the background (``changed``).
    warning : str or None
        A warning to report (a moving camera), else None.
    """

    method: str
    model: BackgroundModel | None
    reason: str
    scores: dict[str, Any]
    warning: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """summary.json's ``segmentation``: method, reason, scores, sample frames."""
        return {"method": self.method, "reason": self.reason, **self.scores,
                "sample": list(self.model.frames) if self.model is not None else None}


def _good_outline(g8: np.ndarray, cfg: MeasureConfig, cap: int | None = None
                  ) -> tuple[float, float, float, float] | None:
    """(centre u, v, semi-axes a, b), px, of a solid coin outline found by Otsu's threshold
    (at most ``cap``), elliptical within 1 px RMS (under a cap, more for a thick coin seen
    large), or None."""
    from coinvision.measure.coin import _find_coin
    from coinvision.measure.levels import _levels

    thr, dark, light = _levels(g8)
    if light - dark < cfg.min_contrast:
        return None
    if cap is not None:
        thr = min(thr, cap)
    cnt, flag, _ = _find_coin(g8, cfg, thr)
    if cnt is None or flag or len(cnt) < 12:
        return None
    pts = cnt[:, 0, :].astype(np.float32)
    try:
        (cx, cy), (d1, d2), ang = cv2.fitEllipseDirect(pts)
    except cv2.error:
        return None
    a, b = 0.5 * max(d1, d2), 0.5 * min(d1, d2)
    if not (a > 0 and b > 0):
        return None
    # distance of the outline's points from the ellipse, to first order: the algebraic
    # residual of the normalised equation times b/2 (exact on the axes, enough as a test)
    t = math.radians(ang if d1 >= d2 else ang + 90.0)
    c, s = math.cos(t), math.sin(t)
    du, dv = pts[:, 0] - cx, pts[:, 1] - cy
    x, y = (c * du + s * dv) / a, (-s * du + c * dv) / b
    r = np.sqrt(x * x + y * y) - 1.0
    # under a cap the coin's grey rim band is partly cut away: the outline is the dark face
    # and part of the band, off an ellipse by up to ≈ h/4 RMS (h = the thickness in px,
    # h/ρ·a), so the tolerance there is 0.3 h on large coins (2.5 px at a = 60 px), 1 px on
    # small ones; without a cap (the plain threshold's own test) 1 px
    tol = max(1.0, 0.3 * cfg.coin_thickness_ratio * a) if cap is not None else 1.0
    return (cx, cy, a, b) if float(np.sqrt(np.mean((r * b) ** 2))) < tol else None


def _moving_count(outlines: list[tuple[float, float, float, float] | None]) -> int:
    """Sample frames with a good outline unlike every other sample frame's (another centre
    within 2 px and semi-axes within 1 px): a dark round object of the backdrop stays put
    and keeps its shape, the tossed coin moves or turns."""
    pts = [c for c in outlines if c is not None]
    n = 0
    for i, c in enumerate(pts):
        if not any(j != i and math.hypot(c[0] - q[0], c[1] - q[1]) < 2.0
                   and abs(c[2] - q[2]) < 1.0 and abs(c[3] - q[3]) < 1.0
                   for j, q in enumerate(pts)):
            n += 1
    return n


def choose_segmentation(frames: Any, cfg: MeasureConfig) -> SegmentationChoice:
    """Background model or threshold for this clip (module docstring).

    Parameters
    ----------
    frames : FrameSequence-like
        ``len(frames)`` and ``frames[i].image`` (a grey or colour array, or None).
    cfg : MeasureConfig
        ``background`` ("auto", "model", "off") and ``background_frames``.
    """
    from coinvision.measure.levels import _grey

    if cfg.background == "off":
        return SegmentationChoice("threshold", None, "background model off (pipeline)", {})
    try:
        n = len(frames)
    except TypeError:
        return SegmentationChoice("threshold", None, "frames not indexable", {})
    idx = sample_indices(n, cfg.background_frames)
    images: list[np.ndarray] = []
    used: list[int] = []
    for i in idx:
        fr = frames[i]
        img = fr.image
        if img is None:
            continue
        g8 = _grey(img, getattr(fr, "bit_depth", None))[0]  # the scale measure_frames uses
        if images and g8.shape != images[0].shape:
            continue
        images.append(g8)
        used.append(i)
    if len(images) < 5:
        return SegmentationChoice("threshold", None,
                                  f"too few frames ({len(images)}) for a background model", {})
    model = estimate_background(images, used)
    changed = float(np.median(changed_fractions(model, images)))
    scores: dict[str, Any] = {"frames": len(images), "changed": round(changed, 4)}
    if changed > cfg.background_max_changed:
        w = (f"the background changes over {100 * changed:.0f}% of the image between frames "
             "(a moving camera?): the coin is segmented by threshold")
        return SegmentationChoice("threshold", None, w, scores, warning=w)
    good_t = _moving_count([_good_outline(g, cfg) for g in images])
    scores["threshold"] = good_t
    if cfg.background == "auto" and good_t == len(images):
        return SegmentationChoice("threshold", None,
                                  "threshold finds the coin in every sample frame", scores)

    cap = int(0.5 * model.level)
    good_b = _moving_count([_good_outline(model.flatten(g)[0], cfg, cap) for g in images])
    scores["background"] = good_b
    if cfg.background == "model" or (good_b > 0 and good_b >= good_t):
        return SegmentationChoice("background", model,
                                  f"background model finds the coin in {good_b} of "
                                  f"{len(images)} sample frames, threshold in {good_t}",
                                  scores)
    return SegmentationChoice("threshold", None,
                              f"threshold finds the coin in {good_t} of {len(images)} sample "
                              f"frames, the background model in {good_b}", scores)
