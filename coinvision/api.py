"""The Python API: :func:`analyse` one toss from any frames; :func:`measure_table`.

In the style of trackpy's ``locate``/``batch``: frames in (a list of 2-D arrays, a 3-D numpy
array, a pims-like reader, or a path the command line would accept), a documented result
out. Nothing is written unless asked (:meth:`Analysis.write`).

>>> import coinvision
>>> result = coinvision.analyse("data/toss27")          # doctest: +SKIP
>>> round(result.psi, 3), result.summary["psi_method"]   # doctest: +SKIP
(1.48, 'model')

Conventions: ``docs/conventions.md`` (image, camera frame, ellipses, normals, time); the
summary's fields and frames.csv's columns: README and ``docs/frames-csv.md``.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from coinvision.errors import InputError
from coinvision.ingest.frames import DEFAULT_FPS, FrameSequence, check_fps, to_grey
from coinvision.ingest.metadata import TossMeta
from coinvision.ingest.toss import Toss, open_toss

if TYPE_CHECKING:
    import pandas as pd

    from coinvision.pipeline import TossAnalysis
    from coinvision.pipeline_config import PipelineConfig

__all__ = ["Analysis", "ArrayFrames", "analyse", "measure_table"]

logger = logging.getLogger(__name__)


class ArrayFrames(FrameSequence):
    """Frames held in memory (or by any reader) as a :class:`FrameSequence`.

    Parameters
    ----------
    frames : sequence of 2-D arrays, 3-D array (n, height, width), or a pims-like reader
        Anything with ``len()`` and integer indexing that yields images, ``uint8`` or
        ``uint16``, grey (2-D) or colour in OpenCV's channel order (BGR, BGRA). Frames are
        read one at a time and never modified.
    fps : float, keyword-only
        Frames per second; frame k is at t = k / fps, s.
    name : str, keyword-only
        The name used in messages and as the toss's name.
    """

    def __init__(self, frames: Any, *, fps: float = DEFAULT_FPS, name: str = "frames") -> None:
        if isinstance(frames, np.ndarray) and frames.ndim == 2:
            raise InputError(f"{name}: got one 2-D image; pass a sequence of frames "
                             "(a list, or an array of shape (n, height, width))")
        try:
            n = len(frames)
        except TypeError:
            raise InputError(f"{name}: frames must be a sequence (len() and indexing), got "
                             f"{type(frames).__name__}") from None
        self._frames = frames
        self._n = int(n)
        self._name = name
        super().__init__(fps=fps)

    @property
    def name(self) -> str:
        return self._name

    def __len__(self) -> int:
        return self._n

    def _describe(self, i: int) -> tuple[str, str]:
        label = f"{self._name}[{i}]"
        return label, label

    def _read(self, i: int) -> tuple[np.ndarray | None, str | None]:
        image = np.asarray(self._frames[i])
        if image.ndim not in (2, 3):
            raise InputError(f"{self._name}[{i}]: a frame must be a 2-D image (or colour "
                             f"height × width × channels), got shape {image.shape}")
        return to_grey(image, source=f"{self._name}[{i}]"), None


@dataclass(frozen=True)
class Analysis:
    """The result of :func:`analyse`.

    Attributes
    ----------
    summary : dict
        summary.json's fields (README, "summary.json"); JSON-able. ``summary["status"]`` is
        ``"error"`` with ``summary["error"]`` the reason when ψ could not be estimated.
    frames : pandas.DataFrame
        frames.csv's table, one row per frame (``docs/frames-csv.md``).
    analysis : TossAnalysis
        Everything the pipeline computed (measurements, calibration, estimate, camera).
    """

    summary: dict[str, Any]
    frames: pd.DataFrame = field(repr=False)
    analysis: TossAnalysis = field(repr=False)

    @property
    def ok(self) -> bool:
        """True if ψ was estimated."""
        return self.analysis.ok

    @property
    def psi(self) -> float | None:
        """ψ ∈ [0, π], rad (summary.json ``psi``); None if the toss could not be analysed."""
        return self.summary["psi"]

    @property
    def p(self) -> float | None:
        """p(ψ), the chance of landing as started (summary.json ``p``); None if not analysed."""
        return self.summary["p"]

    def write(self, out_dir: str | os.PathLike[str], *, plots: bool = True) -> Path:
        """Write the report folder (summary.json, frames.csv, and with ``plots`` the figures
        and report.html) to ``out_dir``, atomically; returns the folder."""
        from coinvision.report.run import write_analysis_report

        out = Path(out_dir)
        write_analysis_report(self.analysis, out, plots=plots)
        return out

    def __repr__(self) -> str:
        s = self.summary
        if s.get("psi") is None:
            return f"Analysis({s.get('toss')!r}, status={s.get('status')!r})"
        return (f"Analysis({s['toss']!r}, psi={s['psi']:.4f}, p={s['p']:.4f}, "
                f"method={s['psi_method']!r}, frames_used={s['frames_used']})")


def _as_toss(frames: Any, fps: float | None, name: str | None, toss_fields: dict[str, Any]
             ) -> Toss:
    """An opened toss from a path or from frames, with ``toss_fields`` over toss.json."""
    if isinstance(frames, str | os.PathLike):
        if fps is None and toss_fields.get("fps") is not None:
            fps = toss_fields["fps"]  # a toss field given here overrides the file's
        toss = open_toss(frames, fps=fps)
        if name is not None:
            toss = replace(toss, name=name)
        base = toss.meta.to_dict()
    else:
        label = name or "frames"
        fps_source = "option"
        if fps is None and toss_fields.get("fps") is not None:
            fps, fps_source = toss_fields["fps"], "toss.json"
        rate = getattr(frames, "frame_rate", None)  # pims readers of videos
        if fps is None and isinstance(rate, int | float) and rate > 0:
            fps, fps_source = float(rate), "video"
        warnings = []
        if fps is None:
            fps, fps_source = DEFAULT_FPS, "default"
            warnings.append(f"{label}: frame rate unknown (no fps given): assuming "
                            f"{DEFAULT_FPS:g} fps; times and spin rates scale with it")
            logger.warning("%s", warnings[-1])
        fps = check_fps(fps, source=label, what="fps")
        seq = ArrayFrames(frames, fps=fps, name=label)
        toss = Toss(name=label, source=Path(f"<{label}>"), frames=seq, meta=TossMeta(),
                    fps=fps, fps_source=fps_source, warnings=warnings)
        base = {}
    if toss_fields:
        meta = TossMeta.from_dict({**base, **toss_fields}, source=f"{toss.name}: toss fields")
        toss = replace(toss, meta=meta)
    return toss


def analyse(frames: Any, fps: float | None = None, *,
            pipeline: str | PipelineConfig = "default", name: str | None = None,
            focal_px: float | None = None, **toss_fields: Any) -> Analysis:
    """Analyse one toss: ψ with its 95% interval, ω_N, φ, p(ψ), per-frame normals.

    Parameters
    ----------
    frames : path, sequence of 2-D arrays, 3-D array (n, height, width), or pims-like reader
        A path is opened as the command line opens it (a frames directory, a video, a
        camera file; its toss.json is read). Anything else is taken as the clip's frames
        in order: ``uint8`` or ``uint16``, grey or colour in OpenCV's channel order (BGR).
    fps : float, optional
        Frames per second (frame k at t = k / fps). For a path it overrides toss.json and
        the video's metadata; for frames it defaults to ``toss_fields["fps"]``, a reader's
        ``frame_rate``, else 600 with a warning.
    pipeline : str or PipelineConfig, keyword-only
        ``"default"``, ``"paper2007"``, a ``.toml`` path, or a loaded configuration.
    name : str, optional, keyword-only
        The toss's name in the summary (default: the path's, or ``"frames"``).
    focal_px : float, optional, keyword-only
        A pinhole camera's focal length, px (the CLI's ``--focal-px``).
    **toss_fields
        Any toss.json field (README, "toss.json"): ``coin_diameter_mm``,
        ``coin_thickness_mm``, ``coin_mass_g``, ``inner_disk_ratio``, ``focal_length_px``,
        ``notes``; they override the path's toss.json key by key.

    Returns
    -------
    Analysis
        ``.summary`` (summary.json's dict), ``.frames`` (frames.csv's DataFrame), ``.psi``
        (rad), ``.p``, ``.write(out_dir, plots=True)``.

    Raises
    ------
    InputError
        Unreadable input, bad fps, an invalid toss field or pipeline (one line). A toss
        that is read but cannot be analysed is not an exception: ``summary["status"]`` is
        ``"error"`` and ``psi`` is None.

    Examples
    --------
    A rendered toss with known ψ, analysed from its arrays:

    >>> import coinvision
    >>> from coinvision.synth.render import render_toss
    >>> from coinvision.synth.simulate import TossParams
    >>> frames, truth = render_toss(TossParams(psi=1.2, n_frames=60), seed=1)
    >>> result = coinvision.analyse(frames, fps=600)
    >>> abs(result.psi - 1.2) < 0.002, result.summary["status"]
    (True, 'ok')
    >>> lo, hi = result.summary["psi_ci95"]; lo < result.psi < hi
    True
    >>> int(result.frames["used"].sum()) == result.summary["frames_used"]
    True
    """
    from coinvision.ioutil import to_jsonable
    from coinvision.pipeline import analyse_toss, frames_table, summary_dict
    from coinvision.pipeline_config import PipelineConfig, load_pipeline

    cfg = pipeline if isinstance(pipeline, PipelineConfig) else load_pipeline(pipeline)
    toss = _as_toss(frames, fps, name, toss_fields)
    analysis = analyse_toss(toss, cfg, focal_px=focal_px)
    return Analysis(summary=to_jsonable(summary_dict(analysis)), frames=frames_table(analysis),
                    analysis=analysis)


def measure_table(frames: Any, fps: float | None = None, *,
            pipeline: str | PipelineConfig = "default", **toss_fields: Any) -> pd.DataFrame:
    """Measure every frame (the two ellipses, flags, marker) without estimating ψ.

    The measure stage alone, as trackpy's ``batch``: one row per frame with frames.csv's
    measurement columns (``docs/frames-csv.md``: ``frame``, ``t``, ``used``, ``flags``,
    ``rim_cx`` … ``inner_theta``; px and rad, ellipses with a ≥ b and θ ∈ [0, π) from +u
    toward +v).

    Parameters
    ----------
    frames, fps, pipeline, **toss_fields
        As :func:`analyse` (the pipeline's ``[measure]`` settings are used).

    Returns
    -------
    pandas.DataFrame

    Examples
    --------
    >>> import coinvision
    >>> from coinvision.synth.render import render_toss
    >>> from coinvision.synth.simulate import TossParams
    >>> frames, _ = render_toss(TossParams(n_frames=5), seed=2)
    >>> table = coinvision.measure_table(frames, fps=600)
    >>> len(table), list(table.columns[:4])
    (5, ['frame', 't', 'used', 'flags'])
    >>> bool(table.loc[table["used"], "rim_a"].between(38, 44).all())  # the coin is 80 px across
    True
    """
    import pandas as pd

    from coinvision.measure.frame import measure_frames
    from coinvision.measure.table import COLUMNS, measurement_rows
    from coinvision.pipeline import stage_configs
    from coinvision.pipeline_config import PipelineConfig, load_pipeline

    cfg = pipeline if isinstance(pipeline, PipelineConfig) else load_pipeline(pipeline)
    toss = _as_toss(frames, fps, None, toss_fields)
    measure_cfg = stage_configs(cfg, toss)[0]
    rows = measurement_rows(measure_frames(toss.frames, measure_cfg),
                            coin_thickness_ratio=toss.meta.coin.thickness_ratio)
    return pd.DataFrame(rows, columns=list(COLUMNS))
