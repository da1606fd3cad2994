"""The p(ψ) figure (the paper's Fig. 3): p(ψ) on [0, π] with this toss's ψ and p."""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

import numpy as np

from coinvision.report.data import ReportData, finite_or_none, interval_or_none
from coinvision.report.figures.common import NOT_AVAILABLE, RIM_COLOR

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure as MplFigure

logger = logging.getLogger(__name__)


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
    _p_psi_axes(ax)
    psi = finite_or_none(s.get("psi"))
    if psi is None:
        psi = finite_or_none(data.psi)
    p = finite_or_none(s.get("p"))
    _psi_and_p_marks(ax, s, psi, p, notes)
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


def _p_psi_axes(ax: Axes) -> None:
    """The axes' guides, limits, ticks at multiples of π/4 (rad) and labels."""
    ax.axhline(0.5, color="0.6", lw=0.6, ls=":")
    for x in (np.pi / 4, np.pi / 2, 3 * np.pi / 4):
        ax.axvline(x, color="0.85", lw=0.6, zorder=0)
    ax.set_xlim(0.0, np.pi)
    ax.set_ylim(0.45, 1.02)
    ax.set_xticks([0, np.pi / 4, np.pi / 2, 3 * np.pi / 4, np.pi],
                  ["0", "π/4", "π/2", "3π/4", "π"])
    ax.set_xlabel("ψ (rad)")
    ax.set_ylabel("p(ψ): same side as started")


def _psi_and_p_marks(ax: Axes, s: dict[str, Any], psi: float | None, p: float | None,
                     notes: list[str]) -> None:
    """ψ (rad, vertical line) and p (horizontal line) with their 95 % bands from summary ``s``.

    Appends to ``notes`` what was not available.
    """
    psi_ci = interval_or_none(s.get("psi_ci95"))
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
