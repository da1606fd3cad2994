"""The batch engine: run one worker function per toss on a process pool or a Dask cluster.

Each toss is a :class:`TossTask`. :func:`execute_task` (module level, so it pickles) runs in a
worker process: it calls the worker function — by default
``coinvision.report.run.report_toss``, imported lazily there — with the toss's source and
``out_dir=<out>/.<name>.partial/``; when that returns, the finished folder is renamed to
``<out>/<name>/``. A toss's folder is therefore complete or absent, never half-written,
whatever happens to the process (killed, interrupted).

:func:`run_tasks` schedules the tasks largest first (the long ones do not form the tail), at
most ``jobs`` at a time, and yields each :class:`TossOutcome` as it finishes. A toss whose
worker raises is an ``error`` outcome with the one-line reason; when the exception is not a
:class:`~coinvision.errors.CoinvisionError` (a bug, not a bad toss), its traceback is kept as
``<out>/<name>/error.txt`` and the reason names that file. A worker process that dies
(crash, ``kill -9``) breaks the process pool: the tosses that were running are rerun one at a
time in a fresh pool, and the one that kills its worker again is an ``error`` outcome — the
batch goes on. On KeyboardInterrupt (SIGINT; the command maps SIGTERM to it) the workers are
terminated and the exception propagates; only finished folders exist.

Start-up. On Linux the workers are forked from this process (start method ``fork``) once it
has imported the pipeline's modules (:data:`PRELOAD`, with single-threaded BLAS/OpenMP) and
loaded the compiled kernels (:func:`coinvision.jit.warm_up`: numba's compiler set up, the
cached kernels loaded, compiled first if the cache is empty), so that the interpreter start,
the imports and the kernels are paid once for all workers, no forkserver or
resource-tracker process is started, and the workers begin on their first toss at once.
Forking is safe only from a single-threaded process: if this process already runs other
threads (a BLAS pool started by an earlier numpy import, a progress-bar monitor, a Dask
client), the pool falls back to a forkserver preloading the same modules. The workers reset
SIGTERM (the command maps it to KeyboardInterrupt in this process) and ignore SIGINT.
"""

from __future__ import annotations

import contextlib
import gc
import importlib
import logging
import multiprocessing
import os
import shutil
import signal
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from coinvision.errors import CoinvisionError, InputError
from coinvision.ioutil import atomic_write_json, atomic_write_text

log = logging.getLogger(__name__)

#: The worker function's signature: ``worker(source, *, out_dir, pipeline, fps, plots) -> dict``
#: (the toss's summary); raises CoinvisionError for a bad toss.
Worker = Callable[..., Mapping[str, Any]]

PARTIAL_SUFFIX = ".partial"
OLD_SUFFIX = ".old"
SUMMARY_JSON = "summary.json"
#: Written into a toss's folder, in place of its report, when the analysis hit a bug.
ERROR_TXT = "error.txt"
DIED = "the worker process died while analysing this toss (crashed or killed)"

#: Environment variables set to "1" for the workers, so that 2 processes on 2 cores do not
#: each start a pool of BLAS/OpenMP threads.
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
              "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")

#: Modules imported once before the workers are forked (by this process, or by a forkserver).
PRELOAD = ("coinvision.batch.engine", "numpy", "cv2", "coinvision.report.run")

#: Run after :data:`PRELOAD` when the workers are forked from this process: loads the
#: compiled kernels once, before the fork ("module:function").
WARM_UP = "coinvision.jit:warm_up"


@dataclass(frozen=True)
class TossTask:
    """One toss to analyse.

    Parameters
    ----------
    name : str
        The toss's name: its row in tosses.csv and its folder ``<out>/<name>/``.
    source : object
        What the worker function analyses (a path or an ingest ``TossSource``); picklable.
    size : int
        A measure of the work (frames, or bytes); larger tasks are started first.
    """

    name: str
    source: Any
    size: int = 0


@dataclass(frozen=True)
class WorkerSettings:
    """What every task of a batch shares (sent to the workers with each task).

    ``worker`` is a module-level function (so it pickles) or None for ``report_toss``.
    """

    out_dir: Path
    pipeline: str = "default"
    fps: float | None = None
    plots: bool = True
    worker: Worker | None = None
    focal_px: float | None = None


