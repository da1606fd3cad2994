"""One toss through the whole pipeline: ingest → measure → normals → estimate.

:func:`analyse_toss` runs the stages named by a pipeline configuration on an opened toss and
returns a :class:`TossAnalysis`; it does no file output (that is ``coinvision.report.run``).
A toss that cannot be analysed (too few usable frames, no coin) is not an exception here:
the analysis carries ``error`` and whatever was measured.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from coinvision import __version__
from coinvision.blas import one_thread
from coinvision.camera.decide import (
    CameraConfig,
    CameraModel,
    calibration_with_camera,
    decide_camera,
    refine_focal_length,
    refine_moved,
)
from coinvision.camera.lens import RollingShutter, intrinsics_from_meta
from coinvision.camera.shutter import (
    ShutterCorrection,
    centre_row_times,
    centre_track,
    fit_rotation,
    midplane_outline,
    resolve_mirror,
)
from coinvision.errors import AnalysisError
from coinvision.estimate.status import toss_status
from coinvision.estimate.toss import EstimateConfig, TossEstimate, estimate_toss
from coinvision.ingest.readahead import ReadAhead
from coinvision.ingest.toss import Toss
from coinvision.jit import join_background, set_up_in_background
from coinvision.measure.background import BackgroundModel, SegmentationChoice, choose_segmentation
from coinvision.measure.calibration import CalibrationReport, check_calibration
from coinvision.measure.config import MeasureConfig
from coinvision.measure.flight import Flight, FlightConfig, find_flight, mark_outside
from coinvision.measure.frame import PointMap, measure_frames
from coinvision.measure.sample_frames import hold_sample
from coinvision.measure.table import COLUMNS as MEASURE_COLUMNS
from coinvision.measure.table import format_csv, measurement_rows
from coinvision.measure.types import FrameMeasurement
from coinvision.normals.candidates import NormalsConfig, normals_for_toss
from coinvision.normals.model import fit_precession, initial_guess
from coinvision.normals.signs import SignsConfig, face_entries
from coinvision.pipeline_config import PipelineConfig, build_stage_config

if TYPE_CHECKING:
    import pandas as pd

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class TossAnalysis:
    """The result of running a pipeline on one toss.

    Parameters
    ----------
    toss : Toss
        The opened toss (lazy frames, metadata, fps).
    pipeline : PipelineConfig
        The configuration that was run.
    measurements : list of FrameMeasurement
        One per frame of the clip, in order.
    calibration : CalibrationReport
        The two-circle calibration check.
    estimate : TossEstimate or None
        ψ, p and the rest; None if the toss could not be analysed.
    error : str or None
        Why the toss could not be analysed (one line), else None.
    warnings : list of str
        Every warning of every stage, in order.
    camera : CameraModel or None
        The camera model the normals were computed with (issue 7; summary.json ``camera``).
    segmentation : SegmentationChoice or None
        How the coin was segmented: against a background model or by threshold
        (summary.json ``segmentation``).
    flight : Flight or None
        The flight window (summary.json ``flight``); frames outside it are flagged
        ``not_in_flight``.
    uncertain : tuple of str
        Why an estimated ψ is not to be trusted (:mod:`coinvision.estimate.status`); empty
        when it is (status ``ok``).
    """

    toss: Toss
    pipeline: PipelineConfig
    measurements: list[FrameMeasurement]
    calibration: CalibrationReport
    estimate: TossEstimate | None
    error: str | None = None
    warnings: list[str] = field(default_factory=list)
    camera: CameraModel | None = None
    segmentation: SegmentationChoice | None = None
    flight: Flight | None = None
    uncertain: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        """True if ψ was estimated."""
        return self.estimate is not None

    @property
    def status(self) -> str:
        """``ok``, ``uncertain`` (ψ estimated, but see :attr:`uncertain`) or ``error``."""
        if self.estimate is None:
            return "error"
        return "uncertain" if self.uncertain else "ok"


def stage_configs(pipeline: PipelineConfig, toss: Toss
                  ) -> tuple[MeasureConfig, NormalsConfig, str, SignsConfig, EstimateConfig]:
    """The stage configuration objects of ``pipeline``, with the toss's coin filled in."""
    src = pipeline.source
    measure_kw = {"coin_thickness_ratio": toss.meta.coin.thickness_ratio, **pipeline.measure}
    measure = build_stage_config(MeasureConfig, measure_kw, stage="measure", source=src)
    normals = build_stage_config(NormalsConfig, pipeline.normals, stage="normals", source=src)
    signs_kw = dict(pipeline.signs)
    method = str(signs_kw.pop("method", "global"))
    signs = build_stage_config(SignsConfig, signs_kw, stage="signs", source=src)
    estimate = build_stage_config(EstimateConfig, pipeline.estimate, stage="estimate",
                                  source=src)
    return measure, normals, method, signs, estimate


