"""The single-toss report's figures: PNGs drawn from a :class:`~coinvision.report.data.ReportData`.

Five figures, after the paper's (Diaconis, Holmes & Montgomery 2007):

``montage``      Fig. 12: frames spread over the toss, cropped around the coin, with the fitted
                 rim and inner-disk ellipses and the resolved normal's image drawn over them.
``sphere``       Fig. 13 a/b: the raw Lemma-1 candidates in sequence, and the resolved normals
                 with the fitted circle (angle ψ about M̂) and M̂.
``tau``          Fig. 5: τ(t) = N·K of the resolved normals and the fitted A + B cos(ω t + θ₀).
``p_psi``        Fig. 3: p(ψ) on [0, π] with this toss's ψ, p and their 95 % intervals.
``calibration``  per-frame checks: rim major axis, inner/rim radius ratio, centre offset vs tilt,
                 and the calibration verdict.

Conventions (docs/conventions.md §1): image (u, v) in px, u right, v down, origin at the top-left
pixel's
centre; ellipse angle θ of the major axis from +u toward +v; normals in the camera frame
(X = +u, Y = −v, Z toward the viewer). Images are drawn in image coordinates (origin top-left,
v axis pointing down), so overlays use (u, v) directly.

Matplotlib is imported only inside this module's drawing functions (object-oriented API with the
Agg canvas, no pyplot, no global backend switch): importing ``coinvision.report.figures`` is
cheap, and nothing else in the package imports it unless plotting (``--no-plots`` never does).

Every figure copes with missing data (no images, no marker, few frames, no τ fit, NaNs): it draws
what it can and says "not available" for the rest. A figure that fails unexpectedly is logged
and replaced by a placeholder naming the error; :func:`write_figures` does not raise for it.
"""

from __future__ import annotations

import logging
import math
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from coinvision.ioutil import atomic_path
from coinvision.report.data import ReportData, finite_or_none, interval_or_none

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure as MplFigure

__all__ = [
    "FIGURE_SPECS",
    "Figure",
    "draw_calibration",
    "draw_montage",
    "draw_p_psi",
    "draw_sphere",
    "draw_tau",
    "ellipse_outline",
    "montage_rows",
    "normal_tip",
    "precession_circle",
    "robust_limits",
    "sphere_view",
    "write_figures",
]

logger = logging.getLogger(__name__)

NOT_AVAILABLE = "not available"

RIM_COLOR = "#e41a1c"      # fitted rim (silhouette) ellipse
INNER_COLOR = "#00c8ff"    # fitted painted inner-disk ellipse
NORMAL_COLOR = "#ffd000"   # resolved normal's image
DIM_ALPHA = 0.35           # opacity of frames not used for the estimate


@dataclass(frozen=True)
class Figure:
    """One written figure, as the HTML report lists it.

    Parameters
    ----------
    key : str
        Stable identifier (``"montage"``, ``"sphere"``, ``"tau"``, ``"p_psi"``,
        ``"calibration"``).
    title : str
        Short title.
    caption : str
        What the figure shows, including what was not available for this toss.
    filename : str
        The PNG's file name, relative to the output directory (the report sits beside it).
    """

    key: str
    title: str
    caption: str
    filename: str


# ---------------------------------------------------------------------------------------------
# Pure geometry helpers (tested independently)
# ---------------------------------------------------------------------------------------------


def ellipse_outline(cx: float, cy: float, a: float, b: float, theta: float,
                    n: int = 120) -> tuple[np.ndarray, np.ndarray]:
    """Points on an ellipse in image coordinates (docs/conventions.md §1).

    Parameters
    ----------
    cx, cy : float
        Centre, px.
    a, b : float
        Semi-axes, px.
    theta : float
        Angle of the ``a`` axis, rad, from +u toward +v (clockwise on screen, v down).
    n : int
        Number of points; the curve is closed (last point = first).

    Returns
    -------
    u, v : numpy.ndarray
        (n,) pixel coordinates, px.
    """
    s = np.linspace(0.0, 2.0 * np.pi, n)
    ct, st = math.cos(theta), math.sin(theta)
    x, y = a * np.cos(s), b * np.sin(s)
    return cx + ct * x - st * y, cy + st * x + ct * y


def normal_tip(cx: float, cy: float, length: float, normal: np.ndarray) -> tuple[float, float]:
    """Image position of the tip of the normal drawn from an ellipse's centre.

    The orthographic image (docs/conventions.md §1: u = u0 + X, v = v0 − Y) of the point centre +
    length·N.

    Parameters
    ----------
    cx, cy : float
        Centre, px.
    length : float
        Length of the 3-D normal, px (the rim's semi-major axis, i.e. the coin's radius).
    normal : array_like
        (3,) unit normal, camera frame.

    Returns
    -------
    (u, v) : tuple of float
        px.
    """
    n = np.asarray(normal, dtype=float)
    return float(cx + length * n[0]), float(cy - length * n[1])


