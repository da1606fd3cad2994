"""Finding the coin: the dark components' outer outlines, the one that is the coin (size,
border, solidity, contrast), in the whole frame or in a crop around a tracking hint.

Ellipses follow docs/conventions.md §1: (u, v) px, origin at the top-left pixel's centre.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from coinvision.geometry.ellipse import Ellipse
from coinvision.measure.config import MeasureConfig
from coinvision.measure.levels import _class_means, _otsu_hist

_DISKS: dict[int, np.ndarray] = {}


def _disk(r: int) -> np.ndarray:
    """The elliptical structuring element of radius ``r`` px (cached)."""
    k = _DISKS.get(r)
    if k is None:
        k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        _DISKS[r] = k
    return k


def _segment(g8: np.ndarray, cfg: MeasureConfig, thr: int) -> np.ndarray:
    """Binary image, 255 where dark."""
    if cfg.threshold == "otsu":
        _, binary = cv2.threshold(g8, thr, 255, cv2.THRESH_BINARY_INV)
        return binary
    block = cfg.adaptive_block_px or (min(g8.shape) // 2) | 1
    block = max(block, 3)
    return cv2.adaptiveThreshold(g8, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY_INV,
                                 block, cfg.adaptive_offset)

def _pick_coin(contours: Any, shape: tuple[int, int], cfg: MeasureConfig, *,
               window: tuple[int, int, int, int] | None = None
               ) -> tuple[np.ndarray | None, str, str]:
    """The coin's outline among dark components: (contour or None, flag, reason).

    With the flag ``occluded_or_poor_fit`` the contour is the largest poorly solid one, with
    ``touches_border`` the largest one cut by the border; None for ``no_coin``.

    ``window`` (u0, v0, u1, v1): the contours were found in that crop of the frame (image
    coordinates); a component touching the crop's edge counts as cut by the border.
    """
    h_img, w_img = shape
    bu0, bv0, bu1, bv1 = window if window is not None else (0, 0, w_img, h_img)
    max_area = cfg.max_area_fraction * h_img * w_img
    solid: list[tuple[float, np.ndarray]] = []
    poor: list[tuple[float, np.ndarray, float]] = []
    border: list[tuple[float, np.ndarray]] = []
    for c in contours:
        if len(c) < 8:
            continue
        area = cv2.contourArea(c)
        if area < cfg.min_area_px or area > max_area:
            continue
        x, y, w, h = cv2.boundingRect(c)
        if x <= bu0 or y <= bv0 or x + w >= bu1 or y + h >= bv1:
            border.append((area, c))
            continue
        hull = cv2.contourArea(cv2.convexHull(c))
        solidity = area / hull if hull > 0 else 0.0
        if solidity >= cfg.min_solidity:
            solid.append((area, c))
        else:
            poor.append((area, c, solidity))
    if solid:
        return max(solid, key=lambda s: s[0])[1], "", ""
    if poor:
        area, c, sol = max(poor, key=lambda s: s[0])
        return c, "occluded_or_poor_fit", f"coin outline solidity {sol:.3f} < {cfg.min_solidity}"
    if border:
        area, c = max(border, key=lambda b: b[0])
        return c, "touches_border", f"dark component of {area:.0f} px² cut by the image border"
    return None, "no_coin", "no dark component of plausible size"

def hint_crop(hint: Ellipse, shape: tuple[int, int], cfg: MeasureConfig, margin: int = 0
              ) -> tuple[int, int, int, int]:
    """(u0, v0, u1, v1), px: the crop about a tracking ``hint`` that the coin is looked for in
    (its semi-major axis grown by the thickness, ``hint_margin`` and ``hint_pad_px``), widened
    by ``margin`` px on every side, clipped to the frame of ``shape`` (h, w)."""
    h_img, w_img = shape
    r = hint.a * (1.0 + cfg.coin_thickness_ratio + cfg.hint_margin) + cfg.hint_pad_px
    u0, v0 = max(int(hint.cx - r) - margin, 0), max(int(hint.cy - r) - margin, 0)
    u1 = min(int(hint.cx + r) + 2 + margin, w_img)
    v1 = min(int(hint.cy + r) + 2 + margin, h_img)
    return u0, v0, u1, v1

def _find_coin_near(g8: np.ndarray, cfg: MeasureConfig, hint: Ellipse, *,
                    cap: int | None = None) -> tuple[np.ndarray, int, float, float] | None:
    """The coin's outline found in a crop around ``hint``, with the crop's Otsu levels.

    The crop of half-size a·(1 + h/ρ + hint_margin) + hint_pad_px about the hint's centre
    holds the whole silhouette of a coin of that major axis a whatever its tilt. It is
    thresholded at its own Otsu level (the coin and its near surround: the same two grey
    classes as the frame's, without the cost of the whole frame's histogram), and its
    outline kept if it is a solid component clear of the crop's edges whose extent fits the
    hint's major axis. Returns (outline in image coordinates, threshold, dark and light
    class means), or None (coin moved, lost, cut, occluded, too little contrast, several
    candidates, or an adaptive threshold): then the whole frame is searched.
    """
    if cfg.threshold != "otsu" or not hint.a > 0:
        return None
    h_img, w_img = g8.shape
    u0, v0, u1, v1 = hint_crop(hint, g8.shape, cfg)
    if not (u1 - u0 >= 8 and v1 - v0 >= 8 and (u1 - u0) * (v1 - v0) < 0.5 * h_img * w_img):
        return None
    crop = g8[v0:v1, u0:u1]
    thr, binary = cv2.threshold(crop, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    if cap is not None and thr > cap:
        thr, binary = cv2.threshold(crop, cap, 255, cv2.THRESH_BINARY_INV)
    dark_mean, light_mean = _class_means(crop, float(thr))
    if light_mean - dark_mean < cfg.min_contrast:
        return None
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE,
                                   offset=(u0, v0))
    cnt, flag, _ = _pick_coin(contours, (h_img, w_img), cfg, window=(u0, v0, u1, v1))
    if cnt is None or flag:
        return None
    _, _, w, h = cv2.boundingRect(cnt)
    if max(w, h) < cfg.hint_min_extent * 2.0 * hint.a:
        return None
    return cnt, int(thr), dark_mean, light_mean

def _find_coin(g8: np.ndarray, cfg: MeasureConfig, thr: int
               ) -> tuple[np.ndarray | None, str, str]:
    """The coin's outline in the whole frame (image coordinates), its flag and reason (see
    :func:`_pick_coin`)."""
    binary = _segment(g8, cfg, thr)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    return _pick_coin(contours, g8.shape, cfg)


def unseen_reach_px(cfg: MeasureConfig) -> int:
    """How near (px) to backdrop taken as unseen an edge point counts as on it: the edge
    profile's half width, rounded up, + 1 (the profile reads that far)."""
    return math.ceil(cfg.profile_half_width_px) + 1


