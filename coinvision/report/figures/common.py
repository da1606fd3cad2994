"""Shared pieces of the report's figures: colours, the pure geometry helpers and tolerant accessors.

Conventions (docs/conventions.md §1): image (u, v) in px, u right, v down, origin at the top-left
pixel's centre; ellipse angle θ of the major axis from +u toward +v; normals in the camera frame
(X = +u, Y = −v, Z toward the viewer). Matplotlib is not imported here (only type names).
"""

from __future__ import annotations

import math
import textwrap
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.axes import Axes

NOT_AVAILABLE = "not available"

RIM_COLOR = "#e41a1c"      # fitted rim (silhouette) ellipse
INNER_COLOR = "#00c8ff"    # fitted painted inner-disk ellipse
NORMAL_COLOR = "#ffd000"   # resolved normal's image
DIM_ALPHA = 0.35           # opacity of frames not used for the estimate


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
