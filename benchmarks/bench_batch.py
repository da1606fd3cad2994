"""Throughput and memory of ``coinvision batch --no-plots`` against a bare decode-only loop.

Renders ``--tosses`` tosses of ``--frames`` frames (default 20 × 100 = 2,000 frames, 320×240)
with the project's renderer into a temporary folder, then, in one run and on the same files
(read once beforehand so that both find them in the page cache):

(a) a bare single-process loop ``cv2.imread(f, IMREAD_UNCHANGED)`` over every frame, in a fresh
    ``python -c`` subprocess (interpreter start and the cv2 import included);
(b) ``coinvision batch ROOT --no-plots --jobs J`` as a subprocess (interpreter start, imports,
    worker start-up, analysis of every toss and the batch outputs included).

(a) and (b) alternate ``--repeats`` times (not polled for memory); the best wall of each is
reported, with the ratio (b)/(a) (the acceptance target is ≤ 1.0 on a 2-core machine),
frames/s of the batch, the
split of (b) into the analysis (sum of the per-toss worker times from its progress lines) and
the rest (engine, interpreter and worker start-up, outputs; on a loaded machine this also
absorbs waiting for a core), and, from one more (untimed) batch, the peak memory of its process
tree (the sum over the main process and the workers, polled with psutil: RSS every 10 ms, which
double-counts pages shared after fork and so is an upper bound, and PSS, which divides shared
pages among their sharers, every 0.1 s). Then the memory check: peak RSS and PSS of batches of
10 and of 40 tosses (the 40 are the 10 copied four times under other names: the same work per
toss), which should not grow with the number of tosses and stay under 500 MB with --jobs 2.

``--noise SIGMA`` renders with sensor noise of SIGMA grey levels (the renderer's
``noise_sigma``; default 0, the clean footage; σ = 2 is issue 4's accuracy condition), so that
the ratio can be measured on realistic footage too (with ``--keep DIR`` the noisy footage goes
to ``DIR/footage_noise<SIGMA>``).

Bytecode: both contestants inherit this environment. Where ``PYTHONDONTWRITEBYTECODE`` is set
(as in this project's sandbox) no ``.pyc`` is ever written for the editable checkout, so
every batch compiles coinvision's modules from source at start-up (≈ 0.1 s of (b)), which an
installed package does not; the run says so. ``--pycache DIR`` runs both with
``PYTHONPYCACHEPREFIX=DIR`` and bytecode writing on (one warm-up batch fills it first): the
start-up of an installed package. Nothing is written into the source tree either way.

Usage: ``python benchmarks/bench_batch.py [--tosses 20] [--frames 100] [--size 320x240]
[--jobs 2] [--repeats 2] [--noise 0] [--pycache DIR] [--no-memory] [--keep DIR]``.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DECODE = """
import sys, cv2
cv2.setNumThreads(1)
files = open(sys.argv[1]).read().split("\\n")
for f in files:
    if cv2.imread(f, cv2.IMREAD_UNCHANGED) is None:
        raise SystemExit("cannot read " + f)
