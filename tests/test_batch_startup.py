"""The batch's start-up: a lean main process, workers forked from it, the t quantile table,
the cheap toss listing.

This module imports nothing heavy at the top (no numpy): the subprocess scripts below import
its workers, and a process that has imported numpy without single-threaded BLAS would not be
forked from (the engine falls back to a forkserver).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from coinvision import __version__

TESTS = str(Path(__file__).parent)
HEAVY = ("numpy", "cv2", "pandas", "scipy", "matplotlib")


# -- workers (module level: they pickle by reference) --------------------------------------


def _summary(source, *, pipeline, fps) -> dict:
    from coinvision.pipeline_config import load_pipeline

    h = (sum(map(ord, source.name)) % 97) / 97
    psi = 1.2 + 0.35 * h
    p = 0.5 + 0.04 * h
    return {"toss": source.name, "source": str(source.path), "status": "ok",
            "frames_total": len(os.listdir(source.path)), "frames_used": 3,
            "fps": fps or 600.0, "psi": psi, "psi_folded": min(psi, math.pi - psi),
            "psi_ci95": [psi - 0.02, psi + 0.02], "psi_method": "model", "p": p,
            "p_ci95": [p - 0.004 - 0.001 * h, p + 0.003], "p_psi_phi": p,
            "omega_n_rev_s": 38.0, "warnings": [],
            "pipeline": load_pipeline(pipeline).to_dict(), "version": __version__}


def light_worker(source, *, out_dir, pipeline, fps, plots):
    """A summary from the toss's name; records its process ids in the summary."""
    from coinvision.ioutil import atomic_write_json

    summary = {**_summary(source, pipeline=pipeline, fps=fps), "plots": plots,
               "worker_pid": os.getpid(), "worker_ppid": os.getppid()}
    atomic_write_json(Path(out_dir) / "summary.json", summary)
    return summary


def sleepy_worker(source, *, out_dir, pipeline, fps, plots):
    """Writes its pid beside the output, then sleeps before doing what light_worker does."""
    pids = Path(out_dir).parent.parent / "pids"
    pids.mkdir(exist_ok=True)
    (pids / str(os.getpid())).write_text("")
    time.sleep(0.5)
    return light_worker(source, out_dir=out_dir, pipeline=pipeline, fps=fps, plots=plots)


def _make_root(root: Path, n: int) -> Path:
    for i in range(n):
        d = root / f"toss{i + 1}"
        d.mkdir(parents=True)
        for k in range(i % 3 + 1):
            (d / f"frame_{k:03d}.png").write_bytes(b"not decoded by these workers")
    return root


def _run_script(script: str, *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(script), *args],
                          capture_output=True, text=True, timeout=timeout)


# -- forking from the main process -----------------------------------------------------------

_FORK_SCRIPT = """
    import json, os, sys
    sys.path.insert(0, sys.argv[1])
    from test_batch_startup import light_worker
    from coinvision.batch.run import BatchConfig, run_batch
    res = run_batch(sys.argv[2], out_dir=sys.argv[3], config=BatchConfig(jobs=2),
                    worker=light_worker)
    print(json.dumps({"pid": os.getpid(), "exit": res.exit_code,
                      "heavy": sorted(m for m in HEAVY if m in sys.modules)}))
""".replace("HEAVY", repr(HEAVY))


def test_workers_are_forked_from_the_main_process(tmp_path: Path):
    root = _make_root(tmp_path / "root", 5)
    out = tmp_path / "out"
    proc = _run_script(_FORK_SCRIPT, TESTS, str(root), str(out))
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert info["exit"] == 0
    parents = {json.loads((out / f"toss{i + 1}" / "summary.json").read_text())["worker_ppid"]
               for i in range(5)}
    assert parents == {info["pid"]}  # forked from it: no forkserver in between
    # With an injected light worker, nothing heavy was imported anywhere in the main process.
    assert info["heavy"] == []


