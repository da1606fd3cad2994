"""The montage figure (the paper's Fig. 12): frames spread over the toss with the fitted ellipses.

Tiles are cropped around the coin in image coordinates (docs/conventions.md §1: u right, v down,
origin at the top-left pixel's centre); overlays use (u, v) directly.
"""

from __future__ import annotations

import logging
import math
import textwrap
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from coinvision.report.data import ReportData
from coinvision.report.figures.common import (
    DIM_ALPHA,
    INNER_COLOR,
    NORMAL_COLOR,
    NOT_AVAILABLE,
    RIM_COLOR,
    _col,
    _flags_text,
    _note,
    _used,
    ellipse_outline,
    normal_tip,
)

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure as MplFigure

logger = logging.getLogger(__name__)

#: The frames table's columns the montage reads.
_MONTAGE_COLUMNS = ("frame", "t", "rim_cx", "rim_cy", "rim_a", "rim_b", "rim_theta", "inner_cx",
                    "inner_cy", "inner_a", "inner_b", "inner_theta", "nx", "ny", "nz")


def montage_rows(frames: pd.DataFrame, n_tiles: int = 12) -> np.ndarray:
    """Row positions (0-based, into ``frames``) of ``n_tiles`` frames spread evenly over the toss.

    Rows with a rim fit are preferred: each evenly spaced slot takes the nearest row that has
    one (if any row has one), and the result has no duplicates.
    """
    n = len(frames)
    if n == 0 or n_tiles <= 0:
        return np.zeros(0, dtype=int)
    if n <= n_tiles:
        return np.arange(n)
    has_rim = np.isfinite(_col(frames, "rim_a"))
    slots = np.linspace(0, n - 1, n_tiles)
    candidates = np.flatnonzero(has_rim) if has_rim.any() else np.arange(n)
    chosen: list[int] = []
    for s in slots:
        order = candidates[np.argsort(np.abs(candidates - s), kind="stable")]
        for r in order:
            if int(r) not in chosen:
                chosen.append(int(r))
                break
    return np.array(sorted(chosen), dtype=int)



def _gray(img: Any) -> tuple[np.ndarray, float, float] | None:
    """Image as a 2-D float array with its display range, or None if unusable."""
    if img is None:
        return None
    a = np.asarray(img)
    if a.ndim == 3 and a.shape[2] in (3, 4):
        a = a[..., :3].mean(axis=2)
    if a.ndim != 2 or a.size == 0:
        return None
    if np.issubdtype(np.asarray(img).dtype, np.integer):
        hi = float(np.iinfo(np.asarray(img).dtype).max)
        return a.astype(float), 0.0, hi
    a = a.astype(float)
    finite = a[np.isfinite(a)]
    if finite.size == 0:
        return None
    lo, hi = float(finite.min()), float(finite.max())
    if lo >= 0.0 and hi <= 1.0:
        lo, hi = 0.0, 1.0
    return a, lo, hi if hi > lo else lo + 1.0



