"""``coinvision batch ROOT``: every toss under ROOT, in parallel, into one output folder.

Outputs in ``out_dir`` (default ``./coinvision-out/<ROOT name>/``, never inside ROOT), each
written atomically; see ``docs/tosses-csv.md`` for every field:

``<toss>/``        each toss's report folder, as ``coinvision TOSS`` writes it (complete or
                   absent: written as ``.<toss>.partial/`` and renamed when finished)
``tosses.csv``     one row per toss (:mod:`coinvision.batch.table`), written at the end
``table1.txt``     the paper's Table 1 (stem-and-leaf of p(ψ)) from this batch
``table2.txt``     the paper's Table 2 (the ψ estimates) from this batch
``summary.json``   counts, ψ and p statistics, the mean p's interval
                   (:mod:`coinvision.batch.aggregate`), the stem-and-leaf lines; written last

Tosses are found by :func:`coinvision.ingest.toss.find_tosses`; a subfolder of ROOT that is
not a toss (no images: e.g. an empty folder) is an ``error`` row with the reason.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from coinvision import __version__
from coinvision.batch.aggregate import batch_statistics
from coinvision.batch.engine import (
    EngineConfig,
    TossOutcome,
    TossTask,
    Worker,
    WorkerSettings,
    clean_leftovers,
    prestart,
    require_dask,
    run_tasks,
)
from coinvision.batch.resume import Expected, read_summary, why_not_reusable
from coinvision.batch.table import error_row, row_from_summary, sort_rows, write_tosses_csv
from coinvision.errors import InputError
from coinvision.ioutil import atomic_write_json, atomic_write_text

log = logging.getLogger(__name__)

TOSSES_CSV = "tosses.csv"
SUMMARY_JSON = "summary.json"
TABLE1 = "table1.txt"
TABLE2 = "table2.txt"
DEFAULT_OUT_ROOT = "coinvision-out"

#: ``on_outcome(outcome, done, total)``: called in the main process as each toss finishes.
Progress = Callable[[TossOutcome, int, int], None]


@dataclass(frozen=True)
class BatchConfig:
    """Settings of a batch (the ``coinvision batch`` options).

    Parameters
    ----------
    jobs : int or None
        Parallel worker processes (None: all cores).
    pipeline : str
        Pipeline NAME or FILE (``coinvision.pipeline_config``).
    resume : bool
        Reuse tosses whose folders are complete and valid (:mod:`coinvision.batch.resume`).
    plots : bool
        Ask the per-toss reports for figures.
    fps : float or None
        Frame rate for every toss (overrides toss.json).
    executor : {"local", "dask"}
        Process pool or Dask cluster.
    scheduler : str or None
        Dask scheduler address (None: a LocalCluster).
    start_method : str or None
        Local pool's multiprocessing start method (None: fork from this process where that
        is safe, else forkserver, else spawn; :func:`coinvision.batch.engine.choose_start_method`).
    worker_log_level : int
        Logging level in the local worker processes (per-toss warnings also go to the
        ``warnings`` column).
    """

    jobs: int | None = None
    pipeline: str = "default"
    resume: bool = False
    plots: bool = True
    fps: float | None = None
    focal_px: float | None = None
    executor: str = "local"
    scheduler: str | None = None
    start_method: str | None = None
    worker_log_level: int = logging.ERROR


@dataclass(frozen=True)
class BatchResult:
    """What a batch produced: its rows (natural toss order) and its summary.json content."""

    root: Path
    out_dir: Path
    rows: list[dict[str, Any]]
    summary: dict[str, Any]
    reused: tuple[str, ...] = ()
    seconds: dict[str, float] = field(default_factory=dict)

    @property
    def n_error(self) -> int:
        """Tosses with status ``error`` (``uncertain`` ones were analysed)."""
        return sum(r["status"] not in ("ok", "uncertain") for r in self.rows)

    @property
    def exit_code(self) -> int:
        """0 if every toss was analysed, else 1."""
        return 0 if self.n_error == 0 else 1


def default_out_dir(root: str | Path) -> Path:
    """``./coinvision-out/<ROOT name>/`` (relative to the current directory)."""
    name = Path(root).resolve().name or "root"
    return Path.cwd() / DEFAULT_OUT_ROOT / name


def _inside(path: Path, folder: Path) -> bool:
    return path == folder or folder in path.parents


def check_out_dir(root: Path, out_dir: Path) -> None:
    """Refuse an output folder inside the input (InputError, exit status 2)."""
    r, o = root.resolve(), out_dir.resolve()
    if _inside(o, r):
        raise InputError(f"{out_dir}: the output folder must not be inside the input {root} "
                         "(choose another --out)")


def _check_fps(fps: float | None) -> None:
    if fps is not None and not (math.isfinite(fps) and fps > 0):
        raise InputError(f"--fps must be a positive number, got {fps!r}")


def _absolute(source: Any) -> Any:
    """A TossSource (or path) with absolute paths, so that workers anywhere find it."""
    if isinstance(source, str | os.PathLike):
        return Path(source).resolve()
    return replace(source, path=Path(source.path).resolve(),
                   files=tuple(Path(f).resolve() for f in source.files))


def count_frames(source: Any) -> int | None:
    """Frames of a toss as found now (image files; a video's or camera file's header); None
    if unknown."""
    from coinvision.ingest.listing import count_images

    try:
        if source.kind == "prefix":
            return len(source.files)
        if source.kind == "folder":
            return count_images(source.path)
        from coinvision.ingest.readers import open_file

        seq = open_file(source.path)  # a video or camera file: its reader from the registry
        n = len(seq)
        close = getattr(seq, "close", None)
        if close is not None:
            close()
        return n
    except Exception:  # an unreadable video or camera file: the worker will say why
        return None


def _relative_source(source: Any, root: Path) -> str:
    rel = Path(os.path.relpath(Path(source.path).resolve(), root.resolve())).as_posix()
    if source.kind == "prefix":
        return (f"{source.prefix}*" if rel == "." else f"{rel}/{source.prefix}*")
    return rel


def discover(root: Path) -> tuple[list[Any], dict[str, str]]:
    """The tosses under ``root`` and the subfolders that are not tosses, with the reason.

    Returns
    -------
    sources : list of TossSource
        From :func:`coinvision.ingest.toss.find_tosses`.
    not_tosses : dict
        {subfolder name: one-line reason} for non-hidden subfolders find_tosses skipped.
    """
    from coinvision.ingest.toss import IGNORED_DIRS, find_tosses, source_for

    sources = find_tosses(root)
    used = {Path(s.path).resolve() for s in sources}
    taken = {s.name for s in sources}
    not_tosses: dict[str, str] = {}
    for entry in sorted(root.iterdir()):
        if entry.name.startswith(".") or entry.name in IGNORED_DIRS or not entry.is_dir():
            continue
        if entry.resolve() in used or entry.name in taken:
            continue
        try:
            source_for(entry)
            reason = f"{entry}: not analysed as a toss"
        except InputError as exc:
            reason = str(exc)
        not_tosses[entry.name] = reason
    return sources, not_tosses


def _expected(task: TossTask, frames: int | None, config: BatchConfig,
              pipeline: Any) -> Expected:
    return Expected(name=task.name, version=__version__, pipeline_name=pipeline.name,
                    pipeline_tables={s: getattr(pipeline, s) for s in
                                     ("measure", "normals", "signs", "estimate")},
                    source=Path(task.source.path), frames_total=frames, fps=config.fps,
                    plots=config.plots, focal_px=config.focal_px)


def _tables(rows: Sequence[dict[str, Any]]) -> tuple[str, str, list[str]]:
    """table1.txt, table2.txt and the stem-and-leaf lines, by coinvision.report.tables.

    Table 1 is the stem-and-leaf plot of the ``p`` column; Table 2 the ``psi`` column, in
    natural toss order (the order is listed under it). Only ``ok`` rows count.
    """
    from coinvision.report import tables

    ok = [r for r in rows if r["status"] == "ok" and r.get("psi") is not None]
    psi = [float(r["psi"]) for r in ok]
    p = [float(r["p"]) for r in ok if r.get("p") is not None]
    lines = list(tables.stem_and_leaf(p)) if p else []
    table1 = tables.format_table1(p)
    table2 = tables.format_table2(psi)
    if ok:
        table2 += "Tosses, in the order of the values: " + ", ".join(
            str(r["toss"]) for r in ok) + "\n"
    return table1, table2, lines


def run_batch(root: str | Path, *, out_dir: str | Path | None = None,
              config: BatchConfig | None = None, worker: Worker | None = None,
              on_outcome: Progress | None = None,
              on_start: Callable[[int, int], None] | None = None) -> BatchResult:
    """Analyse every toss under ``root`` and write the batch outputs into ``out_dir``.

    Parameters
    ----------
    root : path
        The folder of tosses (subfolders, videos, prefix-named frames).
    out_dir : path, optional
        Output folder (default :func:`default_out_dir`); must not be inside ``root``.
    config : BatchConfig, optional
        The batch's settings.
    worker : callable, optional
        ``worker(source, *, out_dir, pipeline, fps, plots) -> summary dict``, a module-level
        function; default ``coinvision.report.run.report_toss``.
    on_outcome : callable, optional
        Progress callback ``(outcome, done, total)``, called as each toss finishes.
    on_start : callable, optional
        ``on_start(to_analyse, reused)``, called once the tosses are found, before any runs.

    Returns
    -------
    BatchResult
        Rows and summary; ``exit_code`` 0 if all tosses were analysed, else 1.

    Raises
    ------
    InputError
        ROOT missing or not a directory, --out inside ROOT, bad --fps, unknown pipeline,
        dask missing. KeyboardInterrupt propagates after the workers are stopped; nothing
        but complete toss folders has been written then.
    """
    config = config or BatchConfig()
    if config.executor == "local" and worker is None and Path(root).is_dir():
        # Only with --start-method forkserver: the forkserver imports the pipeline while this
        # process finds the tosses. By default (fork) the pool imports it into this process
        # just before forking the workers, and not at all if every toss is reused.
        prestart(config.start_method, log_level=config.worker_log_level)
    from coinvision.pipeline_config import load_pipeline

    root = Path(root)
    out = _check_batch_args(root, out_dir, config)
    pipeline = load_pipeline(config.pipeline)
    pipeline_arg = config.pipeline
    if pipeline.source and not pipeline.source.startswith("builtin:"):
        pipeline_arg = str(Path(pipeline.source).resolve())

    sources, not_tosses = discover(root)
    tasks, frames, rel = _batch_tasks(root, out, sources, not_tosses)
    log.info("%s: %d toss(es), %d other folder(s)", root, len(tasks), len(not_tosses))

    out.mkdir(parents=True, exist_ok=True)
    clean_leftovers(out)
    outcomes, todo = _reused_outcomes(tasks, out, frames, config, pipeline)
    reused = tuple(sorted(outcomes))
    if reused:
        log.info("resume: %d toss(es) reused, %d to analyse", len(reused), len(todo))

    settings = WorkerSettings(out_dir=out, pipeline=pipeline_arg, fps=config.fps,
                              plots=config.plots, worker=worker, focal_px=config.focal_px)
    engine = EngineConfig(executor=config.executor, jobs=config.jobs,
                          start_method=config.start_method, scheduler=config.scheduler,
                          log_level=config.worker_log_level)
    seconds: dict[str, float] = {}
    done = 0
    if on_start is not None:
        on_start(len(todo), len(reused))
    for outcome in run_tasks(todo, settings, engine):
        outcomes[outcome.name] = outcome
        seconds[outcome.name] = outcome.seconds
        done += 1
        if on_outcome is not None:
            on_outcome(outcome, done, len(todo))
    rows = _batch_rows(tasks, outcomes, frames, rel, not_tosses)
    return _write_outputs(root, out, rows, pipeline.name, reused, seconds)


def _check_batch_args(root: Path, out_dir: str | Path | None, config: BatchConfig) -> Path:
    """Check ROOT, the output folder and the settings before anything runs; the output folder.

    Raises
    ------
    InputError
        ROOT missing or not a directory, --out inside ROOT, bad --fps or --focal-px, an
        unknown executor, dask missing.
    """
    if not root.is_dir():
        raise InputError(f"{root}: " + ("not a directory (batch takes a directory of tosses)"
                                        if root.exists() else "no such file or directory"))
    out = Path(out_dir) if out_dir is not None else default_out_dir(root)
    check_out_dir(root, out)
    _check_fps(config.fps)
    if config.focal_px is not None and not (math.isfinite(config.focal_px)
                                            and config.focal_px > 0):
        raise InputError(f"--focal-px must be a positive number of px, got {config.focal_px!r}")
    if config.executor == "dask":
        require_dask()
    elif config.executor != "local":
        raise InputError(f"unknown executor {config.executor!r} (local or dask)")
    return out


def _batch_tasks(root: Path, out: Path, sources: Sequence[Any], not_tosses: dict[str, str]
                 ) -> tuple[list[TossTask], dict[str, int | None], dict[str, str]]:
    """One task per toss source; its frame count and its path relative to ROOT, by name.

    A toss named like one of the batch's own files goes to ``not_tosses`` (updated in place)
    with the reason.

    Raises
    ------
    InputError
        A toss's report folder would be written inside ROOT.
    """
    tasks: list[TossTask] = []
    frames: dict[str, int | None] = {}
    rel: dict[str, str] = {}
    reserved = {TOSSES_CSV, SUMMARY_JSON, TABLE1, TABLE2}
    for src in sources:
        if src.name in reserved:
            not_tosses[src.name] = (f"{src.path}: the toss's name clashes with the batch's "
                                    f"{src.name}; rename it")
            continue
        n = count_frames(src)
        frames[src.name] = n
        rel[src.name] = _relative_source(src, root)
        tasks.append(TossTask(src.name, _absolute(src), size=n or 0))
        if _inside(root.resolve(), (out / src.name).resolve()):
            raise InputError(f"{out / src.name}: toss {src.name!r} would be written over the "
                             f"input {root} (choose another --out)")
    return tasks, frames, rel


def _reused_outcomes(tasks: Sequence[TossTask], out: Path, frames: dict[str, int | None],
                     config: BatchConfig, pipeline: Any
                     ) -> tuple[dict[str, TossOutcome], list[TossTask]]:
    """With ``--resume``: the tosses whose complete report folders are reused, and the rest.

    Returns the reused outcomes by name and the tasks still to analyse, in order.
    """
    outcomes: dict[str, TossOutcome] = {}
    todo: list[TossTask] = []
    for task in tasks:
        if config.resume:
            summary = read_summary(out / task.name / SUMMARY_JSON)
            why = why_not_reusable(summary, _expected(task, frames[task.name], config, pipeline))
            if why is None and summary is not None and summary.get("status", "ok") in (
                    "ok", "uncertain"):
                outcomes[task.name] = TossOutcome(task.name, "ok", summary=summary, reused=True)
                continue
            log.debug("toss %s: not reused: %s", task.name, why or "it failed")
        todo.append(task)
    return outcomes, todo


def _batch_rows(tasks: Sequence[TossTask], outcomes: dict[str, TossOutcome],
                frames: dict[str, int | None], rel: dict[str, str],
                not_tosses: dict[str, str]) -> list[dict[str, Any]]:
    """tosses.csv's rows, sorted: each task's summary or error, then the folders not tosses."""
    rows: list[dict[str, Any]] = []
    for task in tasks:
        oc = outcomes[task.name]
        summary = oc.summary or {}
        if oc.ok and summary.get("status", "ok") in ("ok", "uncertain"):
            rows.append(row_from_summary(task.name, summary, source=rel[task.name],
                                         frames_total=frames[task.name]))
        else:
            reason = oc.error or str(summary.get("error") or "not analysed")
            rows.append(error_row(task.name, reason, source=rel[task.name],
                                  frames_total=frames[task.name]))
    for name, reason in not_tosses.items():
        rows.append(error_row(name, reason, source=name))
    return [dict(r) for r in sort_rows(rows)]


def _write_outputs(root: Path, out: Path, rows: list[dict[str, Any]], pipeline_name: str,
                   reused: tuple[str, ...], seconds: dict[str, float]) -> BatchResult:
    stats = batch_statistics(rows)
    table1, table2, lines = _tables(rows)
    atomic_write_text(out / TABLE1, table1 if table1.endswith("\n") else table1 + "\n")
    atomic_write_text(out / TABLE2, table2 if table2.endswith("\n") else table2 + "\n")
    write_tosses_csv(out / TOSSES_CSV, rows)
    summary = {
        "root": str(root.resolve()), "out": str(out.resolve()),
        "pipeline": pipeline_name, "version": __version__,
        **stats,
        "stem_and_leaf": lines,
        "files": {"tosses": TOSSES_CSV, "table1": TABLE1, "table2": TABLE2},
    }
    atomic_write_json(out / SUMMARY_JSON, summary)
    return BatchResult(root=root, out_dir=out, rows=rows, summary=summary, reused=reused,
                       seconds=seconds)
