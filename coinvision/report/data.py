"""What the report's figures are drawn from: one toss's analysis, flattened to arrays.

The analysis stage (``coinvision.pipeline``) fills a :class:`ReportData`; the figure and HTML
writers (``coinvision.report.figures``, ``coinvision.report.html``) only read it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import numpy as np
    import pandas as pd


@dataclass(frozen=True)
class ReportData:
    """One toss's results, ready to plot.

    Parameters
    ----------
    summary : dict
        The ``summary.json`` content (docs/contract.md keys: ``psi``, ``psi_ci95``, ``p``, ...).
    frames : pandas.DataFrame
        The ``frames.csv`` content: one row per frame, columns ``frame``, ``t``, ``used``,
        ``flags``, ``rim_cx`` … ``inner_theta`` (px, rad, docs/conventions.md §1), ``nx``, ``ny``,
        ``nz``.
    t : numpy.ndarray
        (n,) times, s, of the frames whose normals were resolved.
    raw_normals : numpy.ndarray
        (n, 3) one Lemma-1 candidate per frame *before* sign resolution (the scrambled
        sequence of the paper's Fig. 13a), camera frame.
    normals : numpy.ndarray
        (n, 3) the resolved heads normals (Fig. 13b), camera frame.
    axis : numpy.ndarray or None
        (3,) unit M̂ (the fitted plane's normal, oriented by the rotation sense).
    psi : float or None
        The reported ψ, rad.
    up : numpy.ndarray or None
        (3,) the up direction K in the camera frame (from the centre's track), if known.
    tau_params : dict or None
        Theorem-1* fit of τ(t) = N·K: keys ``A``, ``B``, ``omega`` (rad/s), ``phase`` (rad).
    get_image : callable or None
        ``get_image(frame_index) -> 2-D array or None``: re-reads a frame for the montage.
    extra : dict
        Anything else a figure may use (e.g. calibration per-frame figures).
    """

    summary: dict[str, Any]
    frames: pd.DataFrame
    t: np.ndarray
    raw_normals: np.ndarray
    normals: np.ndarray
    axis: np.ndarray | None = None
    psi: float | None = None
    up: np.ndarray | None = None
    tau_params: dict[str, float] | None = None
    get_image: Callable[[int], np.ndarray | None] | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def finite_or_none(x: Any) -> float | None:
    """``x`` as a finite float, else None (booleans, strings, NaN, inf, None are not numbers)."""
    if isinstance(x, bool):
        return None
    try:
        f = float(x)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def interval_or_none(x: Any) -> tuple[float, float] | None:
    """A ``[lo, hi]`` pair (or ``{"lo", "hi"}``) of finite floats, ordered, else None."""
    if x is None or isinstance(x, str):
        return None
    if isinstance(x, dict):
        x = (x.get("lo"), x.get("hi"))
    try:
        lo, hi = (finite_or_none(v) for v in x)
    except (TypeError, ValueError):
        return None
    if lo is None or hi is None:
        return None
    return (min(lo, hi), max(lo, hi))