def precession_residuals(normals: np.ndarray, t: np.ndarray, se_tilt: np.ndarray,
                         se_azimuth: np.ndarray) -> tuple[np.ndarray, int]:
    """The precession model's whitened residuals for the focal length's refinement."""
    fit = fit_precession(normals, t, se_tilt=se_tilt, se_azimuth=se_azimuth,
                         init=initial_guess(normals, t))
    return fit.residuals, fit.n


#: Under a rolling shutter the measure stage's residual tests (made before the outline is
#: un-sheared) are widened by this factor; the un-sheared fits are then held to the usual RMS.
ROLLING_SHUTTER_RELAX = 8.0
#: The first pass's angular standard-error floor, rad (sheared outlines: 1–2° errors).
ROLLING_SHUTTER_SE_FLOOR = math.radians(2.0)


def _measure_rolling(toss: Toss, cfg: MeasureConfig, point_map: PointMap | None,
                     estimate_cfg: EstimateConfig, normals_cfg: NormalsConfig, signs_method: str,
                     signs_cfg: SignsConfig, warnings: list[str], *,
                     background: BackgroundModel | None = None,
                     frames: Any = None) -> list[FrameMeasurement]:
    """The measurements of a rolling-shutter toss (``coinvision.camera.shutter``).

    A first pass measures the outlines as seen (residual tests widened; each frame at its
    centre row's time) and keeps their edge points; the coin's rotation vector ω_N·M̂ is
    fitted so that the un-sheared outlines are conics (:func:`~coinvision.camera.shutter.
    fit_rotation`, at the first pass's ω_N) and told from its orthographic mirror by the
    painted disk's offset (:func:`~coinvision.camera.shutter.resolve_mirror`); the second
    pass measures each edge point moved to its frame's reference time. Falls back to the
    first pass, with a warning, if the correction cannot be made. ``frames``: the toss's
    frames as the first pass reads them (:func:`~coinvision.measure.sample_frames.
    hold_sample`; default ``toss.frames``)."""
    from coinvision.geometry.disk_normals import normal_candidates_array

    height = int(toss.frames.shape[0])
    shutter = RollingShutter(toss.meta.rolling_shutter_readout_s, height)
    # (no edge model: a sheared outline is not the ellipse or silhouette the model draws)
    relaxed = replace(cfg, max_rms_px=ROLLING_SHUTTER_RELAX * cfg.max_rms_px,
                      max_residual_px=ROLLING_SHUTTER_RELAX * cfg.max_residual_px,
                      edge_model_passes=0)
    seen: dict[int, dict[str, np.ndarray]] = {}

    def keep(p: np.ndarray, k: int, name: str) -> np.ndarray:
        q = point_map(p, k, name) if point_map is not None else np.asarray(p, float)
        seen.setdefault(int(k), {})[name] = q
        return q

    first = centre_row_times(measure_frames(toss.frames if frames is None else frames,
                                            relaxed, point_map=keep, background=background),
                             shutter)
    frame_t = {i: toss.frames.time_of(i) for i in range(len(toss.frames))}  # no decoding
    # the sheared outlines' normals are off by a degree or two and their inner/rim centre
    # offsets (the tilt cue) by far more: the first pass trusts neither
    rough = replace(normals_cfg, tilt_cue=False,
                    se_floor=max(normals_cfg.se_floor, ROLLING_SHUTTER_SE_FLOOR))
    radius, half_h = toss.meta.coin.radius_mm, 0.5 * toss.meta.coin_thickness_mm
    try:
        # (only its ω_N is read: no search for competing sign paths, which only widen ψ's
        # interval)
        est = estimate_toss(first, toss.meta, config=estimate_cfg, signs=signs_method,
                            normals_config=rough,
                            signs_config=replace(signs_cfg, n_mirror_starts=0))
        if est.omega_n is None:
            raise AnalysisError("no precession model in the first pass")
        poly, scale = centre_track(first, radius)
        pts: dict[int, tuple[np.ndarray, str]] = {}
        planes: dict[int, np.ndarray] = {}
        for m in first:
            got = seen.get(int(m.frame), {})
            name = "inner" if m.inner is not None and m.inner and "inner" in got else \
                "rim_mid" if m.rim_mid is not None and m.rim_mid and "rim_mid" in got else None
            if not m.usable or name is None:
                continue
            ell = getattr(m, name).ellipse
            pts[int(m.frame)] = (got[name], name)
            planes[int(m.frame)] = normal_candidates_array(min(ell.b / ell.a, 1.0),
                                                           ell.theta)[0][:2]
        axis, omega, normals = fit_rotation(pts, frame_t, poly, planes, float(est.omega_n),
                                            shutter=shutter, scale_px_per_mm=scale,
                                            half_thickness_mm=half_h)
        axis, normals, _ = resolve_mirror(
            axis, omega, normals, {k: v["inner"] for k, v in seen.items() if "inner" in v},
            {k: v["rim"] for k, v in seen.items() if "rim" in v}, frame_t, poly,
            shutter=shutter, scale_px_per_mm=scale, half_thickness_mm=half_h)
    except (AnalysisError, ValueError) as exc:
        warnings.append(f"rolling shutter: outlines not corrected ({exc})")
        return first
    corr = ShutterCorrection(shutter, axis, omega, frame_t, poly, normals, scale, half_h)
    logger.info("rolling shutter: rotation %.1f rev/s about (%.3f, %.3f, %.3f)",
                omega / (2 * math.pi), *axis)

    def mapped(p: np.ndarray, k: int, name: str) -> np.ndarray:
        if name == "rim_mid" and "rim" in seen.get(int(k), {}):   # from the corrected outline
            return midplane_outline(corr(seen[int(k)]["rim"], k, "rim"),
                                    0.5 * cfg.coin_thickness_ratio)
        return corr(point_map(p, k, name) if point_map is not None else p, k, name)

    second = measure_frames(toss.frames, relaxed, point_map=mapped, background=background)
    return [_held_to(m, cfg, corr) for m in second]