@dataclass(frozen=True)
class TossOutcome:
    """What became of one task: ``status`` ``ok`` (with the summary) or ``error`` (reason).

    ``summary`` is the toss's summary.json as read back from the file (so a fresh and a
    resumed run see identical values); ``seconds`` is the worker's wall time.
    """

    name: str
    status: str
    error: str = ""
    summary: dict[str, Any] | None = None
    seconds: float = 0.0
    reused: bool = False

    @property
    def ok(self) -> bool:
        """True if the toss was analysed."""
        return self.status == "ok"


@dataclass(frozen=True)
class EngineConfig:
    """How the tasks are run.

    Parameters
    ----------
    executor : {"local", "dask"}
        A local process pool, or a Dask distributed cluster.
    jobs : int or None
        Local: worker processes (None: all cores, at most one per task). Dask without a
        scheduler: workers of the LocalCluster.
    start_method : {"forkserver", "spawn", "fork"} or None
        Local pool's multiprocessing context (None: :func:`choose_start_method` — fork from
        this process when that is safe, else forkserver where available, else spawn).
    scheduler : str or None
        Dask scheduler address (None: a LocalCluster with ``jobs`` single-threaded workers).
    max_tasks_per_child : int or None
        Local: restart a worker after this many tosses (None: never).
    log_level : int
        Logging level in the local workers (records go to stderr as ``coinvision: ...``).
    """

    executor: str = "local"
    jobs: int | None = None
    start_method: str | None = None
    scheduler: str | None = None
    max_tasks_per_child: int | None = None
    log_level: int = logging.ERROR


def one_line(exc: BaseException) -> str:
    """An exception as a one-line reason."""
    text = " ".join(str(exc).split())
    if isinstance(exc, CoinvisionError):
        return text or type(exc).__name__
    return f"internal error: {type(exc).__name__}: {text}" if text else \
        f"internal error: {type(exc).__name__}"


def limit_threads() -> None:
    """Keep a worker process single-threaded (OpenCV, and BLAS/OpenMP if not yet started)."""
    for var in THREAD_ENV:
        os.environ.setdefault(var, "1")
    if "cv2" in sys.modules:
        sys.modules["cv2"].setNumThreads(1)


def _init_worker(log_level: int = logging.ERROR) -> None:
    # The parent handles SIGINT (Ctrl-C reaches the whole process group) and terminates us
    # (SIGTERM: a forked worker inherits the command's SIGTERM-as-KeyboardInterrupt handler,
    # which would make a terminated worker report the interrupt and carry on).
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    limit_threads()
    if log_level > logging.DEBUG and "cv2" in sys.modules:
        # OpenCV's own messages about corrupt frames: the reader reports them per toss.
        with contextlib.suppress(Exception):
            cv2 = sys.modules["cv2"]
            cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_FATAL)
    logging.basicConfig(level=log_level, stream=sys.stderr, force=True,
                        format="coinvision: %(levelname)s: %(message)s")


def partial_dir(out_dir: Path, name: str) -> Path:
    """Where a toss's report is written before it is complete."""
    return out_dir / f".{name}{PARTIAL_SUFFIX}"


def _install(partial: Path, final: Path) -> None:
    """Rename the finished ``partial`` folder to ``final``, replacing an older one."""
    old = final.with_name(f".{final.name}{OLD_SUFFIX}")
    if old.exists():
        shutil.rmtree(old)
    if final.exists():
        os.replace(final, old)
    os.replace(partial, final)
    if old.exists():
        shutil.rmtree(old, ignore_errors=True)


def clean_leftovers(out_dir: Path) -> None:
    """Remove the partial folders of an interrupted run; restore a replaced folder if needed."""
    if not out_dir.is_dir():
        return
    for p in out_dir.iterdir():
        if not (p.name.startswith(".") and p.is_dir()):
            continue
        if p.name.endswith(PARTIAL_SUFFIX):
            shutil.rmtree(p, ignore_errors=True)
        elif p.name.endswith(OLD_SUFFIX):
            final = out_dir / p.name[1:-len(OLD_SUFFIX)]
            if final.exists():
                shutil.rmtree(p, ignore_errors=True)
            else:
                os.replace(p, final)


