"""The τ figure (the paper's Fig. 5): τ(t) = N·K of the resolved normals and its fit."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from coinvision.report.data import ReportData, finite_or_none
from coinvision.report.figures.common import NOT_AVAILABLE, RIM_COLOR, _array3, _unit3

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure as MplFigure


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
    _tau_fit(ax, data.tau_params or {}, t, notes)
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


def _tau_fit(ax: Axes, tp: dict[str, Any], t: np.ndarray, notes: list[str]) -> None:
    """The fitted A + B cos(ω t + θ₀) over the clip's times ``t`` (s; drawn in ms).

    ``tp`` holds A, B, omega (rad/s) and phase (rad); without them a note is appended instead.
    """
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