def _find_coin_unseen(g8: np.ndarray, unseen: np.ndarray, cfg: MeasureConfig,
                      hint: Ellipse | None
                      ) -> tuple[np.ndarray, np.ndarray, int, float, float] | None:
    """The coin's outline in a flattened frame where part of the backdrop is too dark to see
    the coin's edge in front of it, and which of its points are on a seen edge.

    ``unseen`` (uint8, the frame's shape, 255 where the background model is darker than
    ``unseen_level`` of its level: a dark object of the backdrop, as dark as the coin's
    black): there the flattened frame shows the coin at about the backdrop's level (its
    black divided by the object's), so the coin's outline found in the flattened frame has
    a bite, or follows the object's edge, where it crosses the object. Here the unseen
    pixels join the dark ones (the coin is taken as possibly there), the component with the
    most seen dark pixels is the coin (in the crop about ``hint``, as
    :func:`_find_coin_near`, else in the whole frame), and its outline's points within
    ``profile_half_width_px`` + 1 px of an unseen pixel are marked not seen: their edge, if
    any, is the object's or invisible. The threshold is Otsu's over the seen pixels only.

    Returns (outline (n, 1, 2) int32 in frame px, seen (n,) bool, threshold, dark and light
    class means), or None: no unseen pixel near the coin, no plausible component, its seen
    part cut by the crop's or the frame's edge, or fewer than 20 of its points seen (how
    much of the coin's edge they cover is judged on the fitted ellipse: ``unseen_min_arc``).
    """
    h_img, w_img = g8.shape
    u0, v0, u1, v1 = (hint_crop(hint, g8.shape, cfg) if hint is not None and hint.a > 0
                      else (0, 0, w_img, h_img))
    if u1 - u0 < 8 or v1 - v0 < 8:
        return None
    crop, hid = g8[v0:v1, u0:u1], unseen[v0:v1, u0:u1]
    if not cv2.countNonZero(hid):
        return None
    seen = cv2.bitwise_not(hid)
    hist = cv2.calcHist([crop], [0], seen, [256], [0, 256]).ravel().astype(np.float64)
    thr, dark_mean, light_mean = _otsu_hist(hist)
    if light_mean - dark_mean < cfg.min_contrast:
        return None
    dark = cv2.bitwise_and(cv2.threshold(crop, thr, 255, cv2.THRESH_BINARY_INV)[1], seen)
    n_lab, labels = cv2.connectedComponents(cv2.bitwise_or(dark, hid), connectivity=8)
    if n_lab < 2:
        return None
    counts = np.bincount(labels[dark > 0], minlength=n_lab)
    counts[0] = 0
    lab = int(np.argmax(counts))
    n_seen = int(counts[lab])
    if n_seen < cfg.min_area_px or n_seen > cfg.max_area_fraction * h_img * w_img:
        return None
    part = (labels == lab).astype(np.uint8) * 255
    ys, xs = np.nonzero(cv2.bitwise_and(part, dark))
    # the coin's seen part cut by the crop's or the frame's edge: not whole
    if xs.min() <= 0 or ys.min() <= 0 or xs.max() >= crop.shape[1] - 1 \
            or ys.max() >= crop.shape[0] - 1:
        return None
    contours, _ = cv2.findContours(part, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE,
                                   offset=(u0, v0))
    if not contours:
        return None
    cnt = max(contours, key=cv2.contourArea)
    near = cv2.dilate(hid, _disk(unseen_reach_px(cfg)))
    p = cnt[:, 0, :] - (u0, v0)
    ok = near[p[:, 1], p[:, 0]] == 0
    if int(ok.sum()) < 20:
        return None
    return cnt, ok, int(thr), dark_mean, light_mean


