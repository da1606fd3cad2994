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

One module per figure (``montage``, ``sphere``, ``tau``, ``p_psi``, ``calibration``), each with
its ``draw_<key>(fig, data) -> caption``; ``common`` holds the colours, the pure geometry
helpers and the tolerant accessors they share; this package's :data:`FIGURE_SPECS` lists them
in report order and :func:`write_figures` writes them. To add a figure: a module with its
``draw_<key>`` and one entry in :data:`FIGURE_SPECS` (docs/architecture.md).

Matplotlib is imported only inside the drawing functions (object-oriented API with the Agg
canvas, no pyplot, no global backend switch): importing ``coinvision.report.figures`` is cheap,
and nothing else in the package imports it unless plotting (``--no-plots`` never does).

Every figure copes with missing data (no images, no marker, few frames, no τ fit, NaNs): it draws
what it can and says "not available" for the rest. A figure that fails unexpectedly is logged
and replaced by a placeholder naming the error; :func:`write_figures` does not raise for it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from coinvision.ioutil import atomic_path
from coinvision.report.data import ReportData
from coinvision.report.figures.calibration import draw_calibration
from coinvision.report.figures.common import (
    DIM_ALPHA,
    INNER_COLOR,
    NORMAL_COLOR,
    NOT_AVAILABLE,
    RIM_COLOR,
    _note,
    ellipse_outline,
    normal_tip,
    precession_circle,
    robust_limits,
)
from coinvision.report.figures.montage import draw_montage, montage_rows
from coinvision.report.figures.p_psi import draw_p_psi
from coinvision.report.figures.sphere import _to_mpl as _to_mpl  # the tests check it
from coinvision.report.figures.sphere import draw_sphere, sphere_view
from coinvision.report.figures.tau import draw_tau

__all__ = [
    "DIM_ALPHA",
    "FIGURE_SPECS",
    "INNER_COLOR",
    "NORMAL_COLOR",
    "NOT_AVAILABLE",
    "RIM_COLOR",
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
