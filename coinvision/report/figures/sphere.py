"""The sphere figure (the paper's Fig. 13 a/b): the normals on the unit sphere, camera frame.

Camera frame (docs/conventions.md §1): X = +u, Y = −v (up in the image), Z toward the viewer.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from coinvision.report.data import ReportData, finite_or_none
from coinvision.report.figures.common import (
    NOT_AVAILABLE,
    RIM_COLOR,
    _array3,
    _unit3,
    precession_circle,
)

if TYPE_CHECKING:  # pragma: no cover - typing only
    from matplotlib.figure import Figure as MplFigure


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
    notes: list[str] = []
    view = sphere_view(data.axis)
    ax = _sphere_axes(fig, 1, "(a) raw candidates, in sequence", view)
    n_raw = _raw_panel(ax, _array3(data.raw_normals), notes)
    ax = _sphere_axes(fig, 2, "(b) resolved normals, fitted circle", view)
    n_res = _resolved_panel(ax, _array3(data.normals), notes)
    _axis_and_circle(ax, data, notes)
    cap = (f"Normals on the unit sphere, camera frame (the paper's Fig. 13). (a) The {n_raw} "
           "Lemma-1 candidates as computed frame by frame, before sign resolution, joined in "
           f"time order and numbered. (b) The {n_res} resolved heads normals (colour = time; "
           "joined in time order: consecutive normals should be short chords of the circle, "
           "long chords are jumps), "
           "the fitted circle at angle ψ about M̂ (red) and M̂ (black arrow).")
    if notes:
        cap += " " + "; ".join(notes).capitalize() + "."
    return cap


def _raw_panel(ax: Any, raw: np.ndarray, notes: list[str]) -> int:
    """Panel (a): the finite rows of the (n, 3) raw candidates, joined and numbered; their count.

    Appends to ``notes`` what was not available.
    """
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
    return len(raw)


def _resolved_panel(ax: Any, res: np.ndarray, notes: list[str]) -> int:
    """Panel (b): the finite rows of the (n, 3) resolved normals, coloured by time; their count."""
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
    return len(res)


def _axis_and_circle(ax: Any, data: ReportData, notes: list[str]) -> None:
    """Panel (b)'s M̂ (arrow) and the circle at angle ψ (rad) about it, when known."""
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