def _held_to(m: FrameMeasurement, cfg: MeasureConfig, corr: ShutterCorrection
             ) -> FrameMeasurement:
    """A corrected frame at its reference time, rejected if the fit carrying its normal (the
    painted disk's, else the rim's mid-plane: the silhouette of a thick coin is no plane
    figure, its map is approximate) is still poor."""
    if m.usable and not corr.corrects(int(m.frame)):
        return FrameMeasurement(m.frame, m.t, flags=frozenset({"occluded_or_poor_fit"}),
                                reason="near edge-on: not corrected for the rolling shutter")
    fit = m.inner if m.inner is not None and m.inner else \
        m.rim_mid if m.rim_mid is not None and m.rim_mid else m.rim
    if fit is not None and fit and fit.rms > cfg.max_rms_px:
        return FrameMeasurement(m.frame, m.t, flags=frozenset({"occluded_or_poor_fit"}),
                                reason=f"rim rms {fit.rms:.2f} px > {cfg.max_rms_px} after "
                                       "the rolling-shutter correction")
    if int(m.frame) in corr.frame_t:
        m = replace(m, t=corr.ref_time(int(m.frame)))
    return m


def analyse_toss(toss: Toss, pipeline: PipelineConfig, *, focal_px: float | None = None,
                 camera_config: CameraConfig | None = None) -> TossAnalysis:
    """Run ``pipeline`` on ``toss``: measure every frame, check calibration, estimate ψ
    (:func:`_analyse_toss`).

    Start-up (issue 15): numba's import and set-up begin in a thread
    (:func:`coinvision.jit.set_up_in_background`) and the frames are decoded ahead in
    another (:class:`coinvision.ingest.readahead.ReadAhead`), both beside the analysis's
    first steps; the results are those of reading and measuring in one thread. numpy's BLAS
    runs on one thread meanwhile (:func:`coinvision.blas.one_thread`): a batch's workers
    do, and the results do not depend on the thread count.

    Raises
    ------
    InputError
        The pipeline's settings are invalid, or a frame has a different size (from ingest).
    """
    set_up_in_background()
    try:
        with one_thread(), ReadAhead(toss.frames) as frames:
            analysis = _analyse_toss(replace(toss, frames=frames), pipeline,
                                     focal_px=focal_px, camera_config=camera_config)
    finally:
        # an analysis that stopped before its first kernel leaves no set-up running behind
        # it (while it runs, scipy.linalg cannot be imported: coinvision.jit.set_up)
        join_background()
    return replace(analysis, toss=toss)


