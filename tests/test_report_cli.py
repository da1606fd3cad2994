"""`coinvision TOSS`: the report folder, summary.json's contract, exit statuses, bad input."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from coinvision.cli import main
from coinvision.report.summary import SUMMARY_KEYS
from coinvision.synth.camera import CameraParams
from coinvision.synth.footage import toss_meta, write_toss
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams

FRAMES_COLUMNS = ("frame", "t", "used", "flags", "rim_cx", "rim_cy", "rim_a", "rim_b",
                  "rim_theta", "inner_cx", "inner_cy", "inner_a", "inner_b", "inner_theta",
                  "nx", "ny", "nz")


def _render(path, *, psi=1.3, n_frames=60, seed=5, fmt="png", **render_kw):
    toss = TossParams(psi=psi, rev_s=38.0, fps=600.0, n_frames=n_frames)
    render = RenderParams(noise_sigma=2.0, marker=True, **render_kw)
    frames, truth = render_toss(toss, CameraParams(), render, seed=seed)
    write_toss(path, frames, truth, toss_meta(truth), fmt=fmt)
    return path


def _snapshot(path):
    return sorted((p.name, p.stat().st_size, p.stat().st_mtime_ns) for p in path.rglob("*"))


@pytest.fixture(scope="module")
def toss_dir(tmp_path_factory):
    return _render(tmp_path_factory.mktemp("toss") / "toss_a")


def test_report_writes_the_contract(toss_dir, tmp_path, capsys):
    before = _snapshot(toss_dir)
    out = tmp_path / "out"
    assert main([str(toss_dir), "--out", str(out), "--no-plots"]) == 0
    text = capsys.readouterr().out
    assert "psi" in text and "calibration" in text
    summary = json.loads((out / "summary.json").read_text())
    assert set(SUMMARY_KEYS) <= set(summary)
    assert summary["status"] == "ok" and summary["toss"] == "toss_a"
    assert summary["frames_total"] == 60 and 5 <= summary["frames_used"] <= 60
    # against the render's truth (ψ = 1.3, orthographic, noise 2, 60 frames): the README's
    # whole-pipeline claim is |Δψ| ≤ 0.0012 rad on the accuracy renders; 0.003 allows for
    # this shorter clip (60 frames); the 95% interval must cover the truth and be informative
    lo, hi = summary["psi_ci95"]
    assert abs(summary["psi"] - 1.3) <= 0.003
    assert lo <= 1.3 <= hi and hi - lo < 0.02
    assert summary["psi_folded"] == pytest.approx(min(summary["psi"], math.pi - summary["psi"]))
    assert summary["pipeline"]["name"] == "default"
    frames = pd.read_csv(out / "frames.csv")
    assert all(c in frames.columns for c in FRAMES_COLUMNS)
    assert len(frames) == 60
    used = frames[frames["used"]]
    assert len(used) == summary["frames_used"]
    assert np.allclose(np.linalg.norm(used[["nx", "ny", "nz"]].to_numpy(), axis=1), 1.0)
    assert not (out / "report.html").exists()  # --no-plots
    assert _snapshot(toss_dir) == before  # the input is never written to


def test_report_command_alias_and_json(toss_dir, tmp_path, capsys):
    assert main(["report", str(toss_dir), "--out", str(tmp_path), "--no-plots", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed == json.loads((tmp_path / "summary.json").read_text())


def test_report_with_plots_writes_html(toss_dir, tmp_path):
    assert main([str(toss_dir), "--out", str(tmp_path), "-q"]) == 0
    html = (tmp_path / "report.html").read_text()
    for name in ("fig_montage.png", "fig_sphere.png", "fig_tau.png", "fig_p_psi.png",
                 "fig_calibration.png"):
        assert (tmp_path / name).stat().st_size > 5000
        assert name in html


def test_too_few_frames_exits_1_with_reason(tmp_path, capsys):
    toss = _render(tmp_path / "short", n_frames=4)
    out = tmp_path / "out"
    assert main([str(toss), "--out", str(out), "--no-plots"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "short" in err[0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "error" and summary["psi"] is None
    assert any("frames" in w for w in summary["warnings"])


@pytest.mark.parametrize("argv_tail, message", [
    (["/no/such/toss"], "no such file"),
    (["--pipeline", "nonesuch"], "unknown pipeline"),
    (["--fps", "-3"], "fps"),
])
def test_bad_input_is_one_line_exit_2(toss_dir, tmp_path, capsys, argv_tail, message):
    argv = ([str(toss_dir)] if argv_tail[0].startswith("-") else []) + argv_tail
    assert main([*argv, "--out", str(tmp_path / "o"), "--no-plots"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_output_inside_input_is_refused(toss_dir, capsys):
    before = _snapshot(toss_dir)
    assert main([str(toss_dir), "--out", str(toss_dir / "out"), "--no-plots"]) == 2
    assert "inside the input" in capsys.readouterr().err
    assert _snapshot(toss_dir) == before


def test_directory_without_images(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty"), "--out", str(tmp_path / "o"), "--no-plots"]) == 2
    assert "empty" in capsys.readouterr().err


def test_video_and_frames_agree(tmp_path):
    frames_dir = _render(tmp_path / "f", seed=9)
    video_dir = _render(tmp_path / "v", seed=9, fmt="avi")
    video = next(video_dir.glob("*.avi"))
    psi = []
    for src, out in ((frames_dir, tmp_path / "of"), (video, tmp_path / "ov")):
        assert main([str(src), "--out", str(out), "--no-plots", "-q"]) == 0
        psi.append(json.loads((out / "summary.json").read_text())["psi"])
    assert psi[0] == pytest.approx(psi[1], abs=0.01)


def test_folder_of_corrupt_frames_exits_1_naming_the_problem(tmp_path, capsys):
    bad = tmp_path / "corrupt"
    bad.mkdir()
    for i in range(3):
        (bad / f"frame_{i:04d}.png").write_bytes(b"not a png")
    out = tmp_path / "out"
    assert main([str(bad), "--out", str(out), "--no-plots"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert "none of the 3 frames could be read" in err[-1]
    assert json.loads((out / "summary.json").read_text())["status"] == "error"


def test_a_toss_that_never_turns_over_has_p_1(tmp_path):
    psi = 0.6  # < π/4: the coin wobbles but never turns over
    toss = _render(tmp_path / "wobble", psi=psi, n_frames=80, seed=11)
    out = tmp_path / "out"
    assert main([str(toss), "--out", str(out), "--no-plots", "-q"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["psi_folded"] == pytest.approx(psi, abs=0.01)
    assert summary["p"] == 1.0 and summary["p_ci95"] == [1.0, 1.0]