def _find_coin_either_sign(flat: np.ndarray, backdrop: np.ndarray, level: float,
                           unseen: np.ndarray, cfg: MeasureConfig, hint: Ellipse | None, *,
                           blur_px: float, seg_blur_px: float, z: float
                           ) -> tuple[np.ndarray, np.ndarray, float] | None:
    """The coin's outline in front of backdrop it is not darker than, read in either sign.

    ``flat`` (float32, the frame flattened against the background model ``backdrop``, both
    of the frame's shape; the flattened backdrop is at ``level``): in front of a dark object
    of the backdrop (``unseen``, uint8, 255 where the model is darker than
    ``clutter_level`` of its level) the coin's lit rim band is brighter than the backdrop
    and its face only a little darker, so the dark-coin threshold finds the coin only where
    it passes over lighter backdrop. Here, in the crop about ``hint``, the flattened frame
    is smoothed by a Gaussian of ``blur_px`` (its noise, amplified where the backdrop is
    dark, would otherwise outweigh the face's small step) and folded about the backdrop's
    level, ``level − |G(flat) − level|``: whatever differs from the backdrop, in either
    sign, is darker than it, and the backdrop stays at ``level`` less the folded noise; its
    edges are found in that image. The coin's pixels are those where the frame differs
    from the background in the frame's own grey (where the camera's noise is the same over
    light and dark backdrop), ``|G'(flat · backdrop / level) − G'(backdrop)|`` with a
    Gaussian G' of ``seg_blur_px``, by more than ``z`` times the robust spread of that
    difference over the crop (1.4826 · its median: the coin covers a small part of it), at
    least 1 grey level, closed over the thin line where the band's step meets the face's
    and the difference passes through 0; the coin is their solid component clear of the
    crop's edges (in the whole frame without ``hint``).

    Returns (outline (n, 1, 2) int32 in frame px, the folded image (float32, the frame's
    shape: outside the crop the flattened frame itself), the threshold in the folded image
    at the outline's median backdrop), or None: no dark backdrop in the crop, or no solid
    component clear of its edges.
    """
    h_img, w_img = flat.shape
    u0, v0, u1, v1 = (hint_crop(hint, flat.shape, cfg,
                                margin=math.ceil(cfg.profile_half_width_px) + 3)
                      if hint is not None and hint.a > 0 else (0, 0, w_img, h_img))
    if u1 - u0 < 8 or v1 - v0 < 8 or not cv2.countNonZero(unseen[v0:v1, u0:u1]):
        return None
    lv = np.float32(level)
    fc, bc = flat[v0:v1, u0:u1], np.ascontiguousarray(backdrop[v0:v1, u0:u1])
    diff = np.abs((cv2.GaussianBlur(fc, (0, 0), blur_px) if blur_px > 0 else fc) - lv)
    raw = np.abs(cv2.GaussianBlur(fc * (bc / lv), (0, 0), seg_blur_px)
                 - cv2.GaussianBlur(bc, (0, 0), seg_blur_px))
    tau = max(1.0, z * 1.4826 * float(np.median(raw)))
    binary = np.where(raw > np.float32(tau), 255, 0).astype(np.uint8)
    binary = cv2.morphologyEx(binary, cv2.MORPH_CLOSE, _disk(1))
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE,
                                   offset=(u0, v0))
    cnt, flag, _ = _pick_coin(contours, (h_img, w_img), cfg, window=(u0, v0, u1, v1))
    if cnt is None or flag:
        return None
    out = np.array(flat, dtype=np.float32, copy=True)
    out[v0:v1, u0:u1] = lv - diff
    p = cnt[:, 0, :]
    thr = level - tau * level / float(np.median(np.maximum(backdrop[p[:, 1], p[:, 0]], 1.0)))
    return cnt, out, thr
