"""The report's figures: geometry helpers, overlay orientation, files, missing data."""

from __future__ import annotations

import logging
import math
import struct
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_figures_synth import R_PX, ellipse_of, make_report_data, raster_disk

from coinvision.report import figures as F
from coinvision.report.data import ReportData
from coinvision.report.figures import (
    Figure,
    draw_montage,
    ellipse_outline,
    montage_rows,
    normal_tip,
    precession_circle,
    write_figures,
)

KEYS = ["montage", "sphere", "tau", "p_psi", "calibration"]


def _png_size(path: Path) -> tuple[int, int]:
    raw = path.read_bytes()
    assert raw[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    assert raw[12:16] == b"IHDR"
    return struct.unpack(">II", raw[16:24])


def _normal_for(theta: float, beta: float) -> np.ndarray:
    """Heads-up unit normal whose disk image has major-axis angle θ and tilt β (docs/conventions.md
    §2)."""
    m = np.array([math.sin(theta), math.cos(theta)])  # minor-axis unit vector, camera X, Y
    return np.array([math.sin(beta) * m[0], math.sin(beta) * m[1], math.cos(beta)])


def _one_frame(normal: np.ndarray, *, cx: float = 80.0, cy: float = 64.0,
               inner: bool = False) -> ReportData:
    a, b, th = ellipse_of(normal, R_PX)
    row = {"frame": 0, "t": 0.0, "used": True, "flags": "", "rim_cx": cx, "rim_cy": cy,
           "rim_a": a, "rim_b": b, "rim_theta": th, "nx": normal[0], "ny": normal[1],
           "nz": normal[2]}
    frames = pd.DataFrame([row])
    img = raster_disk(cx, cy, normal, inner_ratio=0.5 if inner else 0.0)
    return ReportData(summary={}, frames=frames, t=np.zeros(1), raw_normals=normal[None],
                      normals=normal[None], get_image=lambda k: img)


def _orientation(cols: np.ndarray, rows: np.ndarray) -> float:
    """Major-axis angle of a pixel set, from +col toward +row, in [0, π)."""
    x, y = cols - cols.mean(), rows - rows.mean()
    return (0.5 * math.atan2(2 * np.mean(x * y), np.mean(x * x) - np.mean(y * y))) % math.pi


def _angle_diff(a: float, b: float, period: float = math.pi) -> float:
    d = (a - b) % period
    return min(d, period - d)


# --- pure geometry ---------------------------------------------------------------------------


@pytest.mark.parametrize("theta_deg", [0, 20, 45, 90, 135, 170, 180])
@pytest.mark.parametrize("beta_deg", [5, 45, 75])
def test_ellipse_outline_on_the_rasterised_disk(theta_deg: float, beta_deg: float) -> None:
    """Scaled-in outline points are on the coin, scaled-out points are off it (θ sweep)."""
    theta, beta = math.radians(theta_deg), math.radians(beta_deg)
    n = _normal_for(theta, beta)
    a, b, th = ellipse_of(n, R_PX)
    assert _angle_diff(th, theta) < 1e-9 or math.isclose(b, a)
    img = raster_disk(80.0, 64.0, n, inner_ratio=0.0).astype(float)
    inside_margin, outside_margin = 2.5, 2.5  # px
    for k, expect_coin in ((1.0 - inside_margin / b, True), (1.0 + outside_margin / b, False)):
        u, v = ellipse_outline(80.0, 64.0, k * a, k * b, th, n=90)
        vals = img[np.round(v).astype(int), np.round(u).astype(int)]
        if expect_coin:
            assert np.all(vals < 100), vals
        else:
            assert np.all(vals > 140), vals


def test_ellipse_outline_axes_and_closure() -> None:
    u, v = ellipse_outline(10.0, 20.0, 5.0, 2.0, math.radians(30), n=101)
    assert (u[0], v[0]) == pytest.approx((u[-1], v[-1]))
    # s = 0 is the end of the major axis: +u rotated toward +v by θ (v down).
    assert (u[0], v[0]) == pytest.approx((10 + 5 * math.cos(math.pi / 6),
                                          20 + 5 * math.sin(math.pi / 6)))
    r = np.hypot(u - 10, v - 20)
    assert r.max() == pytest.approx(5.0, rel=1e-3) and r.min() == pytest.approx(2.0, rel=1e-3)


def test_normal_tip_is_the_orthographic_image_of_the_normal() -> None:
    n = np.array([0.36, -0.48, 0.8])
    # docs/conventions.md §1: (X, Y, Z) -> (u0 + s X, v0 - s Y); the point centre + L·N, s = 1
    # px/px.
    tip = normal_tip(50.0, 40.0, 20.0, n)
    assert tip == pytest.approx((50.0 + 20.0 * 0.36, 40.0 + 20.0 * 0.48))
    # and it lies along the disk image's minor axis
    a, b, th = ellipse_of(n, 20.0)
    d = np.array(tip) - (50.0, 40.0)
    assert abs(d @ (math.cos(th), math.sin(th))) < 1e-9
    assert np.linalg.norm(d) == pytest.approx(math.sqrt(1 - (b / a) ** 2) * 20.0)


@pytest.mark.parametrize("psi", [0.0, 0.4, math.pi / 2, 2.5, math.pi])
@pytest.mark.parametrize("axis", [(0, 0, 1), (1, 0, 0), (0.3, -0.8, 0.52)])
def test_precession_circle(psi: float, axis: tuple[float, float, float]) -> None:
    m = np.asarray(axis, float) / np.linalg.norm(axis)
    c = precession_circle(axis, psi, n=73)
    np.testing.assert_allclose(np.linalg.norm(c, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.arccos(np.clip(c @ m, -1, 1)), psi, atol=1e-6)
    if 0.1 < psi < math.pi - 0.1:  # counter-clockwise about M̂ (docs/conventions.md §3)
        assert np.all(np.cross(c[:-1], c[1:]) @ m > 0)


def test_montage_rows() -> None:
    df = pd.DataFrame({"frame": np.arange(100), "rim_a": np.where(np.arange(100) % 10 == 0,
                                                                  np.nan, 20.0)})
    rows = montage_rows(df, 12)
    assert len(rows) == 12 and len(set(rows)) == 12 and np.all(np.diff(rows) > 0)
    assert not np.any(rows % 10 == 0)  # frames with a rim fit preferred
    assert rows[0] <= 2 and rows[-1] >= 97
    assert list(montage_rows(df.iloc[:5], 12)) == [0, 1, 2, 3, 4]
    assert montage_rows(df.iloc[:0], 12).size == 0
    no_rim = pd.DataFrame({"frame": np.arange(30)})
    assert len(montage_rows(no_rim, 12)) == 12


# --- the montage overlay on screen -------------------------------------------------------------


def _render(draw, data: ReportData):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure as MplFigure

    fig = MplFigure(dpi=100)
    canvas = FigureCanvasAgg(fig)
    draw(fig, data)
    canvas.draw()
    buf = np.asarray(canvas.buffer_rgba())[..., :3].astype(int)
    return fig, buf


@pytest.mark.parametrize("theta_deg", [0, 30, 60, 90, 120, 150, 178])
def test_montage_overlay_orientation_on_screen(theta_deg: float) -> None:
    """In the rendered PNG the coin, its red rim ellipse and the normal line up (v down)."""
    theta = math.radians(theta_deg)
    n = _normal_for(theta, math.radians(60))
    data = _one_frame(n)
    fig, buf = _render(draw_montage, data)
    ax = fig.axes[0]
    h = buf.shape[0]
    xc, yc = ax.transData.transform((80.0, 64.0))
    ccol, crow = xc, h - yc  # display y is up, buffer rows go down
    scale = abs(ax.transData.transform((80.0 + R_PX, 64.0))[0] - xc)  # display px per image px
    rows, cols = np.mgrid[0:buf.shape[0], 0:buf.shape[1]]
    near = np.hypot(cols - ccol, rows - crow) < 1.1 * scale
    R, G, B = buf[..., 0], buf[..., 1], buf[..., 2]
    red = near & (R > 170) & (G < 90) & (B < 90)
    coin = near & (R < 70) & (abs(R - G) < 8) & (abs(G - B) < 8)
    yellow = near & (R > 200) & (G > 150) & (B < 90)
    assert red.sum() > 50 and coin.sum() > 200 and yellow.sum() > 10
    # screen (col, row) has the image's orientation: the angle from +u toward +v is θ
    assert _angle_diff(_orientation(cols[coin], rows[coin]), theta) < math.radians(2)
    assert _angle_diff(_orientation(cols[red], rows[red]), theta) < math.radians(2)
    assert np.hypot(cols[red].mean() - cols[coin].mean(),
                    rows[red].mean() - rows[coin].mean()) < 0.03 * scale
    # the normal arrow points along (n_X, −n_Y) on screen
    dy = rows[yellow].mean() - crow
    dx = cols[yellow].mean() - ccol
    assert _angle_diff(math.atan2(dy, dx), math.atan2(-n[1], n[0]), 2 * math.pi) < math.radians(8)


def test_montage_inner_ellipse_inside_rim() -> None:
    n = _normal_for(math.radians(40), math.radians(50))
    data = _one_frame(n, inner=True)
    a, b, th = ellipse_of(n, R_PX)
    frames = data.frames.assign(inner_cx=80.0, inner_cy=64.0, inner_a=0.5 * a, inner_b=0.5 * b,
                                inner_theta=th)
    fig, _ = _render(draw_montage, replace(data, frames=frames))
    lines = fig.axes[0].lines
    colours = [ln.get_color() for ln in lines]
    assert F.RIM_COLOR in colours and F.INNER_COLOR in colours
    inner = lines[colours.index(F.INNER_COLOR)]
    u, v = inner.get_data()
    img = data.get_image(0)
    vals = img[np.round(v).astype(int), np.round(u).astype(int)]
    # the cyan outline runs along the white disk's edge: white on one side, black on the other
    assert 60 < np.median(vals) < 220


# --- files ----------------------------------------------------------------------------------


class _Records(logging.Handler):
    def __init__(self) -> None:
        super().__init__(level=logging.WARNING)
        self.records: list[logging.LogRecord] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.records.append(record)


@pytest.fixture(scope="module")
def full_run(tmp_path_factory: pytest.TempPathFactory
             ) -> tuple[list[Figure], Path, list[logging.LogRecord]]:
    out = tmp_path_factory.mktemp("figs")
    handler = _Records()
    log = logging.getLogger("coinvision")
    log.addHandler(handler)
    try:
        figs = write_figures(make_report_data(), out, dpi=80)
    finally:
        log.removeHandler(handler)
    return figs, out, handler.records


NOT_AVAILABLE_WORD = "not available"


def test_write_figures_files(full_run: tuple[list[Figure], Path, list]) -> None:
    figs, out, _ = full_run
    assert [f.key for f in figs] == KEYS
    assert len({f.filename for f in figs}) == len(figs)
    for f in figs:
        assert f.title and f.caption and NOT_AVAILABLE_WORD not in f.caption
        w, h = _png_size(out / f.filename)
        assert 300 <= w <= 2000 and 150 <= h <= 2000, (f.key, w, h)
        assert (out / f.filename).stat().st_size > 5000
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temp files left


def test_full_data_logs_nothing(full_run: tuple[list[Figure], Path, list]) -> None:
    assert not [r.getMessage() for r in full_run[2]]


def _strip(data: ReportData, case: str) -> ReportData:
    fr = data.frames
    if case == "no_images":
        return replace(data, get_image=None)
    if case == "no_up_no_tau":
        return replace(data, up=None, tau_params=None)
    if case == "no_axis_no_psi":
        return replace(data, axis=None, psi=None, summary={**data.summary, "psi": None,
                                                          "psi_ci95": None})
    if case == "empty":
        return ReportData(summary={}, frames=pd.DataFrame(), t=np.zeros(0),
                          raw_normals=np.zeros((0, 3)), normals=np.zeros((0, 3)))
    if case == "nan_columns":
        num = [c for c in fr.columns if c not in ("frame", "t", "used", "flags")]
        return replace(data, frames=fr.assign(**{c: np.nan for c in num}),
                       normals=np.full_like(data.normals, np.nan))
    if case == "few_columns":
        return replace(data, frames=fr[["frame", "t"]], summary={"toss": "x"})
    if case == "one_frame":
        return replace(data, frames=fr.iloc[:1], t=data.t[:1], normals=data.normals[:1],
                       raw_normals=data.raw_normals[:1])
    if case == "odd_summary":
        return replace(data, summary={"calibration": "verdict as a plain string",
                                      "psi": "nan", "p": None, "psi_ci95": [None, 1.0],
                                      "p_ci95": "n/a"})
    if case == "csv_like":  # frames read back from frames.csv: strings and empty cells
        csv = fr.astype(object).where(fr.notna(), "")
        csv["used"] = fr["used"].map({True: "true", False: "false"})
        return replace(data, frames=csv)
    if case == "image_raises":
        def boom(k: int) -> np.ndarray:
            raise OSError(f"frame {k} unreadable")
        return replace(data, get_image=boom)
    raise AssertionError(case)


CASES = ["no_images", "no_up_no_tau", "no_axis_no_psi", "empty", "nan_columns", "few_columns",
         "one_frame", "odd_summary", "csv_like", "image_raises"]


@pytest.mark.parametrize("case", CASES)
def test_missing_data_does_not_raise(case: str, tmp_path: Path,
                                    caplog: pytest.LogCaptureFixture) -> None:
    data = _strip(make_report_data(n_frames=24), case)
    with caplog.at_level(logging.WARNING, logger="coinvision"):
        figs = write_figures(data, tmp_path, dpi=40)
    assert [f.key for f in figs] == KEYS
    for f in figs:
        _png_size(tmp_path / f.filename)
    failed = [r for r in caplog.records if "failed" in r.getMessage()]
    assert not failed, [r.getMessage() for r in failed]  # handled, not by the safety net
    caps = {f.key: f.caption for f in figs}
    if case == "no_up_no_tau":
        assert NOT_AVAILABLE_WORD in caps["tau"]
    if case == "no_axis_no_psi":
        assert NOT_AVAILABLE_WORD in caps["sphere"] and NOT_AVAILABLE_WORD in caps["p_psi"]
    if case in ("no_images", "image_raises"):
        assert NOT_AVAILABLE_WORD in caps["montage"]
    if case == "empty":
        assert all(NOT_AVAILABLE_WORD in caps[k] for k in ("montage", "tau", "calibration"))
    if case == "image_raises":
        assert any("unreadable" in r.getMessage() for r in caplog.records)


def test_a_failing_figure_becomes_a_placeholder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                               caplog: pytest.LogCaptureFixture) -> None:
    def broken(fig, data):
        raise RuntimeError("boom")

    specs = (("tau", "τ", "fig_tau.png", broken), *F.FIGURE_SPECS[3:4])
    monkeypatch.setattr(F, "FIGURE_SPECS", specs)
    with caplog.at_level(logging.WARNING, logger="coinvision"):
        figs = write_figures(make_report_data(n_frames=12), tmp_path, dpi=40)
    assert [f.key for f in figs] == ["tau", "p_psi"]
    assert "not available" in figs[0].caption and "boom" in figs[0].caption
    _png_size(tmp_path / "fig_tau.png")
    assert any("boom" in r.getMessage() for r in caplog.records)


def test_importing_report_modules_does_not_import_matplotlib() -> None:
    code = ("import sys, coinvision.report.data, coinvision.report.figures, "
            "coinvision.report.html; sys.exit('matplotlib' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


# --- calibration figure ---------------------------------------------------------------------


def test_robust_limits(rng: np.random.Generator) -> None:
    y = np.r_[40.0 + rng.normal(0.0, 0.3, 60), 195.0, 114.0, np.nan]
    lo, hi = F.robust_limits(y)
    bulk = y[np.isfinite(y) & (y < 100)]
    assert lo < bulk.min() and hi > bulk.max() and hi < 100
    lo, hi = F.robust_limits(np.array([-0.3, -0.1, -0.2]), include=0.0)
    assert lo < -0.3 and hi > 0.0
    lo, hi = F.robust_limits(np.full(5, 22.0))
    assert lo < 22.0 < hi
    assert F.robust_limits(np.array([np.nan])) == (0.0, 1.0)


def test_calibration_prefers_the_measure_stage_columns() -> None:
    """With mid_a / cal_* columns (measure stage) those are plotted; outliers go off scale."""
    data = make_report_data(n_frames=40)
    fr = data.frames.copy()
    fr["mid_a"] = fr["rim_a"] - 0.6  # the silhouette of a thick coin is wider than its mid-plane
    fr.loc[5, "rim_a"] = 150.0       # an edge-on silhouette fit
    fr.loc[6, "mid_a"] = 150.0
    fr["cal_major_ratio"] = 0.5
    fr["cal_offset_excess_px"] = np.where(fr["inner_a"].notna(), -0.2, np.nan)
    fig, _ = _render(F.draw_calibration, replace(data, frames=fr))
    ax_a, ax_b, ax_c = fig.axes[:3]
    lo, hi = ax_a.get_ylim()
    assert lo < float(fr["mid_a"].median()) < hi and hi < 100
    assert "mid-plane" in ax_a.get_title()
    assert any("off scale" in t.get_text() for t in ax_a.get_legend().get_texts())
    lo, hi = ax_c.get_ylim()
    assert lo < -0.2 and hi > 0.0  # the orthographic expectation 0 is in view
    assert "beyond the thickness" in ax_c.get_title()
    lo, hi = ax_b.get_ylim()
    assert lo < 0.5 < hi and "mid-plane" in ax_b.get_title()


@pytest.mark.parametrize("axis", [(0.3, 0.8, 0.52), (1, 0, 0), (0, 0, 1), (0, 0, -1),
                                  (0.2, -0.9, -0.4)])
def test_sphere_view_sees_the_circle_open(axis: tuple[float, float, float]) -> None:
    """The viewer sits 55° off M̂, on the camera's side, so the circle about M̂ shows open."""
    m = np.asarray(axis, float) / np.linalg.norm(axis)
    elev, azim = np.radians(F.sphere_view(m))
    eye_mpl = np.array([np.cos(elev) * np.cos(azim), np.cos(elev) * np.sin(azim), np.sin(elev)])
    eye = np.array([eye_mpl[0], eye_mpl[2], -eye_mpl[1]])  # inverse of (X, Y, Z) -> (X, -Z, Y)
    assert math.degrees(math.acos(np.clip(eye @ m, -1, 1))) == pytest.approx(55.0, abs=1e-6)
    assert eye[2] >= -1e-9 or abs(m[2]) > 0.999
    np.testing.assert_allclose(F._to_mpl(np.eye(3)), [[1, 0, 0], [0, 0, 1], [0, -1, 0]])
    assert F.sphere_view(None) == (18.0, -62.0)