"""


def render_footage(root: Path, n_tosses: int, n_frames: int, size: tuple[int, int],
                   seed: int = 2007, noise_sigma: float = 0.0) -> None:
    """Render ``n_tosses`` natural tosses (ψ drawn from the paper's range 1.2–1.55 rad,
    36–40 rev/s, 600 fps) with the project's renderer into ``root/tossNN/``, with sensor
    noise of ``noise_sigma`` grey levels (0: none)."""
    import numpy as np

    from coinvision.synth.camera import DEFAULT_SCALE_PX_PER_MM, CameraParams
    from coinvision.synth.footage import write_toss
    from coinvision.synth.render import RenderParams, render_toss
    from coinvision.synth.simulate import TossParams

    rng = np.random.default_rng(seed)
    w, h = size
    camera = CameraParams(width=w, height=h, scale_px_per_mm=DEFAULT_SCALE_PX_PER_MM * h / 240)
    render = RenderParams(noise_sigma=noise_sigma) if noise_sigma else None
    for i in range(n_tosses):
        toss = TossParams(psi=float(rng.uniform(1.2, 1.55)), rev_s=float(rng.uniform(36, 40)),
                          n_frames=n_frames)
        frames, truth = render_toss(toss, camera, render, seed=seed + i)
        write_toss(root / f"toss{i + 1:02d}", frames, truth)


def _tree_memory(proc: object, *, pss: bool) -> tuple[int, int]:
    """(RSS, PSS) summed over ``proc`` and its descendants, bytes (PSS 0 unless ``pss``)."""
    import psutil

    rss = pss_total = 0
    try:
        procs = [proc, *proc.children(recursive=True)]  # type: ignore[attr-defined]
    except psutil.Error:
        return 0, 0
    for p in procs:
        try:
            if pss:
                info = p.memory_full_info()
                pss_total += getattr(info, "pss", 0)
            else:
                info = p.memory_info()
            rss += info.rss
        except psutil.Error:
            pass
    return rss, pss_total


def run_measured(cmd: list[str], *, env: dict[str, str] | None = None,
                 poll: bool = True) -> tuple[float, int, int, str]:
    """Run ``cmd``; (wall s, peak RSS of its process tree in bytes, return code, stderr).

    The peak PSS of the tree (shared pages divided among the processes sharing them; polled
    every 0.1 s, as it is slower to read) is kept in ``run_measured.last_pss``. With
    ``poll=False`` memory is not polled (peaks 0): the polling itself takes CPU time from a
    command that keeps both cores busy, so the timed runs are not polled.
    """
    try:
        import psutil
    except ImportError:  # pragma: no cover - psutil comes with dask.distributed
        psutil = None
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    peak = peak_pss = 0
    if psutil is not None and poll:
        ps = psutil.Process(proc.pid)
        k = 0
        while proc.poll() is None:
            rss, pss = _tree_memory(ps, pss=k % 10 == 0)
            peak, peak_pss = max(peak, rss), max(peak_pss, pss)
            k += 1
            time.sleep(0.01)
    run_measured.last_pss = peak_pss  # type: ignore[attr-defined]
    err = proc.communicate()[1]
    wall = time.perf_counter() - t0
    if psutil is None and poll:
        import resource

        peak = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024
    text = err.decode(errors="replace")
    if proc.returncode not in (0, 1):
        sys.stderr.write(text)
    return wall, peak, proc.returncode, text


def worker_seconds(stderr: str) -> float:
    """Sum of the per-toss worker times in the batch's progress lines ``... (0.21 s)``."""
    return sum(float(m) for m in re.findall(r"\(([0-9.]+) s\)$", stderr, flags=re.M))