_SIGTERM_SCRIPT = """
    import sys
    sys.path.insert(0, sys.argv[1])
    from test_batch_startup import sleepy_worker
    from coinvision.batch.run import BatchConfig, run_batch
    from coinvision.commands.batch import _sigterm_as_interrupt
    try:
        with _sigterm_as_interrupt():
            run_batch(sys.argv[2], out_dir=sys.argv[3], config=BatchConfig(jobs=2),
                      worker=sleepy_worker)
    except KeyboardInterrupt:
        sys.exit(130)
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_sigterm_stops_forked_workers(tmp_path: Path):
    """A forked worker inherits the command's SIGTERM handler: the engine must reset it, or
    a terminated worker would report the interrupt and carry on with the next toss."""
    root = _make_root(tmp_path / "root", 8)
    out = tmp_path / "run" / "out"
    out.parent.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", textwrap.dedent(_SIGTERM_SCRIPT), TESTS,
                             str(root), str(out)], stderr=subprocess.PIPE)
    pids = tmp_path / "run" / "pids"
    deadline = time.monotonic() + 30
    while (not pids.exists() or len(os.listdir(pids)) < 2) and time.monotonic() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)
    t0 = time.monotonic()
    _, err = proc.communicate(timeout=30)
    stopped_in = time.monotonic() - t0
    assert proc.returncode == 130, err.decode()
    # Terminated at once (a worker that ignored SIGTERM would hold the main process in its
    # 5 s join per worker).
    assert stopped_in < 4.0
    workers = [int(p) for p in os.listdir(pids)]
    assert len(workers) == 2 and proc.pid not in workers
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(p) for p in workers)
    assert len([p for p in out.iterdir() if not p.name.startswith(".")]) < 8
    assert [p.name for p in out.rglob(".*")] == []  # nothing half-written


def test_start_method_falls_back_when_threads_exist(monkeypatch):
    from coinvision.batch import engine

    if not sys.platform.startswith("linux"):
        pytest.skip("fork is the default on Linux only")
    monkeypatch.setattr(engine, "thread_count", lambda: 1)
    assert engine.choose_start_method() == "fork"
    assert engine.choose_start_method("spawn") == "spawn"
    assert engine.choose_start_method(max_tasks_per_child=3) == "forkserver"
    for threads in (2, None):
        monkeypatch.setattr(engine, "thread_count", lambda n=threads: n)
        assert engine.choose_start_method() == "forkserver"
        assert engine.choose_start_method("fork") == "fork"  # asked for: given


def test_thread_count_sees_native_threads():
    from coinvision.batch.engine import thread_count

    if thread_count() is None:
        pytest.skip("no /proc/self/task")
    import threading

    before = thread_count()
    stop = threading.Event()
    t = threading.Thread(target=stop.wait)
    t.start()
    try:
        assert thread_count() == before + 1
    finally:
        stop.set()
        t.join()


# -- a lean main process -----------------------------------------------------------------------

_RESUME_SCRIPT = """
    import json, sys
    from coinvision.cli import main
    code = main(["batch", sys.argv[1], "--out", sys.argv[2], "--resume", "-q", "--no-plots"])
    print(json.dumps({"exit": code, "heavy": sorted(m for m in HEAVY if m in sys.modules)}))