def _analyse_toss(toss: Toss, pipeline: PipelineConfig, *, focal_px: float | None = None,
                  camera_config: CameraConfig | None = None) -> TossAnalysis:
    """Run ``pipeline`` on ``toss``: measure every frame, check calibration, estimate ψ.

    The camera model (:func:`coinvision.camera.decide.decide_camera`): orthographic, or
    pinhole with f from ``focal_px`` (a CLI option), toss.json's ``focal_length_px`` or
    estimated from the concentric pairs and refined by the precession model; the normals are
    then the perspective ones (:mod:`coinvision.normals.perspective`).

    Raises
    ------
    InputError
        The pipeline's settings are invalid, or a frame has a different size (from ingest).
    """
    measure_cfg, normals_cfg, signs_method, signs_cfg, estimate_cfg = stage_configs(
        pipeline, toss)
    warnings = list(toss.warnings)
    # the background model's sample frames are decoded once, for the choice and the
    # measurement (the rest of the clip stays lazy): by the read-ahead where it reads
    # ahead (it hands frames read at random on to its pass), else held by hold_sample
    read_ahead = isinstance(toss.frames, ReadAhead) and toss.frames.reading_ahead
    frames = toss.frames if read_ahead else hold_sample(toss.frames, measure_cfg)
    segmentation = choose_segmentation(frames, measure_cfg)
    if segmentation.warning:
        warnings.append(segmentation.warning)
    lens = None   # the lens to undistort the edge points with (camera_matrix, dist_coeffs)
    if toss.meta.camera_matrix is not None or toss.meta.dist_coeffs:
        height, width = toss.frames.shape
        lens = intrinsics_from_meta(toss.meta, (int(width), int(height)))
        lens = lens if lens is not None and lens.distorts else None
    point_map = None if lens is None else (lambda p, k, name: lens.undistort(p))
    if toss.meta.rolling_shutter_readout_s > 0:
        measurements = _measure_rolling(toss, measure_cfg, point_map, estimate_cfg,
                                        normals_cfg, signs_method, signs_cfg, warnings,
                                        background=segmentation.model, frames=frames)
        # the un-sheared outlines' normals keep errors of about a degree
        normals_cfg = replace(normals_cfg,
                              se_floor=max(normals_cfg.se_floor, ROLLING_SHUTTER_SE_FLOOR))
    else:
        measurements = measure_frames(frames, measure_cfg, point_map=point_map,
                                      background=segmentation.model)
    flight: Flight | None = None
    if any(m.usable for m in measurements):
        height, width = toss.frames.shape
        flight = find_flight(measurements, image_size=(int(width), int(height)))
    if flight is not None:
        measurements = mark_outside(measurements, flight)
    unreadable = [m for m in measurements if "unreadable" in m.flags]
    if unreadable:
        warnings.append(f"{len(unreadable)} unreadable frame(s) skipped: "
                        + "; ".join(m.reason for m in unreadable[:3])
                        + (" …" if len(unreadable) > 3 else ""))
    calibration = check_calibration(measurements, inner_disk_ratio=toss.meta.inner_disk_ratio,
                                    coin_thickness_ratio=toss.meta.coin.thickness_ratio)
    estimate: TossEstimate | None = None
    error: str | None = None
    if measurements and len(unreadable) == len(measurements):
        warnings.extend(w for w in calibration.warnings if w not in warnings)
        error = (f"none of the {len(measurements)} frames could be read "
                 f"(first: {unreadable[0].reason})")
        warnings.append(error)
        return TossAnalysis(toss, pipeline, measurements, calibration, None, error, warnings,
                            segmentation=segmentation, flight=flight)
    if flight is None and sum(m.usable for m in measurements) >= FlightConfig().min_frames:
        warnings.extend(w for w in calibration.warnings if w not in warnings)
        error = ("no flight found: the coin was measured in "
                 f"{sum(m.usable for m in measurements)} frames but does not move in them")
        warnings.append(error)
        return TossAnalysis(toss, pipeline, measurements, calibration, None, error, warnings,
                            segmentation=segmentation, flight=flight)
    cam_cfg = camera_config or CameraConfig()
    if focal_px is not None:
        cam_cfg = replace(cam_cfg, focal_px=float(focal_px))
    height, width = toss.frames.shape
    intrinsics = intrinsics_from_meta(toss.meta, (int(width), int(height)))
    camera = decide_camera(measurements, toss.meta, image_size=(int(width), int(height)),
                           config=cam_cfg, intrinsics=intrinsics)

    def run(cam: CameraModel) -> TossEstimate:
        return estimate_toss(measurements, toss.meta, config=estimate_cfg, signs=signs_method,
                             normals_config=normals_cfg, signs_config=signs_cfg,
                             camera=cam.pinhole, perspective_config=cam_cfg.perspective)

    try:
        estimate = run(camera)
        if camera.model == "pinhole" and camera.source == "estimated" and cam_cfg.refine:
            fns = normals_for_toss(measurements, toss.meta, config=normals_cfg.under_pinhole())
            for _ in range(cam_cfg.refine_passes):   # again while f moved beyond its error
                refined = refine_focal_length(
                    measurements, fns, estimate.frames, estimate.chosen_index, estimate.used,
                    estimate.normals, camera, toss.meta,
                    motion_residuals=precession_residuals, config=cam_cfg)
                if refined is camera:
                    break
                again = refine_moved(camera, refined)
                camera = refined
                estimate = run(camera)
                if not again:
                    break
        warnings_est = list(estimate.warnings)
    except AnalysisError as exc:
        error = str(exc)
        warnings_est = [error]
    calibration = calibration_with_camera(calibration, camera)
    warnings.extend(w for w in calibration.warnings if w not in warnings)
    warnings.extend(warnings_est)
    uncertain: tuple[str, ...] = ()
    if estimate is not None:
        disk = sum(m.usable and m.inner is not None for m in measurements)
        uncertain = toss_status(estimate, float(toss.fps), disk_frames=disk).reasons
        warnings.extend(f"uncertain: {r}" for r in uncertain)
    return TossAnalysis(toss, pipeline, measurements, calibration, estimate, error, warnings,
                        camera, segmentation, flight, uncertain)


