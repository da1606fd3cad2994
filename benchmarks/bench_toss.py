"""Wall time of ``coinvision TOSS --no-plots`` as a user has it: installed, first run and warm.

Installs this checkout with ``pip install --no-deps --target DIR .`` (the dependencies are
this interpreter's; pip builds the wheel in its isolated build environment and compiles the
modules' bytecode as it installs, as a real install does) into a temporary folder, then,
with ``PYTHONPATH=DIR`` and from a folder outside the checkout (so that the installed copy is
the one imported):

1. the first run after the install: numba compiles every kernel the run calls and writes
   its cache beside the installed modules (``DIR/coinvision/**/__pycache__``);
2. ``--repeats`` warm runs (bytecode and compiled kernels from their caches): best and all
   walls;
3. one warm run under ``python -X importtime``: the import time of the heavy dependencies and
   of coinvision's own modules, and the time the run spends loading the cached kernels
   (``coinvision.jit.warm_up`` timed in a separate process after the pipeline's imports:
   numba's set-up plus every kernel that declared an example call, run even if no module
   made a kernel yet, so that numba's own start-up cost is measured);
4. ``--read-only`` (Linux, as root, needs ``unshare``): the same install mounted read-only
   and a read-only home, so that numba can write neither beside the modules nor into
   ``~/.cache``: the run must still succeed (the kernels' cache then goes to a private folder
   in the temporary directory); and with the temporary directory read-only as well (no cache
   at all: a warning, the kernels compiled on each run), each with the same ψ.

ψ of every run is read from its summary.json and must equal the first run's to the printed
digits. Usage: ``python benchmarks/bench_toss.py [TOSS] [--repeats 5] [--read-only]
[--keep DIR]`` (TOSS defaults to the repository's data/toss27).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
#: Times, in a fresh process, the pipeline's imports, numba's import (which the pipeline
#: defers to its first kernel call) and coinvision.jit.warm_up (run as if a module had made a
#: kernel, so that numba's own start-up is measured even before any module makes one): wall
#: and CPU s of each.
PROBE = """
import time
t0, c0 = time.perf_counter(), time.process_time()
import coinvision.report.run
t1, c1 = time.perf_counter(), time.process_time()
import numba  # (the pipeline imports it at its first kernel call)
import coinvision.jit as jit
t2, c2 = time.perf_counter(), time.process_time()
jit.made = max(jit.made, 1)
jit.warm_up()
t3, c3 = time.perf_counter(), time.process_time()
print(*(f"{x:.3f}" for x in (t1 - t0, c1 - c0, t2 - t1, c2 - c1, t3 - t2, c3 - c2)))
"""
HEAVY = ("numpy", "cv2", "numba", "llvmlite", "scipy", "pandas", "matplotlib")


def install(target: Path) -> float:
    """``pip install`` this checkout into ``target``; wall s."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps",
                    "--target", str(target), str(REPO)],
                   check=True, cwd=target.parent)
    # pip builds in a copy, but setuptools leaves build/ and *.egg-info in the checkout
    for leftover in ("build", "coinvision.egg-info"):
        shutil.rmtree(REPO / leftover, ignore_errors=True)
    return time.perf_counter() - t0


def _cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run_toss(cmd_prefix: list[str], toss: Path, out: Path, env: dict[str, str],
             cwd: Path) -> tuple[float, int, str, float | None]:
    """Run ``coinvision TOSS --no-plots --out OUT``; (wall s, exit code, stderr, ψ). The
    run's CPU time (user + system, s) is kept in ``run_toss.cpu``: on a shared machine it
    is the steadier figure (wall includes waiting for a core)."""
    shutil.rmtree(out, ignore_errors=True)
    cmd = [*cmd_prefix, sys.executable, "-m", "coinvision", str(toss), "--no-plots", "-q",
           "--out", str(out)]
    c0, t0 = _cpu(), time.perf_counter()
    proc = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    run_toss.cpu = _cpu() - c0  # type: ignore[attr-defined]
    psi = None
    summary = out / "summary.json"
    if summary.is_file():
        psi = json.loads(summary.read_text()).get("psi")
    return wall, proc.returncode, proc.stderr, psi


