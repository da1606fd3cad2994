"""Writing rendered tosses (png, tiff16, mp4, avi) and the ``coinvision render`` command."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from coinvision.cli import main
from coinvision.errors import InputError
from coinvision.ingest.metadata import TossMeta
from coinvision.synth.camera import CameraParams
from coinvision.synth.footage import prepare_out_dir, read_truth, toss_meta, write_toss
from coinvision.synth.render import RenderParams, render_toss
from coinvision.synth.simulate import TossParams


@pytest.fixture(scope="module")
def small_toss():
    return render_toss(TossParams(n_frames=6), render=RenderParams(noise_sigma=2.0, marker=True),
                       seed=3)


def _read_video(path):
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        frames.append(f)
    fps = cap.get(cv2.CAP_PROP_FPS)
    cap.release()
    return frames, fps


def test_png_folder_round_trip(tmp_path, small_toss):
    frames, truth = small_toss
    files = write_toss(tmp_path / "t", frames, truth, fmt="png")
    names = sorted(p.name for p in (tmp_path / "t").iterdir())
    assert names == [f"frame_{k:04d}.png" for k in range(6)] + ["toss.json", "truth.json"]
    assert [p.name for p in files[:6]] == names[:6]
    for k, f in enumerate(frames):
        back = cv2.imread(str(tmp_path / "t" / f"frame_{k:04d}.png"), cv2.IMREAD_UNCHANGED)
        assert back.dtype == np.uint8 and np.array_equal(back, f)
    meta = TossMeta.read(tmp_path / "t" / "toss.json")
    assert meta.fps == 600.0 and meta.focal_length_px is None
    assert meta.coin_diameter_mm == pytest.approx(30.6) and meta.inner_disk_ratio == 0.5
    written = read_truth(tmp_path / "t")
    assert written["output"] == {"format": "png", "files": names[:6]}
    assert written["frames"] == json.loads(json.dumps(truth["frames"]))


def test_tiff16_round_trip(tmp_path):
    frames, truth = render_toss(TossParams(n_frames=3), render=RenderParams(bit_depth=16,
                                                                            noise_sigma=1.0))
    write_toss(tmp_path, frames, truth, fmt="tiff16")
    for k, f in enumerate(frames):
        back = cv2.imread(str(tmp_path / f"frame_{k:04d}.tiff"), cv2.IMREAD_UNCHANGED)
        assert back.dtype == np.uint16 and np.array_equal(back, f)
    # 8-bit frames are scaled ×257.
    f8, t8 = render_toss(TossParams(n_frames=2))
    write_toss(tmp_path / "e", f8, t8, fmt="tiff16")
    back = cv2.imread(str(tmp_path / "e" / "frame_0001.tiff"), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(back, f8[1].astype(np.uint16) * 257)


def test_avi_is_lossless_and_mp4_is_close(tmp_path, small_toss):
    frames, truth = small_toss
    write_toss(tmp_path / "toss_a", frames, truth, fmt="avi")
    video, fps = _read_video(tmp_path / "toss_a" / "toss_a.avi")
    assert fps == pytest.approx(600.0) and len(video) == len(frames)
    assert all(np.array_equal(v[:, :, 0], f) for v, f in zip(video, frames))
    assert read_truth(tmp_path / "toss_a")["output"]["codec"] == "FFV1"
    write_toss(tmp_path / "m", frames, truth, fmt="mp4", name="clip")
    video, _ = _read_video(tmp_path / "m" / "clip.mp4")
    assert len(video) == len(frames)
    for v, f in zip(video, frames):  # mp4v is lossy: noise smoothed, a few levels of offset
        d = v[:, :, 0].astype(float) - f
        assert abs(d.mean()) < 6.0 and np.mean(np.abs(d - d.mean())) < 3.0
    assert sorted(p.name for p in (tmp_path / "m").iterdir()) == \
        ["clip.mp4", "toss.json", "truth.json"]


def test_perspective_toss_json_records_the_focal_length(tmp_path):
    camera = CameraParams(projection="perspective", focal_px=1200.0, distance_mm=450.0)
    frames, truth = render_toss(TossParams(n_frames=2), camera)
    write_toss(tmp_path, frames, truth)
    assert TossMeta.read(tmp_path / "toss.json").focal_length_px == 1200.0
    assert toss_meta(truth).focal_length_px == 1200.0


def test_prepare_out_dir(tmp_path):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "frame_0009.png").write_bytes(b"old")
    (tmp_path / "d" / "keep.txt").write_text("mine")
    with pytest.raises(InputError, match="not empty"):
        prepare_out_dir(tmp_path / "d")
    prepare_out_dir(tmp_path / "d", force=True)
    assert sorted(p.name for p in (tmp_path / "d").iterdir()) == ["keep.txt"]
    (tmp_path / "f").write_text("x")
    with pytest.raises(InputError, match="not a directory"):
        prepare_out_dir(tmp_path / "f")


def test_write_toss_rejects_unknown_format(tmp_path, small_toss):
    frames, truth = small_toss
    with pytest.raises(ValueError, match="format"):
        write_toss(tmp_path, frames, truth, fmt="gif")


# ------------------------------------------------------------------------------ the CLI
def test_cli_renders_a_toss(tmp_path, capsys):
    out = tmp_path / "toss"
    rc = main(["render", str(out), "--frames", "8", "--psi", "1.2", "--marker", "--blur", "0.1",
               "--background", "gradient", "--seed", "5"])
    assert rc == 0
    assert "wrote 8 frames" in capsys.readouterr().out
    truth = read_truth(out)
    assert truth["motion"]["psi"] == pytest.approx(1.2, abs=1e-12)
    assert truth["n_frames"] == 8 and truth["seed"] == 5
    assert truth["render"]["marker"] and truth["render"]["blur"] == 0.1
    assert len(list(out.glob("frame_*.png"))) == 8
    img = cv2.imread(str(out / "frame_0000.png"), cv2.IMREAD_UNCHANGED)
    assert img.shape == (240, 320) and img.dtype == np.uint8
    # The default coin is min(W, H)/3 = 80 px across.
    assert 2 * truth["frames"][0]["rim"]["a"] == pytest.approx(80.0, rel=1e-9)


def test_cli_same_seed_same_files(tmp_path):
    for name in ("a", "b"):
        assert main(["render", str(tmp_path / name), "--frames", "3", "-q", "--seed", "11"]) == 0
    for k in range(3):
        fa = (tmp_path / "a" / f"frame_{k:04d}.png").read_bytes()
        fb = (tmp_path / "b" / f"frame_{k:04d}.png").read_bytes()
        assert fa == fb


@pytest.mark.parametrize("fmt,expect", [("tiff16", "frame_0000.tiff"), ("mp4", "v.mp4"),
                                        ("avi", "v.avi")])
def test_cli_formats(tmp_path, fmt, expect):
    out = tmp_path / "v"
    assert main(["render", str(out), "--frames", "3", "-q", "--format", fmt]) == 0
    assert (out / expect).is_file() and (out / "toss.json").is_file()


def test_cli_perspective_options(tmp_path):
    out = tmp_path / "p"
    assert main(["render", str(out), "--frames", "4", "-q", "--projection", "perspective",
                 "--focal-px", "1500", "--distance-mm", "400", "--roll", "15",
                 "--pixel-aspect", "1.05", "--tails", "painted", "--thickness-mm", "0"]) == 0
    truth = read_truth(out)
    assert truth["camera"]["focal_px"] == 1500.0 and truth["camera"]["pixel_aspect"] == 1.05
    assert truth["camera"]["roll"] == pytest.approx(math.radians(15))
    assert truth["coin"]["thickness_mm"] == 0.0
    assert truth["frames"][0]["inner_tails"] is not None


def test_cli_leave_frame_and_occluder(tmp_path):
    out = tmp_path / "l"
    assert main(["render", str(out), "--frames", "30", "-q", "--leave-frame",
                 "--occluder"]) == 0
    recs = read_truth(out)["frames"]
    assert recs[0]["in_frame"] and not recs[-1]["in_frame"]


def _one_line_error(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, err
    assert len(err) == 1 and "error" in err[0]
    return err[0]


@pytest.mark.parametrize("args,needle", [
    (["--psi", "3.5"], "--psi"),
    (["--psi", "-0.01"], "--psi"),
    (["--psi", "nan"], "--psi"),
    (["--fps", "-600"], "--fps"),
    (["--fps", "0"], "--fps"),
    (["--frames", "0"], "--frames"),
    (["--size", "64x64", "--scale", "2.6"], "cannot hold"),
    (["--size", "320x120", "--scale", "2.6", "--frames", "100"], "cannot hold"),
    (["--size", "big"], "size"),
    (["--blur", "2"], "--blur"),
    (["--noise", "-1"], "--noise"),
    (["--projection", "perspective", "--distance-mm", "30"], "too close"),
    (["--format", "gif"], "format"),
])
def test_cli_bad_arguments(tmp_path, capsys, args, needle):
    line = _one_line_error(capsys, ["render", str(tmp_path / "x"), "--frames", "5", *args]
                           if "--frames" not in args else ["render", str(tmp_path / "x"), *args])
    assert needle in line
    assert not (tmp_path / "x").exists()


def test_cli_refuses_a_non_empty_out_dir_without_force(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["render", str(out), "--frames", "4", "-q"]) == 0
    line = _one_line_error(capsys, ["render", str(out), "--frames", "2"])
    assert str(out) in line and "--force" in line
    assert main(["render", str(out), "--frames", "2", "-q", "--force"]) == 0
    assert sorted(p.name for p in out.glob("frame_*")) == ["frame_0000.png", "frame_0001.png"]


def test_bundled_toss27_is_what_its_truth_says():
    """data/toss27: ψ = 1.48, 100 frames at 600 fps, marker, and its frames redraw from truth."""
    from pathlib import Path

    from coinvision.synth.render import params_from_truth

    folder = Path(__file__).resolve().parent.parent / "data" / "toss27"
    truth = read_truth(folder)
    assert truth["motion"]["psi"] == pytest.approx(1.48, abs=1e-12)
    assert truth["fps"] == 600.0 and truth["n_frames"] == 100
    assert truth["render"]["marker"] and truth["render"]["background"] == "gradient"
    assert truth["render"]["noise_sigma"] == 2.0 and 0 < truth["render"]["blur"] <= 0.25
    meta = TossMeta.read(folder / "toss.json")
    assert meta.fps == 600.0 and meta.focal_length_px is None
    toss, camera, render, seed = params_from_truth(truth)
    frames, again = render_toss(toss, camera, render, seed=seed)
    for a, b in zip(again["frames"], truth["frames"]):
        assert np.allclose(a["normal"], b["normal"], atol=1e-12)
        assert np.allclose(list(a["inner"].values()), list(b["inner"].values()), atol=1e-9)
        assert a["visible_face"] == b["visible_face"]
    for k in (0, 37, 99):
        disk = cv2.imread(str(folder / f"frame_{k:04d}.png"), cv2.IMREAD_UNCHANGED)
        assert np.max(np.abs(disk.astype(int) - frames[k])) <= 1
