"""The plane fit's bootstrap gives the same bits whatever numpy's BLAS thread count (issue 15):
a single toss runs numpy's default thread pool, a batch's workers one thread each."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import ThreadpoolController

from coinvision.estimate.methods import bootstrap_plane_psi, plane_estimate


def _normals(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``n`` unit normals about a cone around M̂ (ψ ≈ 1.2) with noise, weights, resamples."""
    rng = np.random.default_rng(seed)
    phase = rng.uniform(0, 2 * np.pi, n)
    psi = 1.2
    nv = np.column_stack([np.sin(psi) * np.cos(phase), np.sin(psi) * np.sin(phase),
                          np.full(n, np.cos(psi))]) + rng.normal(0, 0.01, (n, 3))
    nv /= np.linalg.norm(nv, axis=1)[:, None]
    return nv, rng.uniform(0.5, 2.0, n), rng.integers(0, n, (1000, n))


def test_bootstrap_is_the_same_with_one_or_two_blas_threads():
    # 300 frames: a (1000, 300) by (300, 9) product, which OpenBLAS splits among its threads
    # (above its size threshold); with the split the moments' sums can differ in their last
    # bits (seen on this machine: 6e-14), so the intervals would too
    controller = ThreadpoolController()
    nv, w, idx = _normals(300, seed=0)
    axis = np.array([0.0, 0.0, 1.0])
    with controller.limit(limits=1, user_api="blas"):
        one = bootstrap_plane_psi(nv, w, axis, idx)
    with controller.limit(limits=2, user_api="blas"):
        two = bootstrap_plane_psi(nv, w, axis, idx)
        again = plane_estimate(nv, np.arange(300) / 600.0, weights=w)
    assert len(one) == 1000
    assert np.array_equal(one, two)  # bit for bit, not approximately
    with controller.limit(limits=1, user_api="blas"):
        ref = plane_estimate(nv, np.arange(300) / 600.0, weights=w)
    assert again.ci95 == ref.ci95 and np.array_equal(again.boot, ref.boot)


def test_one_thread_restores_the_thread_count():
    from coinvision.blas import one_thread

    controller = ThreadpoolController()

    def counts() -> list[int]:
        return [lib["num_threads"] for lib in ThreadpoolController().info()
                if lib["user_api"] == "blas"]

    with controller.limit(limits=2, user_api="blas"):
        before = counts()
        with one_thread():
            assert set(counts()) == {1}
        assert counts() == before == [2] * len(before)


def test_bootstrap_restores_the_thread_count():
    controller = ThreadpoolController()
    nv, w, idx = _normals(40, seed=1)
    with controller.limit(limits=2, user_api="blas"):
        before = [lib["num_threads"] for lib in ThreadpoolController().info()
                  if lib["user_api"] == "blas"]
        bootstrap_plane_psi(nv, w, np.array([0.0, 0.0, 1.0]), idx)
        after = [lib["num_threads"] for lib in ThreadpoolController().info()
                 if lib["user_api"] == "blas"]
    assert after == before


@pytest.mark.slow
def test_a_batch_and_a_single_run_write_the_same_report(tmp_path: Path):
    """A 60-frame render analysed by ``coinvision TOSS`` (numpy's default BLAS threads) and by
    ``coinvision batch`` (workers with one BLAS thread): summary.json and frames.csv equal,
    byte for byte, apart from where the report says it was written."""
    from coinvision.synth.camera import CameraParams
    from coinvision.synth.footage import write_toss
    from coinvision.synth.render import RenderParams, render_toss
    from coinvision.synth.simulate import TossParams

    root = tmp_path / "in"
    camera = CameraParams(width=160, height=120, scale_px_per_mm=1.6)
    frames, truth = render_toss(TossParams(psi=1.35, n_frames=60), camera,
                                RenderParams(noise_sigma=2.0), seed=5)
    write_toss(root / "t1", frames, truth)
    env = {k: v for k, v in os.environ.items()
           if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
    run = [sys.executable, "-m", "coinvision"]
    subprocess.run([*run, str(root / "t1"), "--no-plots", "--out", str(tmp_path / "single"),
                    "-q"], check=True, env=env, cwd=Path(__file__).parent.parent)
    subprocess.run([*run, "batch", str(root), "--no-plots", "--out", str(tmp_path / "batch"),
                    "--jobs", "1", "-q"], check=True, env=env,
                   cwd=Path(__file__).parent.parent)
    single = json.loads((tmp_path / "single" / "summary.json").read_text())
    batch = json.loads((tmp_path / "batch" / "t1" / "summary.json").read_text())
    assert single["frames_used"] >= 30  # the bootstrap's product is large enough to thread
    assert single == batch
    assert ((tmp_path / "single" / "frames.csv").read_bytes()
            == (tmp_path / "batch" / "t1" / "frames.csv").read_bytes())
