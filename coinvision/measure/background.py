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
        object.__setattr__(self, "_grid_inv", (1.0 / grid).astype(np.float32))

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

    @property
    def shape(self) -> tuple[int, int]:
        """(height, width) of the frames it models."""
        return self.image.shape  # type: ignore[return-value]

    def gain(self, grey: np.ndarray) -> float:
        """A frame's global gain against the background: the median of frame / background
        over a grid of pixels every 8 px (the coin covers too few of them to move it)."""
        g = grey[_GAIN_STEP // 2::_GAIN_STEP, _GAIN_STEP // 2::_GAIN_STEP]
        r = (g.astype(np.float32) * self._grid_inv).ravel()
        return max(_median(r), 1e-3)

    def flatten(self, grey: np.ndarray, *, window: tuple[int, int, int, int] | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """The frame flattened against the background: (8-bit image, float32 image).

        level · frame / (gain · background): the background maps to ``level``, the coin to
        its own grey in proportion to the light behind it. With ``window`` (u0, v0, u1, v1),
        px, only that part of the images is computed (the rest is left undefined: the
        caller reads only inside it); the gain is still the whole frame's.
        """
        scale = 1.0 / self.gain(grey)
        if window is None:
            flat = self._divide(grey, self._inv, scale)
            return cv2.convertScaleAbs(flat), flat
        u0, v0, u1, v1 = window
        flat = np.empty(grey.shape, np.float32)
        g8 = np.empty(grey.shape, np.uint8)
        part = self._divide(grey[v0:v1, u0:u1], self._inv[v0:v1, u0:u1], scale)
        flat[v0:v1, u0:u1] = part
        g8[v0:v1, u0:u1] = cv2.convertScaleAbs(part)
        return g8, flat

    @staticmethod
    def _divide(grey: np.ndarray, inv: np.ndarray, scale: float) -> np.ndarray:
        """grey · inv · scale as float32 (an 8-bit frame converted on the fly)."""
        if grey.dtype == np.float32:
            return cv2.multiply(grey, inv, scale=scale)
        if grey.dtype == np.uint8:
            return cv2.multiply(grey, inv, scale=scale, dtype=cv2.CV_32F)
        return cv2.multiply(grey.astype(np.float32), inv, scale=scale)


def _median(r: np.ndarray) -> float:
    """``numpy.median`` of a 1-D float array, to the bit (the mean of the two middle values
    in the array's own precision for an even count), without its wrapper's cost."""
    n = r.size
    if n == 0:
        return float("nan")
    h = n // 2
    if n % 2:
        return float(np.partition(r, h)[h])
    p = np.partition(r, (h - 1, h))
    return float((p[h - 1] + p[h]) / p.dtype.type(2))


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
    model = BackgroundModel(bg, float(np.median(bg)), tuple(frames))
    gains = [model.gain(im) for im in images]
    if max(gains) - min(gains) > 0.01:
        scaled = [cv2.convertScaleAbs(im, alpha=1.0 / g) for im, g in zip(images, gains)]
        bg = _bright_stack(scaled)
        model = BackgroundModel(bg, float(np.median(bg)), tuple(frames))
    return model


def changed_fraction(model: BackgroundModel, g8: np.ndarray, *, rel: float = 0.12,
                     abs_min: float = 10.0) -> float:
    """Fraction of the gain grid's pixels where the frame differs from the background by more
    than ``rel`` of it and ``abs_min`` grey levels (a coin covers a few percent)."""
    s = _GAIN_STEP
    g = g8[s // 2::s, s // 2::s].astype(np.float32)
    b = model.image[s // 2::s, s // 2::s] * model.gain(g8)
    d = np.abs(g - b)
    return float(np.mean((d > rel * b) & (d > abs_min)))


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
    changed = float(np.median([changed_fraction(model, g) for g in images]))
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
