"""The batch engine with fake workers: ordering, failures, crashes, resume, interrupts, usage.

The fake workers are module-level (so they pickle into the worker processes); they write a
summary.json as report_toss does, with values derived from the toss's name.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from coinvision import __version__
from coinvision.batch.engine import (
    DIED,
    TossTask,
    WorkerSettings,
    clean_leftovers,
    execute_task,
    order_tasks,
)
from coinvision.batch.run import BatchConfig, run_batch
from coinvision.batch.table import COLUMNS, CONTRACT_COLUMNS, read_tosses_csv
from coinvision.cli import main
from coinvision.errors import AnalysisError
from coinvision.ioutil import atomic_write_json

# -- fake workers ---------------------------------------------------------------------------


def _fake_summary(source, *, pipeline, fps):
    from coinvision.physics.probability import p_same_side
    from coinvision.pipeline_config import load_pipeline

    name = source.name
    h = int(hashlib.sha256(name.encode()).hexdigest()[:8], 16) / 2**32
    psi = 1.2 + 0.35 * h
    p = float(p_same_side(psi))
    lo, hi = sorted((float(p_same_side(psi + 0.02)), float(p_same_side(psi - 0.02))))
    n = len(source.files) if source.kind == "prefix" else len(os.listdir(source.path))
    return {
        "toss": name, "source": str(source.path), "status": "ok", "frames_total": n,
        "frames_used": n, "fps": fps or 600.0, "psi": psi,
        "psi_folded": min(psi, math.pi - psi), "psi_ci95": [psi - 0.02, psi + 0.02],
        "psi_method": "model", "psi_plane": psi + 1e-3, "psi_model": psi, "psi_berry": None,
        "omega_n_rev_s": 38.0 + h, "phi": 1.0, "p": p, "p_ci95": [lo, hi],
        "p_psi_phi": p, "warnings": [f"fake warning for {name}"],
        "pipeline": load_pipeline(pipeline).to_dict(), "version": __version__,
    }


def fake_worker(source, *, out_dir, pipeline, fps, plots):
    """Good tosses get a summary; a name starting 'bad' fails; 'crash' kills its process."""
    if source.name.startswith("bad"):
        raise AnalysisError(f"{source.path}: no coin found in any frame")
    if source.name.startswith("crash"):
        os.kill(os.getpid(), signal.SIGKILL)
    if source.name.startswith("boom"):
        raise ZeroDivisionError("division by zero")
    summary = {**_fake_summary(source, pipeline=pipeline, fps=fps), "plots": plots}
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    (Path(out_dir) / "frames.csv").write_text("frame,t\n0,0.0\n")
    atomic_write_json(Path(out_dir) / "summary.json", summary)
    return summary


def slow_worker(source, *, out_dir, pipeline, fps, plots):
    """fake_worker after a pause (for interrupting a batch part-way)."""
    time.sleep(0.4)
    return fake_worker(source, out_dir=out_dir, pipeline=pipeline, fps=fps, plots=plots)


def sleepy_worker(source, *, out_dir, pipeline, fps, plots):
    """fake_worker for t0 and t1; every other toss sleeps far longer than any test waits, so
    only a terminated worker is gone when the batch stops."""
    if source.name not in ("t0", "t1"):
        time.sleep(120)
    return fake_worker(source, out_dir=out_dir, pipeline=pipeline, fps=fps, plots=plots)


def refusing_worker(source, *, out_dir, pipeline, fps, plots):
    """Fails every toss: proves that --resume did not call the worker."""
    raise AnalysisError(f"{source.name}: worker called")


# -- fixtures -------------------------------------------------------------------------------


def _make_toss(folder: Path, n_frames: int) -> None:
    folder.mkdir(parents=True)
    img = np.zeros((8, 8), np.uint8)
    for k in range(n_frames):
        cv2.imwrite(str(folder / f"frame_{k:03d}.png"), img)


@pytest.fixture
def good_root(tmp_path: Path) -> Path:
    root = tmp_path / "good"
    for i, n in [(1, 2), (2, 5), (10, 3), (3, 1), (11, 4)]:
        _make_toss(root / f"toss{i}", n)
    return root


def _csv(out: Path) -> str:
    return (out / "tosses.csv").read_text()


def _by_name(rows):
    return {r["toss"]: r for r in rows}


def test_order_largest_first_then_name():
    tasks = [TossTask("b", None, 3), TossTask("a", None, 3), TossTask("c", None, 9)]
    assert [t.name for t in order_tasks(tasks)] == ["c", "a", "b"]


def test_execute_task_installs_complete_folder_only(tmp_path: Path, good_root: Path):
    from coinvision.ingest.toss import find_tosses

    src = find_tosses(good_root)[0]
    settings = WorkerSettings(out_dir=tmp_path / "out", worker=fake_worker)
    oc = execute_task(TossTask(src.name, src, 2), settings)
    assert oc.ok and oc.summary["toss"] == src.name
    assert (tmp_path / "out" / src.name / "summary.json").is_file()
    assert not any(p.name.endswith(".partial") for p in (tmp_path / "out").iterdir())
    bad = execute_task(TossTask("bad1", replace(src, name="bad1"), 2), settings)
    assert bad.status == "error" and "no coin found" in bad.error
    assert not (tmp_path / "out" / "bad1").exists()
    assert not (tmp_path / "out" / ".bad1.partial").exists()


def test_jobs_1_and_2_give_identical_csv(tmp_path: Path, good_root: Path):
    r1 = run_batch(good_root, out_dir=tmp_path / "o1", config=BatchConfig(jobs=1),
                   worker=fake_worker)
    r2 = run_batch(good_root, out_dir=tmp_path / "o2", config=BatchConfig(jobs=2),
                   worker=fake_worker)
    assert r1.exit_code == r2.exit_code == 0
    assert _csv(tmp_path / "o1") == _csv(tmp_path / "o2")
    rows = read_tosses_csv(tmp_path / "o1" / "tosses.csv")
    assert [r["toss"] for r in rows] == ["toss1", "toss2", "toss3", "toss10", "toss11"]
    header = _csv(tmp_path / "o1").splitlines()[0].split(",")
    assert tuple(header[:len(CONTRACT_COLUMNS)]) == CONTRACT_COLUMNS and tuple(header) == COLUMNS
    # Values are exact (shortest round-trip floats) and the summary matches the folder.
    for r in rows:
        s = json.loads((tmp_path / "o1" / r["toss"] / "summary.json").read_text())
        assert float(r["psi"]) == s["psi"] and float(r["p_ci95_hi"]) == s["p_ci95"][1]
        assert r["warnings"] == ";".join(s["warnings"]) and r["status"] == "ok"
    for f in ("table1.txt", "table2.txt", "summary.json"):
        assert (tmp_path / "o1" / f).read_text() == (tmp_path / "o2" / f).read_text() \
            or f == "summary.json"


def test_mixed_batch_marks_bad_tosses_and_keeps_good_rows(tmp_path: Path, good_root: Path):
    mixed = tmp_path / "mixed"
    for i, n in [(1, 2), (2, 5), (10, 3), (3, 1), (11, 4)]:
        _make_toss(mixed / f"toss{i}", n)
    _make_toss(mixed / "bad_nocoin", 3)
    _make_toss(mixed / "boom", 2)
    (mixed / "empty").mkdir()
    res = run_batch(mixed, out_dir=tmp_path / "om", config=BatchConfig(jobs=2),
                    worker=fake_worker)
    good = run_batch(good_root, out_dir=tmp_path / "og", config=BatchConfig(jobs=2),
                     worker=fake_worker)
    assert res.exit_code == 1 and good.exit_code == 0
    rows = _by_name(read_tosses_csv(tmp_path / "om" / "tosses.csv"))
    assert rows["bad_nocoin"]["status"] == "error"
    assert "no coin found" in rows["bad_nocoin"]["error"]
    assert rows["boom"]["error"] == ("internal error: ZeroDivisionError: division by zero "
                                     "(traceback in boom/error.txt)")
    # The bug's traceback is kept where the row says, and the folder holds nothing else.
    assert sorted(p.name for p in (tmp_path / "om" / "boom").iterdir()) == ["error.txt"]
    trace = (tmp_path / "om" / "boom" / "error.txt").read_text()
    assert "Traceback (most recent call last)" in trace
    assert 'raise ZeroDivisionError("division by zero")' in trace and "fake_worker" in trace
    assert rows["empty"]["status"] == "error" and "no image files" in rows["empty"]["error"]
    assert all(rows[k]["psi"] == "" for k in ("bad_nocoin", "boom", "empty"))
    good_rows = read_tosses_csv(tmp_path / "og" / "tosses.csv")
    for g in good_rows:
        assert rows[g["toss"]] == g
    assert not (tmp_path / "om" / "bad_nocoin").exists()
    s = json.loads((tmp_path / "om" / "summary.json").read_text())
    assert (s["tosses"], s["ok"], s["error"]) == (8, 5, 3)
    assert set(s["errors"]) == {"bad_nocoin", "boom", "empty"}


def test_killed_worker_marks_only_that_toss(tmp_path: Path, good_root: Path):
    _make_toss(good_root / "crash_me", 9)  # the largest: runs first, beside another toss
    res = run_batch(good_root, out_dir=tmp_path / "o", config=BatchConfig(jobs=2),
                    worker=fake_worker)
    rows = _by_name(res.rows)
    assert res.exit_code == 1
    assert rows["crash_me"]["status"] == "error" and rows["crash_me"]["error"] == DIED
    assert all(r["status"] == "ok" for n, r in rows.items() if n != "crash_me")


def test_resume_reuses_valid_folders_and_redoes_the_rest(tmp_path: Path, good_root: Path):
    out = tmp_path / "o"
    run_batch(good_root, out_dir=out, config=BatchConfig(jobs=2), worker=fake_worker)
    before = _csv(out)
    res = run_batch(good_root, out_dir=out, config=BatchConfig(jobs=2, resume=True),
                    worker=refusing_worker)
    assert res.exit_code == 0 and len(res.reused) == 5 and _csv(out) == before
    # A corrupt summary, a changed toss and an older version are analysed again.
    (out / "toss1" / "summary.json").write_text("{not json")
    cv2.imwrite(str(good_root / "toss2" / "frame_999.png"), np.zeros((8, 8), np.uint8))
    s3 = json.loads((out / "toss3" / "summary.json").read_text())
    atomic_write_json(out / "toss3" / "summary.json", {**s3, "version": "0.0.0"})
    res = run_batch(good_root, out_dir=out, config=BatchConfig(jobs=2, resume=True),
                    worker=refusing_worker)
    assert sorted(res.reused) == ["toss10", "toss11"]
    assert {r["toss"] for r in res.rows if r["status"] == "error"} == {"toss1", "toss2",
                                                                      "toss3"}
    # Another pipeline: nothing is reused.
    res = run_batch(good_root, out_dir=out,
                    config=BatchConfig(jobs=1, resume=True, pipeline="paper2007"),
                    worker=refusing_worker)
    assert res.reused == ()


def test_leftovers_of_an_interrupted_run_are_cleaned(tmp_path: Path):
    out = tmp_path / "o"
    (out / ".a.partial").mkdir(parents=True)
    (out / ".a.partial" / "summary.json").write_text("{")
    (out / ".b.old").mkdir()
    (out / ".c.old").mkdir()
    (out / "c").mkdir()
    clean_leftovers(out)
    assert sorted(p.name for p in out.iterdir()) == ["b", "c"]


_INTERRUPT_SCRIPT = textwrap.dedent("""
    import sys
    sys.path.insert(0, {tests!r})
    from test_batch_engine import slow_worker, sleepy_worker
    from coinvision.batch.run import BatchConfig, run_batch
    from coinvision.commands.batch import _sigterm_as_interrupt
    try:
        with _sigterm_as_interrupt():
            run_batch({root!r}, out_dir={out!r},
                      config=BatchConfig(jobs=2, start_method={method!r}),
                      worker={worker})
    except KeyboardInterrupt:
        sys.exit(130)