def draw_montage(fig: MplFigure, data: ReportData, *, n_tiles: int = 12,
                 ncols: int = 4) -> str:
    """Draw the montage of frames with the fitted ellipses and the normal (the paper's Fig. 12).

    Each tile is centred on the frame's rim centre, with the same half-width (1.4 × the median
    rim semi-major axis) for all tiles; images are shown in image coordinates (v down).
    Overlays: the rim ellipse (red), the inner-disk ellipse (cyan), and the resolved normal's
    orthographic image — an arrow from the centre to (u_c + a·n_X, v_c − a·n_Y) with a the rim's
    semi-major axis (yellow). Tiles of frames not used for the estimate are dimmed.

    Returns
    -------
    str
        The caption.
    """
    frames = data.frames if data.frames is not None else pd.DataFrame()
    rows = montage_rows(frames, n_tiles)
    if rows.size == 0:
        ax = fig.add_subplot(1, 1, 1)
        ax.set_axis_off()
        _note(ax, f"Montage {NOT_AVAILABLE}: no frames.", fontsize=12)
        return f"Montage {NOT_AVAILABLE}: the toss has no frames."
    nt = rows.size
    nrows, ncols = _montage_grid(fig, nt, ncols)
    cols = {c: _col(frames, c) for c in _MONTAGE_COLUMNS}
    used = _used(frames)
    flags = frames["flags"].tolist() if "flags" in frames.columns else [None] * len(frames)
    centre = _median_rim(cols)
    n_missing_img = 0
    for i, r in enumerate(rows):
        ax = fig.add_subplot(nrows, ncols, i + 1)
        frame_idx = int(cols["frame"][r]) if np.isfinite(cols["frame"][r]) else int(r)
        shown = _montage_tile(ax, _tile_image(data, frame_idx), cols, int(r), bool(used[r]),
                              centre)
        n_missing_img += not shown
        _tile_labels(ax, frame_idx, cols["t"][r], bool(used[r]), flags[r])
    fig.suptitle("Frames with fitted rim (red) and inner-disk (cyan) ellipses, normal (yellow)",
                 fontsize=9, y=0.995, va="top")
    cap = (f"{nt} of {len(frames)} frames spread over the toss (the paper's Fig. 12), cropped "
           "around the coin. Red: fitted rim ellipse; cyan: fitted inner-disk ellipse; yellow "
           "arrow: the resolved heads normal's image (n_X, −n_Y)·a from the centre. Each tile "
           "gives the frame index, its time and its flags; dimmed tiles are frames not used for "
           "the estimate.")
    if n_missing_img:
        cap += f" Image {NOT_AVAILABLE} for {n_missing_img} of {nt} tiles."
    return cap


def _montage_grid(fig: MplFigure, n_tiles: int, ncols: int) -> tuple[int, int]:
    """Size the figure for ``n_tiles`` tiles of 2.1 in, ``ncols`` wide; (rows, columns)."""
    ncols = max(1, min(ncols, n_tiles))
    nrows = math.ceil(n_tiles / ncols)
    fig.set_size_inches(2.1 * ncols, 2.1 * nrows + 0.35)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=1 - 0.35 / (2.1 * nrows + 0.35),
                        wspace=0.03, hspace=0.03)
    return nrows, ncols


def _median_rim(cols: dict[str, np.ndarray]) -> tuple[float, float, float | None]:
    """Median rim centre (u, v), px, and the tiles' half-width 1.4 × median rim a, px (or None).

    NaN centre coordinates where no frame has a rim fit.
    """
    def med(c: str) -> float:
        return np.nanmedian(cols[c]) if np.isfinite(cols[c]).any() else np.nan
    med_a, med_cx, med_cy = med("rim_a"), med("rim_cx"), med("rim_cy")
    return med_cx, med_cy, (1.4 * med_a if np.isfinite(med_a) else None)


def _tile_image(data: ReportData, frame_idx: int) -> tuple[np.ndarray, float, float] | None:
    """The frame's image as :func:`_gray` gives it, or None (no reader, or it failed: logged)."""
    if data.get_image is None:
        return None
    try:
        return _gray(data.get_image(frame_idx))
    except Exception as exc:  # a frame that cannot be re-read: note it, go on
        logger.warning("montage: frame %d could not be read: %s", frame_idx, exc)
        return None