#: The columns of frames.csv, in order: the measurement columns, then the normals'.
FRAMES_COLUMNS: tuple[str, ...] = (*MEASURE_COLUMNS, "measured", "nx", "ny", "nz", "candidate")


def face_labels(analysis: TossAnalysis) -> str | None:
    """summary.json's ``face_labels``: ``"known"`` when a face cue told heads from tails,
    ``"unknown"`` when none did (the sign resolution's ``unresolved`` has a ``face:`` entry:
    e.g. both faces painted and the heads-only marker seen in too few frames), None without
    an estimate.

    With ``"unknown"`` the labelling is an assumption (the painted face seen was taken as
    heads): ``psi`` may be π − ψ (``psi_folded`` is not affected), frames.csv's
    ``nx``, ``ny``, ``nz`` are the normal of the face taken as heads (N or −N) and its
    ``heads_visible`` is left empty (docs/frames-csv.md).
    """
    est = analysis.estimate
    if est is None:
        return None
    unresolved = (est.sign_resolution or {}).get("unresolved", ())
    return "unknown" if face_entries(unresolved) else "known"


def _chosen_normals(analysis: TossAnalysis, frames: list[int]
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per row of ``frames``: the resolved normal (NaN where none), its candidate index (−1)
    and whether it was used."""
    n = len(frames)
    nxyz = np.full((n, 3), np.nan)
    cand = np.full(n, -1, dtype=int)
    used = np.zeros(n, dtype=bool)
    est = analysis.estimate
    if est is not None:
        row_of = {int(f): i for i, f in enumerate(frames)}
        for k, f in enumerate(est.frames):
            i = row_of.get(int(f))
            if i is None:
                continue
            nxyz[i] = est.normals[k]
            cand[i] = int(est.chosen_index[k])
            used[i] = bool(est.used[k])
    return nxyz, cand, used


def frames_rows(analysis: TossAnalysis) -> list[dict[str, Any]]:
    """frames.csv's rows as dicts (keys :data:`FRAMES_COLUMNS`): the measurement columns plus
    the chosen normal.

    Adds to :func:`coinvision.measure.table.measurement_rows`'s columns: ``nx``, ``ny``,
    ``nz`` (the resolved heads normal, camera frame, docs/conventions.md §1; NaN where not
    resolved),
    ``candidate`` (its Lemma-1 candidate index 0–3, rows (σ₁, σ₂) = (+,+), (−,+), (+,−),
    (−,−); −1 where none) and ``measured`` (the measurement's own ``used``: rim fitted, no
    rejecting flag). ``used`` is then True only for frames whose normal entered the ψ
    estimates. Where no face cue told heads from tails (:func:`face_labels` ``"unknown"``)
    ``heads_visible`` is empty in every row.
    """
    rows = measurement_rows(analysis.measurements,
                            coin_thickness_ratio=analysis.toss.meta.coin.thickness_ratio)
    nxyz, cand, used = _chosen_normals(analysis, [int(r["frame"]) for r in rows])
    normals = nxyz.tolist()
    unknown = face_labels(analysis) == "unknown"
    for i, row in enumerate(rows):
        if unknown:   # no face cue: the disk (or a marker seen too rarely) is no label
            row["heads_visible"] = None
        row["measured"] = row["used"]
        row["used"] = bool(used[i])
        row["nx"], row["ny"], row["nz"] = normals[i]
        row["candidate"] = int(cand[i])
    return rows


#: Column types of frames.csv's table where pandas cannot infer them (a toss with no frames).
_FRAMES_DTYPES = {"frame": "int64", "t": "float64", "used": "bool", "measured": "bool",
                  "nx": "float64", "ny": "float64", "nz": "float64", "candidate": "int64"}


def frames_table(analysis: TossAnalysis, rows: list[dict[str, Any]] | None = None
                 ) -> pd.DataFrame:
    """frames.csv as a DataFrame (:func:`frames_rows`; pass ``rows`` if already made).
    pandas is imported here; frames.csv itself is written by :func:`frames_csv`."""
    import pandas as pd

    rows = frames_rows(analysis) if rows is None else rows
    df = pd.DataFrame(rows, columns=list(FRAMES_COLUMNS))
    return df if rows else df.astype(_FRAMES_DTYPES)


def frames_csv(analysis: TossAnalysis, rows: list[dict[str, Any]] | None = None) -> str:
    """frames.csv's text: the bytes of ``frames_table(analysis).to_csv(index=False,
    float_format="%.6g")``, written without pandas (:func:`coinvision.measure.table.format_csv`);
    pass ``rows`` (:func:`frames_rows`) if already made."""
    return format_csv(frames_rows(analysis) if rows is None else rows, FRAMES_COLUMNS,
                      float_format="%.6g")


def _camera_file(analysis: TossAnalysis) -> dict[str, Any] | None:
    """summary.json's ``camera_file``: the video's or camera file's header (None for images);
    for a video whose frames kept their presentation times, the rate measured from them."""
    cf = analysis.toss.camera_file
    frames = analysis.toss.frames
    if (cf is not None and cf.get("frame_rate_timestamps") is None and cf.get("format") ==
            "video" and getattr(frames, "use_timestamps", False) and analysis.measurements):
        from coinvision.ingest.frames import timestamp_rate

        cf = {**cf, "frame_rate_timestamps": timestamp_rate(
            np.array([m.t for m in analysis.measurements]))}
    return cf


def summary_dict(analysis: TossAnalysis) -> dict[str, Any]:
    """summary.json for one toss (fields documented in ``coinvision.report.summary``)."""
    toss = analysis.toss
    s: dict[str, Any] = {
        "toss": toss.name, "source": str(toss.source),
        "status": analysis.status,
        "error": "; ".join(analysis.uncertain) if analysis.uncertain else analysis.error,
        "frames_total": len(analysis.measurements), "frames_used": 0,
        "fps": toss.fps, "fps_source": toss.fps_source,
        "psi": None, "psi_folded": None, "psi_ci95": None, "psi_method": None,
        "psi_plane": None, "psi_model": None, "psi_berry": None, "omega_n_rev_s": None,
        "phi": None, "p": None, "p_ci95": None, "p_psi_phi": None,
    }
    if analysis.estimate is not None:
        s.update(analysis.estimate.summary_fields())
    s["calibration"] = analysis.calibration.to_dict()
    s["camera"] = analysis.camera.to_dict() if analysis.camera is not None else None
    s["camera_file"] = _camera_file(analysis)
    s["flight"] = analysis.flight.to_dict() if analysis.flight is not None else None
    s["segmentation"] = (analysis.segmentation.to_dict()
                         if analysis.segmentation is not None else None)
    s.setdefault("sign_resolution", None)
    s["face_labels"] = face_labels(analysis)
    s["warnings"] = list(dict.fromkeys(analysis.warnings))
    s["pipeline"] = analysis.pipeline.to_dict()
    s["version"] = __version__
    s["meta"] = toss.meta.to_dict()
    from coinvision.study.faces import start_face_fields  # docs/study-json.md

    faces, face_warnings = start_face_fields(
        s, analysis.estimate, {m.frame: m.t for m in analysis.measurements},
        toss.meta.start_face)
    s.update(faces)
    s["warnings"] += [w for w in face_warnings if w not in s["warnings"]]
    return s