def import_times(stderr: str) -> dict[str, float]:
    """Cumulative import time, s, of each top-level module in ``-X importtime`` output, and
    the self time of coinvision's own modules summed (key ``coinvision (own)``)."""
    out: dict[str, float] = {}
    own = 0.0
    for line in stderr.splitlines():
        m = re.match(r"import time:\s+(\d+) \|\s+(\d+) \|( *)(\S+)", line)
        if not m:
            continue
        self_us, cum_us, name = int(m.group(1)), int(m.group(2)), m.group(4)
        if name.startswith("coinvision"):
            own += self_us / 1e6
        elif "." not in name and name in HEAVY:
            out[name] = max(out.get(name, 0.0), cum_us / 1e6)
    out["coinvision (own)"] = own
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("toss", nargs="?", type=Path, default=REPO / "data" / "toss27")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--read-only", action="store_true",
                        help="also run from a read-only install and home (root, unshare)")
    parser.add_argument("--keep", type=Path, default=None, help="install into DIR, keep it")
    args = parser.parse_args()
    toss = args.toss.resolve()
    tmp = Path(tempfile.mkdtemp(prefix="bench_toss_"))
    target = (args.keep or tmp) / "site"
    env = {**os.environ, "PYTHONPATH": str(target)}
    for var in ("PYTHONDONTWRITEBYTECODE", "PYTHONPYCACHEPREFIX", "NUMBA_CACHE_DIR",
                "NUMBA_DISABLE_JIT"):
        env.pop(var, None)
    try:
        if target.exists():
            shutil.rmtree(target)
        target.mkdir(parents=True)
        print(f"install: {install(target):.1f} s (pip install --no-deps --target {target})")
        wall, code, err, psi0 = run_toss([], toss, tmp / "out_first", env, tmp)
        if code != 0:
            sys.exit(f"first run failed (exit {code}):\n{err}")
        caches = sorted(p.name for p in target.rglob("*.nbi"))
        print(f"first run after the install (compiling): {wall:6.2f} s "
              f"(CPU {run_toss.cpu:.2f} s), psi = {psi0:.7f}, "  # type: ignore[attr-defined]
              f"{len(caches)} kernel cache index(es) written beside the modules")
        walls, cpus = [], []
        for r in range(args.repeats):
            wall, code, err, psi = run_toss([], toss, tmp / f"out{r}", env, tmp)
            assert code == 0 and psi == psi0, (code, psi, err)
            walls.append(wall)
            cpus.append(run_toss.cpu)  # type: ignore[attr-defined]
        print(f"warm run: best {min(walls):6.2f} s  walls {[round(w, 2) for w in walls]}  "
              f"(target <= 1.0 s); CPU best {min(cpus):.2f} s")
        wall, code, err, psi = run_toss([], toss, tmp / "out_imp",
                                        {**env, "PYTHONPROFILEIMPORTTIME": "1"}, tmp)
        times = import_times(err)
        print("imports of the warm run (cumulative, s): " + ", ".join(
            f"{k} {v:.3f}" for k, v in times.items()) + "  (absent: not imported)")
        probes = [[float(x) for x in subprocess.run(
            [sys.executable, "-c", PROBE], env=env, cwd=tmp, capture_output=True, text=True,
            check=True).stdout.split()] for _ in range(1 + args.repeats)]
        # the first probe may compile jit's own kernel: the best of the others, per column
        warm = [f"{min(col):.3f}" for col in zip(*probes[1:] or probes)]
        print(f"in a fresh process, wall (CPU) s: importing the pipeline {warm[0]} "
              f"({warm[1]}); then numba's import {warm[2]} "
              f"({warm[3]}); numba's set-up and the kernels with an example call "
              f"(coinvision.jit.warm_up) {warm[4]} ({warm[5]})")
        if args.read_only:
            read_only(target, toss, tmp, env, psi0)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def read_only(target: Path, toss: Path, tmp: Path, env: dict[str, str], psi0: float) -> None:
    """Runs from a read-only copy of the install (without its kernel caches) and a read-only
    home, in a private mount namespace; then with every temporary directory Python would
    choose read-only too (``TMPDIR``, /tmp, /var/tmp and the working folder; the outputs then
    go to /dev/shm)."""
    if shutil.which("unshare") is None or os.geteuid() != 0 or not os.path.isdir("/dev/shm"):
        print("read-only: skipped (needs root, unshare and /dev/shm)")
        return
    ro = tmp / "ro_site"
    shutil.copytree(target, ro, ignore=shutil.ignore_patterns("*.nbi", "*.nbc"))
    home = tmp / "ro_home"
    home.mkdir()
    shm = Path(tempfile.mkdtemp(prefix="bench_toss_", dir="/dev/shm"))
    # jit's own kernel, loaded as if a module had made one: where its cache goes
    warm = ("import logging, time; logging.basicConfig(); t = time.perf_counter(); "
            "import coinvision.jit as jit; jit.made = max(jit.made, 1); jit.warm_up(); "
            "print(f'{time.perf_counter() - t:.2f}')")
    try:
        for k, label in enumerate(("install and home read-only",
                                   "install, home and every temporary directory read-only")):
            private_tmp = tmp / f"ro_tmp{k}"
            private_tmp.mkdir()
            dirs = [str(ro), str(home)]
            if k:
                dirs += [d for d in ("/tmp", "/var/tmp") if os.path.isdir(d)]
            mounts = " && ".join(f"mount --bind {d} {d} && mount -o remount,bind,ro {d}"
                                 for d in dirs)
            run_env = {**env, "PYTHONPATH": str(ro), "HOME": str(home),
                       "TMPDIR": str(home if k else private_tmp)}
            run_env.pop("XDG_CACHE_HOME", None)
            for attempt in ("first", "second"):
                out = shm / f"{k}_{attempt}"
                t0 = time.perf_counter()
                proc = subprocess.run(
                    ["unshare", "-m", "sh", "-c", f'{mounts} && exec "$@"', "sh",
                     sys.executable, "-m", "coinvision", str(toss), "--no-plots", "--out",
                     str(out)], env=run_env, cwd=home, capture_output=True, text=True)
                wall = time.perf_counter() - t0
                psi = (json.loads((out / "summary.json").read_text()).get("psi")
                       if (out / "summary.json").is_file() else None)
                note = proc.stderr.strip().splitlines()
                print(f"read-only ({label}), {attempt} run: exit {proc.returncode}, "
                      f"{wall:6.2f} s, psi {'same' if psi == psi0 else psi}"
                      + (f"; stderr: {note[0]}" if note else ""))
                if proc.returncode != 0:
                    print(proc.stderr)
                proc = subprocess.run(
                    ["unshare", "-m", "sh", "-c", f'{mounts} && exec "$@"', "sh",
                     sys.executable, "-c", warm], env=run_env, cwd=home, capture_output=True,
                    text=True)
                note = proc.stderr.strip().splitlines()
                cached = sorted(str(p) for d in (private_tmp, home, ro)
                                for p in d.rglob("*.nbi"))
                print(f"    coinvision.jit.warm_up there: exit {proc.returncode}, "
                      f"{proc.stdout.strip() or '-'} s"
                      + (f"; stderr: {note[-1]}" if note else "")
                      + f"; kernel caches: {cached or 'none'}")
    finally:
        shutil.rmtree(shm, ignore_errors=True)


if __name__ == "__main__":
    main()