def _default_worker(source: Any, **kwargs: Any) -> Mapping[str, Any]:
    from coinvision.report.run import report_toss

    return report_toss(source, **kwargs)


def execute_task(task: TossTask, settings: WorkerSettings) -> TossOutcome:
    """Analyse one toss in this process; its folder is installed only when complete.

    Never raises for a bad toss: the outcome carries the one-line reason.
    """
    limit_threads()
    t0 = time.perf_counter()
    out_dir = Path(settings.out_dir)
    partial = partial_dir(out_dir, task.name)
    shutil.rmtree(partial, ignore_errors=True)
    worker = settings.worker or _default_worker
    try:
        extra = {} if settings.focal_px is None else {"focal_px": settings.focal_px}
        summary = worker(task.source, out_dir=partial, pipeline=settings.pipeline,
                         fps=settings.fps, plots=settings.plots, **extra)
        if not isinstance(summary, Mapping):
            raise TypeError(f"worker returned {type(summary).__name__}, not a summary dict")
        path = partial / SUMMARY_JSON
        if not path.is_file():
            atomic_write_json(path, dict(summary))
        from coinvision.batch.resume import read_summary

        stored = read_summary(path)
        if stored is None:
            raise ValueError(f"{path}: summary.json was not written as a JSON object")
        _install(partial, out_dir / task.name)
    except Exception as exc:
        shutil.rmtree(partial, ignore_errors=True)
        reason = one_line(exc)
        if not isinstance(exc, CoinvisionError):
            log.debug("toss %s: unexpected error", task.name, exc_info=True)
            reason += _keep_traceback(out_dir, task.name, reason)
        return TossOutcome(task.name, "error", reason, seconds=time.perf_counter() - t0)
    return TossOutcome(task.name, "ok", summary=stored, seconds=time.perf_counter() - t0)


def _keep_traceback(out_dir: Path, name: str, reason: str) -> str:
    """Install ``<out_dir>/<name>/error.txt`` holding the current exception's traceback (a
    bug in the analysis, not a bad toss); return the note that names it for the toss's row,
    or "" if it could not be written."""
    partial = partial_dir(out_dir, name)
    try:
        partial.mkdir(parents=True)
        text = (f"toss {name}: {reason}\n\ncoinvision {_version()} could not analyse this "
                f"toss because of an error in its own code; please report it with this "
                f"file.\n\n{traceback.format_exc()}")
        atomic_write_text(partial / ERROR_TXT, text)
        _install(partial, out_dir / name)
    except OSError as exc:
        shutil.rmtree(partial, ignore_errors=True)
        log.warning("toss %s: could not write %s: %s", name, ERROR_TXT, exc)
        return ""
    return f" (traceback in {name}/{ERROR_TXT})"


def _version() -> str:
    from coinvision import __version__

    return __version__


