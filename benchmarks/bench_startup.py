"""Where a single toss's start-up goes, warm (kernels cached) and on a fresh install.

Usage::

    python benchmarks/bench_startup.py [--toss DIR] [--repeat R] [--fresh]

Prints, each the best of R runs (CPU time of the process, s, and wall time; the machine may
be shared, and CPU time is the steadier figure):

1. **The whole run**: ``python -m coinvision TOSS --no-plots`` (default data/toss27), warm:
   the kernels cached and the modules' bytecode too (the first, untimed run writes it, as
   ``pip install`` does, even where ``PYTHONDONTWRITEBYTECODE`` is set: without it every run
   compiles coinvision's sources, ≈ 0.2 s); then the same with the start-up's two threads
   off (numba's set-up in the background, the frames read ahead: patched out in the child)
   for comparison. The load average is printed first: on a shared machine the wall times
   need a free core, CPU times do not.
2. **Its phases**, in one process: numpy and cv2 imported; numba imported as the pipeline
   imports it (:func:`coinvision.jit.import_numba`, which :func:`coinvision.jit.set_up`
   calls at the first kernel call; ``coinvision.jit``'s own import counted here too);
   numba's compiler set up (``set_up``: the smallest kernel loaded); the run itself (the
   other kernels loaded from the disk cache, the analysis, the report); and the same run
   again in the same process (the analysis alone: every import and kernel in place). Each kernel's
   cache load is timed (numba's ``Dispatcher.compile``, which loads a cached kernel, wrapped
   for the measurement), with its number of cached signatures.
3. With ``--fresh``: the first run after a fresh install (an empty ``NUMBA_CACHE_DIR``:
   every kernel the run calls is compiled), its wall and CPU time, and each kernel's compile
   time from numba's compile events (a kernel's time includes the kernels it calls,
   compiled inside it).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

_PHASES = textwrap.dedent("""
    import json, sys, time
    sys.path.insert(0, {root!r})
    c0 = time.process_time()
    marks = {{}}
    def mark(name, c=[c0]):
        now = time.process_time()
        marks[name] = now - c[0]
        c[0] = now
    import numpy as np, cv2
    mark("numpy, cv2")
    from coinvision import jit
    jit.import_numba()  # as the pipeline imports it (jit.set_up)
    mark("numba import")
    from numba.core.dispatcher import Dispatcher
    loads = []
    real = Dispatcher.compile
    def timed(self, sig):
        t = time.process_time()
        out = real(self, sig)
        loads.append([self.py_func.__module__ + "." + self.py_func.__name__,
                      time.process_time() - t])
        return out
    Dispatcher.compile = timed
    jit.set_up()
    mark("numba set-up (first kernel)")
    loads.clear()
    from coinvision.cli import main
    def run(out):
        try:
            main([{toss!r}, "--no-plots", "-q", "--out", out])
        except SystemExit:
            pass
    run({out!r} + "/a")
    mark("the run (kernel loads, analysis, report)")
    n_loads = len(loads)
    run({out!r} + "/b")
    mark("the run again (analysis alone)")
    print(json.dumps({{"marks": marks, "loads": loads[:n_loads]}}))
""")

#: Prefixed to a run: numba set up when the first kernel is called and the frames read when
#: measured (the start-up's two threads off; coinvision.pipeline.analyse_toss).
_NO_THREADS = (f"import sys; sys.path.insert(0, {str(ROOT)!r}); "
               "import coinvision.pipeline as p; p.set_up_in_background = lambda: False; "
               "p.ReadAhead.start = lambda self: self; ")

_FRESH = textwrap.dedent("""
    import json, sys, time, collections
    sys.path.insert(0, {root!r})
    from numba.core import event
    class Listener(event.Listener):
        def __init__(self):
            self.start = {{}}
            self.total = collections.Counter()
        def on_start(self, ev):
            self.start[id(ev.data)] = time.perf_counter()
        def on_end(self, ev):
            t = self.start.pop(id(ev.data), None)
            d = (ev.data or {{}}).get("dispatcher")
            if t is not None and d is not None:
                f = d.py_func
                self.total[f.__module__ + "." + f.__name__] += time.perf_counter() - t
    listener = Listener()
    event.register("numba:compile", listener)
    from coinvision.cli import main
    try:
        main([{toss!r}, "--no-plots", "-q", "--out", {out!r}])
    except SystemExit:
        pass
    print(json.dumps(listener.total.most_common()))