""")


def _installed(out: Path) -> list[str]:
    return sorted(p.name for p in out.iterdir() if p.is_dir() and not p.name.startswith(".")) \
        if out.exists() else []


def _children(pid: int) -> set[int]:
    """Live processes whose parent is ``pid`` (Linux /proc)."""
    kids = set()
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            try:
                stat = Path(entry.path, "stat").read_text()
            except OSError:
                continue
            fields = stat.rsplit(")", 1)[1].split()
            if int(fields[1]) == pid and fields[0] != "Z":
                kids.add(int(entry.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _batch_with_two_done(tmp_path: Path, n: int, method: str | None, worker: str
                         ) -> tuple[Path, Path, subprocess.Popen]:
    """Start a batch of ``n`` one-frame tosses in a subprocess (``worker`` from this module,
    2 jobs, start ``method``) and return once two toss folders are installed."""
    root = tmp_path / "root"
    for i in range(n):
        _make_toss(root / f"t{i}", 1)
    out = tmp_path / "o"
    script = _INTERRUPT_SCRIPT.format(tests=str(Path(__file__).parent), root=str(root),
                                      out=str(out), method=method, worker=worker)
    proc = subprocess.Popen([sys.executable, "-c", script], stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while len(_installed(out)) < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    return root, out, proc


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@pytest.mark.parametrize("method", ["fork", "forkserver"])
def test_interrupt_leaves_no_worker_behind(tmp_path: Path, sig, method):
    """Workers busy on long tosses are terminated by SIGINT or SIGTERM: none outlives the
    batch, whatever the start method (they would otherwise sleep for two minutes)."""
    _, out, proc = _batch_with_two_done(tmp_path, 6, method, "sleepy_worker")
    time.sleep(0.2)  # the workers have taken t2 and t3
    workers = _children(proc.pid) if method == "fork" else set()
    if method == "forkserver":  # the workers are the forkserver's children
        workers = {k for s in _children(proc.pid) for k in _children(s)}
    assert len(workers) == 2, "the two workers are running"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err.decode()
    deadline = time.monotonic() + 5
    while any(_alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [w for w in workers if _alive(w)], "a worker outlived the batch"
    assert not (out / "tosses.csv").exists()
    assert sorted(_installed(out)) == ["t0", "t1"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_then_resume_equals_uninterrupted(tmp_path: Path, sig):
    root, out, proc = _batch_with_two_done(tmp_path, 8, None, "slow_worker")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err.decode()
    done = _installed(out)
    assert 2 <= len(done) < 8
    # Nothing half-written: no tosses.csv, no temporary or partial files, complete folders.
    assert not (out / "tosses.csv").exists()
    assert [p.name for p in out.rglob(".*")] == []
    for name in done:
        json.loads((out / name / "summary.json").read_text())
    resumed = run_batch(root, out_dir=out, config=BatchConfig(jobs=2, resume=True),
                        worker=fake_worker)
    assert set(resumed.reused) == set(done)
    run_batch(root, out_dir=tmp_path / "full", config=BatchConfig(jobs=2), worker=fake_worker)
    assert _csv(out) == _csv(tmp_path / "full")


def test_usage_errors_exit_2(tmp_path: Path, good_root: Path, capsys):
    cases = [
        ["batch", str(tmp_path / "missing")],
        ["batch", str(good_root), "--out", str(good_root / "out")],
        ["batch", str(good_root), "--out", str(good_root)],
        ["batch", str(good_root), "--jobs", "0", "--out", str(tmp_path / "o")],
        ["batch", str(good_root), "--pipeline", "no-such", "--out", str(tmp_path / "o")],
        ["batch", str(good_root), "--fps", "-3", "--out", str(tmp_path / "o")],
        ["batch", str(good_root), "--scheduler", "tcp://x:1", "--out", str(tmp_path / "o")],
        ["batch", str(good_root), "--executor", "nope"],
        ["batch", str(good_root / "toss1" / "frame_000.png"), "--out", str(tmp_path / "o")],
    ]
    for argv in cases:
        capsys.readouterr()
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "error" in err[0], (argv, err)
    assert not (good_root / "out").exists() and not (tmp_path / "o" / "tosses.csv").exists()


def test_dask_missing_is_a_usage_error(tmp_path: Path, good_root: Path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import fails
    out = tmp_path / "o"
    assert main(["batch", str(good_root), "--executor", "dask", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "coinvision[dask]" in err[0]
    assert not out.exists()


def test_default_out_dir_is_cwd_coinvision_out(tmp_path: Path, good_root: Path,
                                               monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = run_batch(good_root, config=BatchConfig(jobs=1), worker=fake_worker)
    assert res.out_dir == tmp_path / "coinvision-out" / "good"
    assert (tmp_path / "coinvision-out" / "good" / "tosses.csv").is_file()


def test_dask_local_cluster_gives_the_same_csv(tmp_path: Path, good_root: Path):
    import distributed  # in the test dependencies (pyproject's "test" extra)
    _make_toss(good_root / "bad_x", 2)
    local = run_batch(good_root, out_dir=tmp_path / "local", config=BatchConfig(jobs=2),
                      worker=fake_worker)
    cluster = distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                       dashboard_address=None)
    try:
        res = run_batch(good_root, out_dir=tmp_path / "dask",
                        config=BatchConfig(executor="dask", scheduler=cluster.scheduler_address),
                        worker=fake_worker)
    finally:
        cluster.close()
    assert res.exit_code == local.exit_code == 1
    assert _csv(tmp_path / "dask") == _csv(tmp_path / "local")