def available_cores() -> int:
    """Cores this process may run on (its CPU affinity where the OS has one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def order_tasks(tasks: Iterable[TossTask]) -> list[TossTask]:
    """Largest first; ties in name order (a deterministic schedule)."""
    return sorted(tasks, key=lambda t: (-int(t.size), t.name))


def default_start_method() -> str:
    """fork on Linux, else forkserver where the platform has it (macOS), else spawn.

    fork is the default only where it is known to be safe with OpenCV and numpy (Linux, from
    a single-threaded process: :func:`choose_start_method` checks that when the pool starts).
    """
    methods = multiprocessing.get_all_start_methods()
    if sys.platform.startswith("linux") and "fork" in methods:
        return "fork"
    return "forkserver" if "forkserver" in methods else "spawn"


def thread_count() -> int | None:
    """Threads of this process, native ones included (Linux: ``/proc/self/task``); None
    where the OS does not say."""
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return None


def choose_start_method(requested: str | None = None, *,
                        max_tasks_per_child: int | None = None) -> str:
    """The start method a pool uses now: ``requested`` if given, else :func:`default_start_method`,
    except that fork falls back to forkserver (or spawn) when this process runs more than one
    thread (forking it could copy a lock held by another thread) or when workers are to be
    restarted (``max_tasks_per_child``, which Python does not allow with fork)."""
    if requested:
        return requested
    method = default_start_method()
    if method == "fork" and (max_tasks_per_child is not None or thread_count() != 1):
        methods = multiprocessing.get_all_start_methods()
        method = "forkserver" if "forkserver" in methods else "spawn"
    return method


def _context(method: str | None, preload: Sequence[str]) -> multiprocessing.context.BaseContext:
    method = method or default_start_method()
    if method not in multiprocessing.get_all_start_methods():
        raise InputError(f"start method {method!r} is not available on this platform")
    ctx = multiprocessing.get_context(method)
    if method == "forkserver" and preload:
        ctx.set_forkserver_preload(list(preload))
    return ctx


def preload(modules: Sequence[str] = PRELOAD, *, log_level: int = logging.ERROR,
            warm_up: str | None = WARM_UP) -> None:
    """Import ``modules`` into this process, then run ``warm_up`` ("module:function", once
    per process, and only if its module was imported by them: the compiled kernels' module,
    which no pipeline module imports unless it makes a kernel), before forking workers from
    it.

    Done inside :func:`_worker_environment`, so that a numpy imported here for the first
    time starts no BLAS/OpenMP threads (they would make forking unsafe, and the workers are
    to be single-threaded anyway); this process's own numpy then stays single-threaded.
    """
    with _worker_environment(log_level):
        for name in modules:
            importlib.import_module(name)
        module, _, function = (warm_up or "").partition(":")
        if module in sys.modules and warm_up not in _warmed:
            seconds = getattr(sys.modules[module], function)()
            _warmed.add(warm_up)
            log.debug("warm-up %s: %.3f s", warm_up, seconds)


_warmed: set[str] = set()


def prestart(start_method: str | None = None, *, log_level: int = logging.ERROR) -> None:
    """Start the forkserver now, preloading the pipeline's modules, so that this import
    overlaps with the caller's own work.

    Does nothing unless the start method is forkserver (the default, fork, needs no server:
    the pool preloads the modules into this process just before forking). Safe to call more
    than once.
    """
    if (start_method or default_start_method()) != "forkserver":
        return
    from multiprocessing import forkserver

    _context("forkserver", PRELOAD)
    with _worker_environment(log_level):
        forkserver.ensure_running()


@contextlib.contextmanager
def _worker_environment(log_level: int = logging.ERROR) -> Iterator[None]:
    """Single-threaded BLAS/OpenMP in the children (env vars are inherited at start), and
    OpenCV's own log quiet unless debugging."""
    values = dict.fromkeys(THREAD_ENV, "1")
    if log_level > logging.DEBUG:
        values["OPENCV_LOG_LEVEL"] = "FATAL"
    saved = {var: os.environ.get(var) for var in values}
    for var, value in values.items():
        os.environ.setdefault(var, value)
    try:
        yield
    finally:
        for var, value in saved.items():
            if value is None:
                os.environ.pop(var, None)
            else:
                os.environ[var] = value


def _child_pids() -> set[int]:
    """The pids of this process's live multiprocessing children (public API only)."""
    return {p.pid for p in multiprocessing.active_children() if p.pid is not None}


def _terminate(executor: ProcessPoolExecutor, others: set[int]) -> None:
    """Stop a pool's workers at once: every live multiprocessing child of this process that
    was not already running when the pool was made (``others``: pids to leave alone).

    ``multiprocessing.active_children`` is the public record of the processes this process
    started; the pool's workers are among them whatever the start method (fork, forkserver,
    spawn), so no private attribute of the executor is read.
    """
    procs = [p for p in multiprocessing.active_children() if p.pid not in others]
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(timeout=5)
    executor.shutdown(wait=False, cancel_futures=True)


