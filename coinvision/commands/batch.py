"""``coinvision batch ROOT``: analyse every toss under ROOT into a per-toss p(ψ) table.

Exit status: 0 every toss analysed; 1 some tosses failed (their rows say why); 2 usage or
input errors (ROOT missing, --out inside ROOT, unknown pipeline, dask not installed); 130
interrupted (SIGINT or SIGTERM: the workers are stopped, only complete toss folders remain,
and ``--resume`` carries on).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import signal
import sys
from collections.abc import Iterator
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``coinvision batch``."""
    parser.add_argument("root", metavar="ROOT",
                        help="folder of tosses: one per subfolder, video files, or frames "
                             "named with a toss prefix (toss27_0001.png)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="output folder (default ./coinvision-out/<ROOT name>/; "
                             "never inside ROOT)")
    parser.add_argument("--jobs", "-j", metavar="N", type=int, default=None,
                        help="parallel worker processes (default: all cores)")
    parser.add_argument("--pipeline", metavar="NAME|FILE", default="default",
                        help="pipeline name or .toml file (default: default)")
    parser.add_argument("--resume", action="store_true",
                        help="skip tosses whose report folders are complete and valid")
    parser.add_argument("--no-plots", dest="plots", action="store_false",
                        help="no figures in the per-toss reports (faster)")
    parser.add_argument("--fps", metavar="F", type=float, default=None,
                        help="frames per second for every toss (overrides toss.json)")
    parser.add_argument("--focal-px", metavar="F", type=float, default=None,
                        help="pinhole focal length in px for every toss (overrides toss.json;"
                             " default: decided per toss from the two-circle check)")
    parser.add_argument("--executor", choices=("local", "dask"), default="local",
                        help="local process pool (default) or a Dask cluster")
    parser.add_argument("--scheduler", metavar="ADDRESS", default=None,
                        help="Dask scheduler address (with --executor dask; default: a "
                             "local cluster)")
    parser.add_argument("--start-method", choices=("forkserver", "spawn", "fork"),
                        default=None, help=argparse.SUPPRESS)
    parser.add_argument("--json", action="store_true",
                        help="print the batch's summary.json to stdout")


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """Treat SIGTERM like Ctrl-C while the batch runs (workers stopped, nothing half-written)."""

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class _Progress:
    """A tqdm bar on a terminal (stderr); plain lines otherwise; nothing with -q."""

    def __init__(self, *, quiet: bool) -> None:
        self.quiet = quiet
        self.bar: Any = None

    def start(self, total: int, reused: int) -> None:
        if self.quiet:
            return
        if reused:
            print(f"coinvision: batch: {reused} toss(es) reused (--resume), {total} to analyse",
                  file=sys.stderr, flush=True)
        if sys.stderr.isatty() and total:
            from tqdm import tqdm

            # No monitor thread (tqdm starts one per process by default): the workers are
            # forked from this process after the bar exists, and forking is safe only from a
            # single-threaded process (coinvision.batch.engine).
            bar = type("_Bar", (tqdm,), {"monitor_interval": 0})
            self.bar = bar(total=total, unit="toss", file=sys.stderr, dynamic_ncols=True)

    def __call__(self, outcome: Any, done: int, total: int) -> None:
        if self.quiet:
            return
        if self.bar is not None:
            self.bar.update(1)
            if not outcome.ok:
                self.bar.write(f"coinvision: batch: {outcome.name}: error: {outcome.error}",
                               file=sys.stderr)
            return
        state = "ok" if outcome.ok else f"error: {outcome.error}"
        print(f"coinvision: batch: [{done}/{total}] {outcome.name}: {state} "
              f"({outcome.seconds:.2f} s)", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def run(args: argparse.Namespace) -> int:
    """Run the batch; print a short summary (or summary.json with --json)."""
    from coinvision.batch.run import BatchConfig, run_batch
    from coinvision.errors import InputError

    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {args.jobs}")
    if args.scheduler and args.executor != "dask":
        raise InputError("--scheduler needs --executor dask")
    verbose = getattr(args, "verbose", False)
    quiet = getattr(args, "quiet", False)
    config = BatchConfig(jobs=args.jobs, pipeline=args.pipeline, resume=args.resume,
                         plots=args.plots, fps=args.fps, focal_px=args.focal_px,
                         executor=args.executor,
                         scheduler=args.scheduler, start_method=args.start_method,
                         worker_log_level=logging.DEBUG if verbose else logging.ERROR)
    progress = _Progress(quiet=quiet)
    try:
        with _sigterm_as_interrupt():
            result = run_batch(args.root, out_dir=args.out, config=config,
                               on_outcome=progress, on_start=progress.start)
    finally:
        progress.close()
    s = result.summary
    if args.json:
        print(json.dumps(s, indent=2))
    elif not quiet:
        p_mean, ci = s.get("p_mean"), s.get("p_mean_ci95")
        line = f"{s['tosses']} tosses: {s['ok']} ok, {s['error']} failed"
        if p_mean is not None and ci:
            line += f"; mean p = {p_mean:.4f} [{ci[0]:.4f}, {ci[1]:.4f}] (95%)"
        print(line)
        print(f"results in {result.out_dir}")
    return result.exit_code
