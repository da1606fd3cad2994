"""The calibration figure: per-frame checks of the camera model and the calibration verdict."""

from __future__ import annotations

import textwrap
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from coinvision.report.data import ReportData, finite_or_none
from coinvision.report.figures.common import (
    NOT_AVAILABLE,
    RIM_COLOR,
    _col,
    _note,
    _used,
    robust_limits,
)

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure as MplFigure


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
    """The first finite value under any of ``keys`` in :func:`_calibration_dicts`, else None."""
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
    notes: list[str] = []
    # (a) the coin's radius in px: the mid-plane ellipse (thickness modelled) where the
    # measure stage gives it, else the silhouette's (which a thick coin widens).
    mid_a = _col(df, "mid_a")
    use_mid = bool(np.isfinite(mid_a).any())
    major = mid_a if use_mid else _col(df, "rim_a")
    _major_panel(axs[0, 0], x, major, used, use_mid, notes)
    _ratio_panel(axs[0, 1], data, x, major, used, use_mid, notes)
    use_excess = _offset_panel(axs[1, 0], data, df, used, notes)
    for a_ in axs.flat[:3]:
        a_.tick_params(labelsize=7)
    _verdict_panel(axs[1, 1], data)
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


def _scatter(ax: Axes, xx: np.ndarray, yy: np.ndarray, used: np.ndarray, *,
             include: float | None = None) -> int:
    """Plot the finite (xx, yy), filled where ``used``, outliers as triangles on the edge.

    The y limits are :func:`robust_limits` (with ``include``). Returns the number of finite
    points (0: nothing drawn).
    """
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


def _major_panel(ax: Axes, x: np.ndarray, major: np.ndarray, used: np.ndarray, use_mid: bool,
                 notes: list[str]) -> None:
    """Panel (a): the coin's semi-major axis ``major`` (px) against the frame ``x``."""
    if _scatter(ax, x, major, used):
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


def _ratio_panel(ax: Axes, data: ReportData, x: np.ndarray, major: np.ndarray,
                 used: np.ndarray, use_mid: bool, notes: list[str]) -> None:
    """Panel (b): the painted radius ratio inner a / ``major`` and the painted ratio if known."""
    df = data.frames if data.frames is not None else pd.DataFrame()
    ratio = _col(df, "cal_major_ratio")
    if not np.isfinite(ratio).any():
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = _col(df, "inner_a") / major
    if _scatter(ax, x, ratio, used):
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


def _offset_panel(ax: Axes, data: ReportData, df: pd.DataFrame, used: np.ndarray,
                  notes: list[str]) -> bool:
    """Panel (c): centre offsets (px) against the tilt β (deg); True if beyond the thickness.

    Beyond the thickness term where the measure stage computed it (``cal_offset_excess_px``,
    0 orthographically), else the raw offset of the two centres with the thickness term drawn.
    """
    rim_a, inner_a = _col(df, "rim_a"), _col(df, "inner_a")
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio_in = _col(df, "inner_b") / inner_a  # the painted disk has no thickness bias
        ratio_ba = np.where(np.isfinite(ratio_in), ratio_in, _col(df, "rim_b") / rim_a)
        tilt = np.degrees(np.arccos(np.clip(ratio_ba, 0.0, 1.0)))
    excess = _col(df, "cal_offset_excess_px")
    use_excess = bool(np.isfinite(excess).any())
    if use_excess:
        off = excess
    else:
        off = np.hypot(_col(df, "inner_cx") - _col(df, "rim_cx"),
                       _col(df, "inner_cy") - _col(df, "rim_cy"))
    if _scatter(ax, tilt, off, used, include=0.0):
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
    return use_excess


def _verdict_panel(ax: Axes, data: ReportData) -> None:
    """Panel (d): the calibration verdict (:func:`_verdict_lines`), coloured by its ok-flag."""
    ax.set_axis_off()
    text, ok = _verdict_lines(data)
    color = {True: "#1a7f37", False: "#b42318", None: "0.25"}[ok]
    head = {True: "Calibration OK", False: "Calibration NOT OK", None: "Calibration"}[ok]
    ax.text(0.02, 0.98, head, transform=ax.transAxes, ha="left", va="top", fontsize=10,
            fontweight="bold", color=color)
    ax.text(0.02, 0.86, text, transform=ax.transAxes, ha="left", va="top", fontsize=7.5,
            color="0.15")