def _montage_tile(ax: Axes, img: tuple[np.ndarray, float, float] | None,
                  cols: dict[str, np.ndarray], r: int, used: bool,
                  centre: tuple[float, float, float | None]) -> bool:
    """Draw one tile: the cropped image, then the ellipses and the normal; True if an image.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    img : (image, vmin, vmax) or None
        From :func:`_tile_image`.
    cols : dict of numpy.ndarray
        The frames table's columns (:data:`_MONTAGE_COLUMNS`).
    r : int
        The frame's row.
    used : bool
        Whether the frame was used for the estimate (else dimmed).
    centre : (float, float, float or None)
        :func:`_median_rim`: the fallback centre, px, and the half-width, px.
    """
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_facecolor("0.15")
    alpha = 1.0 if used else DIM_ALPHA
    med_cx, med_cy, h = centre
    cx = cols["rim_cx"][r] if np.isfinite(cols["rim_cx"][r]) else med_cx
    cy = cols["rim_cy"][r] if np.isfinite(cols["rim_cy"][r]) else med_cy
    if img is not None:
        H, W = img[0].shape
        if not np.isfinite(cx) or not np.isfinite(cy):
            cx, cy = (W - 1) / 2.0, (H - 1) / 2.0
        if h is None:
            h = 0.5 * max(W, H)
        u0, u1 = max(0, math.floor(cx - h)), min(W, math.ceil(cx + h) + 1)
        v0, v1 = max(0, math.floor(cy - h)), min(H, math.ceil(cy + h) + 1)
        if u1 > u0 and v1 > v0:
            # extent: pixel centres at integer (u, v), v down (origin top-left).
            ax.imshow(img[0][v0:v1, u0:u1], cmap="gray", vmin=img[1], vmax=img[2],
                      extent=(u0 - 0.5, u1 - 0.5, v1 - 0.5, v0 - 0.5), origin="upper",
                      interpolation="nearest", alpha=alpha)
    if h is None or not np.isfinite(cx) or not np.isfinite(cy):
        cx, cy, h = 0.0, 0.0, 1.0
        ax.text(0.5, 0.5, "no image,\nno rim fit", transform=ax.transAxes, ha="center",
                va="center", fontsize=7, color="0.8")
    ax.set_xlim(cx - h, cx + h)
    ax.set_ylim(cy + h, cy - h)  # v down
    ax.set_aspect("equal")
    _tile_overlays(ax, cols, r, used, alpha)
    return img is not None


def _tile_overlays(ax: Axes, cols: dict[str, np.ndarray], r: int, used: bool,
                   alpha: float) -> None:
    """The rim and inner-disk ellipses and the normal's arrow of row ``r`` (px, v down)."""
    lw = 1.2 if used else 0.8
    for prefix, color in (("rim", RIM_COLOR), ("inner", INNER_COLOR)):
        e = [cols[f"{prefix}_{k}"][r] for k in ("cx", "cy", "a", "b", "theta")]
        if all(np.isfinite(e)):
            u, v = ellipse_outline(*e)
            ax.plot(u, v, color=color, lw=lw, alpha=max(alpha, 0.6))
    nvec = np.array([cols["nx"][r], cols["ny"][r], cols["nz"][r]])
    a = cols["rim_a"][r]
    if np.all(np.isfinite(nvec[:2])) and np.isfinite(a) and np.isfinite(cols["rim_cx"][r]):
        ucen, vcen = cols["rim_cx"][r], cols["rim_cy"][r]
        tip = normal_tip(ucen, vcen, a, nvec)
        ax.annotate("", xy=tip, xytext=(ucen, vcen),
                    arrowprops={"arrowstyle": "-|>", "color": NORMAL_COLOR, "lw": 1.3,
                                "shrinkA": 0, "shrinkB": 0, "mutation_scale": 9})
        ax.plot([ucen], [vcen], "o", ms=2, color=NORMAL_COLOR)


def _tile_labels(ax: Axes, frame_idx: int, t: float, used: bool, flags: Any) -> None:
    """The tile's label (frame index, time t in s shown in ms, "unused") and its flags."""
    label = f"#{frame_idx}" + (f"  t={1e3 * t:.1f} ms" if np.isfinite(t) else "")
    if not used:
        label += "  (unused)"
    ax.text(0.03, 0.97, label, transform=ax.transAxes, ha="left", va="top", fontsize=6.5,
            color="white", bbox={"boxstyle": "square,pad=0.15", "fc": "black", "alpha": 0.55,
                                 "lw": 0})
    ftxt = _flags_text(flags)
    if ftxt:
        ax.text(0.03, 0.03, "\n".join(textwrap.wrap(ftxt, 30)), transform=ax.transAxes,
                ha="left", va="bottom", fontsize=5.5, color="#ffe08a",
                bbox={"boxstyle": "square,pad=0.15", "fc": "black", "alpha": 0.55, "lw": 0})