def batch_cmd(root: Path, out: Path, jobs: int) -> list[str]:
    return [sys.executable, "-m", "coinvision", "batch", str(root), "--out", str(out),
            "--no-plots", "--jobs", str(jobs)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tosses", type=int, default=20)
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--size", default="320x240", help="WxH (default 320x240)")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--noise", type=float, default=0.0, metavar="SIGMA",
                        help="renderer noise_sigma in grey levels (default 0: clean footage)")
    parser.add_argument("--pycache", type=Path, default=None, metavar="DIR",
                        help="run both with PYTHONPYCACHEPREFIX=DIR and bytecode writing on "
                             "(an installed package's start-up)")
    parser.add_argument("--no-memory", action="store_true", help="skip the 10 vs 40 check")
    parser.add_argument("--keep", type=Path, default=None, help="render into DIR and keep it")
    args = parser.parse_args()
    w, h = (int(x) for x in args.size.lower().split("x"))
    if not args.noise >= 0:
        parser.error(f"--noise must be >= 0, got {args.noise}")

    tmp = Path(tempfile.mkdtemp(prefix="bench_batch_"))
    base = args.keep or tmp
    root = base / (f"footage_noise{args.noise:g}" if args.noise else "footage")
    env = None
    if args.pycache is not None:
        env = {**os.environ, "PYTHONPYCACHEPREFIX": str(args.pycache.resolve())}
        env.pop("PYTHONDONTWRITEBYTECODE", None)
    try:
        t0 = time.perf_counter()
        if not root.exists():
            render_footage(root, args.tosses, args.frames, (w, h), noise_sigma=args.noise)
        files = sorted(str(p) for p in root.rglob("*.png"))
        print(f"footage: {args.tosses} tosses, {len(files)} frames {w}x{h}, noise sigma "
              f"{args.noise:g} (rendered in {time.perf_counter() - t0:.1f} s) in {root}")
        if env is not None:
            print(f"bytecode: cached in {env['PYTHONPYCACHEPREFIX']} (warm-up batch first)")
            run_measured(batch_cmd(root, tmp / "warmup", args.jobs), env=env)
        elif os.environ.get("PYTHONDONTWRITEBYTECODE"):
            print("bytecode: PYTHONDONTWRITEBYTECODE is set: every batch compiles coinvision's "
                  "modules at start-up (an installed package would not; see --pycache)")
        listing = tmp / "files.txt"
        listing.write_text("\n".join(files))
        for f in files:  # page cache: both contestants read from memory
            Path(f).read_bytes()

        decode_walls, batch_walls, peaks, busy = [], [], [], []
        rc = None
        for r in range(args.repeats):
            wall, _, code, _ = run_measured([sys.executable, "-c", DECODE, str(listing)],
                                            env=env, poll=False)
            assert code == 0, "decode loop failed"
            decode_walls.append(wall)
            out = tmp / f"out{r}"
            wall, _, rc, err = run_measured(batch_cmd(root, out, args.jobs), env=env,
                                            poll=False)
            batch_walls.append(wall)
            busy.append(worker_seconds(err))
        # memory: one more batch, polled (not timed)
        _, peak, _, _ = run_measured(batch_cmd(root, tmp / "out_mem", args.jobs), env=env)
        peaks.append((peak, run_measured.last_pss))  # type: ignore[attr-defined]
        n_ok = sum(1 for line in (out / "tosses.csv").read_text().splitlines()[1:]
                   if line.split(",")[1] == "ok")
        a, b = min(decode_walls), min(batch_walls)
        print(f"(a) bare cv2.imread loop, 1 process:      {a:6.2f} s  "
              f"({len(files) / a:6.0f} frames/s)  walls {[round(x, 2) for x in decode_walls]}")
        print(f"(b) coinvision batch --no-plots --jobs {args.jobs}: {b:6.2f} s  "
              f"({len(files) / b:6.0f} frames/s)  walls {[round(x, 2) for x in batch_walls]}")
        print(f"ratio (b)/(a) = {b / a:.2f}   (target <= 1.0)")
        k = batch_walls.index(b)
        print(f"    of (b): the analysis itself {busy[k]:.2f} worker-s "
              f"({1e3 * busy[k] / len(files):.1f} ms/frame on one core, vs "
              f"{1e3 * a / len(files):.2f} ms/frame decode-only); engine, start-up and outputs "
              f"{b - busy[k] / args.jobs:.2f} s = wall - worker-s / jobs")
        print(f"batch: exit {rc}, {n_ok}/{args.tosses} tosses ok, peak memory of the process "
              f"tree: RSS {max(p[0] for p in peaks) / 2**20:.0f} MB, "
              f"PSS {max(p[1] for p in peaks) / 2**20:.0f} MB")

        if not args.no_memory:
            small, large = tmp / "ten", tmp / "forty"
            tosses = sorted(p for p in root.iterdir() if p.is_dir())[:10]
            for k in range(4):
                for t in tosses:
                    if k == 0:
                        shutil.copytree(t, small / t.name)
                    shutil.copytree(t, large / f"{t.name}_{k}")
            res = {}
            for label, folder in (("10", small), ("40", large)):
                wall, peak, code, _ = run_measured(batch_cmd(folder, tmp / f"m{label}",
                                                             args.jobs), env=env)
                res[label] = (wall, peak, run_measured.last_pss)  # type: ignore[attr-defined]
            mb = 2**20
            print(f"memory, --jobs {args.jobs}, peak RSS (PSS) of the tree: "
                  f"10 tosses {res['10'][1] / mb:.0f} MB ({res['10'][2] / mb:.0f} MB) "
                  f"in {res['10'][0]:.1f} s; 40 tosses {res['40'][1] / mb:.0f} MB "
                  f"({res['40'][2] / mb:.0f} MB) in {res['40'][0]:.1f} s; "
                  f"RSS ratio 40/10 = {res['40'][1] / max(res['10'][1], 1):.2f}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
