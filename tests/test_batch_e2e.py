"""``coinvision batch`` end to end on small renders (30 frames, 160×120, coin 49 px) with the real
pipeline."""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from coinvision.batch.table import read_tosses_csv
from coinvision.cli import main
from coinvision.physics.probability import p_same_side

PSI = (1.30, 1.52)


def _render(folder: Path, psi: float, seed: int, **toss_kw) -> None:
    from coinvision.synth.camera import CameraParams
    from coinvision.synth.footage import write_toss
    from coinvision.synth.render import render_toss
    from coinvision.synth.simulate import TossParams

    # big and long enough that the good tosses' intervals are within the status rule's ±0.02
    # (a smaller, shorter toss is honestly `uncertain`, which is not what this test is about)
    camera = CameraParams(width=160, height=120, scale_px_per_mm=1.6)
    frames, truth = render_toss(TossParams(psi=psi, n_frames=30, **toss_kw), camera, seed=seed)
    write_toss(folder, frames, truth)


@pytest.fixture(scope="module")
def roots(tmp_path_factory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("batch_e2e")
    good = base / "good"
    for i, psi in enumerate(PSI):
        _render(good / f"toss{i + 1}", psi, seed=i)
    mixed = base / "mixed"
    shutil.copytree(good, mixed)
    (mixed / "empty").mkdir()
    corrupt = mixed / "corrupt"
    corrupt.mkdir()
    for k in range(6):
        (corrupt / f"frame_{k:04d}.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(97)))
    _render(mixed / "outside", 1.4, seed=9, apex_mm=(400.0, 0.0, 0.0))
    return {"good": good, "mixed": mixed, "base": base}


@pytest.fixture(scope="module")
def good_run(roots) -> Path:
    out = roots["base"] / "out_good"
    assert main(["batch", str(roots["good"]), "--out", str(out), "--no-plots", "--jobs", "1",
                 "-q"]) == 0
    return out


def test_good_batch_recovers_psi_and_writes_everything(good_run: Path):
    rows = read_tosses_csv(good_run / "tosses.csv")
    assert [r["toss"] for r in rows] == ["toss1", "toss2"]
    for r, psi in zip(rows, PSI):
        # ψ within 0.05 of the render's truth, and the reported intervals cover the true ψ
        # and the true p(ψ)
        assert r["status"] == "ok" and r["error"] == ""
        assert abs(float(r["psi"]) - psi) < 0.05
        assert float(r["psi_ci95_lo"]) <= psi <= float(r["psi_ci95_hi"])
        assert float(r["p_ci95_lo"]) <= p_same_side(psi) <= float(r["p_ci95_hi"])
        s = json.loads((good_run / r["toss"] / "summary.json").read_text())
        assert float(r["psi"]) == s["psi"] and int(r["frames_used"]) == s["frames_used"]
        assert (good_run / r["toss"] / "frames.csv").is_file()
    summary = json.loads((good_run / "summary.json").read_text())
    assert (summary["tosses"], summary["ok"], summary["uncertain"], summary["error"]) == (
        2, 2, 0, 0)
    assert summary["p_mean"] == pytest.approx(np.mean([float(r["p"]) for r in rows]))
    table1 = (good_run / "table1.txt").read_text()
    assert summary["stem_and_leaf"] == table1.splitlines()[1:]
    assert "Table 2" in (good_run / "table2.txt").read_text()
    assert not [p for p in good_run.rglob(".*")]


def test_mixed_batch_marks_bad_tosses_and_keeps_good_rows(roots, good_run: Path, capsys):
    out = roots["base"] / "out_mixed"
    code = main(["batch", str(roots["mixed"]), "--out", str(out), "--no-plots", "--jobs", "2",
                 "--json"])
    assert code == 1
    printed = json.loads(capsys.readouterr().out)
    assert printed["error"] == 3
    rows = {r["toss"]: r for r in read_tosses_csv(out / "tosses.csv")}
    assert set(rows) == {"toss1", "toss2", "empty", "corrupt", "outside"}
    for bad in ("empty", "corrupt", "outside"):
        assert rows[bad]["status"] == "error" and rows[bad]["error"], bad
        assert rows[bad]["psi"] == ""
    assert "no image files" in rows["empty"]["error"]
    # Good rows equal those of the good tosses alone (run with --jobs 1).
    for g in read_tosses_csv(good_run / "tosses.csv"):
        assert rows[g["toss"]] == g


def _installed(out: Path) -> list[str]:
    if not out.exists():
        return []
    return sorted(p.name for p in out.iterdir()
                  if not p.name.startswith(".") and (p / "summary.json").is_file())


def test_sigterm_part_way_then_resume_equals_uninterrupted(roots, good_run: Path):
    out = roots["base"] / "out_interrupted"
    cmd = [sys.executable, "-m", "coinvision", "batch", str(roots["good"]), "--out", str(out),
           "--no-plots", "--jobs", "1", "-q"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    while not _installed(out) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err.decode()
    done = _installed(out)
    assert len(done) == 1
    assert not (out / "tosses.csv").exists()
    assert [p.name for p in out.rglob(".*")] == []  # no partial folders or temporary files
    assert main(["batch", str(roots["good"]), "--out", str(out), "--no-plots", "--resume",
                 "-q"]) == 0
    assert (out / "tosses.csv").read_text() == (good_run / "tosses.csv").read_text()


def test_resume_redoes_tosses_made_without_plots():
    from coinvision.batch.resume import Expected, why_not_reusable

    exp = Expected(name="t", version="1", pipeline_name="default", plots=True)
    summary = {"toss": "t", "version": "1", "pipeline": "default", "plots": False}
    assert why_not_reusable(summary, exp) == "made without plots"
    assert why_not_reusable({**summary, "plots": True}, exp) is None
    assert why_not_reusable(summary, Expected(name="t", version="1",
                                              pipeline_name="default")) is None


def test_resume_redoes_tosses_made_with_another_focal_length():
    from coinvision.batch.resume import Expected, why_not_reusable

    exp = Expected(name="t", version="1", pipeline_name="default", focal_px=1200.0)
    summary = {"toss": "t", "version": "1", "pipeline": "default",
               "camera": {"model": "pinhole", "f_px": 1500.0}}
    assert "focal length" in why_not_reusable(summary, exp)
    summary["camera"]["f_px"] = 1200.0
    assert why_not_reusable(summary, exp) is None


def test_batch_rejects_a_bad_focal_length(tmp_path, capsys):
    from coinvision.cli import main

    (tmp_path / "root").mkdir()
    assert main(["batch", str(tmp_path / "root"), "--out", str(tmp_path / "o"),
                 "--focal-px", "-5"]) == 2
    assert "--focal-px" in capsys.readouterr().err