def run_local(tasks: Sequence[TossTask], settings: WorkerSettings, *, jobs: int,
              start_method: str | None = None, max_tasks_per_child: int | None = None,
              log_level: int = logging.ERROR) -> Iterator[TossOutcome]:
    """Run ``tasks`` on a local process pool of ``jobs`` processes; yield outcomes as they come.

    At most ``jobs`` tasks are in flight, so that when a worker dies the suspects are known:
    they are rerun one at a time, and a task that breaks the pool alone is an error.
    """
    pending = deque(order_tasks(tasks))
    solo: deque[TossTask] = deque()
    if not pending:
        return
    jobs = max(1, min(int(jobs), len(pending)))
    # The real pipeline's modules, imported once before the workers start: into this process
    # when they are forked from it, else into the forkserver. An injected worker's module is
    # imported already (it pickles by reference).
    modules = PRELOAD if settings.worker is None else ()
    kwargs: dict[str, Any] = {}
    if max_tasks_per_child is not None:
        kwargs["max_tasks_per_child"] = max_tasks_per_child
    fresh: list[ProcessPoolExecutor] = []  # a pool whose workers are not started yet
    # Children of this process that are not the pool's workers (the caller's own): an
    # interrupt terminates every other child, i.e. the workers of whichever pool is running.
    not_workers = _child_pids()

    def new_pool() -> ProcessPoolExecutor:
        method = choose_start_method(start_method, max_tasks_per_child=max_tasks_per_child)
        if method == "fork" and modules:
            preload(modules, log_level=log_level)  # a no-op once imported
            method = choose_start_method(start_method, max_tasks_per_child=max_tasks_per_child)
        log.debug("local pool: %d worker(s), start method %s", jobs, method)
        executor = ProcessPoolExecutor(max_workers=jobs, mp_context=_context(method, modules),
                                       initializer=_init_worker, initargs=(log_level,),
                                       **kwargs)
        fresh[:] = [executor]
        return executor

    def submit(executor: ProcessPoolExecutor, task: TossTask) -> Future[TossOutcome]:
        if executor not in fresh:
            return executor.submit(execute_task, task, settings)
        # The first submit starts the workers (all of them, with fork): the objects alive
        # here now are frozen, so that the workers' garbage collector neither scans them nor
        # copies their pages (copy-on-write) by touching them.
        fresh.clear()
        gc.freeze()
        try:
            return executor.submit(execute_task, task, settings)
        finally:
            gc.unfreeze()

    inflight: dict[Future[TossOutcome], TossTask] = {}
    with _worker_environment(log_level):
        executor = new_pool()
        try:
            while pending or solo or inflight:
                if solo:
                    if not inflight:
                        task = solo.popleft()
                        inflight[submit(executor, task)] = task
                else:
                    while pending and len(inflight) < jobs:
                        task = pending.popleft()
                        inflight[submit(executor, task)] = task
                done, _ = wait(inflight, return_when=FIRST_COMPLETED)
                broken: list[TossTask] = []
                for fut in done:
                    task = inflight.pop(fut)
                    try:
                        yield fut.result()
                    except BrokenProcessPool:
                        broken.append(task)
                    except Exception as exc:  # e.g. an unpicklable source or result
                        yield TossOutcome(task.name, "error", one_line(exc))
                if not broken:
                    continue
                # The pool is dead: every other in-flight future fails too (or has finished).
                suspects = list(broken)
                for fut, task in list(inflight.items()):
                    try:
                        yield fut.result()
                    except BrokenProcessPool:
                        suspects.append(task)
                    except Exception as exc:
                        yield TossOutcome(task.name, "error", one_line(exc))
                inflight.clear()
                executor.shutdown(wait=True, cancel_futures=True)
                if len(suspects) == 1:
                    log.warning("toss %s: worker process died", suspects[0].name)
                    yield TossOutcome(suspects[0].name, "error", DIED)
                else:
                    log.warning("a worker process died; rerunning %d toss(es) one at a time",
                                len(suspects))
                    solo.extend(sorted(suspects, key=lambda t: t.name))
                executor = new_pool()
        except BaseException:
            _terminate(executor, not_workers)
            for task in inflight.values():  # what the stopped workers left unfinished
                shutil.rmtree(partial_dir(settings.out_dir, task.name), ignore_errors=True)
            raise
        executor.shutdown(wait=True)


