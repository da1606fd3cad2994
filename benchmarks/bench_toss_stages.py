"""Where a batch worker's time per toss goes, stage by stage (CPU ms per toss, exclusive).

Runs the batch's worker function (:func:`coinvision.batch.engine.execute_task`, the real
pipeline and report writer, ``--no-plots``) on each toss of a folder, in this one process
as a forked worker has it: one BLAS thread, ``cv2.setNumThreads(1)``, numba set up first
(:func:`coinvision.jit.warm_up`). The frames are decoded in the analysing thread (the
read-ahead's thread is not started), so that every stage's CPU time is this thread's
(``time.thread_time``) and the decoding is counted apart. Each stage's time is exclusive:
a stage nested in another (decoding inside the segmentation's choice or the measurement,
sign resolution inside the estimate) is counted in its own row only. One toss is analysed
first and reported apart: a fresh worker loads each compiled kernel from its cache then.

Footage: ``ROOT`` (a folder of toss folders), or, without it, ``--tosses`` tosses rendered as
``benchmarks/bench_batch.py`` renders them (320×240, 100 frames, noise-free; ``--noise``).

Usage: ``python benchmarks/bench_toss_stages.py [ROOT] [--tosses 10] [--repeats 2]
[--noise 0]``.
"""

from __future__ import annotations

import argparse
import collections
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")   # as the batch's workers (numpy not imported yet)

_clock = time.thread_time

#: (module, function, label) in the order printed; each timer replaces the function in its
#: module (the pipeline calls them through these names)
_STAGES = (
    ("coinvision.report.run", "open_toss", "open the toss (toss.json, listing)"),
    ("coinvision.report.run", "load_pipeline", "load the pipeline's configuration"),
    ("coinvision.ingest.frames", "_decode_png", "decode (cv2.imread, header check)"),
    ("coinvision.pipeline", "choose_segmentation", "segmentation choice (12 sample frames)"),
    ("coinvision.pipeline", "measure_frames", "measurement (measure_frames)"),
    ("coinvision.pipeline", "find_flight", "flight"),
    ("coinvision.pipeline", "check_calibration", "calibration check"),
    ("coinvision.pipeline", "decide_camera", "camera decision (focal-length fits)"),
    ("coinvision.pipeline", "estimate_toss", "estimate: the rest (assembly, p, tau)"),
    ("coinvision.estimate.toss", "_candidates", "estimate: normals' candidates"),
    ("coinvision.estimate.toss", "resolve_signs", "estimate: sign resolution"),
    ("coinvision.estimate.methods", "bootstrap_plane_psi", "estimate: plane fit's bootstrap"),
    ("coinvision.estimate.toss", "_run_estimators", "estimate: plane, model, Berry fits"),
    ("coinvision.pipeline", "toss_status", "status rule"),
    ("coinvision.report.run", "frames_rows", "frames.csv rows"),
    ("coinvision.report.run", "frames_csv", "frames.csv text"),
    ("coinvision.report.run", "summary_dict", "summary.json fields"),
    ("coinvision.report.run", "to_jsonable", "summary.json to JSON types"),
    ("coinvision.report.run", "atomic_write_text", "frames.csv written (atomic)"),
    ("coinvision.report.run", "atomic_write_json", "summary.json written (atomic)"),
    ("coinvision.report.run", "analyse_toss", "analysis: the rest"),
    ("coinvision.batch.engine", "execute_task", "engine: the rest (install, read back)"),
)


def _instrument(acc: dict[str, float]) -> None:
    """Replace each stage's function by an exclusive timer (time in nested stages is
    subtracted from the caller's)."""
    import importlib

    import cv2

    import coinvision.ingest.frames as frames_mod

    # decoding: the image reader's own calls, timed inside the reader's module
    class _Cv2:
        def __getattr__(self, name: str) -> object:
            return getattr(cv2, name)

    proxy = _Cv2()
    check = frames_mod.check_image_header
    frames_mod._decode_png = None  # (a label holder: the two calls below are timed as one)
    stack: list[list[float]] = []

    def timed(fn, label):
        def run(*a, **k):
            t0 = _clock()
            stack.append([0.0])
            try:
                return fn(*a, **k)
            finally:
                inner = stack.pop()[0]
                spent = _clock() - t0
                acc[label] += spent - inner
                if stack:
                    stack[-1][0] += spent
        return run

    labels = {(m, f): label for m, f, label in _STAGES}
    decode = labels[("coinvision.ingest.frames", "_decode_png")]
    proxy.imread = timed(cv2.imread, decode)  # type: ignore[attr-defined]
    frames_mod.cv2 = proxy  # type: ignore[assignment]
    frames_mod.check_image_header = timed(check, decode)
    for module, name, label in _STAGES:
        if name == "_decode_png":
            continue
        mod = importlib.import_module(module)
        setattr(mod, name, timed(getattr(mod, name), label))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", nargs="?", type=Path, default=None)
    ap.add_argument("--tosses", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--noise", type=float, default=0.0)
    args = ap.parse_args()

    tmp = Path(tempfile.mkdtemp(prefix="bench_toss_stages_"))
    try:
        root = args.root
        if root is None:
            sys.path.insert(0, str(Path(__file__).resolve().parent))
            from bench_batch import render_footage

            root = tmp / "footage"
            render_footage(root, args.tosses, 100, (320, 240), noise_sigma=args.noise)
        import cv2

        cv2.setNumThreads(1)
        import coinvision.ingest.readahead as readahead
        import coinvision.jit as jit
        from coinvision.batch.engine import TossTask, WorkerSettings

        readahead.ReadAhead.start = lambda self: self  # decode in the analysing thread
        jit.warm_up()
        acc: dict[str, float] = collections.defaultdict(float)
        _instrument(acc)
        import coinvision.batch.engine as engine

        tosses = sorted(p for p in root.iterdir() if p.is_dir())
        settings = WorkerSettings(out_dir=tmp / "out", plots=False)
        frames = sum(len(list(p.glob("*.png"))) for p in tosses)
        t0 = _clock()
        first = engine.execute_task(TossTask(tosses[0].name, str(tosses[0])), settings)
        first_s = _clock() - t0
        acc.clear()
        total = 0.0
        for _ in range(args.repeats):
            for p in tosses:
                t0 = _clock()
                out = engine.execute_task(TossTask(p.name, str(p)), settings)
                total += _clock() - t0
                if not out.ok:
                    raise SystemExit(f"{p.name}: {out.error}")
        n = len(tosses) * args.repeats
        per_frame = frames / len(tosses)
        print(f"{len(tosses)} tosses in {root} ({per_frame:.0f} frames each), {args.repeats} "
              f"passes; CPU ms per toss (this thread), exclusive:")
        for _, _, label in _STAGES:
            print(f"  {label:44s} {1e3 * acc[label] / n:8.2f}")
        print(f"  {'the whole worker call (execute_task)':44s} {1e3 * total / n:8.2f}  "
              f"({1e3 * total / n / per_frame:.2f} ms a frame)")
        print(f"first toss in a fresh worker: {1e3 * first_s:.0f} ms (status {first.status}; "
              f"the kernels loaded from their cache)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