""")


def _python(code: str, env: dict[str, str] | None = None, *,
            write_bytecode: bool = False) -> tuple[str, float, float]:
    """Run ``code`` in a fresh interpreter: (stdout, wall s, CPU s of the child); with
    ``write_bytecode``, without ``PYTHONDONTWRITEBYTECODE`` (the modules' bytecode cached)."""
    child = {**os.environ, **(env or {})}
    if write_bytecode:
        child.pop("PYTHONDONTWRITEBYTECODE", None)
    before = os.times()
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, env=child, check=False)
    wall = time.perf_counter() - t0
    after = os.times()
    if proc.returncode != 0:
        raise SystemExit(proc.stderr.strip().splitlines()[-1] if proc.stderr else "failed")
    cpu = (after.children_user - before.children_user
           + after.children_system - before.children_system)
    return proc.stdout, wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--toss", default="data/toss27", help="toss directory (default %(default)s)")
    ap.add_argument("--repeat", type=int, default=5, help="runs, best taken (default 5)")
    ap.add_argument("--fresh", action="store_true",
                    help="also the first run after a fresh install (compiles every kernel)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        whole = (f"import sys, runpy; sys.path.insert(0, {str(ROOT)!r}); "
                 f"sys.argv = ['coinvision', {args.toss!r}, '--no-plots', '-q', '--out', "
                 f"{tmp + '/w'!r}]; runpy.run_module('coinvision', run_name='__main__')")
        # the kernels and the bytecode cached, the files in the page cache
        _python(whole, write_bytecode=True)
        print("load average (1, 5, 15 min): " + ", ".join(f"{x:.1f}" for x in os.getloadavg()))
        runs, plain = [], []
        for _ in range(args.repeat):  # interleaved: both see the same load
            runs.append(_python(whole)[1:])
            plain.append(_python(_NO_THREADS + whole)[1:])
        print(f"1. python -m coinvision {args.toss} --no-plots, warm (best of {args.repeat}): "
              f"{min(r[1] for r in runs):.2f} s CPU, {min(r[0] for r in runs):.2f} s wall "
              f"(median {statistics.median(r[0] for r in runs):.2f} s); without the "
              f"start-up's threads {min(r[1] for r in plain):.2f} s CPU, "
              f"{min(r[0] for r in plain):.2f} s wall "
              f"(median {statistics.median(r[0] for r in plain):.2f} s)")

        best: dict[str, float] = {}
        loads: dict[str, float] = {}
        for _ in range(args.repeat):
            out, _, _ = _python(_PHASES.format(root=str(ROOT), toss=args.toss, out=tmp + "/p"))
            info = json.loads(out.strip().splitlines()[-1])
            for k, v in info["marks"].items():
                best[k] = min(best.get(k, math.inf), v)
            for name, v in info["loads"]:
                loads[name] = min(loads.get(name, math.inf), v)
        print(f"2. its phases in one process, CPU s (best of {args.repeat} each):")
        for k, v in best.items():
            print(f"   {k:42s} {v:6.3f}")
        print(f"   of the run, the cache loads of its {len(loads)} kernels: "
              f"{sum(loads.values()):.3f} s")
        for name, v in sorted(loads.items(), key=lambda kv: -kv[1]):
            print(f"     {1e3 * v:6.1f} ms  {name}")

        if args.fresh:
            cache = tempfile.mkdtemp(dir=tmp)
            out, wall, cpu = _python(_FRESH.format(root=str(ROOT), toss=args.toss,
                                                   out=tmp + "/f"),
                                     env={"NUMBA_CACHE_DIR": cache})
            total = json.loads(out.strip().splitlines()[-1])
            print(f"3. the first run after a fresh install (empty NUMBA_CACHE_DIR): "
                  f"{cpu:.1f} s CPU, {wall:.1f} s wall; compile time per kernel (wall s, "
                  "including the kernels it calls):")
            for name, v in total:
                if name.startswith("coinvision."):
                    print(f"   {v:6.2f}  {name}")


if __name__ == "__main__":
    main()
