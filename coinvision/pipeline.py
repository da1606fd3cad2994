"""One toss through the whole pipeline: ingest → measure → normals → estimate.

:func:`analyse_toss` runs the stages named by a pipeline configuration on an opened toss and
returns a :class:`TossAnalysis`; it does no file output (that is ``coinvision.report.run``).
A toss that cannot be analysed (too few usable frames, no coin) is not an exception here:
the analysis carries ``error`` and whatever was measured.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from coinvision import __version__
from coinvision.errors import AnalysisError
from coinvision.estimate.camera import (
    CameraConfig,
    CameraModel,
    calibration_with_camera,
    decide_camera,
    refine_focal_length,
)
from coinvision.estimate.status import toss_status
from coinvision.estimate.toss import EstimateConfig, TossEstimate, estimate_toss
from coinvision.ingest.toss import Toss
from coinvision.measure.background import SegmentationChoice, choose_segmentation
from coinvision.measure.calibration import CalibrationReport, check_calibration
from coinvision.measure.config import MeasureConfig
from coinvision.measure.flight import Flight, FlightConfig, find_flight, mark_outside
from coinvision.measure.frame import measure_frames
from coinvision.measure.table import COLUMNS as MEASURE_COLUMNS
from coinvision.measure.table import format_csv, measurement_rows
from coinvision.measure.types import FrameMeasurement
from coinvision.normals.candidates import NormalsConfig, normals_for_toss
from coinvision.normals.signs import SignsConfig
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


def analyse_toss(toss: Toss, pipeline: PipelineConfig, *, focal_px: float | None = None,
                 camera_config: CameraConfig | None = None) -> TossAnalysis:
    """Run ``pipeline`` on ``toss``: measure every frame, check calibration, estimate ψ.

    The camera model (:func:`coinvision.estimate.camera.decide_camera`): orthographic, or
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
    segmentation = choose_segmentation(toss.frames, measure_cfg)
    if segmentation.warning:
        warnings.append(segmentation.warning)
    measurements = measure_frames(toss.frames, measure_cfg, background=segmentation.model)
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
    camera = decide_camera(measurements, toss.meta, image_size=(int(width), int(height)),
                           config=cam_cfg)

    def run(cam: CameraModel) -> TossEstimate:
        return estimate_toss(measurements, toss.meta, config=estimate_cfg, signs=signs_method,
                             normals_config=normals_cfg, signs_config=signs_cfg,
                             camera=cam.pinhole, perspective_config=cam_cfg.perspective)

    try:
        estimate = run(camera)
        if camera.model == "pinhole" and camera.source == "estimated" and cam_cfg.refine:
            fns = normals_for_toss(measurements, toss.meta, config=normals_cfg)
            refined = refine_focal_length(
                measurements, fns, estimate.frames, estimate.chosen_index, estimate.used,
                estimate.normals, camera, toss.meta, config=cam_cfg)
            if refined is not camera:
                camera = refined
                estimate = run(camera)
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
    ``nz`` (the resolved heads normal, camera frame, GUIDE §1; NaN where not resolved),
    ``candidate`` (its Lemma-1 candidate index 0–3, rows (σ₁, σ₂) = (+,+), (−,+), (+,−),
    (−,−); −1 where none) and ``measured`` (the measurement's own ``used``: rim fitted, no
    rejecting flag). ``used`` is then True only for frames whose normal entered the ψ
    estimates.
    """
    rows = measurement_rows(analysis.measurements,
                            coin_thickness_ratio=analysis.toss.meta.coin.thickness_ratio)
    nxyz, cand, used = _chosen_normals(analysis, [int(r["frame"]) for r in rows])
    normals = nxyz.tolist()
    for i, row in enumerate(rows):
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
    s["flight"] = analysis.flight.to_dict() if analysis.flight is not None else None
    s["segmentation"] = (analysis.segmentation.to_dict()
                         if analysis.segmentation is not None else None)
    s.setdefault("sign_resolution", None)
    s["warnings"] = list(dict.fromkeys(analysis.warnings))
    s["pipeline"] = analysis.pipeline.to_dict()
    s["version"] = __version__
    s["meta"] = toss.meta.to_dict()
    return s
