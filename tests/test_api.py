"""The Python API (coinvision.analyse): the README's example, the doctests, inputs and errors."""

from __future__ import annotations

import doctest
import json
import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import coinvision
from coinvision.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _readme_python_block() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Python API", 1)[1]
    m = re.search(r"```python\n(.*?)```", section, re.S)
    assert m, "README's Python API section has no python block"
    return m.group(1)


@pytest.fixture(scope="module")
def cli_toss27(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("cli") / "toss27"
    assert main([str(ROOT / "data" / "toss27"), "--out", str(out), "--no-plots", "-q"]) == 0
    return json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_readme_example_runs_and_gives_the_clis_psi(tmp_path, monkeypatch, capsys, cli_toss27):
    (tmp_path / "data").symlink_to(ROOT / "data")  # the example's relative paths
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(_readme_python_block(), "README.md", "exec"), namespace)
    printed = capsys.readouterr().out
    assert f"psi = {cli_toss27['psi']:.4f} rad" in printed
    # 1e-9: the same frames and settings through the same code; only summation order could
    # differ, and it does not
    assert abs(namespace["result"].psi - cli_toss27["psi"]) <= 1e-9
    assert abs(namespace["mine"].psi - cli_toss27["psi"]) <= 1e-9
    written = json.loads((tmp_path / "toss27-report" / "summary.json").read_text())
    assert abs(written["psi"] - cli_toss27["psi"]) <= 1e-9
    assert (tmp_path / "toss27-report" / "frames.csv").is_file()


@pytest.mark.slow
def test_docstring_examples():
    import coinvision.api

    res = doctest.testmod(coinvision.api, optionflags=doctest.ELLIPSIS, verbose=False)
    assert res.attempted >= 6 and res.failed == 0


def test_import_is_light_and_names_resolve():
    code = ("import sys, coinvision; assert 'numpy' not in sys.modules, 'numpy loaded'; "
            "names = sorted(coinvision.__all__); "
            "assert all(getattr(coinvision, n) is not None for n in names); print(len(names))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True).stdout
    assert int(out) == len(coinvision.__all__)
    with pytest.raises(AttributeError, match="no attribute 'nonesuch'"):
        _ = coinvision.nonesuch


@pytest.fixture(scope="module")
def rendered():
    from coinvision.synth.render import RenderParams, render_toss
    from coinvision.synth.simulate import TossParams

    frames, truth = render_toss(TossParams(psi=1.25, n_frames=50),
                                render=RenderParams(noise_sigma=1.0), seed=3)
    return frames, truth


def test_list_and_3d_array_give_the_same_result(rendered):
    frames, _ = rendered
    a = coinvision.analyse(frames, fps=600)
    b = coinvision.analyse(np.stack(frames), fps=600)
    assert a.ok and a.psi == b.psi
    # the render's truth, ψ = 1.25 (50 frames, noise 1): within the README's whole-pipeline
    # 0.0012 rad plus a margin for the short clip, and inside the reported interval
    assert abs(a.psi - 1.25) < 0.003
    lo, hi = a.summary["psi_ci95"]
    assert lo <= 1.25 <= hi
    assert a.p == pytest.approx(coinvision.p_same_side(a.psi))
    assert len(a.frames) == 50 and int(a.frames["used"].sum()) == a.summary["frames_used"]
    assert a.summary["fps_source"] == "option" and a.summary["toss"] == "frames"


def test_pims_like_reader_with_frame_rate_and_colour(rendered):
    frames, _ = rendered

    class Reader:  # the two things pims readers offer: len() and indexing, and frame_rate
        frame_rate = 600.0

        def __len__(self):
            return len(frames)

        def __getitem__(self, i):
            g = frames[i]
            return np.dstack([g, g, g])  # colour (BGR) frames are converted to grey

    r = coinvision.analyse(Reader(), name="reader")
    assert r.summary["fps"] == 600.0 and r.summary["fps_source"] == "video"
    assert r.psi == coinvision.analyse(frames, fps=600).psi
    assert r.summary["toss"] == "reader"


def test_frames_are_not_modified(rendered):
    frames, _ = rendered
    copies = [f.copy() for f in frames]
    coinvision.analyse(frames, fps=600)
    assert all(np.array_equal(a, b) for a, b in zip(frames, copies))


def test_toss_fields_reach_the_analysis(rendered):
    frames, _ = rendered
    r = coinvision.analyse(frames, fps=600, coin_thickness_mm=2.0, notes="mine")
    assert r.summary["meta"]["coin_thickness_mm"] == 2.0 and r.summary["meta"]["notes"] == "mine"


@pytest.mark.parametrize("bad, message", [
    (np.zeros((10, 10), np.uint8), "one 2-D image"),
    ([np.zeros((20, 20), np.float64)] * 6, "unsupported pixel type"),
    (42, "must be a sequence"),
])
def test_bad_frames_are_one_line_input_errors(bad, message):
    with pytest.raises(coinvision.InputError, match=message) as info:
        coinvision.analyse(bad, fps=600)
    assert "\n" not in str(info.value)


def test_bad_fps_and_bad_toss_field(rendered):
    frames, _ = rendered
    with pytest.raises(coinvision.InputError, match="fps"):
        coinvision.analyse(frames, fps=-1)
    with pytest.raises(coinvision.InputError, match="inner_disk_ratio"):
        coinvision.analyse(frames, fps=600, inner_disk_ratio=1.5)


def test_too_few_frames_is_a_result_not_an_exception(rendered):
    frames, _ = rendered
    r = coinvision.analyse(frames[:3], fps=600)
    assert not r.ok and r.psi is None and r.summary["status"] == "error"
    assert "too few" in r.summary["error"]


def test_write_matches_the_summary(rendered, tmp_path):
    frames, _ = rendered
    r = coinvision.analyse(frames, fps=600)
    out = r.write(tmp_path / "rep", plots=False)
    written = json.loads((out / "summary.json").read_text())
    assert written["psi"] == r.psi and written["plots"] is False
    assert math.isfinite(written["psi_ci95"][0])
