"""Per-frame measurement: find the coin, its rim and painted inner disk as ellipses, the marker.

The pipeline for one grey image (all pure; no I/O):

1. **Threshold** the whole frame (global Otsu, or a local-mean adaptive threshold) into dark
   and light; the coin is black on a lighter background. With a background model of the
   static camera (:mod:`coinvision.measure.background`), the frame flattened against it
   (the backdrop's texture, clutter and uneven light divided out) is thresholded instead,
   and the rim's edges are found in it; steps 4–5 read the frame itself. With a tracking
   hint, a crop around the coin's predicted place at the crop's own Otsu level first
   (:func:`coinvision.measure.coin._find_coin_near`).
2. **Find the coin** among the dark components' outer outlines: not smaller than
   ``min_area_px``, not larger than ``max_area_fraction`` of the frame (background), not cut by
   the border (→ ``touches_border``), convex enough (solidity, → ``occluded_or_poor_fit``),
   darker than its surround by ``min_contrast`` (else ``no_coin``).
3. **Rim**: the outline's pixel points, moved along the normals of a first ellipse fit to the
   half-level crossing between the grey just inside (the coin's black, or the shaded rim
   band) and the local background level (sub-pixel, :mod:`coinvision.measure.subpixel`);
   fitted with OpenCV's direct fit; the thick coin's mid-plane ellipse; residual test (RMS,
   largest distance).
4. **Inner disk**: inside the coin's mask, white pixels above black + ``inner_level``·(white −
   black); the largest component, if big enough; its edge refined between the global white
   and black levels; fitted and tested likewise (a failure drops the disk: ``inner_missing``).
5. **Marker**: the mid-grey blob of the black annulus (edge bands excluded) that has the painted
   marker's size and round shape at its place on the face (not the rim band's crescent); its
   centroid weighted by grey level above black (sub-pixel).

6. **The fits' errors**: every fit's rms and covariance (exact orthogonal distances) and,
   with ``fit_method="refined"``, the refinement of the fit that carries the normal, for many
   frames at once (:func:`_apply_refinements`, :mod:`coinvision.geometry.ellipse_batch`).

Everything after step 1 works on a small region of interest around the coin. The steps live
in their own modules: grey levels :mod:`~coinvision.measure.levels`, finding the coin
:mod:`~coinvision.measure.coin`, the rim and its mid-plane :mod:`~coinvision.measure.rim`
(on the compiled sub-pixel kernels of :mod:`~coinvision.measure.subpixel`), the inner disk
:mod:`~coinvision.measure.inner`, the marker :mod:`~coinvision.measure.marker`; this module
runs them for a frame (:func:`measure_frame`) and, tracking the coin, for a clip
(:func:`measure_frames`). Ellipses follow
docs/conventions.md §1: (u, v) px, origin at the top-left pixel's centre, a ≥ b, θ ∈ [0, π) from +u
toward
+v.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Iterable, Sequence
from typing import Any, NamedTuple

import cv2
import numpy as np

from coinvision.geometry.ellipse import Ellipse, EllipseFit, FitFailure
from coinvision.geometry.ellipse_batch import complete_fits
from coinvision.measure.background import BackgroundModel
from coinvision.measure.coin import (
    _disk,
    _find_coin,
    _find_coin_either_sign,
    _find_coin_near,
    _find_coin_unseen,
    hint_crop,
    unseen_reach_px,
)
from coinvision.measure.config import DEFAULT_CONFIG, MeasureConfig
from coinvision.measure.inner import _inner_method, _measure_inner
from coinvision.measure.levels import _class_means, _grey, _levels, _masked_hist, _mode
from coinvision.measure.marker import _measure_marker
from coinvision.measure.rim import (
    _first_ellipse,
    _inliers,
    _median,
    _midplane_ellipse,
    _refine,
    _refine_local_inside,
    _residual_check_ellipse,
    midplane_points,
)
from coinvision.measure.types import REJECTING_FLAGS, FrameMeasurement

__all__ = ["PointMap", "measure_frame", "measure_frames", "midplane_points"]

logger = logging.getLogger(__name__)


def _shift_ellipse(e: Ellipse, du: float, dv: float) -> Ellipse:
    return Ellipse(e.cx + du, e.cy + dv, e.a, e.b, e.theta)

def _shift(f: EllipseFit, du: float, dv: float, cov_scale: float = 1.0) -> EllipseFit:
    cov = f.cov if cov_scale == 1.0 else f.cov * (cov_scale * cov_scale)
    return EllipseFit(_shift_ellipse(f.ellipse, du, dv), f.rms, cov, f.n_points, f.method)

def measure_frame(image: np.ndarray | None, config: MeasureConfig = DEFAULT_CONFIG, *,
                  frame: int = 0, t: float = 0.0, hint: Ellipse | None = None,
                  bit_depth: int | None = None,
                  background: BackgroundModel | None = None) -> FrameMeasurement:
    """Measure the coin in one grey frame.

    Parameters
    ----------
    image : numpy.ndarray or None
        Grey (or BGR) image, rows = v, columns = u (docs/conventions.md §1); ``uint8``, ``uint16``
        (scaled
        by its real range: ``bit_depth``, or the smallest of 10, 12, 14, 16 bits holding its
        maximum) or float (0–255; 0–1 if its maximum is ≤ 1). None: an unreadable frame.
    config : MeasureConfig
        Tuning parameters.
    frame, t : int, float
        Frame index and time (s), copied into the result.
    hint : Ellipse, optional
        Where the coin is expected (e.g. its rim in the previous frame, moved on by its
        velocity; image px, docs/conventions.md §1). The coin is looked for in a crop around it
        first, and
        in the whole frame if it is not found whole there. The result is the same as without
        a hint, except that among several plausible dark objects the one at the hint is
        taken rather than the largest.
    bit_depth : int, optional
        Significant bits of a ``uint16`` image (12 for a 12-bit camera); None: inferred from
        the image's maximum.
    background : BackgroundModel, optional
        The static camera's background (:mod:`coinvision.measure.background`): the coin and
        its rim are then found in the frame flattened against it (textured, cluttered or
        unevenly lit backdrops); the painted disk and the marker in the frame itself.

    Returns
    -------
    FrameMeasurement
        ``rim`` and ``inner`` ellipse fits (docs/conventions.md §1: px, a ≥ b, θ ∈ [0, π) from +u
        toward
        +v) or None, ``marker_uv`` (px) or None, ``heads_visible``, ``flags`` and ``reason``.
        A frame with a rejecting flag (no_coin, touches_border, occluded_or_poor_fit,
        unreadable) has no rim and no inner fit.
    """
    m, jobs, _ = _measure(image, config, frame, t, hint, bit_depth, background)
    return _apply_refinements([(m, jobs)])[0]

class _Job(NamedTuple):
    """A fit to finish before a frame's measurement is complete (:func:`_apply_refinements`).

    ``name`` is the FrameMeasurement field; ``points`` and ``ellipse`` (OpenCV's ``method``
    fit of them) are in ROI coordinates, whose origin is (x0, y0) in the frame. The fit's
    covariance is multiplied by ``cov_scale``² (a rim seen over a short arc,
    ``MeasureConfig.unseen_se_factor``).
    """

    name: str
    points: np.ndarray
    ellipse: Ellipse
    method: str
    refine: bool
    x0: float
    y0: float
    cov_scale: float = 1.0

def _measure(image: np.ndarray | None, cfg: MeasureConfig, frame: int, t: float,
             hint: Ellipse | None, bit_depth: int | None = None,
             background: BackgroundModel | None = None, size: float | None = None
             ) -> tuple[FrameMeasurement, list[_Job], Ellipse | None]:
    """:func:`_measure_once`; against a background model, a frame rejected as a poor fit is
    measured again with the coin's black looked for below half the flattened backdrop's level
    (a cast shadow darkens the backdrop by up to about half, and at Otsu's level it can join
    the coin's outline). Only where that second pass is not rejected does it replace the
    first (it sits the pixel outline deeper inside the edge, which the sub-pixel pass
    mostly but not wholly undoes: ~0.05 px). Where that is rejected too, a third pass grows
    the first outline over the coin's rim band (:func:`_grow`), kept where it is neither
    rejected nor edge-on (without a background model, where the threshold's outline is
    rejected, only this pass is made, into the pixels below ``_GROW_LEVEL`` of the crop's
    or frame's light class: a brick wall's bricks differ by up to a third, so the band in
    front of them falls on either side of Otsu's level there too); and a fourth takes the
    coin's outline through the backdrop too dark to see its edge in front of (``unseen_level``,
    :func:`~coinvision.measure.coin._find_coin_unseen`) and fits only the edge points clear
    of it, kept where they cover ``unseen_min_arc`` of the silhouette, its semi-major axis
    is within ``unseen_max_size_change`` of ``size`` (px: the tracked coin's face radius
    in the image; None: unknown, the pass is not kept) and it is neither rejected nor
    edge-on, then once more so with ``clutter_level``. A frame kept whole whose rim's edge
    points run along such backdrop (``unseen_touch`` of them, :func:`_touch_fraction`)
    is measured by the fourth pass too, which replaces it where it is kept. Last, a frame
    still rejected (or with no dark outline at all, ``no_coin``) with a tracked size is read
    in either sign (``either_sign``: in front of clutter as dark as its face the coin's lit
    band is brighter than the backdrop, :func:`~coinvision.measure.coin.
    _find_coin_either_sign`, :func:`_band_side_points`), kept where its outline runs along
    such clutter, its arc, size and residual tests pass and it is not edge-on (its fits'
    errors widened by ``either_sign_se_factor``)."""
    got = _measure_passes(image, cfg, frame, t, hint, bit_depth, background, size)
    if background is not None and cfg.unseen_touch > 0 and cfg.unseen_level > 0 \
            and size is not None and not got[0].flags & (REJECTING_FLAGS | {"edge_on"}) \
            and not got[0].reason.startswith((_PARTIAL, _EITHER)) \
            and _touch_fraction(got[1], background, cfg) \
            >= cfg.unseen_touch:
        # a whole outline that runs along backdrop as dark as the coin: its edge points
        # there are the object's or a blend, and only those clear of it are fitted
        hidden = _measure_once(image, cfg, frame, t, hint, bit_depth, background,
                               unseen=cfg.unseen_level, size=size)
        if _retry_kept(hidden[0]):
            return hidden
    return got


def _measure_passes(image: np.ndarray | None, cfg: MeasureConfig, frame: int, t: float,
                    hint: Ellipse | None, bit_depth: int | None,
                    background: BackgroundModel | None, size: float | None
                    ) -> tuple[FrameMeasurement, list[_Job], Ellipse | None]:
    """:func:`_measure`'s passes up to the first kept one (its docstring), before the check
    of a whole outline along unseen backdrop (``unseen_touch``)."""
    out = _measure_once(image, cfg, frame, t, hint, bit_depth, background)
    if background is None and "occluded_or_poor_fit" in out[0].flags \
            and out[0].outline is not None:
        # the threshold's outline on a textured wall: grown over the band as below
        grown = _measure_once(image, cfg, frame, t, hint, bit_depth, None, grow=0.0)
        return grown if _retry_kept(grown[0]) else out
    if background is not None and "occluded_or_poor_fit" in out[0].flags:
        again = _measure_once(image, cfg, frame, t, hint, bit_depth, background,
                              cap=int(0.5 * background.level))
        if not again[0].flags & REJECTING_FLAGS:
            return again
        if out[0].outline is not None:
            grown = _measure_once(image, cfg, frame, t, hint, bit_depth, background,
                                  grow=_GROW_LEVEL * background.level)
            if _retry_kept(grown[0]):
                return grown
        for level in _unseen_levels(cfg):
            hidden = _measure_once(image, cfg, frame, t, hint, bit_depth, background,
                                   unseen=level, size=size)
            if _retry_kept(hidden[0]):
                return hidden
    if background is not None and out[0].flags & {"occluded_or_poor_fit", "no_coin"} \
            and cfg.either_sign and cfg.clutter_level > 0 and size is not None \
            and hint is not None \
            and background.unseen_near(cfg.clutter_level, unseen_reach_px(cfg)) is not None:
        # in front of clutter as dark as its face the coin may have no dark outline at
        # all (no_coin) or only the parts of one
        either = _measure_once(image, cfg, frame, t, hint, bit_depth, background,
                               size=size, either_sign=True)
        if _retry_kept(either[0]):
            return either
    return out


def _touch_fraction(jobs: list[_Job], background: BackgroundModel, cfg: MeasureConfig
                    ) -> float:
    """Fraction of the rim's edge points (the ``rim`` job's) within
    ``profile_half_width_px`` + 1 px of backdrop darker than ``unseen_level``
    (:meth:`BackgroundModel.unseen_near`, the model's mask dilated once per clip), as
    :func:`~coinvision.measure.coin._find_coin_unseen` marks them not seen; 0 where the
    backdrop has none."""
    job = next((j for j in jobs if j.name == "rim"), None)
    if job is None or not len(job.points):
        return 0.0
    return _touch_points(np.add(job.points, (job.x0, job.y0)), background, cfg.unseen_level,
                         cfg)


def _touch_points(pts: np.ndarray, background: BackgroundModel, fraction: float,
                  cfg: MeasureConfig) -> float:
    """Fraction of ``pts`` ((n, 2) frame px, n > 0) within ``profile_half_width_px`` + 1 px
    of backdrop darker than ``fraction`` of the model's level (:func:`_touch_fraction`)."""
    near = background.unseen_near(fraction, unseen_reach_px(cfg))
    if near is None:
        return 0.0
    return float(np.count_nonzero(_pixels_at(near, pts))) / len(pts)


def _pixels_at(image: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``image``'s pixels nearest to ``pts`` ((n, 2) px, u, v; clipped to the image)."""
    h, w = image.shape[:2]
    u = np.clip(np.rint(pts[:, 0]).astype(np.int64), 0, w - 1)
    v = np.clip(np.rint(pts[:, 1]).astype(np.int64), 0, h - 1)
    return image[v, u]


def _band_side_points(pts: np.ndarray, c: _Coin, flat: np.ndarray,
                      background: BackgroundModel, cfg: MeasureConfig) -> np.ndarray | None:
    """The edge points ``pts`` (ROI px) of a coin read in either sign that lie on its
    silhouette, or None where fewer than 20 do.

    In front of clutter (backdrop darker than ``clutter_level``) a point whose inside, 1.5 px
    towards the centre in the flattened frame ``flat`` (frame px), is brighter than the
    backdrop's level is on the lit rim band's outer edge: the silhouette. One whose inside
    is darker is the face's edge; on the side of the major axis where the band is (that of
    the bright points) the band may be there but unseen (its unlit grey matches the
    clutter), and the face's edge then lies inside the silhouette by up to the band's width:
    those points are left out (more than 0.2 b from the major axis: the band narrows
    towards the tips), and on both sides where no point shows the band. In front of lighter
    backdrop the band is darker than it and every point is on the silhouette."""
    e = _first_ellipse(pts)
    if e is None:
        return None
    fp = np.add(pts, (c.x0, c.y0))
    to_c = np.array([e.cx + c.x0, e.cy + c.y0]) - fp
    to_c /= np.maximum(np.hypot(to_c[:, 0], to_c[:, 1]), 1e-9)[:, None]
    bright = _pixels_at(flat, fp + 1.5 * to_c) > background.level
    near = background.unseen_near(cfg.clutter_level, unseen_reach_px(cfg))
    over = np.zeros(len(pts), bool) if near is None else _pixels_at(near, fp) > 0
    cs, sn = math.cos(e.theta), math.sin(e.theta)
    y = -sn * (pts[:, 0] - e.cx) + cs * (pts[:, 1] - e.cy)   # along the minor axis, px
    off_tip = np.abs(y) > 0.2 * e.b
    band = bright & over
    if np.count_nonzero(band) >= 5:
        side = np.sign(_median(y[band]))
        drop = over & ~bright & off_tip & (np.sign(y) == side)
    else:
        drop = over & ~bright & off_tip
    keep = pts[~drop]
    return keep if len(keep) >= 20 else None


def _unseen_levels(cfg: MeasureConfig) -> list[float]:
    """The backdrop levels (fractions of the model's median) below which the passes through
    unseen backdrop take the coin's edge as not seen, in turn: ``unseen_level`` (backdrop
    as dark as the coin's black), then ``clutter_level`` (mid-grey clutter, in front of
    which the coin's grey rim band has no contrast); 0 leaves a pass out."""
    levels = [cfg.unseen_level] if cfg.unseen_level > 0 else []
    if cfg.clutter_level > max(cfg.unseen_level, 0.0):
        levels.append(cfg.clutter_level)
    return levels


def _retry_kept(m: FrameMeasurement) -> bool:
    """Whether a retry of :func:`_measure` (the grown or the unseen outline) replaces the
    first pass: neither rejected nor edge-on (near edge-on the rim band is most of the
    silhouette, and a grown outline fits it too loosely)."""
    return not m.flags & (REJECTING_FLAGS | {"edge_on"})


#: Against a background model, the coin's grey rim band is looked for (:func:`_grow`) where
#: the flattened frame is below this fraction of the flattened backdrop's level.
_GROW_LEVEL = 0.8


def _grow(cnt: np.ndarray, g8: np.ndarray, level: float, cfg: MeasureConfig) -> np.ndarray:
    """The coin's outline grown over its rim band, frame px.

    The flattened frame divides the band's grey by the backdrop behind it: in front of a
    light part of a brick wall it falls above Otsu's level and is left out of the outline,
    in front of a darker part it is kept, and the outline then jumps between the face's
    edge and the band's (up to the band's width, (h/ρ)·a, px), which no ellipse fits. Here
    the outline's region is grown, by at most that width, into the pixels darker than
    ``level`` (the band darkens any backdrop to well under it; a cast shadow further away
    is not reached), and the largest outer outline of the result returned."""
    (_, _), (d1, d2), _ = cv2.minAreaRect(cnt)
    k = math.ceil(0.5 * max(d1, d2) * cfg.coin_thickness_ratio) + 1
    h_img, w_img = g8.shape
    x, y, w, h = cv2.boundingRect(cnt)
    x0, y0 = max(x - k - 1, 0), max(y - k - 1, 0)
    x1, y1 = min(x + w + k + 1, w_img), min(y + h + k + 1, h_img)
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.drawContours(mask, [cnt - np.array([x0, y0], np.int32)], -1, 255, -1)
    reach = cv2.dilate(mask, _disk(k))
    dark = cv2.threshold(g8[y0:y1, x0:x1], int(level), 255, cv2.THRESH_BINARY_INV)[1]
    mask = cv2.bitwise_or(mask, cv2.bitwise_and(reach, dark))
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE,
                                   offset=(x0, y0))
    return max(contours, key=cv2.contourArea) if contours else cnt

def _measure_once(image: np.ndarray | None, cfg: MeasureConfig, frame: int, t: float,
                  hint: Ellipse | None, bit_depth: int | None = None,
                  background: BackgroundModel | None = None, cap: int | None = None,
                  grow: float | None = None, unseen: float = 0.0,
                  size: float | None = None, either_sign: bool = False
                  ) -> tuple[FrameMeasurement, list[_Job], Ellipse | None]:
    """:func:`measure_frame` up to its fits: the measurement without them, the fits to make
    (:func:`_apply_refinements`) and the rim's algebraic ellipse in the frame (or None for a
    rejected frame, which has no jobs). With ``background`` the coin and its rim are found in
    the frame flattened against it (:meth:`BackgroundModel.flatten`); the inner disk and the
    marker are read in the frame itself.

    The steps: the coin's outline (:func:`_locate`), its region of interest and grey levels
    (:func:`_coin_region`), the rim and its mid-plane (:func:`_rim_ellipses`), the inner disk
    (:func:`_inner_disk`), the marker, the fits to finish (:func:`_fit_jobs`).
    """
    if image is None:
        return FrameMeasurement(frame, t, flags=frozenset({"unreadable"}),
                                reason="no image (frame could not be read)"), [], None
    g8, gs = _grey(image, bit_depth)
    face8, face_gs = g8, gs      # the coin's face is read in the frame itself
    found: tuple[np.ndarray, int, float, float] | FrameMeasurement | None = None
    seen: np.ndarray | None = None
    rim_cfg = cfg
    if background is not None and either_sign:   # the coin read in either sign (_EITHER)
        if hint is None or size is None:
            return _rejected(frame, t, "coin not read in either sign: no track")
        _, flat = background.flatten(gs)
        # about the hint with the tracked size (the hint's own rim may be a part of the
        # coin), else in the whole frame (the hint's place may be extrapolated from parts)
        for near in (Ellipse(hint.cx, hint.cy, size, size, 0.0), None):
            got_e = _find_coin_either_sign(flat, background.image, background.level,
                                           background.unseen(cfg.clutter_level), cfg, near,
                                           blur_px=_EITHER_BLUR_PX,
                                           seg_blur_px=_EITHER_SEG_BLUR_PX, z=_EITHER_Z)
            if got_e is not None:
                break
        if got_e is None:
            return _rejected(frame, t, f"coin not {_EITHER[4:]}")
        cnt_e, gs, thr_e = got_e
        touch = _touch_points(cnt_e[:, 0, :].astype(np.float64), background,
                              cfg.clutter_level, cfg)
        if touch < cfg.unseen_touch:   # not in front of clutter: the passes above stand
            return _rejected(frame, t, f"{_EITHER}: its outline runs along clutter for "
                             f"{100 * touch:.0f}% of it", _outline_moments(cnt_e))
        g8 = np.clip(np.rint(gs), 0, 255).astype(np.uint8)
        found = (cnt_e, int(thr_e), *_class_means(g8, float(thr_e)))
        rim_cfg = dataclasses.replace(cfg, min_contrast=_EITHER_STEP * background.level)
    elif background is not None and unseen > 0:   # through the backdrop too dark to see it on
        g8, gs = background.flatten(gs)
        hidden = background.unseen(unseen)
        got = _find_coin_unseen(g8, hidden, cfg, hint)
        if got is None and hint is not None:
            got = _find_coin_unseen(g8, hidden, cfg, None)
        if got is None:
            return _rejected(frame, t, "coin not found through the dark backdrop")
        found, seen = (got[0], *got[2:]), got[1]
    elif background is not None:   # find the coin and its rim against the static background
        # flattened only around the hint where the coin is found there (not for a grown
        # outline, which may reach past that part)
        win = _near_window(hint, g8.shape, cfg) if hint is not None and grow is None \
            else None
        if win is not None:
            fg8, fgs = background.flatten(gs, window=win)
            found = _find_coin_near(fg8, cfg, hint, cap=cap)  # type: ignore[arg-type]
            if found is not None:
                g8, gs = fg8, fgs
        if found is None:
            g8, gs = background.flatten(gs)
            found = _locate(g8, cfg, None if win is not None else hint, cap, frame, t)
    else:
        found = _locate(g8, cfg, hint, cap, frame, t)
    if isinstance(found, FrameMeasurement):
        return found, [], None
    if grow is not None:        # the outline grown over the rim band (_grow)
        level = grow if grow > 0 else _GROW_LEVEL * found[3]   # 0: of the light class
        found = (_grow(found[0], g8, level, cfg), *found[1:])
    c = _coin_region(found, g8, gs, face8, face_gs, cfg, separate_face=background is not None,
                     seen=seen)

    if either_sign:   # the level just inside each edge point, in either sign
        c = c._replace(rim_dark=-1e6)
        # the low threshold's outline lies up to ~3 px outside a strong edge: moved to its
        # crossing first over a wider profile
        wide = dataclasses.replace(rim_cfg, profile_half_width_px=_EITHER_REACH_PX)
        pre = _refine_local_inside(c.rim_roi, c.pts, c.rim_dark, wide, from_pixels=True,
                                   model=False)
        if pre is None:
            return _rejected(frame, t, f"{_EITHER}: edge not found along most of the "
                             "outline", _outline_moments(found[0]))
        pre = _band_side_points(pre, c, flat, background, cfg)
        if pre is None:
            return _rejected(frame, t, f"{_EITHER}: too few edge points where the silhouette "
                             "can be told from the face's edge", _outline_moments(found[0]))
        c = c._replace(pts=pre)
    rim_fit = _rim_ellipses(c, rim_cfg, drop_outliers=background is not None,
                            edge_model=cap is None and grow is None and seen is None
                            and not either_sign)
    if isinstance(rim_fit, str):
        return _rejected(frame, t, rim_fit, _outline_moments(found[0]))
    rim, plane, flags = rim_fit.ellipse, rim_fit.plane, set(rim_fit.flags)
    seen_note = ""
    cov_scale = 1.0
    if seen is not None:
        arc = _arc_fraction(rim, rim_fit.points)
        why = ""
        if arc < cfg.unseen_min_arc:
            why = (f"{_PARTIAL} {100 * arc:.0f}% of its outline (< "
                   f"{100 * cfg.unseen_min_arc:.0f}%; the rest in front of dark backdrop)")
        elif size is None or not abs(plane.a / size - 1.0) <= cfg.unseen_max_size_change:
            why = (f"{_PARTIAL} {100 * arc:.0f}% of its outline, its size "
                   + ("unknown (no track)" if size is None else
                      f"{plane.a:.1f} px off the track's {size:.1f} px"))
        if why:
            return _rejected(frame, t, why, _outline_moments(found[0]))
        seen_note = f"{_PARTIAL} {100 * arc:.0f}% of its outline (the rest in front of dark " \
                    "backdrop)"
        if arc < cfg.unseen_widen_below:
            cov_scale = cfg.unseen_se_factor
    if either_sign:
        arc = _arc_fraction(rim, rim_fit.points)
        if arc < cfg.unseen_min_arc:
            return _rejected(frame, t, f"{_EITHER} over {100 * arc:.0f}% of its outline (< "
                             f"{100 * cfg.unseen_min_arc:.0f}%)", _outline_moments(found[0]))
        if size is None or not abs(plane.a / size - 1.0) <= cfg.unseen_max_size_change:
            return _rejected(frame, t, f"{_EITHER} its size {plane.a:.1f} px off the track's "
                             f"{size:.1f} px", _outline_moments(found[0]))
        seen_note = f"{_EITHER} (in front of clutter as dark as its face)"
        cov_scale = cfg.either_sign_se_factor
    inner, inner_pts, white_mask, white, reasons = _inner_disk(c, rim, plane, cfg)
    if seen_note:
        reasons.insert(0, seen_note)
    if inner is None:
        flags.add("inner_missing")

    # marker: a mid-grey blob in the black annulus
    ref = white if inner is not None else c.light_mean
    marker = _measure_marker(c.roi, c.eroded, white_mask, c.dark, ref, cfg, face=plane,
                             inner=inner)
    if marker is not None and background is not None:   # confirmed within the silhouette
        again = _measure_marker(c.roi, _face_mask(c, rim, cfg), white_mask, c.dark, ref, cfg,
                                face=plane, inner=inner)
        if again is None or math.hypot(again[0] - marker[0], again[1] - marker[1]) > 1.0:
            marker = None

    jobs = _fit_jobs(cfg, rim_fit, inner, inner_pts, c.x0, c.y0)
    if cov_scale != 1.0:
        jobs = [j._replace(cov_scale=cov_scale) for j in jobs]
    heads: bool | None
    if inner is not None or marker is not None:
        heads = True
    elif "edge_on" in flags:
        heads = None
    else:
        heads = False
    marker_uv = None if marker is None else (marker[0] + c.x0, marker[1] + c.y0)
    m = FrameMeasurement(frame, t, marker_uv=marker_uv, heads_visible=heads,
                         flags=frozenset(flags), reason="; ".join(reasons))
    return m, jobs, _shift_ellipse(rim, c.x0, c.y0)


#: How the reason of a frame whose rim was read in either sign starts.
_EITHER = "rim read in either sign"
#: The either-sign pass (:func:`~coinvision.measure.coin._find_coin_either_sign`): the
#: Gaussian (px) smoothing the flattened frame its edges are found in (its bias grows with
#: it: on desk seed 19 b came out +0.2 px at 0.6 px, +0.5 px at 1.0); the one (px) and the
#: multiple of the noise's robust spread that segment the coin's difference from the
#: backdrop (the face in front of a grey-35 disk differs by 5–6 grey levels); the smallest
#: step of an edge point, as a fraction of the backdrop's level (the face's step there is
#: ≈ 0.17 of it); how far (px) the segmentation's outline is first moved to its edges (it
#: lies up to ~3 px outside a strong edge).
_EITHER_BLUR_PX = 0.6
_EITHER_SEG_BLUR_PX = 1.5
_EITHER_Z = 4.0
_EITHER_STEP = 0.08
_EITHER_REACH_PX = 4.5

#: How the reason of a frame measured through dark backdrop starts (``unseen_level``).
_PARTIAL = "rim seen over"

#: Most recent rims whose semi-major axes give the tracked coin's size (:func:`_size_mode`)
#: (:func:`measure_frames`).
_SIZE_FRAMES = 25

#: Rims agreeing on the coin's size within ``_SIZE_WINDOW`` frames of a frame that the size
#: about it must rest on before the frame is judged against it
#: (``MeasureConfig.size_track_tolerance``, :func:`_reject_off_size`).
_SIZE_MIN_FRAMES = 3
_SIZE_WINDOW = 30
#: Relative spread of the face-plane semi-major axes taken as one size (:func:`_size_mode`).
_SIZE_CLUSTER = 0.03

#: How the reason of a whole frame off the tracked size starts.
_OFF_TRACK = "coin's face-plane semi-major axis"

#: Bins of the eccentric anomaly in which :func:`_arc_fraction` counts the edge points.
_ARC_BINS = 36


def _arc_fraction(e: Ellipse, pts: np.ndarray) -> float:
    """Fraction of ``_ARC_BINS`` equal bins of the eccentric anomaly about ``e`` (the
    points' angle in the ellipse's own axes, each scaled by its semi-axis) that hold at
    least one of ``pts`` (n, 2), the same px as ``e``."""
    c, s = math.cos(e.theta), math.sin(e.theta)
    du, dv = pts[:, 0] - e.cx, pts[:, 1] - e.cy
    ang = np.arctan2((-s * du + c * dv) / e.b, (c * du + s * dv) / e.a)
    k = np.floor((ang + math.pi) * (_ARC_BINS / (2.0 * math.pi))).astype(np.int64)
    return float(np.unique(np.clip(k, 0, _ARC_BINS - 1)).size) / _ARC_BINS


def _near_window(hint: Ellipse, shape: tuple[int, int], cfg: MeasureConfig
                 ) -> tuple[int, int, int, int] | None:
    """(u0, v0, u1, v1), px: the part of the frame that :func:`_find_coin_near`'s crop about
    ``hint`` and the region of interest around an outline found in it read (the crop and
    the profiles' margin, :func:`_coin_region`), or None where there is no such crop."""
    if cfg.threshold != "otsu" or not hint.a > 0:
        return None
    u0, v0, u1, v1 = hint_crop(hint, shape, cfg, margin=math.ceil(cfg.profile_half_width_px) + 3)
    if u1 - u0 < 8 or v1 - v0 < 8:
        return None
    return u0, v0, u1, v1


def _locate(g8: np.ndarray, cfg: MeasureConfig, hint: Ellipse | None, cap: int | None,
            frame: int, t: float
            ) -> tuple[np.ndarray, int, float, float] | FrameMeasurement:
    """The coin's pixel outline (frame px) with the threshold and the dark and light classes'
    means: near the hint first, else in the whole frame; or the frame's rejection
    (``no_coin``, ``touches_border``, ``occluded_or_poor_fit``)."""
    near = _find_coin_near(g8, cfg, hint, cap=cap) if hint is not None else None
    if near is not None:
        return near
    if hint is not None:
        logger.debug("coin not found whole near the hint; searching the whole frame")
    thr, dark_mean, light_mean = _levels(g8)
    if cap is not None and thr > cap:
        thr = cap
    if light_mean - dark_mean < cfg.min_contrast:
        return FrameMeasurement(frame, t, flags=frozenset({"no_coin"}),
                                reason=f"no dark object: grey classes {dark_mean:.0f} and "
                                       f"{light_mean:.0f} differ by < {cfg.min_contrast}")
    cnt, flag, reason = _find_coin(g8, cfg, thr)
    if cnt is None or flag:
        return FrameMeasurement(frame, t, flags=frozenset({flag}), reason=reason,
                                outline=_outline_moments(cnt) if cnt is not None else None)
    return cnt, thr, dark_mean, light_mean


def _outline_moments(cnt: np.ndarray) -> tuple[float, float, float] | None:
    """(centroid u, v, px; area, px²) of a pixel outline (FrameMeasurement ``outline``)."""
    mo = cv2.moments(cnt)
    if not mo["m00"] > 0:
        return None
    return (float(mo["m10"] / mo["m00"]), float(mo["m01"] / mo["m00"]), float(mo["m00"]))


class _Coin(NamedTuple):
    """The coin's region of interest (ROI): origin (x0, y0) in the frame, px.

    ``pts``: the pixel outline (ROI px, float64); ``rim_roi``, ``rim_dark``: the grey image
    (float32) and black level the rim is found in (the flattened frame against a
    background); ``roi``, ``roi8``, ``dark``: the face's (the frame's own); ``eroded``: the
    coin's mask, eroded; ``hist``: the face's grey histogram in it; ``light_mean``: the light
    class's mean.
    """

    x0: int
    y0: int
    pts: np.ndarray
    rim_roi: np.ndarray
    rim_dark: float
    roi: np.ndarray
    roi8: np.ndarray
    dark: float
    eroded: np.ndarray
    hist: np.ndarray
    light_mean: float


def _coin_region(found: tuple[np.ndarray, int, float, float], g8: np.ndarray, gs: np.ndarray,
                 face8: np.ndarray, face_gs: np.ndarray, cfg: MeasureConfig, *,
                 separate_face: bool, seen: np.ndarray | None = None) -> _Coin:
    """The ROI around the outline (the profiles' half-width + 2 px of margin), the coin's
    eroded mask and the black level (the mode of the dark class inside it); with
    ``separate_face`` the face's greys are read from ``face8``/``face_gs``; with ``seen``
    (bool per outline point) only those points are the rim's (``pts``)."""
    cnt, thr, dark_mean, light_mean = found
    h_img, w_img = g8.shape
    x, y, w, h = cv2.boundingRect(cnt)
    m = math.ceil(cfg.profile_half_width_px) + 2
    x0, y0 = max(x - m, 0), max(y - m, 0)
    x1, y1 = min(x + w + m, w_img), min(y + h + m, h_img)
    roi = np.ascontiguousarray(gs[y0:y1, x0:x1], dtype=np.float32)
    roi8 = g8[y0:y1, x0:x1]
    pts = cnt[:, 0, :].astype(np.float64) - (x0, y0)
    if seen is not None:
        pts = pts[seen]
    mask = np.zeros(roi8.shape, np.uint8)
    cv2.drawContours(mask, [cnt - np.array([x0, y0], np.int32)], -1, 255, -1)
    eroded = cv2.erode(mask, _disk(cfg.mask_erosion_px)) if cfg.mask_erosion_px else mask
    hist = np.empty(256, np.float32)
    if _masked_hist(roi8, eroded, hist) < 20:
        eroded = mask
        _masked_hist(roi8, eroded, hist)
    dark_top = thr + 1 if cfg.threshold == "otsu" else int(0.5 * (dark_mean + light_mean))
    dark = _mode(hist, 0, dark_top)
    rim_roi, rim_dark = roi, dark
    if separate_face:   # the face: the frame's own grey levels
        roi = np.ascontiguousarray(face_gs[y0:y1, x0:x1], dtype=np.float32)
        roi8 = face8[y0:y1, x0:x1]
        _masked_hist(roi8, eroded, hist)
        dark = _mode(hist, 0, dark_top)
    return _Coin(x0, y0, pts, rim_roi, rim_dark, roi, roi8, dark, eroded, hist, light_mean)


def _face_mask(c: _Coin, rim: Ellipse, cfg: MeasureConfig) -> np.ndarray:
    """The coin's region from its fitted silhouette ``rim`` (ROI px) instead of the pixel
    outline, to confirm a marker found in the outline's: the filled ellipse, its edge band
    of ``mask_erosion_px`` left out (the outline's own mask where that leaves too few
    pixels). A marker is kept only where it is found there too, within 1 px (the
    outline's marker and its centroid then stand).

    Against a textured backdrop the outline found in the flattened frame can cut into the
    coin where the rim band's grey matches the backdrop behind it (a dark wood grain line):
    the band is then split into short pieces inside the outline's mask, which look like the
    marker (a compact mid-grey spot) on a black tails face. The fitted ellipse keeps the
    whole band in the mask, as on a plain wall, where its crescent is told from the marker
    by its shape. (The painted disk, well inside the rim, is still looked for in the
    outline's mask.)"""
    e = max(cfg.mask_erosion_px, 0)
    a, b = rim.a - e, rim.b - e
    if not (a > 1.0 and b > 1.0):
        return c.eroded
    mask = np.zeros(c.roi8.shape, np.uint8)
    cv2.ellipse(mask, ((rim.cx, rim.cy), (2.0 * a, 2.0 * b), math.degrees(rim.theta)), 255, -1)
    return mask if cv2.countNonZero(mask) >= 20 else c.eroded


class _Rim(NamedTuple):
    """The rim's edge ``points`` and their direct fit ``ellipse``, the face's ``plane``
    ellipse and the ``mid_points`` it fits (or None: the plane is the rim), ROI px; the
    ``flags`` (``edge_on``/``face_on``) and the first fit's b/a ``first_ratio``, on which they
    and the rim's refinement are decided."""

    points: np.ndarray
    ellipse: Ellipse
    plane: Ellipse
    mid_points: np.ndarray | None
    flags: frozenset[str]
    first_ratio: float


def _rim_ellipses(c: _Coin, cfg: MeasureConfig, *, drop_outliers: bool,
                  edge_model: bool = True) -> _Rim | str:
    """The rim (:class:`_Rim`), ROI coordinates, or why the frame is rejected.

    One sub-pixel pass from the pixel outline (with the level just inside each point); the
    mid-plane ellipse where the thickness is known and the coin is not edge-on (the plane's
    ellipse is then the mid-plane's, else the silhouette's); with ``drop_outliers`` (against
    a textured backdrop the rim band can match the backdrop behind it, and the outline then
    cuts into the coin) the points off the ellipse dropped, twice, each time against the
    ellipse of the rest, if most remain; the residual test.
    """
    if not cfg.subpixel:
        rim_pts = c.pts
    elif cfg.rim_local_inside:
        # the rim's edge model (the outline as the segmentation finds it) not on an outline
        # found below a capped threshold or grown over the rim band (_measure)
        rim_pts = _refine_local_inside(c.rim_roi, c.pts, c.rim_dark, cfg, from_pixels=True,
                                       model=edge_model)
    else:
        rim_pts = _refine(c.rim_roi, c.pts, c.rim_dark, None, cfg)
    if rim_pts is None:
        return "rim edge not found along most of the outline"
    # The fits here are OpenCV's algebraic ones (bare ellipses); their rms and covariance,
    # and with fit_method "refined" the refinement of the fit that carries the frame's normal
    # (and, near edge-on, of the silhouette's), follow for many frames at once
    # (_apply_refinements).
    no_fit = "rim fit failed: no ellipse through the edge points"
    rim = _first_ellipse(rim_pts)
    if rim is None:
        return no_fit
    flags: set[str] = set()
    ratio = rim.axis_ratio
    if ratio < cfg.edge_on_ratio:
        flags.add("edge_on")
    elif ratio > cfg.face_on_ratio:
        flags.add("face_on")
    thick = cfg.coin_thickness_ratio > 0 and "edge_on" not in flags
    plane, mid_pts = _plane(rim_pts, rim, cfg, thick)
    r: np.ndarray | None = None    # the residuals of the last plane's points, where known
    if drop_outliers:
        n0 = len(rim_pts)
        for _ in range(2):
            ok, r = _inliers(plane, mid_pts if mid_pts is not None else rim_pts, cfg)
            if ok.all() or ok.sum() < 0.6 * n0:
                break
            r = None
            rim_pts = rim_pts[ok]
            e1 = _first_ellipse(rim_pts)
            if e1 is None:
                return no_fit
            rim = e1
            plane, mid_pts = _plane(rim_pts, rim, cfg, thick)
    # residual test: against the thick silhouette's model where the thickness is known
    why = (_residual_check_ellipse(plane, mid_pts, cfg, "rim (mid-plane)", r)
           if mid_pts is not None else _residual_check_ellipse(rim, rim_pts, cfg, "rim", r))
    if why:
        return why
    return _Rim(rim_pts, rim, plane, mid_pts, frozenset(flags), ratio)


def _plane(rim_pts: np.ndarray, rim: Ellipse, cfg: MeasureConfig, thick: bool
           ) -> tuple[Ellipse, np.ndarray | None]:
    """The face's plane: the mid-plane ellipse and points of a thick coin's silhouette
    (:func:`_midplane_ellipse`) where ``thick`` and it converges, else the rim itself."""
    if thick:
        e_mid = _midplane_ellipse(rim_pts, rim, cfg)
        if e_mid is not None:
            return e_mid, midplane_points(rim_pts, e_mid, 0.5 * cfg.coin_thickness_ratio)
    return rim, None


def _inner_disk(c: _Coin, rim: Ellipse, plane: Ellipse, cfg: MeasureConfig
                ) -> tuple[Ellipse | None, np.ndarray | None, np.ndarray | None, float,
                           list[str]]:
    """The inner disk: white inside the coin's (eroded) mask (:func:`_measure_inner`).

    Returns (ellipse, edge points, white mask, white level, reasons), ROI coordinates; the
    ellipse, points and mask are None where no disk is found (the reasons say why).
    """
    reasons: list[str] = []
    inner: Ellipse | None = None
    inner_pts: np.ndarray | None = None
    white_mask: np.ndarray | None = None
    white = float("nan")
    lo_white = math.ceil(c.dark + cfg.min_contrast)
    n_bright = float(c.hist[lo_white:].sum())
    if n_bright >= cfg.min_inner_area_fraction * rim.area:
        white_est = _mode(c.hist, lo_white, 256)
        least_white = c.dark + cfg.min_white_fraction * (c.light_mean - c.dark)
        if white_est < least_white:  # e.g. the shaded rim band of a thick coin near edge-on
            reasons.append(f"brightest level inside the coin ({white_est:.0f}) is not the "
                           f"painted white (< {least_white:.0f})")
        else:
            t_in = c.dark + cfg.inner_level * (white_est - c.dark)
            white_mask = cv2.bitwise_and(
                cv2.threshold(c.roi8, t_in, 255, cv2.THRESH_BINARY)[1], c.eroded)
            inner, inner_pts, why, white = _measure_inner(c.roi, white_mask, c.dark,
                                                          white_est, rim, cfg, plane=plane)
            if why:
                reasons.append(why)
    else:
        reasons.append("no white inside the coin")
    if inner is None:
        white_mask = None
    return inner, inner_pts, white_mask, white, reasons


def _fit_jobs(cfg: MeasureConfig, rim: _Rim, inner: Ellipse | None,
              inner_pts: np.ndarray | None, x0: float, y0: float) -> list[_Job]:
    """The fits to finish (:func:`_apply_refinements`). With ``fit_method="refined"`` the
    ellipse that carries the normal is refined (the inner disk's; where there is none the
    mid-plane's, else the silhouette's), and the near edge-on rim's."""
    refine = cfg.fit_method == "refined"
    refine_rim = refine and (cfg.refine_all or rim.first_ratio < cfg.refine_rim_below_ratio)
    carrier = refine and (inner is None or cfg.refine_all)
    jobs: list[_Job] = []
    if rim.mid_points is not None:   # plane: the direct fit of the mid-plane points (to tol)
        jobs.append(_Job("rim_mid", rim.mid_points, rim.plane, "direct", carrier, x0, y0))
    if carrier and (rim.mid_points is None or cfg.refine_all):
        refine_rim = True
    jobs.append(_Job("rim", rim.points, rim.ellipse, "direct", refine_rim, x0, y0))
    if inner is not None and inner_pts is not None:
        jobs.append(_Job("inner", inner_pts, inner, _inner_method(cfg), refine, x0, y0))
    return jobs


def _rejected(frame: int, t: float, reason: str,
              outline: tuple[float, float, float] | None = None
              ) -> tuple[FrameMeasurement, list[_Job], None]:
    return FrameMeasurement(frame, t, flags=frozenset({"occluded_or_poor_fit"}),
                            reason=reason, outline=outline), [], None

def _apply_refinements(items: list[tuple[FrameMeasurement, list[_Job]]]
                       ) -> list[FrameMeasurement]:
    """The measurements with their fits: every job's rms and covariance, refined where asked.

    All frames' jobs at once (:func:`~coinvision.geometry.ellipse_batch.complete_fits`):
    the orthogonal-distance refinement (``method="refined"``) for those to refine, the
    algebraic fit's exact rms and covariance for the others and for a refinement that
    fails. A frame whose rim then has no fit is rejected (``occluded_or_poor_fit``); an
    inner disk without one is dropped (``inner_missing``).
    """
    flat = [(i, job) for i, (_, jobs) in enumerate(items) for job in jobs]
    fits: dict[tuple[int, str], EllipseFit | FitFailure] = {}
    if flat:
        done = complete_fits([j.points for _, j in flat], [j.ellipse for _, j in flat],
                             [j.method for _, j in flat], [j.refine for _, j in flat])
        for (i, j), f in zip(flat, done):
            fits[i, j.name] = f
    out = []
    for i, (m, jobs) in enumerate(items):
        if not jobs:
            out.append(m)
            continue
        done = {j.name: _shift(f, j.x0, j.y0, j.cov_scale) if f else f
                for j in jobs for f in [fits[i, j.name]]}
        rim = done.get("rim")
        if not rim:
            out.append(FrameMeasurement(m.frame, m.t, flags=frozenset({"occluded_or_poor_fit"}),
                                        reason=f"rim fit failed: {getattr(rim, 'reason', '')}"))
            continue
        flags, reason, heads = m.flags, m.reason, m.heads_visible
        inner = done.get("inner") or None
        if "inner" in done and inner is None:
            flags = flags | {"inner_missing"}
            reason = "; ".join(filter(None, (reason,
                                             f"inner fit failed: {done['inner'].reason}")))
            if m.marker_uv is None:
                heads = None if "edge_on" in flags else False
        out.append(dataclasses.replace(m, rim=rim, inner=inner, rim_mid=done.get("rim_mid") or None,
                                       flags=flags, reason=reason, heads_visible=heads))
    return out

def _predict(track: list[tuple[int, Ellipse]], frame: int) -> Ellipse | None:
    """Where the coin should be in ``frame``: the last rim, moved on by the last velocity."""
    if not track:
        return None
    k1, e1 = track[-1]
    if len(track) < 2:
        return e1
    k0, e0 = track[-2]
    if k1 <= k0:
        return e1
    f = (frame - k1) / (k1 - k0)
    return Ellipse(e1.cx + f * (e1.cx - e0.cx), e1.cy + f * (e1.cy - e0.cy), e1.a, e1.b,
                   e1.theta)

PointMap = Callable[[np.ndarray, int, str], np.ndarray]
"""(points (n, 2) frame px, frame index, fit name ``rim``/``rim_mid``/``inner``/``marker``) →
the points (n, 2) in the coordinates the ellipses are fitted in."""

def _in_ideal_image(m: FrameMeasurement, jobs: list[_Job], point_map: PointMap
                    ) -> tuple[FrameMeasurement, list[_Job]]:
    """The frame's edge points (and marker) moved by ``point_map`` (e.g. a lens's
    undistortion) just before they are fitted; each algebraic fit is redone on the moved
    points. The images are not resampled."""
    out = []
    for j in jobs:
        pts = point_map(np.add(j.points, (j.x0, j.y0)), m.frame, j.name) - (j.x0, j.y0)
        ell = _first_ellipse(pts, j.method)
        if ell is not None:
            out.append(j._replace(points=pts, ellipse=ell))
    if m.marker_uv is not None:
        m = dataclasses.replace(m, marker_uv=tuple(float(x) for x in
                                                   point_map(np.array([m.marker_uv]),
                                                             m.frame, "marker")[0]))
    return m, out

def measure_frames(frames: Iterable[Any], config: MeasureConfig = DEFAULT_CONFIG, *,
                   track: bool = True, point_map: PointMap | None = None,
                   background: BackgroundModel | None = None) -> list[FrameMeasurement]:
    """Measure every frame of a sequence (the batch wrapper of :func:`measure_frame`).

    Parameters
    ----------
    frames : iterable of Frame
        Objects with ``index``, ``t``, ``image`` (None if unreadable) and optionally
        ``source`` and ``error`` (``coinvision.ingest.frames.Frame``).
    config : MeasureConfig
    track : bool
        Pass each frame the coin's predicted place as ``hint`` (the last two usable frames'
        rims, extrapolated), so that the coin is looked for in a small crop first, and the
        coin's size (:func:`_size_mode` of the last 25 face-plane ellipses' semi-major
        axes, not edge-on), which a rim fitted to the part of it seen in front of
        dark backdrop must match (``unseen_max_size_change``; the last 32 frames rejected
        before that size is known are measured so again once it is, with the first frames'
        size). Against a background model, once the clip is measured, the frames off the
        coin's size about them are rejected (``size_track_tolerance``,
        :func:`_reject_off_size`).
    background : BackgroundModel, optional
        See :func:`measure_frame` (:func:`coinvision.measure.background.choose_segmentation`
        decides whether a clip has one).

    Returns
    -------
    list of FrameMeasurement
        One per frame, in order; an unreadable frame is flagged ``unreadable`` (the reader has
        already warned, naming it) and the batch goes on.
    """
    out: list[FrameMeasurement] = []
    pending: list[tuple[FrameMeasurement, list[_Job]]] = []
    seen: list[tuple[int, Ellipse]] = []
    sizes: list[float] = []   # the last rims' face-plane semi-major axes, px
    first: list[float] = []   # the first ones
    first_seen: list[tuple[int, Ellipse]] = []
    early: list[tuple[int, Any]] = []   # (position, frame) rejected before the size was known
    retry = track and background is not None and bool(_unseen_levels(config))
    gate = track and background is not None and config.size_track_tolerance > 0
    sized: list[tuple[int, float, bool]] = []   # (position, face-plane a px, whole)
    for fr in frames:
        k = int(fr.index)
        hint = _predict(seen, k) if track else None
        size = _size_mode(sizes) if track and sizes else None
        m, jobs, rim = _measure(fr.image, config, k, float(fr.t), hint,
                                getattr(fr, "bit_depth", None), background, size)
        if retry and size is None and "occluded_or_poor_fit" in m.flags:
            early = [*early[-(_EARLY_FRAMES - 1):], (len(out) + len(pending), fr)]
        # the coin's size in frame px, as the tracked size it is compared with (before the
        # jobs are mapped into the ideal image)
        plane_a = (next((j.ellipse.a for j in jobs if j.name == "rim_mid"), rim.a)
                   if rim is not None else None)
        whole = rim is not None and "edge_on" not in m.flags \
            and not m.reason.startswith((_PARTIAL, _EITHER))
        if rim is not None and "edge_on" not in m.flags:
            sized.append((len(out) + len(pending), float(plane_a), whole))
        if point_map is not None and jobs:
            m, jobs = _in_ideal_image(m, jobs, point_map)
        if fr.image is None:
            err = getattr(fr, "error", None)
            src = getattr(fr, "source", f"frame {fr.index}")
            m = FrameMeasurement(m.frame, m.t, flags=m.flags,
                                 reason=f"{src}: {err}" if err else m.reason)
        elif rim is not None:
            seen = [*seen[-1:], (k, rim)]
            if len(first_seen) < 2:
                first_seen.append((k, rim))
            if "edge_on" not in m.flags:   # (a rim seen in part was held to the track)
                sizes = [*sizes[-(_SIZE_FRAMES - 1):], plane_a]
                if len(first) < _SIZE_FRAMES:
                    first.append(plane_a)
        logger.debug("frame %d: flags %s %s", m.frame, sorted(m.flags), m.reason)
        pending.append((m, jobs))
        if len(pending) >= _REFINE_CHUNK:
            out.extend(_apply_refinements(pending))
            pending = []
    out.extend(_apply_refinements(pending))
    if early and first:
        _retry_early(out, early, config, first_seen, _size_mode(first), point_map,
                     background)
    if gate:
        _reject_off_size(out, sized, config)
    return out


def _size_mode(sizes: Sequence[float]) -> float:
    """The coin's size from recent face-plane semi-major axes ``sizes`` (px): the median of
    the largest group of them within ``_SIZE_CLUSTER`` (relative) of one of them (the
    latest such group where several are as large). The coin's whole outlines agree on its
    size to well under 1 %; the ellipses fitted to a part of it (where it crosses dark
    clutter, or near edge-on) are smaller and scatter widely, and can be the majority of a
    stretch of frames, where a median would follow them."""
    return _size_group(sizes)[0]


def _size_group(sizes: Sequence[float]) -> tuple[float, int]:
    """:func:`_size_mode` and the number of ``sizes`` in its group."""
    v = np.asarray(sizes, dtype=np.float64)
    if v.size <= 2:
        return _median(v), 1
    near = np.abs(v[None, :] / v[:, None] - 1.0) <= _SIZE_CLUSTER
    count = near.sum(axis=1)
    best = int(np.flatnonzero(count == count.max())[-1])
    return _median(v[near[best]]), int(count[best])


def _reject_off_size(out: list[FrameMeasurement], sized: list[tuple[int, float, bool]],
                     cfg: MeasureConfig) -> None:
    """Reject, in place, the frames whose face-plane ellipse is off the coin's size about
    them (``MeasureConfig.size_track_tolerance``): the :func:`_size_mode` of the measured,
    not edge-on frames' semi-major axes within ``_SIZE_WINDOW`` frames either side (whole
    outlines and those seen through dark backdrop, which were held to the tracked size),
    where its group holds at least ``_SIZE_MIN_FRAMES``. A whole outline off it by more
    than the tolerance, or one seen through dark backdrop by more than
    ``unseen_max_size_change``, was a part of the coin fitted as if it were all of it."""
    pos = np.array([p for p, _, _ in sized], dtype=np.int64)
    a = np.array([x for _, x, _ in sized], dtype=np.float64)
    if not a.size:
        return
    # every size about a frame is the median of some of a: within [min a, max a]. Where
    # the clip's largest over its smallest is within the smaller tolerance, no frame is
    # off it (the test below is not needed to say so)
    tol_min = min(cfg.size_track_tolerance if w else cfg.unseen_max_size_change
                  for _, _, w in sized)
    lo, hi = float(a.min()), float(a.max())
    if lo > 0 and hi / lo - 1.0 <= tol_min and 1.0 - lo / hi <= tol_min:
        return
    for p, x, w in sized:
        ref, n = _size_group(a[np.abs(pos - p) <= _SIZE_WINDOW])
        if n < _SIZE_MIN_FRAMES:
            continue
        tol = cfg.size_track_tolerance if w else cfg.unseen_max_size_change
        if abs(x / ref - 1.0) <= tol:
            continue
        m = out[p]
        rim = m.rim.ellipse if m.rim is not None else None
        out[p] = _rejected(m.frame, m.t, f"{_OFF_TRACK} {x:.1f} px is off the coin's "
                           f"{ref:.1f} px by more than {100 * tol:.0f}% (a part of the coin "
                           "fitted)", None if rim is None
                           else (rim.cx, rim.cy, math.pi * rim.a * rim.b))[0]


def _retry_early(out: list[FrameMeasurement], early: list[tuple[int, Any]],
                 cfg: MeasureConfig, first_seen: list[tuple[int, Ellipse]], size: float,
                 point_map: PointMap | None, background: BackgroundModel | None) -> None:
    """The frames rejected before the coin's size was known (the clip's first frames),
    measured again through the dark backdrop (``unseen_level``) with the size of the first
    whole frames and the coin's place extrapolated back from the first two rims; ``out``
    is updated in place where that is kept (:func:`_measure`)."""
    for pos, fr in early:
        k = int(fr.index)
        for level in _unseen_levels(cfg):
            m, jobs, _ = _measure_once(fr.image, cfg, k, float(fr.t), _predict(first_seen, k),
                                       getattr(fr, "bit_depth", None), background,
                                       unseen=level, size=size)
            if _retry_kept(m):
                break
        else:
            continue
        if point_map is not None and jobs:
            m, jobs = _in_ideal_image(m, jobs, point_map)
        out[pos] = _apply_refinements([(m, jobs)])[0]


#: Frames whose fits are refined together by :func:`measure_frames`.
_REFINE_CHUNK = 128
#: Most frames :func:`measure_frames` keeps to measure again once the coin's size is known
#: (the last ones rejected before it).
_EARLY_FRAMES = 32
