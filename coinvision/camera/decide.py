"""The camera model of a toss: orthographic, or pinhole with a focal length (issue 7).

:func:`decide_camera` chooses, in this order:

1. ``CameraConfig.mode = "orthographic"``: orthographic, whatever else is known;
2. a focal length given as an option (``CameraConfig.focal_px``, source ``"option"``) or in
   toss.json (``focal_length_px``, source ``"toss.json"``);
3. otherwise (``mode = "auto"``) the focal length estimated from the concentric pairs, the rim
   and the painted disk carried to the mid-plane (:func:`coinvision.camera.pairs.
   concentric_pairs`, :func:`coinvision.camera.estimate_focal_length`), source
   ``"estimated"``; ``mode = "pinhole"`` requires an estimate (or a given f).

The pinhole model is then kept only if it matters: where the orthographic Lemma-1 normals are
within ``agree_deg`` of the perspective ones in every frame (95th percentile;
:func:`coinvision.camera.orthographic_bias_deg`), or 1/f is not significantly
above 0, the model is ``"orthographic"`` and the pipeline's results are exactly the
orthographic pipeline's. The principal point is the image centre ((W − 1)/2, (H − 1)/2) unless
given. Units: px, degrees where named ``_deg``.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from coinvision.camera.bias import orthographic_bias_deg
from coinvision.camera.focal import FocalLengthEstimate, estimate_focal_length
from coinvision.camera.lens import Intrinsics
from coinvision.camera.pairs import PerspectiveConfig, concentric_pairs, pose_se_floors
from coinvision.camera.pinhole import PinholeCamera
from coinvision.camera.poses import circle_poses
from coinvision.camera.settings import FocalLengthConfig
from coinvision.ingest.metadata import TossMeta
from coinvision.measure.calibration import CalibrationReport
from coinvision.measure.types import FrameMeasurement

__all__ = ["CAMERA_MODES", "CameraConfig", "CameraModel", "calibration_with_camera",
           "decide_camera", "refine_focal_length"]

log = logging.getLogger(__name__)

CAMERA_MODES = ("auto", "orthographic", "pinhole")

MotionResiduals = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
                           tuple[np.ndarray, int]]
"""(normals, t, se_tilt, se_azimuth) -> (whitened residuals, frames fitted) of a motion model."""


@dataclass(frozen=True, kw_only=True)
class CameraConfig:
    """Settings of the camera decision (keyword-only).

    Parameters
    ----------
    mode : {"auto", "orthographic", "pinhole"}
        See the module docstring.
    focal_px : float or None
        A focal length given by the user, px (overrides toss.json).
    principal_point : (float, float) or None
        (u₀, v₀), px; None: the image centre.
    agree_deg : float
        The orthographic model is kept where its normals are within this of the pinhole
        ones (95th percentile over the frames), degrees.
    passes : int
        Rounds of (carry the disk to the mid-plane with the current camera, estimate f).
    min_separation_px : float
        Frames whose two tilts the thickness offset does not tell apart by this are left out
        of the estimate (:func:`~coinvision.camera.pairs.concentric_pairs`).
    focal : FocalLengthConfig
        Settings of :func:`~coinvision.camera.estimate_focal_length`.
    refine : bool
        Refine an estimated f by the precession model (:func:`refine_focal_length`).
    refine_range : (float, float)
        Search range of the refinement, as factors of the first estimate.
    refine_grid : int
        Log-spaced trial values of f in that range, before a bounded 1-D minimisation.
    refine_min_frames : int
        Fewest kept frames with a trusted disk for the refinement (else all kept frames).
    refine_cap : float
        Cap on each frame's whitened squared residual (σ² units): robustness.
    refine_blocks : int
        The refined f's standard error is a delete-one-block jackknife over this many blocks
        of consecutive frames (each block left out in turn, f refitted): the toss's own
        spread, which sees the misfit that the residuals' curvature misses (the silhouette's
        and the painted disk's fit biases change slowly along the toss, so neighbouring
        frames' residuals are correlated). Scaled by t₀.₉₇₅(B − 1)/z₀.₉₇₅ so that ±1.96·se
        is the jackknife's Student-t 95 % interval (B − 1 degrees of freedom); the larger of
        it and the curvature's error is reported. 0: the curvature's error only.
    refine_passes : int
        Most rounds of (refine f, resolve the signs again at it): the refinement recomputes
        only the frames the sign resolution kept at the f it starts from, and at a first
        estimate far off (the close study's seed 4: 601 px against 893) the painted disk's
        frames are outliers there and left out. A round is repeated while the refined f
        moved by more than its own standard error (:func:`refine_moved`).
    refine_orthographic_dchi2 : float
        In ``auto`` mode the refinement returns "orthographic" when the orthographic normals
        (f → ∞) fit the precession model within this Δχ² (scaled) of the best f.
    perspective : PerspectiveConfig
        Settings of the perspective normals (:mod:`coinvision.normals.perspective`), passed
        on to the estimate stage with the pinhole camera.
    """

    mode: str = "auto"
    focal_px: float | None = None
    principal_point: tuple[float, float] | None = None
    agree_deg: float = 0.25
    passes: int = 2
    min_separation_px: float = 1.0
    focal: FocalLengthConfig = field(default_factory=FocalLengthConfig)
    refine: bool = True
    refine_range: tuple[float, float] = (0.6, 1.7)
    refine_grid: int = 25
    refine_min_frames: int = 8
    refine_cap: float = 25.0
    refine_orthographic_dchi2: float = 9.0
    refine_blocks: int = 10
    refine_passes: int = 3
    perspective: PerspectiveConfig = field(default_factory=PerspectiveConfig)

    def __post_init__(self) -> None:
        if self.mode not in CAMERA_MODES:
            raise ValueError(f"camera mode must be one of {CAMERA_MODES}, got {self.mode!r}")
        if self.focal_px is not None and not (self.focal_px > 0 and math.isfinite(self.focal_px)):
            raise ValueError(f"focal length must be a positive number of px, got "
                             f"{self.focal_px!r}")
        if not (self.agree_deg >= 0 and self.passes >= 1 and self.refine_passes >= 1):
            raise ValueError(f"invalid CameraConfig: {self}")


@dataclass(frozen=True)
class CameraModel:
    """The camera model a toss is analysed with (summary.json's ``camera``).

    Parameters
    ----------
    model : {"orthographic", "pinhole"}
        The model used.
    f_px, se_f_px : float
        Focal length and its standard error, px (``inf`` when unknown or orthographic by
        estimate; a given f has se 0). An estimated f not refined by the precession model
        (``f_refined`` False: the refinement not run, failed or inconclusive) has the
        concentric pairs' standard error combined with their model error,
        √(se² + se_model²) (``FocalLengthEstimate.se_model_f_px``): their own scatter does not
        see the bias the frames share (the close study's seed 4: 600.7 ± 11.6 px against a
        true 892.8; ± 249 px with it).
    u0, v0 : float
        Principal point, px.
    source : {"default", "option", "toss.json", "estimated"}
        Where f came from ("default": nothing known and nothing estimable, orthographic).
    f_lower_bound_px : float
        When the estimate found no significant perspective: f is above this (else NaN).
    bias_deg_median, bias_deg_max : float
        How far the orthographic normals are from the pinhole ones over the toss's frames,
        degrees (NaN when no finite f).
    n_frames : int
        Frames in the estimate (0 if f was given).
    text : str
        One line for the calibration report, e.g. ``"perspective: f = 1570 ± 30 px; the
        orthographic model would bias normals by up to 6.0°"``.
    estimate : FocalLengthEstimate or None
        The estimate itself, if one was made.
    dist_coeffs : tuple of float
        The lens distortion the edge points were undistorted with (OpenCV's order; ()
        none).
    readout_s : float
        The rolling-shutter readout the outlines were corrected for, s (0: none).
    f_refined : bool
        An estimated f was refined by the precession model (:func:`refine_focal_length`);
        False for the concentric pairs' estimate alone and for a given f (summary.json:
        null unless the model is pinhole with f estimated).
    """

    model: str
    f_px: float
    se_f_px: float
    u0: float
    v0: float
    source: str
    f_lower_bound_px: float = float("nan")
    bias_deg_median: float = float("nan")
    bias_deg_max: float = float("nan")
    n_frames: int = 0
    text: str = ""
    estimate: FocalLengthEstimate | None = field(default=None, repr=False)
    dist_coeffs: tuple[float, ...] = ()
    readout_s: float = 0.0
    f_refined: bool = False

    @property
    def pinhole(self) -> PinholeCamera | None:
        """The pinhole camera if the model is ``"pinhole"``, else None."""
        if self.model != "pinhole":
            return None
        return PinholeCamera(self.f_px, self.u0, self.v0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (non-finite numbers as None): model, f_px, se_f_px, source, principal
        point, f_lower_bound_px, bias figures, n_frames, text, dist_coeffs,
        rolling_shutter_readout_s, f_refined (null unless the model is pinhole with f estimated)."""
        def num(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None
        return {"model": self.model, "f_px": num(self.f_px), "se_f_px": num(self.se_f_px),
                "source": self.source, "principal_point": [self.u0, self.v0],
                "f_lower_bound_px": num(self.f_lower_bound_px),
                "orthographic_bias_deg_median": num(self.bias_deg_median),
                "orthographic_bias_deg_max": num(self.bias_deg_max),
                "n_frames": int(self.n_frames), "text": self.text,
                "dist_coeffs": list(self.dist_coeffs) or None,
                "rolling_shutter_readout_s": float(self.readout_s),
                "f_refined": (bool(self.f_refined) if self.source == "estimated"
                              and self.model == "pinhole" else None)}


def _bias(measurements: Sequence[FrameMeasurement], camera: PinholeCamera,
          ratio: float) -> np.ndarray:
    rims = []
    for m in measurements:
        if not m.usable or "edge_on" in m.flags:
            continue
        fit = m.rim_mid if m.rim_mid is not None and m.rim_mid else m.rim
        if fit is not None and fit and fit.ellipse.b > 0:
            rims.append(fit.ellipse)
    if not rims:
        return np.zeros(0)
    try:
        return orthographic_bias_deg(camera, rims, ratio=ratio)
    except ValueError as exc:
        log.debug("orthographic bias not computed: %s", exc)
        return np.zeros(0)


def _with_bias(cam: CameraModel, measurements: Sequence[FrameMeasurement], ratio: float,
               agree_deg: float) -> CameraModel:
    """Fill the bias figures; fall back to orthographic where the models agree."""
    pin = PinholeCamera(cam.f_px, cam.u0, cam.v0)
    bias = _bias(measurements, pin, ratio)
    med = float(np.median(bias)) if len(bias) else float("nan")
    top = float(np.max(bias)) if len(bias) else float("nan")
    p95 = float(np.percentile(bias, 95)) if len(bias) else float("nan")
    se_txt = f" ± {cam.se_f_px:.0f}" if cam.se_f_px > 0 and math.isfinite(cam.se_f_px) else ""
    src = {"estimated": "estimated", "option": "given", "toss.json": "from toss.json"}.get(
        cam.source, cam.source)
    if math.isfinite(p95) and p95 <= agree_deg:
        text = (f"orthographic: f = {cam.f_px:.0f}{se_txt} px ({src}), but the orthographic "
                f"normals are within {top:.2f}° of the pinhole ones")
        return replace(cam, model="orthographic", bias_deg_median=med, bias_deg_max=top,
                       text=text)
    text = (f"perspective: f = {cam.f_px:.0f}{se_txt} px ({src}); the orthographic model "
            f"would bias normals by up to {top:.1f}° (median {med:.1f}°)")
    return replace(cam, model="pinhole", bias_deg_median=med, bias_deg_max=top, text=text)


def decide_camera(measurements: Sequence[FrameMeasurement], meta: TossMeta, *,
                  image_size: tuple[int, int], config: CameraConfig | None = None,
                  intrinsics: Intrinsics | None = None) -> CameraModel:
    """The camera model of a toss (module docstring).

    Parameters
    ----------
    measurements : sequence of FrameMeasurement
        The measure stage's output.
    meta : TossMeta
        Coin dimensions, ``inner_disk_ratio``, ``focal_length_px``.
    image_size : (int, int), keyword-only
        (width, height) of the frames, px (for the default principal point).
    config : CameraConfig, optional, keyword-only
    intrinsics : Intrinsics, optional, keyword-only
        The camera's intrinsics from toss.json or its calibration file
        (:func:`coinvision.camera.lens.intrinsics_from_meta`): f = fx and the principal
        point (cx, cy) of the ideal image the measurements are in (``CameraConfig``'s
        ``focal_px`` and ``principal_point`` override them).

    Returns
    -------
    CameraModel
    """
    cam = _decide(measurements, meta, image_size=image_size, config=config,
                  intrinsics=intrinsics)
    dist = intrinsics.dist if intrinsics is not None and intrinsics.distorts else ()
    return replace(cam, dist_coeffs=tuple(dist), readout_s=meta.rolling_shutter_readout_s)


def _decide(measurements: Sequence[FrameMeasurement], meta: TossMeta, *,
            image_size: tuple[int, int], config: CameraConfig | None = None,
            intrinsics: Intrinsics | None = None) -> CameraModel:
    """:func:`decide_camera` without the lens fields."""
    cfg = config or CameraConfig()
    w, h = image_size
    centre = (0.5 * (w - 1), 0.5 * (h - 1)) if intrinsics is None else \
        (intrinsics.cx, intrinsics.cy)
    u0, v0 = cfg.principal_point or centre
    ratio = meta.inner_disk_ratio
    inf, nan = math.inf, math.nan
    if cfg.mode == "orthographic":
        return CameraModel("orthographic", inf, inf, u0, v0, "option",
                           text="orthographic (chosen)")
    given = cfg.focal_px if cfg.focal_px is not None else (
        intrinsics.fx if intrinsics is not None else meta.focal_length_px)
    if given is not None:
        source = "option" if cfg.focal_px is not None else "toss.json"
        cam = CameraModel("pinhole", float(given), 0.0, u0, v0, source)
        if cfg.mode == "pinhole":
            return _with_bias(cam, measurements, ratio, -1.0)
        return _with_bias(cam, measurements, ratio, cfg.agree_deg)
    camera: PinholeCamera | None = None
    est: FocalLengthEstimate | None = None
    n_pairs = 0
    for _ in range(cfg.passes):
        _, pairs = concentric_pairs(measurements, meta, camera,
                                    min_separation_px=cfg.min_separation_px)
        n_pairs = len(pairs)
        try:
            est = estimate_focal_length(pairs, principal_point=(u0, v0), ratio=ratio,
                                        config=cfg.focal)
        except ValueError as exc:
            log.info("focal length not estimated: %s", exc)
            est = None
            break
        if est.orthographic:
            break
        camera = PinholeCamera(est.f_px, u0, v0)
    if est is None:
        text = (f"orthographic: the focal length cannot be estimated ({n_pairs} frames with "
                "both circles)")
        return CameraModel("orthographic", inf, inf, u0, v0, "default", nan, text=text)
    if est.orthographic:
        text = (f"orthographic: no significant perspective in {est.n_used} frames "
                f"(f > {est.f_lower_bound_px:.0f} px)")
        return CameraModel("orthographic", inf, inf, u0, v0, "estimated",
                           est.f_lower_bound_px, n_frames=est.n_used, text=text, estimate=est)
    # the pairs' own scatter and their model error (a bias the frames share); the
    # refinement, where it succeeds, replaces both by its own
    se = (math.hypot(est.se_f_px, est.se_model_f_px) if math.isfinite(est.se_model_f_px)
          else est.se_f_px)
    cam = CameraModel("pinhole", est.f_px, se, u0, v0, "estimated", nan,
                      n_frames=est.n_used, estimate=est)
    return _with_bias(cam, measurements, ratio, -1.0 if cfg.mode == "pinhole" else cfg.agree_deg)


def calibration_with_camera(report: CalibrationReport, camera: CameraModel) -> CalibrationReport:
    """The calibration report with the camera decision added (additively).

    ``model`` becomes ``"perspective"`` when the pinhole model is used (else unchanged, e.g.
    ``"orthographic"``); the camera's line is appended to the verdict; ``figures`` gains
    ``camera_model``, ``camera_f_px``, ``camera_f_se_px``, ``camera_f_source``,
    ``camera_f_lower_bound_px``, ``orthographic_bias_deg_median``, ``orthographic_bias_deg_max``.
    Under the pinhole model the check's own ``perspective?`` warning is answered, and dropped.
    """
    fig = dict(report.figures)
    fig.update({"camera_model": camera.model, "camera_f_px": camera.f_px,
                "camera_f_se_px": camera.se_f_px, "camera_f_source": camera.source,
                "camera_f_lower_bound_px": camera.f_lower_bound_px,
                "orthographic_bias_deg_median": camera.bias_deg_median,
                "orthographic_bias_deg_max": camera.bias_deg_max})
    warnings = list(report.warnings)
    model = report.model
    if camera.model == "pinhole":
        warnings = [w for w in warnings if not w.startswith("perspective?")]
        model = "perspective"
    verdict = report.verdict
    if len(warnings) != len(report.warnings):  # the perspective? warning was answered
        verdict = (f"{model} check failed: " + "; ".join(warnings) if warnings
                   else f"{model} OK")
    if camera.text:
        verdict = f"{verdict}; {camera.text}" if verdict else camera.text
    return replace(report, ok=not warnings, model=model, verdict=verdict, figures=fig,
                   warnings=warnings)


def _jackknife_se(cost_on: Any, n: int, f_hat: float, se0: float, *, blocks: int,
                  min_rows: int) -> float:
    """Delete-one-block jackknife standard error of the refined f, px.

    The ``n`` rows (in time order) are cut into ``blocks`` runs of consecutive frames; with
    each run left out, f is refitted (bounded 1-D minimisation of ``cost_on(f, rows)`` within
    ±max(8·se0, 5 %) of ``f_hat``) and se² = (B − 1)/B · Σ (f_b − f̄)². Returns 0 where
    fewer than 2 blocks can be left out with ``min_rows`` rows kept."""
    from scipy.optimize import minimize_scalar

    b = min(blocks, n // 2)
    if b < 2 or n - -(-n // b) < min_rows:
        return 0.0
    edges = np.linspace(0, n, b + 1).round().astype(int)
    half = max(8.0 * se0, 0.05 * f_hat)
    fs = []
    for k in range(b):
        keep = np.r_[np.arange(0, edges[k]), np.arange(edges[k + 1], n)]
        try:
            res = minimize_scalar(lambda f, keep=keep: cost_on(float(f), keep)[0],
                                  bounds=(f_hat - half, f_hat + half), method="bounded",
                                  options={"xatol": 1e-4 * f_hat})
        except (ValueError, np.linalg.LinAlgError):
            continue
        fs.append(float(res.x))
    if len(fs) < 2:
        return 0.0
    fs_a = np.asarray(fs)
    m = len(fs_a)
    return float(math.sqrt((m - 1) / m * np.sum((fs_a - fs_a.mean()) ** 2)))


def _student_factor(dof: int) -> float:
    """t₀.₉₇₅(dof) / z₀.₉₇₅: scales a standard error estimated with ``dof`` degrees of
    freedom so that ±1.96·se is its Student-t 95 % interval."""
    from scipy.stats import norm, t

    return float(t.ppf(0.975, dof) / norm.ppf(0.975))


def refine_focal_length(measurements: Sequence[FrameMeasurement], fns: Sequence[Any],
                        frames: np.ndarray, chosen: np.ndarray, used: np.ndarray,
                        normals: np.ndarray, camera: CameraModel, meta: TossMeta, *,
                        motion_residuals: MotionResiduals,
                        config: CameraConfig | None = None) -> CameraModel:
    """Refine f so that the frames' perspective normals follow one precession (docs/conventions.md
    §3).

    With the signs resolved at a first f, each kept frame's normal is recomputed for trial
    focal lengths (the two-fold pose of the painted disk where it was trusted — its conic is
    measured far better than the silhouette's —, else of the rim; the pose nearer the chosen
    normal, with its face sign), the precession model (:func:`coinvision.normals.model.
    fit_precession`) is fitted, and Σ min(r_k², cap) of its whitened residuals is minimised
    over f. A wrong f bends the normals by an amount that changes as the coin crosses the
    field and turns, which no single precession absorbs; this is independent of the
    silhouette's centre, whose shading bias limits the concentric-pair estimate.

    Parameters
    ----------
    measurements : sequence of FrameMeasurement
    fns : sequence of FrameNormals
        The toss's normals (their ``source``, ``se_tilt``, ``se_azimuth`` are used).
    frames, chosen, used, normals : numpy.ndarray
        The sign resolution at the first f: frame indices, chosen rows (0–1 heads seen, 2–3
        tails seen), kept mask and chosen heads normals (n, 3) (``TossEstimate`` fields).
    camera : CameraModel
        The first estimate (pinhole).
    meta : TossMeta
    motion_residuals : callable, keyword-only
        ``(normals (n, 3), t (n,), se_tilt (n,), se_azimuth (n,)) -> (whitened residuals,
        n_frames)`` of the precession model fitted to those normals (the pipeline passes
        :func:`coinvision.pipeline.precession_residuals`; the camera does not depend on
        the motion model's code).
    config : CameraConfig, optional, keyword-only

    Returns
    -------
    CameraModel
        ``camera`` with the refined f and its standard error (the larger of the cost's
        curvature, scaled by the robust χ² per degree of freedom, and a delete-one-block
        jackknife over runs of consecutive frames, ``CameraConfig.refine_blocks``), or
        ``camera`` unchanged if there are too few frames or the refinement fails.
    """
    cfg = config or CameraConfig()
    if camera.model != "pinhole" or not math.isfinite(camera.f_px):
        return camera
    rows = _refine_rows(measurements, fns, frames, chosen, used, normals, meta, cfg, camera)
    if rows is None:
        return camera
    cost_on = _RefineCost(rows, camera.u0, camera.v0, motion_residuals, cfg.refine_cap)
    try:
        f_hat, at_edge, c0, n_fit, curv, c_inf = _minimise_refine_cost(cost_on, camera.f_px,
                                                                       cfg)
    except (ValueError, np.linalg.LinAlgError) as exc:
        log.info("focal length refinement failed: %s", exc)
        return camera
    s2 = max(c0 / max(2 * n_fit - 5, 1), 1.0)
    se = math.sqrt(2.0 * s2 / curv) if curv > 0 else math.inf
    if math.isfinite(se) and cfg.refine_blocks >= 2:
        se_jack = _jackknife_se(cost_on, len(rows), f_hat, se, blocks=cfg.refine_blocks,
                                min_rows=cfg.refine_min_frames)
        se_jack *= _student_factor(min(cfg.refine_blocks, len(rows) // 2) - 1)
        log.debug("focal length: curvature se %.2f px, block jackknife se %.2f px", se,
                  se_jack)
        se = max(se, se_jack)
    if cfg.mode == "auto" and (c_inf - c0) / s2 < cfg.refine_orthographic_dchi2:
        text = (f"orthographic: the precession model fits as well without perspective "
                f"(Δχ² = {(c_inf - c0) / s2:.1f} over {len(rows)} frames)")
        log.info("focal length refinement: %s", text)
        return replace(camera, model="orthographic", f_px=math.inf, se_f_px=math.inf,
                       f_lower_bound_px=f_hat, n_frames=len(rows), text=text)
    if at_edge or not math.isfinite(se):
        log.info("focal length refinement inconclusive (f = %.0f px at the edge of the "
                 "range or flat cost); keeping %.0f px", f_hat, camera.f_px)
        return camera
    log.info("focal length refined by the precession model: %.0f -> %.0f ± %.0f px "
             "(%d frames)", camera.f_px, f_hat, se, len(rows))
    refined = replace(camera, f_px=f_hat, se_f_px=se, n_frames=len(rows), f_refined=True)
    agree = cfg.agree_deg if cfg.mode == "auto" else -1.0
    return _with_bias(refined, measurements, meta.inner_disk_ratio, agree)


def refine_moved(before: CameraModel, after: CameraModel) -> bool:
    """Whether a refinement moved f by more than the refined f's standard error (then the
    frames kept at the former f may not be those the refined f keeps: refine again). False
    when it left the camera unchanged or decided it orthographic."""
    if after is before or after.model != "pinhole" or before.model != "pinhole":
        return False
    return abs(after.f_px - before.f_px) > after.se_f_px


#: One frame of the refinement (:func:`_refine_rows`): inner disk?, its Ellipse (px), the
#: circle's radius (mm), the face sign (±1), the chosen heads normal (3,), t (s), se_tilt and
#: se_azimuth (rad).
_RefineRow = tuple[bool, Any, float, float, np.ndarray, float, float, float]


def _refine_rows(measurements: Sequence[FrameMeasurement], fns: Sequence[Any],
                 frames: np.ndarray, chosen: np.ndarray, used: np.ndarray, normals: np.ndarray,
                 meta: TossMeta, cfg: CameraConfig, camera: CameraModel
                 ) -> list[_RefineRow] | None:
    """The kept frames :func:`refine_focal_length` recomputes, in time order (None: too few).

    Each frame's painted-disk conic where its normal came from the disk, else the rim's
    (mid-plane where measured); only the disk's frames if there are ``refine_min_frames``
    of them. Their errors are the perspective normals' (:func:`_refine_floors`).
    """
    radius = 0.5 * meta.coin_diameter_mm
    by_m = {int(m.frame): m for m in measurements}
    by_f = {int(f.frame): f for f in fns}
    rows = []
    for k in np.nonzero(used)[0]:
        fr = int(frames[k])
        m, fn = by_m.get(fr), by_f.get(fr)
        if m is None or fn is None or chosen[k] < 0:
            continue
        inner = fn.source == "inner" and m.inner is not None and bool(m.inner)
        fit = m.inner if inner else (m.rim_mid if m.rim_mid is not None and m.rim_mid
                                     else m.rim)
        if fit is None or not fit:
            continue
        rad = meta.inner_disk_ratio * radius if inner else radius
        floor_t, floor_a = _refine_floors(inner, fit is m.rim_mid, fit.ellipse, rad, camera,
                                          meta, cfg.perspective)
        rows.append((inner, fit.ellipse, rad, 1.0 if chosen[k] < 2 else -1.0, normals[k],
                     float(m.t), math.hypot(fn.se_tilt, floor_t),
                     math.hypot(fn.se_azimuth, floor_a)))
    n_inner = sum(r[0] for r in rows)
    if n_inner >= cfg.refine_min_frames:
        rows = [r for r in rows if r[0]]
    if len(rows) < cfg.refine_min_frames:
        return None
    t = np.array([r[5] for r in rows])
    order = np.argsort(t, kind="stable")
    return [rows[j] for j in order]


def _refine_floors(inner: bool, mid: bool, ellipse: Any, radius_mm: float,
                   camera: CameraModel, meta: TossMeta, pcfg: PerspectiveConfig
                   ) -> tuple[float, float]:
    """The (tilt, azimuth) error floors, rad, that the perspective normals
    (:func:`coinvision.camera.pairs.pose_se_floors`) add to a frame's orthographic errors,
    for a refinement row's conic at the first f. The orthographic errors model the thick
    coin's outline, these poses do not: without the floors the silhouette's frames (≈ 2.5°
    off at the true f with ≈ 0.06° errors) saturate the capped cost."""
    kind = "inner" if inner else ("mid" if mid else "silhouette")
    pose = circle_poses(ellipse, PinholeCamera(camera.f_px, camera.u0, camera.v0),
                        radius_mm)[0] if kind == "mid" else None
    fold = 0.5 * meta.coin_thickness_mm / (0.5 * meta.coin_diameter_mm)
    return pose_se_floors(kind, pose, ellipse.a, fold, pcfg)


class _RefineCost:
    """Σ min(r_k², cap) of the precession model's whitened residuals at a trial f (px).

    Called as ``cost(f, sel=None) -> (cost, n_fit)``: the normals of the rows ``sel`` (all if
    None) recomputed with the pinhole camera (f, u0, v0) — the pose nearer the chosen normal,
    with its face sign — and the motion model fitted to them (``n_fit`` frames).
    """

    def __init__(self, rows: list[_RefineRow], u0: float, v0: float,
                 motion_residuals: MotionResiduals, cap: float) -> None:
        self.rows = rows
        self.u0, self.v0 = u0, v0
        self.motion_residuals = motion_residuals
        self.cap = cap
        self.t = np.array([r[5] for r in rows])
        self.se_t = np.array([r[6] for r in rows])
        self.se_a = np.array([r[7] for r in rows])

    def __call__(self, f: float, sel: np.ndarray | None = None) -> tuple[float, int]:
        """The cost and the number of frames fitted, at f (px), over the rows ``sel``."""
        pin = PinholeCamera(f, self.u0, self.v0)
        idx = np.arange(len(self.rows)) if sel is None else sel
        nv = np.empty((len(idx), 3))
        for j, r in enumerate(idx):
            _, ell, rad, sgn, n0, *_rest = self.rows[int(r)]
            poses = circle_poses(ell, pin, rad)
            best = max(poses, key=lambda p: float(sgn * p.normal @ n0))
            nv[j] = sgn * best.normal
        residuals, n_fit = self.motion_residuals(nv, self.t[idx], self.se_t[idx],
                                                 self.se_a[idx])
        return float(np.sum(np.minimum(residuals ** 2, self.cap))), n_fit


def _minimise_refine_cost(cost: _RefineCost, f0: float, cfg: CameraConfig
                          ) -> tuple[float, bool, float, int, float, float]:
    """Minimise ``cost`` over f ∈ f0 × ``refine_range`` (px): a log grid, then bounded.

    Returns
    -------
    f_hat : float
        The minimiser, px.
    at_edge : bool
        The grid's minimum was at an end of the range.
    c0 : float
        The cost at f_hat; ``n_fit`` its number of frames fitted.
    n_fit : int
    curv : float
        Its second difference at f_hat ± 1 %, 1/px².
    c_inf : float
        The cost at 10⁴ × f0 (nearly orthographic).

    Raises
    ------
    ValueError, numpy.linalg.LinAlgError
        From the poses or the motion fit.
    """
    from scipy.optimize import minimize_scalar

    lo, hi = cfg.refine_range
    grid = f0 * np.geomspace(lo, hi, cfg.refine_grid)
    costs = np.array([cost(float(f))[0] for f in grid])
    i = int(np.argmin(costs))
    a, b = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
    res = minimize_scalar(lambda f: cost(float(f))[0], bounds=(a, b), method="bounded",
                          options={"xatol": 1e-4 * grid[i]})
    f_hat = float(res.x)
    c0, n_fit = cost(f_hat)
    h = 0.01 * f_hat
    cp, cm = cost(f_hat + h)[0], cost(f_hat - h)[0]
    c_inf = cost(1e4 * f0)[0]
    curv = (cp - 2 * c0 + cm) / (h * h)
    return f_hat, i in (0, len(grid) - 1), c0, n_fit, curv, c_inf