def precession_circle(axis: np.ndarray, psi: float, n: int = 181) -> np.ndarray:
    """The circle of unit vectors at angle ψ about an axis (docs/conventions.md §3, Theorem 1*).

    Parameters
    ----------
    axis : array_like
        (3,) the axis M̂ (normalised here).
    psi : float
        Angle between the vectors and the axis, rad.
    n : int
        Number of points; the curve is closed.

    Returns
    -------
    numpy.ndarray
        (n, 3) unit vectors cos ψ·M̂ + sin ψ·(cos s·Ĝ₁ + sin s·Ĝ₂), (Ĝ₁, Ĝ₂, M̂) right-handed.
    """
    m = np.asarray(axis, dtype=float)
    m = m / np.linalg.norm(m)
    helper = np.array([1.0, 0.0, 0.0]) if abs(m[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    g1 = np.cross(m, helper)
    g1 /= np.linalg.norm(g1)
    g2 = np.cross(m, g1)
    s = np.linspace(0.0, 2.0 * np.pi, n)[:, None]
    return math.cos(psi) * m + math.sin(psi) * (np.cos(s) * g1 + np.sin(s) * g2)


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


def robust_limits(y: np.ndarray, *, include: float | None = None,
                  k: float = 8.0) -> tuple[float, float]:
    """Axis limits that show the bulk of ``y`` and leave gross outliers off scale.

    The limits span the data within median ± k·1.4826·MAD (at least ±1 % of |median|) and the
    value ``include`` if given (e.g. 0, the orthographic expectation), with a 10 % margin.
    """
    y = np.asarray(y, dtype=float)
    y = y[np.isfinite(y)]
    if y.size == 0:
        return (0.0, 1.0)
    med = float(np.median(y))
    mad = 1.4826 * float(np.median(np.abs(y - med)))
    half = max(k * mad, 0.01 * abs(med), 1e-9)
    keep = y[np.abs(y - med) <= half]
    lo, hi = float(keep.min()), float(keep.max())
    if include is not None:
        lo, hi = min(lo, include), max(hi, include)
    span = max(hi - lo, 0.02 * max(abs(med), 1e-9), 1e-9)
    return lo - 0.1 * span, hi + 0.1 * span


# ---------------------------------------------------------------------------------------------
# Tolerant accessors
# ---------------------------------------------------------------------------------------------


def _col(df: pd.DataFrame, name: str) -> np.ndarray:
    """Column as float array (NaN where missing or not numeric); all-NaN if absent."""
    if name not in df.columns:
        return np.full(len(df), np.nan)
    return pd.to_numeric(df[name], errors="coerce").to_numpy(dtype=float, na_value=np.nan)


def _used(df: pd.DataFrame) -> np.ndarray:
    """The ``used`` column as bool (accepts bool, 0/1, "true"/"false"); all False if absent."""
    if "used" not in df.columns:
        return np.zeros(len(df), dtype=bool)
    out = np.zeros(len(df), dtype=bool)
    for i, v in enumerate(df["used"].tolist()):
        if isinstance(v, str):
            out[i] = v.strip().lower() in ("true", "1", "yes", "t")
        elif v is None or (isinstance(v, float) and math.isnan(v)):
            out[i] = False
        else:
            out[i] = bool(v)
    return out


def _flags_text(v: Any) -> str:
    """A frame's flags as a short comma-separated string ('' for none)."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, str):
        parts = [p for p in v.replace(";", ",").replace("|", ",").replace(" ", ",").split(",")
                 if p]
    else:
        try:
            parts = [str(p) for p in v]
        except TypeError:
            parts = [str(v)]
    return ", ".join(sorted(parts))




def _array3(x: Any) -> np.ndarray:
    """(n, 3) float array (empty if missing or malformed)."""
    if x is None:
        return np.zeros((0, 3))
    a = np.asarray(x, dtype=float)
    if a.ndim != 2 or a.shape[1] != 3:
        return np.zeros((0, 3))
    return a


def _unit3(x: Any) -> np.ndarray | None:
    """A finite, non-zero 3-vector normalised, else None."""
    if x is None:
        return None
    a = np.asarray(x, dtype=float).reshape(-1)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or np.linalg.norm(a) == 0:
        return None
    return a / np.linalg.norm(a)


def _note(ax: Axes, text: str, **kw: Any) -> None:
    """Write a centred "not available" note into an axes."""
    ax.text(0.5, 0.5, "\n".join(textwrap.wrap(text, 40)), transform=ax.transAxes,
            ha="center", va="center", fontsize=kw.pop("fontsize", 9), color="0.35", **kw)


# ---------------------------------------------------------------------------------------------
# 1. Montage (Fig. 12)
# ---------------------------------------------------------------------------------------------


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
    ncols = max(1, min(ncols, nt))
    nrows = math.ceil(nt / ncols)
    fig.set_size_inches(2.1 * ncols, 2.1 * nrows + 0.35)
    fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=1 - 0.35 / (2.1 * nrows + 0.35),
                        wspace=0.03, hspace=0.03)

    cols = {c: _col(frames, c) for c in ("frame", "t", "rim_cx", "rim_cy", "rim_a", "rim_b",
                                          "rim_theta", "inner_cx", "inner_cy", "inner_a",
                                          "inner_b", "inner_theta", "nx", "ny", "nz")}
    used = _used(frames)
    flags = frames["flags"].tolist() if "flags" in frames.columns else [None] * len(frames)
    med_a = np.nanmedian(cols["rim_a"]) if np.isfinite(cols["rim_a"]).any() else np.nan
    med_cx = np.nanmedian(cols["rim_cx"]) if np.isfinite(cols["rim_cx"]).any() else np.nan
    med_cy = np.nanmedian(cols["rim_cy"]) if np.isfinite(cols["rim_cy"]).any() else np.nan
    half = 1.4 * med_a if np.isfinite(med_a) else None

    n_images = n_missing_img = 0
    for i, r in enumerate(rows):
        ax = fig.add_subplot(nrows, ncols, i + 1)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_facecolor("0.15")
        alpha = 1.0 if used[r] else DIM_ALPHA
        frame_idx = int(cols["frame"][r]) if np.isfinite(cols["frame"][r]) else int(r)
        img = None
        if data.get_image is not None:
            try:
                img = _gray(data.get_image(frame_idx))
            except Exception as exc:  # a frame that cannot be re-read: note it, go on
                logger.warning("montage: frame %d could not be read: %s", frame_idx, exc)
                img = None
        cx = cols["rim_cx"][r] if np.isfinite(cols["rim_cx"][r]) else med_cx
        cy = cols["rim_cy"][r] if np.isfinite(cols["rim_cy"][r]) else med_cy
        h = half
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
            n_images += 1
        else:
            n_missing_img += 1
        if h is None or not np.isfinite(cx) or not np.isfinite(cy):
            cx, cy, h = 0.0, 0.0, 1.0
            ax.text(0.5, 0.5, "no image,\nno rim fit", transform=ax.transAxes, ha="center",
                    va="center", fontsize=7, color="0.8")
        ax.set_xlim(cx - h, cx + h)
        ax.set_ylim(cy + h, cy - h)  # v down
        ax.set_aspect("equal")

        lw = 1.2 if used[r] else 0.8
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
        t = cols["t"][r]
        label = f"#{frame_idx}" + (f"  t={1e3 * t:.1f} ms" if np.isfinite(t) else "")
        if not used[r]:
            label += "  (unused)"
        ax.text(0.03, 0.97, label, transform=ax.transAxes, ha="left", va="top", fontsize=6.5,
                color="white", bbox={"boxstyle": "square,pad=0.15", "fc": "black", "alpha": 0.55,
                                     "lw": 0})
        ftxt = _flags_text(flags[r])
        if ftxt:
            ax.text(0.03, 0.03, "\n".join(textwrap.wrap(ftxt, 30)), transform=ax.transAxes,
                    ha="left", va="bottom", fontsize=5.5, color="#ffe08a",
                    bbox={"boxstyle": "square,pad=0.15", "fc": "black", "alpha": 0.55, "lw": 0})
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


# ---------------------------------------------------------------------------------------------
# 2. Sphere (Fig. 13 a/b)
# ---------------------------------------------------------------------------------------------


def _to_mpl(v: np.ndarray) -> np.ndarray:
    """Camera-frame vectors (X, Y, Z) → matplotlib 3-D axes (x, y, z) = (X, −Z, Y).

    A rotation (right-handed to right-handed) that puts the image's up (Y) on matplotlib's vertical,
    so that the view ``elev=0, azim=-90`` is the camera's own view (X right, Y up, Z at the viewer).
    """
    v = np.asarray(v, dtype=float)
    return np.stack([v[..., 0], -v[..., 2], v[..., 1]], axis=-1)


def sphere_view(axis: np.ndarray | None, *, tilt_deg: float = 55.0) -> tuple[float, float]:
    """Matplotlib (elev, azim), degrees, of the sphere figure's viewing direction.

    Without an axis: near the camera's own view. With M̂: the direction at ``tilt_deg`` from M̂
    toward the camera (+Z; +Y if M̂ is along Z), so that the circle of normals about M̂ is seen
    open (an ellipse of axis ratio cos(tilt)), from the camera's side.
    """
    m = _unit3(axis)
    if m is None:
        return 18.0, -62.0
    z = np.array([0.0, 0.0, 1.0])
    w = z - (z @ m) * m
    if np.linalg.norm(w) < 1e-6:
        w = np.array([0.0, 1.0, 0.0]) - m[1] * m
    w /= np.linalg.norm(w)
    tilt = math.radians(tilt_deg)
    d = _to_mpl(math.cos(tilt) * m + math.sin(tilt) * w)
    # matplotlib's viewer sits at (cos e cos a, cos e sin a, sin e)
    return (math.degrees(math.asin(float(np.clip(d[2], -1.0, 1.0)))),
            math.degrees(math.atan2(float(d[1]), float(d[0]))))


def _sphere_axes(fig: MplFigure, pos: int, title: str,
                 view: tuple[float, float] = (18.0, -62.0)) -> Any:
    """An orthographic 3-D axes with a wire sphere and the camera-frame axes X, Y, Z."""
    ax = fig.add_subplot(1, 2, pos, projection="3d", proj_type="ortho")
    ax.set_axis_off()
    s = np.linspace(0, 2 * np.pi, 49)
    for lat in np.radians([-60, -30, 0, 30, 60]):
        ax.plot(np.cos(lat) * np.cos(s), np.cos(lat) * np.sin(s), np.full_like(s, np.sin(lat)),
                color="0.84", lw=0.5)
    for lon in np.radians(np.arange(0, 180, 30)):
        ax.plot(np.cos(lon) * np.cos(s), np.sin(lon) * np.cos(s), np.sin(s), color="0.84",
                lw=0.5)
    for vec, name in ((np.eye(3)[0], "X (+u)"), (np.eye(3)[1], "Y (up)"),
                      (np.eye(3)[2], "Z (to camera)")):
        w = _to_mpl(vec)
        ax.quiver(0, 0, 0, *(1.2 * w), color="0.45", lw=0.7, arrow_length_ratio=0.06)
        ax.text(*(1.3 * w), name, fontsize=7, color="0.35", ha="center")
    ax.set_xlim(-1.05, 1.05)
    ax.set_ylim(-1.05, 1.05)
    ax.set_zlim(-1.05, 1.05)
    ax.set_box_aspect((1, 1, 1), zoom=1.2)
    ax.view_init(elev=view[0], azim=view[1])  # (0, -90) is the camera's own view
    fig.text(0.25 if pos == 1 else 0.75, 0.99, title, ha="center", va="top", fontsize=9)
    return ax


def draw_sphere(fig: MplFigure, data: ReportData) -> str:
    """Draw the normals on the unit sphere before and after sign resolution (Fig. 13 a/b).

    Left: the raw Lemma-1 candidates in time order, joined and numbered. Right: the resolved
    heads normals (coloured by time), the fitted circle at angle ψ about M̂, and M̂.
    Camera frame (X = +u, Y = up in the image, Z toward the viewer), seen orthographically from
    55° off M̂ toward the camera (:func:`sphere_view`), the same view in both panels.

    Returns
    -------
    str
        The caption.
    """
    fig.set_size_inches(9.0, 4.4)
    fig.subplots_adjust(left=0.0, right=1.0, bottom=-0.04, top=0.93, wspace=0.0)
    raw = _array3(data.raw_normals)
    res = _array3(data.normals)
    notes: list[str] = []

    view = sphere_view(data.axis)
    ax = _sphere_axes(fig, 1, "(a) raw candidates, in sequence", view)
    raw = raw[np.all(np.isfinite(raw), axis=1)]
    if len(raw):
        w = _to_mpl(raw)
        ax.plot(w[:, 0], w[:, 1], w[:, 2], "-", color="0.55", lw=0.6)
        ax.scatter(w[:, 0], w[:, 1], w[:, 2], c=np.arange(len(w)), cmap="viridis", s=9,
                   depthshade=False)
        step = max(1, math.ceil(len(w) / 30))
        for k in range(0, len(w), step):
            ax.text(*(1.08 * w[k]), str(k + 1), fontsize=5, color="0.2")
    else:
        ax.text2D(0.5, 0.5, f"raw normals {NOT_AVAILABLE}", transform=ax.transAxes,
                  ha="center", fontsize=9, color="0.35")
        notes.append(f"raw candidates {NOT_AVAILABLE}")

    ax = _sphere_axes(fig, 2, "(b) resolved normals, fitted circle", view)
    res = res[np.all(np.isfinite(res), axis=1)]
    if len(res):
        w = _to_mpl(res)
        ax.plot(w[:, 0], w[:, 1], w[:, 2], "-", color="0.7", lw=0.5)
        ax.scatter(w[:, 0], w[:, 1], w[:, 2], c=np.arange(len(w)), cmap="viridis", s=10,
                   depthshade=False)
    else:
        ax.text2D(0.5, 0.6, f"resolved normals {NOT_AVAILABLE}", transform=ax.transAxes,
                  ha="center", fontsize=9, color="0.35")
        notes.append(f"resolved normals {NOT_AVAILABLE}")
    m = _unit3(data.axis)
    psi = finite_or_none(data.psi)
    if psi is None:
        psi = finite_or_none(data.summary.get("psi")) if data.summary else None
    if m is not None:
        wm = _to_mpl(m)
        ax.quiver(0, 0, 0, *wm, color="k", lw=1.2, arrow_length_ratio=0.12)
        ax.scatter(*wm, color="k", s=18, depthshade=False)
        ax.text(*(1.12 * wm), "M̂", fontsize=9)
        if psi is not None:
            c = _to_mpl(precession_circle(m, psi))
            ax.plot(c[:, 0], c[:, 1], c[:, 2], color=RIM_COLOR, lw=1.3)
        else:
            notes.append(f"ψ {NOT_AVAILABLE}, no circle drawn")
    else:
        notes.append(f"M̂ {NOT_AVAILABLE}, no circle drawn")
        ax.text2D(0.5, 0.05, f"M̂ {NOT_AVAILABLE}", transform=ax.transAxes, ha="center",
                  fontsize=8, color="0.35")
    cap = (f"Normals on the unit sphere, camera frame (the paper's Fig. 13). (a) The {len(raw)} "
           "Lemma-1 candidates as computed frame by frame, before sign resolution, joined in "
           f"time order and numbered. (b) The {len(res)} resolved heads normals (colour = time; "
           "joined in time order: consecutive normals should be short chords of the circle, "
           "long chords are jumps), "
           "the fitted circle at angle ψ about M̂ (red) and M̂ (black arrow).")
    if notes:
        cap += " " + "; ".join(notes).capitalize() + "."
    return cap


# ---------------------------------------------------------------------------------------------
# 3. tau (Fig. 5)
# ---------------------------------------------------------------------------------------------


def draw_tau(fig: MplFigure, data: ReportData) -> str:
    """Draw τ(t) = N·K of the resolved normals and its fit A + B cos(ω t + θ₀) (Fig. 5).

    τ > 0: heads up; the zero line (a change of the side facing up) is drawn and the τ < 0
    (tails up) half shaded. Times in ms on the clip's clock (t = frame / fps).

    Returns
    -------
    str
        The caption.
    """
    fig.set_size_inches(7.5, 3.4)
    fig.subplots_adjust(left=0.105, right=0.965, bottom=0.14, top=0.91)
    ax = fig.add_subplot(1, 1, 1)
    ax.set_xlabel("t (ms)")
    ax.set_ylabel("τ = N·K")
    ax.set_ylim(-1.08, 1.08)
    ax.axhspan(-1.08, 0.0, color="0.92", lw=0, zorder=0)
    ax.axhline(0.0, color="0.3", lw=1.0, zorder=1)
    ax.text(1.008, 0.25, "tails up (τ < 0)", transform=ax.transAxes, ha="left", va="center",
            rotation=90, fontsize=7, color="0.4")
    ax.text(1.008, 0.75, "heads up (τ > 0)", transform=ax.transAxes, ha="left", va="center",
            rotation=90, fontsize=7, color="0.4")
    notes: list[str] = []
    t = np.asarray(data.t, dtype=float).reshape(-1) if data.t is not None else np.zeros(0)
    nrm = _array3(data.normals)
    k = _unit3(data.up)
    npts = 0
    if k is None:
        notes.append(f"the up direction K is {NOT_AVAILABLE}, so τ cannot be computed")
    elif len(nrm) == 0 or len(t) != len(nrm):
        notes.append(f"resolved normals {NOT_AVAILABLE}")
    else:
        tau = nrm @ k
        ok = np.isfinite(tau) & np.isfinite(t)
        npts = int(ok.sum())
        ax.plot(1e3 * t[ok], tau[ok], "o", ms=3.5, color="#1f5fa8", label="τ of the normals",
                zorder=3)
    tp = data.tau_params or {}
    A, B = finite_or_none(tp.get("A")), finite_or_none(tp.get("B"))
    om, ph = finite_or_none(tp.get("omega")), finite_or_none(tp.get("phase"))
    if None not in (A, B, om, ph):
        tt = t[np.isfinite(t)]
        if tt.size >= 2 and tt.max() > tt.min():
            t0, t1 = float(tt.min()), float(tt.max())
        else:
            t0, t1 = (float(tt[0]) if tt.size else 0.0), (float(tt[0]) if tt.size else 0.0)
            t1 = t0 + 2.0 * 2.0 * np.pi / abs(om) if om else t0 + 0.1
        grid = np.linspace(t0, t1, 600)
        ax.plot(1e3 * grid, A + B * np.cos(om * grid + ph), "-", color=RIM_COLOR, lw=1.3,
                label=f"fit: {A:.3f} + {B:.3f} cos(ωt + θ₀), ω/2π = {om / (2 * np.pi):.1f} /s",
                zorder=2)
    else:
        notes.append(f"τ fit {NOT_AVAILABLE}")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="lower left", fontsize=7, framealpha=0.9)
    if notes:
        ax.set_title("; ".join(notes), fontsize=8.5, color="#b42318")
    cap = (f"τ(t) = N·K, the heads normal's component along the up direction K, for the {npts} "
           "resolved normals (points), and the Theorem-1* fit A + B cos(ω t + θ₀) with "
           "A = cos ψ cos φ, B = sin ψ sin φ (line; the paper's Fig. 5). The coin shows heads up "
           "where τ > 0; the shaded half τ < 0 is tails up.")
    if notes:
        cap += " " + "; ".join(notes).capitalize() + "."
    return cap


# ---------------------------------------------------------------------------------------------
# 4. p(psi) (Fig. 3)
# ---------------------------------------------------------------------------------------------


def _p_curve(psi: np.ndarray) -> np.ndarray | None:
    """p(ψ) from coinvision.physics.probability (None if that module is not available)."""
    try:
        from coinvision.physics.probability import p_same_side
    except ImportError as exc:
        logger.warning("p(psi) curve not available: %s", exc)
        return None
    return np.asarray(p_same_side(psi), dtype=float)


def draw_p_psi(fig: MplFigure, data: ReportData) -> str:
    """Draw p(ψ) on [0, π] with this toss's ψ and p and their 95 % intervals (Fig. 3).

    Returns
    -------
    str
        The caption.
    """
    fig.set_size_inches(7.8, 3.6)
    fig.subplots_adjust(left=0.09, right=0.70, bottom=0.14, top=0.92)
    ax = fig.add_subplot(1, 1, 1)
    s = data.summary or {}
    grid = np.linspace(0.0, np.pi, 721)
    curve = _p_curve(grid)
    notes: list[str] = []
    if curve is not None:
        ax.plot(grid, curve, color="k", lw=1.3, label="p(ψ)")
    else:
        notes.append(f"p(ψ) curve {NOT_AVAILABLE}")
    ax.axhline(0.5, color="0.6", lw=0.6, ls=":")
    for x in (np.pi / 4, np.pi / 2, 3 * np.pi / 4):
        ax.axvline(x, color="0.85", lw=0.6, zorder=0)
    ax.set_xlim(0.0, np.pi)
    ax.set_ylim(0.45, 1.02)
    ax.set_xticks([0, np.pi / 4, np.pi / 2, 3 * np.pi / 4, np.pi],
                  ["0", "π/4", "π/2", "3π/4", "π"])
    ax.set_xlabel("ψ (rad)")
    ax.set_ylabel("p(ψ): same side as started")
    psi = finite_or_none(s.get("psi"))
    if psi is None:
        psi = finite_or_none(data.psi)
    psi_ci = interval_or_none(s.get("psi_ci95"))
    p = finite_or_none(s.get("p"))
    p_ci = interval_or_none(s.get("p_ci95"))
    if psi_ci is not None:
        ax.axvspan(*psi_ci, color="#1f5fa8", alpha=0.18, lw=0,
                   label=f"ψ 95%: [{psi_ci[0]:.3f}, {psi_ci[1]:.3f}]")
    if psi is not None:
        ax.axvline(psi, color="#1f5fa8", lw=1.3, label=f"ψ = {psi:.4f} rad")
    else:
        notes.append(f"ψ {NOT_AVAILABLE}")
    if p_ci is not None:
        ax.axhspan(*p_ci, color=RIM_COLOR, alpha=0.15, lw=0,
                   label=f"p 95%: [{p_ci[0]:.4f}, {p_ci[1]:.4f}]")
    if p is not None:
        ax.axhline(p, color=RIM_COLOR, lw=1.0, ls="--", label=f"p = {p:.4f}")
        if psi is not None:
            ax.plot([psi], [p], "o", color=RIM_COLOR, ms=5, zorder=4)
    else:
        notes.append(f"p {NOT_AVAILABLE}")
    p_phi = finite_or_none(s.get("p_psi_phi"))
    if p_phi is not None and psi is not None:
        ax.plot([psi], [p_phi], "s", mfc="none", mec="#6a3d9a", ms=6, zorder=4,
                label=f"p(ψ, φ) = {p_phi:.4f}")
    ax.legend(loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=7.5, frameon=False,
              borderaxespad=0.0)
    if notes:
        ax.set_title("; ".join(notes), fontsize=8.5, color="#b42318")
    cap = ("p(ψ), the chance that a coin with precession angle ψ lands on the side it started "
           "(Theorem 2; the paper's Fig. 3), with this toss's ψ (blue line) and its 95 % interval "
           "(blue band), and p (red dashed line) with its 95 % interval (red band)")
    cap += "; the open square is p(ψ, φ) for this toss's start (Theorem 2*)." if (
        p_phi is not None and psi is not None) else "."
    if notes:
        cap += " " + "; ".join(notes).capitalize() + "."
    return cap


# ---------------------------------------------------------------------------------------------
# 5. Calibration
# ---------------------------------------------------------------------------------------------


def _calibration_dicts(data: ReportData) -> list[dict[str, Any]]:
    """Where calibration numbers may be: summary['calibration'], its 'figures', data.extra."""
    cal = data.summary.get("calibration") if data.summary else None
    out: list[dict[str, Any]] = []
    if isinstance(cal, dict):
        out.append(cal)
        if isinstance(cal.get("figures"), dict):
            out.append(cal["figures"])
    extra = data.extra or {}
    out.append(extra)
    ecal = extra.get("calibration")
    if isinstance(ecal, dict):
        out.append(ecal)
        if isinstance(ecal.get("figures"), dict):
            out.append(ecal["figures"])
    return out


def _calib_value(data: ReportData, *keys: str) -> float | None:
    for src in _calibration_dicts(data):
        for key in keys:
            v = finite_or_none(src.get(key))
            if v is not None:
                return v
    return None


_CAL_FIGURES = (  # (key, label, format) shown in the verdict panel when present
    ("centre_offset_median_px", "centre offset, median", "{:.2f} px"),
    ("centre_offset_excess_median_px", "offset beyond thickness, median", "{:.2f} px"),
    ("radius_ratio_mean", "radius ratio, mean", "{:.4f}"),
    ("radius_ratio_sd", "radius ratio, sd", "{:.4f}"),
    ("inner_disk_ratio", "painted ratio (toss.json)", "{:.4f}"),
    ("rim_major_mean_px", "rim major axis, mean", "{:.2f} px"),
    ("rim_major_sd_px", "rim major axis, sd", "{:.2f} px"),
    ("focal_length_px", "focal length (from offsets)", "{:.0f} px"),
    ("pixel_aspect", "pixel aspect", "{:.4f}"),
    ("depth_drift", "depth drift over the toss", "{:+.2%}"),
    ("n_frames", "frames with both ellipses", "{:.0f}"),
)


def _verdict_lines(data: ReportData) -> tuple[str, bool | None]:
    """Text and ok-flag of summary['calibration'] (any shape: dict, string, None)."""
    cal = data.summary.get("calibration") if data.summary else None
    if cal is None:
        return f"Calibration verdict {NOT_AVAILABLE}.", None
    if not isinstance(cal, dict):
        return textwrap.fill(str(cal), 52), None
    ok = cal.get("ok")
    ok = bool(ok) if isinstance(ok, bool | np.bool_) else None
    lines = []
    if cal.get("model") is not None:
        lines.append(f"model: {cal['model']}")
    lines += textwrap.wrap(str(cal.get("verdict", f"verdict {NOT_AVAILABLE}")), 52)[:6]
    lines.append("")
    figs = cal.get("figures") if isinstance(cal.get("figures"), dict) else cal
    shown = 0
    for key, label, fmt in _CAL_FIGURES:
        v = finite_or_none(figs.get(key))
        if v is not None and shown < 8:
            lines.append(f"{label}: {fmt.format(v)}")
            shown += 1
    if not shown:  # unknown layout: show whatever scalars there are
        for k, v in cal.items():
            if k not in ("verdict", "ok", "model", "warnings") and isinstance(
                    v, int | float | str) and shown < 8:
                lines.append(f"{k}: {v:.4g}" if isinstance(v, float) else f"{k}: {v}")
                shown += 1
    return "\n".join(lines), ok


def draw_calibration(fig: MplFigure, data: ReportData) -> str:
    """Draw the per-frame calibration checks and the verdict.

    Panels: (a) the coin's semi-major axis a (px) per frame with its median — the mid-plane
    ellipse's (``mid_a``, thickness modelled) if the frames table has it, else the rim's —
    constant under orthographic projection at a constant distance; (b) the radius ratio
    inner a / that a (``cal_major_ratio`` if present) with its median and the painted ratio if
    known; (c) against the tilt β = arccos(b/a) of the inner disk: the centre offset beyond
    the coin's thickness term (``cal_offset_excess_px``; 0 orthographically, growing with tilt
    under perspective) if present, else the raw offset between the two centres with the
    thickness term (h/2ρ)·a·sin β (drawn if h/ρ is known: ``coin_thickness_ratio`` in
    ``summary['calibration']`` or ``data.extra``); (d) the verdict and the check's figures.
    Points off scale (gross outliers, e.g. edge-on fits) are drawn as red triangles on the edge.
    Filled markers: frames used; open grey markers: the others.

    Returns
    -------
    str
        The caption.
    """
    fig.set_size_inches(8.0, 5.6)
    fig.subplots_adjust(left=0.08, right=0.985, bottom=0.08, top=0.95, wspace=0.22,
                        hspace=0.42)
    df = data.frames if data.frames is not None else pd.DataFrame()
    axs = fig.subplots(2, 2)
    used = _used(df)
    x = _col(df, "frame")
    if not np.isfinite(x).any():
        x = np.arange(len(df), dtype=float)
    rim_a, rim_b = _col(df, "rim_a"), _col(df, "rim_b")
    inner_a = _col(df, "inner_a")
    notes: list[str] = []

    def scatter(ax: Axes, xx: np.ndarray, yy: np.ndarray, *,
                include: float | None = None) -> int:
        ok = np.isfinite(xx) & np.isfinite(yy)
        if not ok.any():
            return 0
        lim = robust_limits(yy[ok], include=include)
        lo, hi = lim
        inside = ok & (yy >= lo) & (yy <= hi)
        ax.plot(xx[inside & used], yy[inside & used], "o", ms=3, color="#1f5fa8", label="used")
        ax.plot(xx[inside & ~used], yy[inside & ~used], "o", ms=3, mfc="none", mec="0.55",
                label="not used")
        off = ok & ~inside
        if off.any():  # outliers drawn as triangles on the frame's edge
            above = off & (yy > hi)
            below = off & (yy < lo)
            pad = 0.02 * (hi - lo)
            ax.plot(xx[above], np.full(above.sum(), hi - pad), "^", ms=4, color="#b42318",
                    label=f"{int(off.sum())} off scale")
            ax.plot(xx[below], np.full(below.sum(), lo + pad), "v", ms=4, color="#b42318")
        ax.set_ylim(lo, hi)
        return int(ok.sum())

    # (a) the coin's radius in px: the mid-plane ellipse (thickness modelled) where the
    # measure stage gives it, else the silhouette's (which a thick coin widens).
    mid_a = _col(df, "mid_a")
    use_mid = bool(np.isfinite(mid_a).any())
    major = mid_a if use_mid else rim_a
    ax = axs[0, 0]
    if scatter(ax, x, major):
        med = float(np.nanmedian(major))
        ax.axhline(med, color=RIM_COLOR, lw=1.0, label=f"median {med:.2f} px")
        ax.legend(fontsize=6.5, loc="best")
    else:
        _note(ax, f"rim fits {NOT_AVAILABLE}")
        notes.append(f"rim axes {NOT_AVAILABLE}")
    ax.set_title("(a) coin's semi-major axis" + (" (mid-plane)" if use_mid else " (rim)"),
                 fontsize=9)
    ax.set_xlabel("frame", fontsize=8)
    ax.set_ylabel("a (px)", fontsize=8)

    # (b) the painted radius ratio
    ax = axs[0, 1]
    ratio = _col(df, "cal_major_ratio")
    if not np.isfinite(ratio).any():
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = inner_a / major
    if scatter(ax, x, ratio):
        med = float(np.nanmedian(ratio))
        ax.axhline(med, color=RIM_COLOR, lw=1.0, label=f"median {med:.4f}")
        exp = _calib_value(data, "inner_disk_ratio", "expected_ratio")
        if exp is not None:
            ax.axhline(exp, color="k", lw=0.8, ls="--", label=f"painted {exp:.4f}")
        ax.legend(fontsize=6.5, loc="best")
    else:
        _note(ax, f"inner-disk fits {NOT_AVAILABLE}")
        notes.append(f"radius ratio {NOT_AVAILABLE}")
    ax.set_title("(b) radius ratio inner a / " + ("mid-plane a" if use_mid else "rim a"),
                 fontsize=9)
    ax.set_xlabel("frame", fontsize=8)
    ax.set_ylabel("ratio", fontsize=8)

    # (c) centre offsets against tilt: beyond the thickness term where the measure stage
    # computed it (0 orthographically), else the raw offset with the thickness term drawn.
    ax = axs[1, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio_in = _col(df, "inner_b") / inner_a  # the painted disk has no thickness bias
        ratio_ba = np.where(np.isfinite(ratio_in), ratio_in, rim_b / rim_a)
        tilt = np.degrees(np.arccos(np.clip(ratio_ba, 0.0, 1.0)))
    excess = _col(df, "cal_offset_excess_px")
    use_excess = bool(np.isfinite(excess).any())
    if use_excess:
        off = excess
    else:
        off = np.hypot(_col(df, "inner_cx") - _col(df, "rim_cx"),
                       _col(df, "inner_cy") - _col(df, "rim_cy"))
    if scatter(ax, tilt, off, include=0.0):
        ax.set_xlim(0, 90)
        if use_excess:
            ax.axhline(0.0, color="k", lw=0.8, ls="--", label="orthographic (0)")
        else:
            hr = _calib_value(data, "coin_thickness_ratio", "thickness_ratio")
            if hr is not None and np.isfinite(rim_a).any():
                bb = np.linspace(0.0, 90.0, 91)
                ax.plot(bb, 0.5 * hr * float(np.nanmedian(rim_a)) * np.sin(np.radians(bb)),
                        "k--", lw=0.8, label="thickness term (h/2ρ)·a·sin β")
        ax.legend(fontsize=6.5, loc="best")
    else:
        _note(ax, f"centre offsets {NOT_AVAILABLE}")
        notes.append(f"centre offsets {NOT_AVAILABLE}")
    ax.set_title("(c) centre offset beyond the thickness term" if use_excess
                 else "(c) inner-disk centre − rim centre", fontsize=9)
    ax.set_xlabel("tilt β = arccos(b/a of the inner disk) (°)", fontsize=8)
    ax.set_ylabel("offset (px)", fontsize=8)
    for a_ in axs.flat[:3]:
        a_.tick_params(labelsize=7)

    ax = axs[1, 1]
    ax.set_axis_off()
    text, ok = _verdict_lines(data)
    color = {True: "#1a7f37", False: "#b42318", None: "0.25"}[ok]
    head = {True: "Calibration OK", False: "Calibration NOT OK", None: "Calibration"}[ok]
    ax.text(0.02, 0.98, head, transform=ax.transAxes, ha="left", va="top", fontsize=10,
            fontweight="bold", color=color)
    ax.text(0.02, 0.86, text, transform=ax.transAxes, ha="left", va="top", fontsize=7.5,
            color="0.15")
    cap = ("Calibration checks per frame: (a) the coin's semi-major axis "
           + ("(mid-plane ellipse, thickness modelled) " if use_mid else "(rim) ")
           + "with its median, constant for a coin at a constant distance under orthographic "
           "projection; (b) the ratio of the inner disk's semi-major axis to it, with its median "
           "and the painted ratio; (c) "
           + ("the two centres' offset beyond the coin's thickness term (0 orthographically, "
              if use_excess else "the offset between the two ellipses' centres (orthographically "
              "only the coin's thickness term, ")
           + "growing with tilt under perspective) against the tilt; (d) the verdict. Filled: "
           "frames used; open: the others; red triangles: off scale.")
    if notes:
        cap += " " + "; ".join(notes).capitalize() + "."
    return cap


# ---------------------------------------------------------------------------------------------
# Writer
# ---------------------------------------------------------------------------------------------

FIGURE_SPECS: tuple[tuple[str, str, str, Callable[[Any, ReportData], str]], ...] = (
    ("montage", "Frames with fitted ellipses and normals", "fig_montage.png", draw_montage),
    ("sphere", "Normals on the sphere, before and after unscrambling", "fig_sphere.png",
     draw_sphere),
    ("tau", "τ(t) = N·K and its fit", "fig_tau.png", draw_tau),
    ("p_psi", "p(ψ) and this toss", "fig_p_psi.png", draw_p_psi),
    ("calibration", "Calibration", "fig_calibration.png", draw_calibration),
)
"""(key, title, filename, draw function) of each figure, in report order."""


def write_figures(data: ReportData, out_dir: Path, *, dpi: int = 110) -> list[Figure]:
    """Draw the report's figures and write them as PNGs into ``out_dir`` (atomically).

    Parameters
    ----------
    data : ReportData
        The toss's analysis.
    out_dir : pathlib.Path
        Output directory (created if needed); files ``fig_<key>.png``.
    dpi : int
        Resolution of the PNGs.

    Returns
    -------
    list of Figure
        One per figure written, in report order. A figure that fails is logged (warning) and
        written as a placeholder saying so; this function does not raise for it.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure as MplFigure

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fig = MplFigure()
    FigureCanvasAgg(fig)
    written: list[Figure] = []
    for key, title, filename, draw in FIGURE_SPECS:
        fig.clear()
        fig.set_layout_engine(None)
        fig.subplots_adjust(left=0.125, right=0.9, bottom=0.11, top=0.88, wspace=0.2,
                            hspace=0.2)
        try:
            caption = draw(fig, data)
        except Exception as exc:  # one broken figure must not sink the report
            logger.warning("figure %r failed: %s: %s", key, type(exc).__name__, exc)
            fig.clear()
            fig.set_layout_engine(None)
            fig.set_size_inches(6.0, 2.0)
            ax = fig.add_subplot(1, 1, 1)
            ax.set_axis_off()
            _note(ax, f"{title}: {NOT_AVAILABLE} ({type(exc).__name__}: {exc})", fontsize=10)
            caption = f"{title}: {NOT_AVAILABLE} — drawing failed ({type(exc).__name__}: {exc})."
        with atomic_path(out_dir / filename) as tmp:
            fig.savefig(tmp, format="png", dpi=dpi, facecolor="white")
        written.append(Figure(key=key, title=title, caption=caption, filename=filename))
        logger.debug("wrote %s", out_dir / filename)
    return written