""".replace("HEAVY", repr(HEAVY))


def test_a_fully_resumed_batch_imports_nothing_heavy(tmp_path: Path):
    """Discovery, resume checks, tosses.csv, the tables and summary.json (the mean p's t
    quantile included) need neither numpy, OpenCV, pandas nor scipy."""
    from coinvision.batch.run import BatchConfig, run_batch

    root = _make_root(tmp_path / "root", 6)
    out = tmp_path / "out"
    first = run_batch(root, out_dir=out, config=BatchConfig(jobs=1, plots=False),
                      worker=light_worker)
    assert first.exit_code == 0 and first.summary["p_mean_ci95"] is not None
    before = {f: (out / f).read_bytes() for f in ("tosses.csv", "table1.txt", "table2.txt",
                                                  "summary.json")}
    proc = _run_script(_RESUME_SCRIPT, str(root), str(out))
    assert proc.returncode == 0, proc.stderr
    info = json.loads(proc.stdout)
    assert info == {"exit": 0, "heavy": []}
    assert {f: (out / f).read_bytes() for f in before} == before


def test_the_workers_pipeline_imports_no_pandas():
    proc = _run_script("""
        import sys
        import coinvision.report.run
        print(",".join(m for m in ("pandas", "matplotlib") if m in sys.modules))
    """)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ""


def test_to_jsonable_without_numpy():
    proc = _run_script("""
        import json, math, sys
        from pathlib import Path
        from coinvision.ioutil import to_jsonable
        out = to_jsonable({1: (1.5, math.nan, math.inf), "p": Path("/x"), "b": [True, None]})
        print(json.dumps([out, "numpy" in sys.modules]))
    """)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout) == [{"1": [1.5, None, None], "p": "/x",
                                        "b": [True, None]}, False]


# -- the t quantile table -----------------------------------------------------------------------


def test_t975_table_is_scipys_stdtrit_exactly():
    from scipy.special import stdtrit

    from coinvision.batch._t975 import T975
    from coinvision.batch.aggregate import _t975
    from tests.tolerances import rounding  # (here: the worker scripts import this module)

    assert len(T975) == 400
    # closed forms at 1 and 2 dof (tan(0.475π); α·√(2/(1 − α²)), α = 0.95), to rounding
    # (tan near π/2 amplifies its argument's rounding ~20×)
    assert T975[0] == pytest.approx(math.tan(0.475 * math.pi), rel=rounding(1.0, cond=20.0))
    assert T975[1] == pytest.approx(0.95 * math.sqrt(2.0 / (1.0 - 0.95**2)), rel=rounding(1.0))
    for dof, t in enumerate(T975, start=1):
        # scipy's stdtrit: accurate to ~1e-11 relative in older releases (1.10.0 is 2e-11 off
        # the closed form at 1 dof), to rounding in newer ones; the table is the exact values
        assert t == pytest.approx(float(stdtrit(dof, 0.975)), rel=1e-10), dof
        assert _t975(dof) == t
    assert _t975(401) == float(stdtrit(401, 0.975))  # beyond the table: scipy itself


@pytest.mark.parametrize("dof", [1, 2, 3, 5, 9, 26, 100, 400])
def test_t975_by_numerical_integration_of_the_t_density(dof):
    """P(T ≤ t) = 0.975 at the tabled t, the density integrated numerically."""
    from scipy.integrate import quad

    from coinvision.batch._t975 import T975

    t = T975[dof - 1]
    log_c = (math.lgamma((dof + 1) / 2) - math.lgamma(dof / 2)
             - 0.5 * math.log(dof * math.pi))

    def density(x: float) -> float:
        return math.exp(log_c - (dof + 1) / 2 * math.log1p(x * x / dof))

    upper, _ = quad(density, t, math.inf, epsabs=1e-14, epsrel=1e-12)
    assert upper == pytest.approx(0.025, abs=1e-10)


# -- the toss listing -----------------------------------------------------------------------------

NAMES = ["a.png", "A.PNG", ".hidden.png", "b.jpeg", "c.tif", "d.TIFF", "e.bmp", "f.gif",
         "noext", ".png", "x.", "x.png.", "movie.mp4", "clip.MOV", ".v.avi", "a.tar.png",
         "frame_10.png", "frame_2.png", "frame_1.JPG", "dir.png"]


def test_is_image_and_video_file_agree_with_pathlib():
    from coinvision.ingest.listing import (
        IMAGE_SUFFIXES,
        VIDEO_SUFFIXES,
        is_image_file,
        is_video_file,
    )

    for name in NAMES:
        for arg in (name, f"some/dir/{name}", Path("some") / name):
            p = Path(arg)
            assert is_image_file(arg) == (p.suffix.lower() in IMAGE_SUFFIXES
                                          and not p.name.startswith(".")), arg
            assert is_video_file(arg) == (p.suffix.lower() in VIDEO_SUFFIXES
                                          and not p.name.startswith(".")), arg


def test_image_names_and_counts_agree_with_a_pathlib_listing(tmp_path: Path):
    from coinvision.ingest.listing import (
        count_images,
        image_names,
        is_image_file,
        list_images,
        natural_key,
    )

    for name in NAMES:
        if name == "dir.png":
            (tmp_path / name).mkdir()
        else:
            (tmp_path / name).write_bytes(b"")
    reference = sorted((p for p in tmp_path.iterdir() if p.is_file() and is_image_file(p)),
                       key=lambda p: natural_key(p.name))
    assert list_images(tmp_path) == reference
    assert image_names(tmp_path) == [p.name for p in reference]
    assert count_images(tmp_path) == len(reference) == 10
    assert count_images(tmp_path, stop_at=1) == 1


def test_image_folder_paths_with_and_without_a_given_listing(tmp_path: Path, monkeypatch):
    from coinvision.ingest.frames import ImageFiles, ImageFolder
    from coinvision.ingest.listing import image_names, list_images

    for k in (10, 2, 1):
        (tmp_path / f"frame_{k}.png").write_bytes(b"")
    monkeypatch.chdir(tmp_path)
    for folder in (tmp_path, Path("."), str(tmp_path) + "/"):
        a = ImageFolder(folder)
        b = ImageFolder(folder, names=image_names(folder))
        c = ImageFiles(list_images(folder))  # the general reader, from Paths
        assert a.files == b.files == c.files == tuple(list_images(folder))
        assert a._paths == b._paths == c._paths == [str(p) for p in a.files]
        assert [a._describe(i) for i in range(3)] == [c._describe(i) for i in range(3)]
        assert a.name == b.name == str(Path(folder))