def require_dask() -> None:
    """Raise InputError (exit status 2) if dask.distributed cannot be imported."""
    try:
        import dask.distributed  # noqa: F401
    except ImportError:
        raise InputError("--executor dask needs dask.distributed, which is not installed: "
                         "pip install 'coinvision[dask]'") from None


def _dask_client(scheduler: str | None, jobs: int) -> Any:
    require_dask()
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout="20s"), None
        except (OSError, TimeoutError) as exc:
            raise InputError(f"cannot connect to the dask scheduler {scheduler}: "
                             f"{one_line(exc)}") from None
    cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                           dashboard_address=None)
    return Client(cluster), cluster


@contextlib.contextmanager
def _quiet_dask(log_level: int) -> Iterator[None]:
    """dask.distributed logs at INFO by its own configuration; keep it to ``log_level``
    (at least WARNING unless debugging) while the batch runs."""
    with contextlib.suppress(ImportError):
        import distributed  # noqa: F401  (configures its loggers on import: do that first)
    logger = logging.getLogger("distributed")
    previous = logger.level
    if log_level > logging.DEBUG:
        logger.setLevel(max(log_level, logging.WARNING))
    try:
        yield
    finally:
        logger.setLevel(previous)


def run_dask(tasks: Sequence[TossTask], settings: WorkerSettings, *, jobs: int,
             scheduler: str | None = None,
             log_level: int = logging.ERROR) -> Iterator[TossOutcome]:
    """Run ``tasks`` on a Dask distributed cluster (``scheduler`` address, or a LocalCluster).

    The same :func:`execute_task` runs on the workers; ``settings.out_dir`` must be a path the
    workers can write (a shared file system on a real cluster). A task whose worker dies more
    than the scheduler's allowed failures is an ``error`` outcome.
    """
    ordered = order_tasks(tasks)
    if not ordered:
        return
    with _quiet_dask(log_level):
        yield from _run_dask(ordered, settings, jobs=jobs, scheduler=scheduler)


def _run_dask(ordered: list[TossTask], settings: WorkerSettings, *, jobs: int,
              scheduler: str | None) -> Iterator[TossOutcome]:
    client, cluster = _dask_client(scheduler, max(1, min(int(jobs), len(ordered))))
    try:
        from dask.distributed import as_completed

        # Priority: larger tasks first (dask runs higher priority first).
        futures = {}
        for rank, task in enumerate(ordered):
            fut = client.submit(execute_task, task, settings, pure=False,
                                key=f"coinvision-toss-{rank}-{os.getpid()}-{time.time_ns()}",
                                priority=len(ordered) - rank)
            futures[fut] = task
        try:
            for fut in as_completed(futures):
                task = futures[fut]
                try:
                    yield fut.result()
                except Exception as exc:  # KilledWorker, pickling, ...
                    reason = DIED if type(exc).__name__ == "KilledWorker" else one_line(exc)
                    yield TossOutcome(task.name, "error", reason)
        except BaseException:
            client.cancel(list(futures), force=True)
            raise
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_tasks(tasks: Sequence[TossTask], settings: WorkerSettings,
              config: EngineConfig | None = None) -> Iterator[TossOutcome]:
    """Run every task with ``config``'s executor; yield each outcome as it finishes.

    Raises
    ------
    InputError
        Unknown executor, dask not installed, or the scheduler unreachable.
    """
    config = config or EngineConfig()
    names = [t.name for t in tasks]
    if len(set(names)) != len(names):
        raise InputError("two tosses have the same name: "
                         + ", ".join(sorted({n for n in names if names.count(n) > 1})))
    jobs = config.jobs if config.jobs is not None else available_cores()
    if jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {jobs}")
    settings = replace(settings, out_dir=Path(settings.out_dir).resolve())
    if config.executor == "local":
        return run_local(tasks, settings, jobs=jobs, start_method=config.start_method,
                         max_tasks_per_child=config.max_tasks_per_child,
                         log_level=config.log_level)
    if config.executor == "dask":
        return run_dask(tasks, settings, jobs=jobs, scheduler=config.scheduler,
                        log_level=config.log_level)
    raise InputError(f"unknown executor {config.executor!r} (local or dask)")
