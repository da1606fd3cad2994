"""Analyse one toss and write its report folder (the I/O edge of ``coinvision TOSS``).

The report folder holds (all written atomically; ``summary.json`` last, so a folder with a
valid summary.json is complete):

``frames.csv``    one row per frame (columns documented in docs/frames-csv.md)
``*.png``         the figures (unless ``plots=False``)
``report.html``   the figures and tables for a person (unless ``plots=False``)
``summary.json``  the toss's results (fields in :mod:`coinvision.report.summary`)
"""

from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

import numpy as np

from coinvision.errors import AnalysisError, InputError
from coinvision.ingest.toss import Toss, TossSource, open_toss
from coinvision.ioutil import atomic_write_json, atomic_write_text, to_jsonable
from coinvision.pipeline import (
    TossAnalysis,
    analyse_toss,
    frames_csv,
    frames_rows,
    frames_table,
    summary_dict,
)
from coinvision.pipeline_config import PipelineConfig, load_pipeline
from coinvision.report.data import ReportData

logger = logging.getLogger(__name__)

DEFAULT_OUT_ROOT = Path("coinvision-out")


def default_out_dir(name: str) -> Path:
    """``./coinvision-out/<name>/`` (docs/contract.md)."""
    return DEFAULT_OUT_ROOT / name


def check_out_dir(out_dir: Path, input_path: Path) -> None:
    """Refuse an output directory inside the input (the input is never written to)."""
    out = Path(os.path.abspath(out_dir))
    src = Path(os.path.abspath(input_path))
    src_dir = src if src.is_dir() else src.parent
    if src.is_dir() and (out == src_dir or src_dir in out.parents):
        raise InputError(f"{out_dir}: output directory is inside the input {input_path}; "
                         "choose another --out")


def report_data(analysis: TossAnalysis, frames: Any) -> ReportData:
    """Flatten an analysis for the figures (see :class:`coinvision.report.data.ReportData`)."""
    est = analysis.estimate
    summary = summary_dict(analysis)
    if est is None:
        empty = np.zeros((0, 3))
        return ReportData(summary=summary, frames=frames, t=np.zeros(0), raw_normals=empty,
                          normals=empty, get_image=_image_getter(analysis.toss))
    used = np.asarray(est.used, dtype=bool)
    return ReportData(
        summary=summary, frames=frames, t=np.asarray(est.t)[used],
        raw_normals=np.asarray(est.raw_normals)[used], normals=np.asarray(est.normals)[used],
        axis=np.asarray(est.axis), psi=est.psi, up=np.asarray(est.up),
        tau_params=dict(est.tau) if est.tau else None, get_image=_image_getter(analysis.toss),
        extra={"calibration": analysis.calibration.to_dict(),
               "coin_thickness_ratio": analysis.toss.meta.coin.thickness_ratio})


def _image_getter(toss: Toss) -> Any:
    def get(i: int) -> np.ndarray | None:
        try:
            return toss.frames.get_frame(int(i)).image
        except (IndexError, InputError):
            return None
    return get


def write_toss_report(source: str | os.PathLike[str] | TossSource, *,
                      out_dir: str | os.PathLike[str] | None = None,
                      pipeline: str | PipelineConfig = "default", fps: float | None = None,
                      plots: bool = True,
                      focal_px: float | None = None) -> tuple[dict[str, Any], Path]:
    """Analyse one toss and write its report folder.

    Parameters
    ----------
    source : path or TossSource
        A frames directory, a video file, or a toss found by ``find_tosses``.
    out_dir : path, optional
        Where to write (default ``./coinvision-out/<toss name>/``); never inside the input.
    pipeline : str or PipelineConfig
        A pipeline name, a .toml path, or a loaded configuration.
    fps : float, optional
        Frame rate overriding toss.json and the video's metadata.
    plots : bool
        Write the figures and report.html (imports matplotlib).
    focal_px : float, optional
        Pinhole focal length, px, overriding toss.json's ``focal_length_px`` (issue 7).

    Returns
    -------
    summary : dict
        summary.json's content; ``summary["status"]`` is "error" if it could not be analysed.
    out_dir : Path

    Raises
    ------
    InputError
        Missing or unreadable input, bad pipeline, output inside the input.
    """
    cfg = pipeline if isinstance(pipeline, PipelineConfig) else load_pipeline(pipeline)
    toss = open_toss(source, fps=fps)
    out = Path(out_dir) if out_dir is not None else default_out_dir(toss.name)
    check_out_dir(out, toss.source)
    analysis = analyse_toss(toss, cfg, focal_px=focal_px)
    return write_analysis_report(analysis, out, plots=plots), out


def write_analysis_report(analysis: TossAnalysis, out: Path, *, plots: bool = True
                          ) -> dict[str, Any]:
    """Write an analysis's report folder (frames.csv, figures, report.html, summary.json
    last) and return summary.json's content (the Python API's ``Analysis.write``)."""
    rows = frames_rows(analysis)
    atomic_write_text(out / "frames.csv", frames_csv(analysis, rows))
    summary = to_jsonable({**summary_dict(analysis), "plots": plots})
    if plots:
        from coinvision.report.figures import write_figures
        from coinvision.report.html import write_html

        data = report_data(analysis, frames_table(analysis, rows))
        figures = write_figures(data, out)
        write_html(data, figures, out / "report.html")
    atomic_write_json(out / "summary.json", summary)
    return summary


def report_toss(source: str | os.PathLike[str] | TossSource, *, out_dir: str | os.PathLike[str],
                pipeline: str | PipelineConfig = "default", fps: float | None = None,
                plots: bool = True, focal_px: float | None = None) -> dict[str, Any]:
    """:func:`write_toss_report`, raising AnalysisError if the toss could not be analysed.

    The batch stage's worker: the report folder is written either way.
    """
    summary, _ = write_toss_report(source, out_dir=out_dir, pipeline=pipeline, fps=fps,
                                   plots=plots, focal_px=focal_px)
    if summary.get("status") == "error":
        raise AnalysisError(str(summary.get("error")))
    return summary
