"""The two-circle calibration check (the paper's black coin with a white disk painted half way in).

Under orthographic projection with square pixels the rim (radius ρ) and the painted disk
(radius k·ρ) of one coin image as two ellipses with the same axis ratio and angle, major axes
in the ratio k, and the rim's major axis is the coin's radius in px, the same in every frame.
What breaks that, and how it shows:

- **coin thickness** (not a fault; modelled): the painted disk lies h/2 above the mid-plane
  whose image the silhouette's fit is centred on, so even orthographically the disk's centre is
  offset from the rim's by (h/2)·s·sin β = (h/ρ)/2 · a_rim · sin β along the minor axis
  (β the tilt, cos β the disk's b/a, s px/mm), and the silhouette's b/a exceeds cos β by
  (h/2ρ)·sin β;
- **perspective**: each ellipse's centre moves off the image of the circle's centre toward the
  near side by ≈ f·r²·sin 2β / (2Z²), more for the rim than for the disk, so the centre offset
  along the minor axis gains ≈ a²·(1 − k²)·cos β·sin β / f (f the focal length, px): it grows
  with tilt. Both offsets point the same way (toward the image of the heads normal), so the
  excess |offset| − thickness term is regressed on x = a²(1 − k²)·cos β·sin β, its slope
  estimating 1/f;
- **non-square pixels** (aspect α): the rim's major axis varies with its image angle θ,
  a ≈ A·(1 + δ·cos 2(θ − θ₀)) with δ ≈ (α − 1)/2;
- **moving depth**: a drifts in time;
- **wrong paint ratio**: inner a / rim a differs from toss.json's ``inner_disk_ratio``.

All in px and rad; ellipses in the convention of docs/conventions.md §1.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coinvision.geometry.ellipse import Ellipse
from coinvision.measure.types import FrameMeasurement
from coinvision.physics.coin import US_HALF_DOLLAR

_HALF_PI = 0.5 * math.pi


@dataclass(frozen=True)
class FrameCalibration:
    """The two ellipses of one frame compared (px, rad).

    Parameters
    ----------
    offset_px : float
        Distance between the inner disk's and the rim's centres.
    offset_major_px, offset_minor_px : float
        The offset (inner − rim centre) along the rim's major axis (cos θ, sin θ) and along its
        minor axis (−sin θ, cos θ) in (u, v); signed.
    offset_expected_px : float
        |offset_minor| expected orthographically from the coin's thickness, (h/ρ)/2·a·sin β.
    offset_excess_px : float
        |offset_minor_px| − offset_expected_px (≈ 0 orthographically; > 0, growing with tilt,
        under perspective).
    ratio_diff : float
        Rim b/a − inner b/a.
    ratio_diff_expected : float
        Its orthographic value from the thickness, (h/2ρ)·sin β.
    theta_diff : float
        Inner θ − rim θ wrapped to [−π/2, π/2), rad (meaningless near face-on).
    major_ratio : float
        Inner a / rim a (the painted radius ratio k orthographically).
    """

    offset_px: float
    offset_major_px: float
    offset_minor_px: float
    offset_expected_px: float
    offset_excess_px: float
    ratio_diff: float
    ratio_diff_expected: float
    theta_diff: float
    major_ratio: float


def frame_calibration(rim: Ellipse, inner: Ellipse, *,
                      coin_thickness_ratio: float = US_HALF_DOLLAR.thickness_ratio,
                      midplane: bool = False) -> FrameCalibration:
    """Compare the rim and inner-disk ellipses of one frame (see :class:`FrameCalibration`).

    ``coin_thickness_ratio`` is h/ρ (0 for a thin disk). The tilt β is taken from the inner
    disk's b/a (the silhouette's is widened by the thickness). ``midplane``: ``rim`` is the
    mid-plane ellipse (``FrameMeasurement.rim_mid``), not the silhouette, so its b/a carries
    no thickness term (its centre is the silhouette's).
    """
    c, s = math.cos(rim.theta), math.sin(rim.theta)
    du, dv = inner.cx - rim.cx, inner.cy - rim.cy
    along_major = c * du + s * dv
    along_minor = -s * du + c * dv
    cos_beta = min(inner.b / inner.a, 1.0)
    sin_beta = math.sqrt(max(1.0 - cos_beta * cos_beta, 0.0))
    expected = 0.5 * coin_thickness_ratio * rim.a * sin_beta
    dtheta = (inner.theta - rim.theta + _HALF_PI) % math.pi - _HALF_PI
    return FrameCalibration(
        offset_px=math.hypot(du, dv),
        offset_major_px=along_major,
        offset_minor_px=along_minor,
        offset_expected_px=expected,
        offset_excess_px=abs(along_minor) - expected,
        ratio_diff=rim.b / rim.a - cos_beta,
        ratio_diff_expected=0.0 if midplane else 0.5 * coin_thickness_ratio * sin_beta,
        theta_diff=dtheta,
        major_ratio=inner.a / rim.a,
    )


@dataclass(frozen=True, kw_only=True)
class CalibrationConfig:
    """Tolerances of the calibration check.

    Parameters
    ----------
    min_frames : int
        Fewest frames with both ellipses for a verdict.
    offset_tol_px : float
        Largest acceptable excess centre offset (median, or predicted at β = 45° from the
        growth with tilt), px.
    ratio_tol : float
        Largest acceptable |mean inner a / rim a − inner_disk_ratio|.
    aspect_tol : float
        Largest acceptable relative amplitude δ of the major axis's variation with 2θ
        (pixel aspect ≈ 1 + 2δ).
    depth_tol : float
        Largest acceptable relative drift of the major axis over the toss.
    major_tol : float
        Largest acceptable relative scatter of the major axis left after the model.
    z : float
        A deviation must also exceed z standard errors to be reported.
    """

    min_frames: int = 5
    offset_tol_px: float = 0.15
    ratio_tol: float = 0.01
    aspect_tol: float = 0.004
    depth_tol: float = 0.01
    major_tol: float = 0.01
    z: float = 4.0


DEFAULT_CALIBRATION = CalibrationConfig()


@dataclass(frozen=True)
class CalibrationReport:
    """Verdict of the two-circle check over a toss.

    Parameters
    ----------
    ok : bool
        True if nothing is wrong (no warnings).
    model : str
        ``"orthographic"``, ``"perspective?"``, ``"non-square pixels?"``, ``"moving depth?"``
        or ``"unchecked"`` (too few frames).
    verdict : str
        One line, e.g. ``"orthographic OK: centre offset median 0.12 px, radius ratio
        0.501 ± 0.003, rim major axis 41.8 ± 0.2 px"``.
    figures : dict
        The figures behind it (px, rad, dimensionless; NaN where not computed): ``n_frames``,
        ``n_frames_rim``, ``centre_offset_median_px``, ``centre_offset_excess_median_px``,
        ``perspective_slope`` (1/f, 1/px) and ``perspective_slope_se``, ``focal_length_px``
        (1/slope, inf if not positive), ``perspective_excess_45_px``,
        ``radius_ratio_mean``, ``radius_ratio_sd``, ``inner_disk_ratio``,
        ``axis_ratio_diff_median`` (after the thickness term), ``theta_diff_median``,
        ``rim_major_mean_px``, ``rim_major_sd_px``, ``aspect_amplitude`` (δ) and its ``_se``,
        ``aspect_angle`` (θ₀), ``pixel_aspect`` (≈ 1 + 2δ), ``depth_drift`` (relative change of
        a over the toss) and its ``_se``, ``rim_major_residual_rel_sd``.
    warnings : list of str
        What is wrong, in words.
    """

    ok: bool
    model: str
    verdict: str
    figures: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (summary.json's ``calibration``)."""
        return {"ok": self.ok, "model": self.model, "verdict": self.verdict,
                "figures": dict(self.figures), "warnings": list(self.warnings)}


def _rim(m: FrameMeasurement) -> Ellipse:
    """The rim's mid-plane ellipse if measured, else the silhouette's."""
    fit = m.rim_mid if m.rim_mid is not None else m.rim
    assert fit is not None
    return fit.ellipse


def _lstsq(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least squares y ≈ x·p: (p, standard errors of p, residual sd)."""
    p, *_ = np.linalg.lstsq(x, y, rcond=None)
    r = y - x @ p
    dof = max(len(y) - x.shape[1], 1)
    sd = float(np.sqrt(r @ r / dof))
    try:
        cov = np.linalg.inv(x.T @ x) * sd * sd
        se = np.sqrt(np.clip(np.diag(cov), 0, None))
    except np.linalg.LinAlgError:
        se = np.full(x.shape[1], np.inf)
    return p, se, sd


def check_calibration(measurements: Sequence[FrameMeasurement], *,
                      inner_disk_ratio: float = 0.5,
                      coin_thickness_ratio: float = US_HALF_DOLLAR.thickness_ratio,
                      config: CalibrationConfig = DEFAULT_CALIBRATION) -> CalibrationReport:
    """Check the camera model of a toss with the rim and the painted disk (see module doc).

    Parameters
    ----------
    measurements : sequence of FrameMeasurement
        The toss's frames; those with a usable rim (not edge-on) enter the major-axis checks,
        those with both ellipses the two-circle checks. The rim's mid-plane ellipse
        (``rim_mid``) is used where measured: a thick coin's silhouette fit overstates a by
        1–8 % as the tilt grows, which would read as a varying scale.
    inner_disk_ratio : float
        Painted radius over coin radius (toss.json).
    coin_thickness_ratio : float
        h/ρ of the coin (``Coin.thickness_ratio``); 0 for a thin disk.
    config : CalibrationConfig
        Tolerances.

    Returns
    -------
    CalibrationReport
    """
    cfg = config
    rims = [m for m in measurements if m.usable and "edge_on" not in m.flags]
    both = [m for m in rims if m.inner is not None]
    fig: dict[str, Any] = {"n_frames": len(both), "n_frames_rim": len(rims),
                           "inner_disk_ratio": float(inner_disk_ratio)}
    if len(both) < cfg.min_frames:
        msg = (f"calibration not checked: {len(both)} frames with both ellipses "
               f"(need {cfg.min_frames})")
        return CalibrationReport(False, "unchecked", msg, fig, [msg])
    warnings: list[str] = []
    models: list[str] = []
    pairs = _two_circle_figures(both, coin_thickness_ratio, fig)
    _check_perspective(pairs, fig, cfg, models, warnings)
    _check_paint_ratio(pairs.k_meas, inner_disk_ratio, fig, cfg, warnings)
    _check_rim_major(rims, fig, cfg, models, warnings)
    model = models[0] if models else "orthographic"
    summary = (f"centre offset median {fig['centre_offset_median_px']:.2f} px "
               f"({fig['centre_offset_excess_median_px']:+.2f} px beyond the coin's thickness "
               f"parallax), radius ratio "
               f"{fig['radius_ratio_mean']:.3f} ± {fig['radius_ratio_sd']:.3f}, rim major axis "
               f"{fig['rim_major_mean_px']:.1f} ± {fig['rim_major_sd_px']:.1f} px")
    if warnings:
        verdict = f"{model} check failed: " + "; ".join(warnings)
    else:
        verdict = f"{model} OK: {summary}"
    return CalibrationReport(not warnings, model, verdict, fig, warnings)


@dataclass(frozen=True)
class _TwoCircles:
    """Per frame with both ellipses (:func:`_two_circle_figures`), (n,) arrays.

    Attributes
    ----------
    excess : numpy.ndarray
        Centre offset beyond the coin's thickness term, px.
    k_meas : numpy.ndarray
        Measured inner/rim major-axis ratio.
    a_both : numpy.ndarray
        The rim's (mid-plane where measured) semi-major axis, px.
    c_in, s_in : numpy.ndarray
        cos and sin of the painted disk's tilt (its axis ratio b/a, at most 1).
    """

    excess: np.ndarray
    k_meas: np.ndarray
    a_both: np.ndarray
    c_in: np.ndarray
    s_in: np.ndarray


def _two_circle_figures(both: Sequence[FrameMeasurement], coin_thickness_ratio: float,
                        fig: dict[str, Any]) -> _TwoCircles:
    """:func:`frame_calibration` of each frame with both ellipses, and their medians in ``fig``.

    Adds ``centre_offset_median_px``, ``centre_offset_excess_median_px``,
    ``radius_ratio_mean``, ``radius_ratio_sd``, ``axis_ratio_diff_median``,
    ``theta_diff_median`` (over frames tilted to b/a < 0.9; rad) to ``fig``.
    """
    cal = [frame_calibration(_rim(m), m.inner.ellipse,  # type: ignore[union-attr]
                             coin_thickness_ratio=coin_thickness_ratio,
                             midplane=m.rim_mid is not None) for m in both]
    off = np.array([c.offset_px for c in cal])
    excess = np.array([c.offset_excess_px for c in cal])
    k_meas = np.array([c.major_ratio for c in cal])
    a_both = np.array([_rim(m).a for m in both])
    c_in = np.array([min(m.inner.ellipse.axis_ratio, 1.0) for m in both])  # type: ignore[union-attr]
    s_in = np.sqrt(1.0 - c_in * c_in)
    fig["centre_offset_median_px"] = float(np.median(off))
    fig["centre_offset_excess_median_px"] = float(np.median(excess))
    fig["radius_ratio_mean"] = float(np.mean(k_meas))
    fig["radius_ratio_sd"] = float(np.std(k_meas, ddof=1))
    fig["axis_ratio_diff_median"] = float(np.median([c.ratio_diff - c.ratio_diff_expected
                                                     for c in cal]))
    tilted = c_in < 0.9
    fig["theta_diff_median"] = (float(np.median([c.theta_diff for c, t in zip(cal, tilted)
                                                 if t])) if tilted.any() else float("nan"))
    return _TwoCircles(excess, k_meas, a_both, c_in, s_in)


def _check_perspective(pairs: _TwoCircles, fig: dict[str, Any], cfg: CalibrationConfig,
                       models: list[str], warnings: list[str]) -> None:
    """Perspective: the excess centre offset growing with tilt, slope 1/f (1/px).

    Adds ``perspective_slope``, ``perspective_slope_se``, ``focal_length_px`` and
    ``perspective_excess_45_px`` to ``fig``; appends ``perspective?`` and its warning.
    """
    kk = float(np.clip(np.median(pairs.k_meas), 0.0, 0.99))
    a_both = pairs.a_both
    x = a_both * a_both * (1.0 - kk * kk) * pairs.c_in * pairs.s_in
    p, se, _ = _lstsq(np.column_stack((np.ones_like(x), x)), pairs.excess)
    slope, slope_se = float(p[1]), float(se[1])
    a_mean = float(np.mean(a_both))
    excess45 = slope * a_mean * a_mean * (1.0 - kk * kk) * 0.5
    fig["perspective_slope"] = slope
    fig["perspective_slope_se"] = slope_se
    fig["focal_length_px"] = 1.0 / slope if slope > 0 else math.inf
    fig["perspective_excess_45_px"] = excess45
    grows = slope > cfg.z * slope_se and excess45 > cfg.offset_tol_px
    if grows or fig["centre_offset_excess_median_px"] > cfg.offset_tol_px:
        models.append("perspective?")
        f_txt = f", f ≈ {1.0 / slope:.0f} px" if slope > 0 else ""
        warnings.append(
            f"perspective?: the two centres are offset along the minor axis by "
            f"{fig['centre_offset_excess_median_px']:.2f} px (median) beyond the coin's "
            f"thickness, {excess45:.2f} px at 45° tilt, growing with tilt{f_txt}")


def _check_paint_ratio(k_meas: np.ndarray, inner_disk_ratio: float, fig: dict[str, Any],
                       cfg: CalibrationConfig, warnings: list[str]) -> None:
    """The measured inner/rim ratio against toss.json's ``inner_disk_ratio``; warns if off."""
    k_sem = fig["radius_ratio_sd"] / math.sqrt(len(k_meas))
    if abs(fig["radius_ratio_mean"] - inner_disk_ratio) > max(cfg.ratio_tol, cfg.z * k_sem):
        warnings.append(f"wrong paint ratio?: inner/rim major axes {fig['radius_ratio_mean']:.3f}"
                        f" ± {fig['radius_ratio_sd']:.3f}, toss.json inner_disk_ratio "
                        f"{inner_disk_ratio:.3f}")


def _check_rim_major(rims: Sequence[FrameMeasurement], fig: dict[str, Any],
                     cfg: CalibrationConfig, models: list[str], warnings: list[str]) -> None:
    """The rim's major axis a = A·(1 + δ cos 2(θ − θ0)) + drift (px): pixel aspect, depth drift.

    Adds ``rim_major_mean_px``, ``rim_major_sd_px``, ``aspect_amplitude`` (δ),
    ``aspect_amplitude_se``, ``aspect_angle`` (θ0, rad), ``pixel_aspect``, ``depth_drift``
    (relative, over the toss), ``depth_drift_se``, ``rim_major_residual_rel_sd`` to ``fig``
    (NaN with too few frames); appends ``non-square pixels?`` / ``moving depth?`` and warnings.
    """
    a_rim = np.array([_rim(m).a for m in rims])
    th = np.array([_rim(m).theta for m in rims])
    tt = np.array([m.t for m in rims], dtype=float)
    fig["rim_major_mean_px"] = float(np.mean(a_rim))
    fig["rim_major_sd_px"] = float(np.std(a_rim, ddof=1)) if len(a_rim) > 1 else float("nan")
    cols = [np.ones_like(a_rim), np.cos(2 * th), np.sin(2 * th)]
    span = float(tt.max() - tt.min()) if len(tt) else 0.0
    if span > 0:
        cols.append((tt - tt.mean()) / span)
    design = np.column_stack(cols)
    if not len(a_rim) > design.shape[1] + 1:
        for key in ("aspect_amplitude", "aspect_amplitude_se", "aspect_angle", "pixel_aspect",
                    "depth_drift", "depth_drift_se", "rim_major_residual_rel_sd"):
            fig[key] = float("nan")
        return
    p, se, sd = _lstsq(design, a_rim)
    h12 = math.hypot(p[1], p[2])
    amp = h12 / p[0]
    amp_se = (math.hypot(p[1] * se[1], p[2] * se[2]) / h12 if h12 > 0
              else math.hypot(se[1], se[2]) / math.sqrt(2.0)) / p[0]
    fig["aspect_amplitude"] = amp
    fig["aspect_amplitude_se"] = amp_se
    fig["aspect_angle"] = (0.5 * math.atan2(p[2], p[1])) % math.pi
    fig["pixel_aspect"] = (1.0 + amp) / (1.0 - amp)
    drift = float(p[3] / p[0]) if span > 0 else float("nan")
    drift_se = float(se[3] / p[0]) if span > 0 else float("nan")
    fig["depth_drift"] = drift
    fig["depth_drift_se"] = drift_se
    fig["rim_major_residual_rel_sd"] = sd / p[0]
    if amp > max(cfg.aspect_tol, cfg.z * amp_se):
        models.append("non-square pixels?")
        warnings.append(
            f"non-square pixels?: the rim's major axis varies with its image angle by "
            f"±{100 * amp:.1f}% (longest at θ = {math.degrees(fig['aspect_angle']):.0f}°): "
            f"pixel aspect ≈ {fig['pixel_aspect']:.3f}")
    if span > 0 and abs(drift) > max(cfg.depth_tol, cfg.z * drift_se):
        models.append("moving depth?")
        warnings.append(f"moving depth?: the rim's major axis drifts by {100 * drift:+.1f}% "
                        "over the toss (the coin moves toward or away from the camera)")
    if sd / p[0] > cfg.major_tol:
        warnings.append(f"the rim's major axis is not constant: scatter "
                        f"{100 * sd / p[0]:.1f}% after the model")
