"""Opening tosses: fps precedence, metadata files, errors, prefix groups, find_tosses, and
that the input is never written to."""

from __future__ import annotations

import json
import logging
import os

import cv2
import numpy as np
import pytest

from coinvision.errors import InputError
from coinvision.ingest.frames import ImageFolder, PrefixGroup, VideoFile
from coinvision.ingest.toss import (
    TossSource,
    find_tosses,
    open_toss,
    source_for,
    split_by_prefix,
    toss_prefix,
)


def frame(value: int = 0, shape=(24, 32)) -> np.ndarray:
    im = np.full(shape, value, np.uint8)
    im[::4, ::4] = 255 - value
    return im


def make_folder(folder, n=3, prefix="frame_", ext=".png", start=0):
    folder.mkdir(parents=True, exist_ok=True)
    for k in range(start, start + n):
        assert cv2.imwrite(str(folder / f"{prefix}{k}{ext}"), frame(k))
    return folder


def make_video(path, n=8, fps=480.0, fourcc="mp4v"):
    path.parent.mkdir(parents=True, exist_ok=True)
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (32, 24), False)
    assert writer.isOpened()
    for k in range(n):
        writer.write(frame(10 * k))
    writer.release()
    return path


def snapshot(root):
    """Every file and folder under root with its size and mtime (ns)."""
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = os.path.join(dirpath, name)
            st = os.stat(p)
            out[os.path.relpath(p, root)] = (st.st_size, st.st_mtime_ns)
    return out


def one_line_error(excinfo, *needles):
    msg = str(excinfo.value)
    assert "\n" not in msg
    for needle in needles:
        assert str(needle) in msg, (needle, msg)
    return msg


# -- fps precedence ------------------------------------------------------------------------


@pytest.mark.parametrize(("option", "json_fps", "expected", "source"), [
    (500.0, 1000.0, 500.0, "option"),
    (None, 1000.0, 1000.0, "toss.json"),
    (None, None, 600.0, "default"),
    (250, None, 250.0, "option"),
])
def test_fps_precedence_folder(tmp_path, caplog, option, json_fps, expected, source):
    folder = make_folder(tmp_path / "toss27")
    if json_fps is not None:
        (folder / "toss.json").write_text(json.dumps({"fps": json_fps, "notes": "x"}))
    with caplog.at_level(logging.WARNING, logger="coinvision.ingest"):
        toss = open_toss(folder, fps=option)
    assert toss.fps == expected and toss.fps_source == source
    assert toss.frames.fps == expected
    assert toss.frames.get_frame(2).t == pytest.approx(2 / expected)
    assert toss.name == "toss27" and toss.source == folder
    assert isinstance(toss.frames, ImageFolder) and len(toss.frames) == 3
    if source == "default":
        assert len(toss.warnings) == 1 and "600 fps" in toss.warnings[0]
        assert str(folder) in toss.warnings[0]
        assert [r.getMessage() for r in caplog.records] == toss.warnings
    else:
        assert toss.warnings == [] and caplog.records == []
    if json_fps is not None:
        assert toss.meta.fps == json_fps and toss.meta.notes == "x"


@pytest.mark.parametrize(("option", "json_fps", "expected", "source"), [
    (300.0, 1000.0, 300.0, "option"),
    (None, 1000.0, 1000.0, "toss.json"),
    (None, None, 480.0, "video"),
])
def test_fps_precedence_video(tmp_path, option, json_fps, expected, source):
    video = make_video(tmp_path / "toss30.mp4", fps=480.0)
    if json_fps is not None:
        (tmp_path / "toss.json").write_text(json.dumps({"fps": json_fps}))
    toss = open_toss(video, fps=option)
    assert toss.name == "toss30" and toss.source == video
    assert isinstance(toss.frames, VideoFile) and len(toss.frames) == 8
    assert toss.fps == pytest.approx(expected) and toss.fps_source == source
    assert toss.frames.get_frame(7).t == pytest.approx(7 / expected)
    assert toss.warnings == []


def test_low_video_fps_is_warned_as_a_possible_playback_rate(tmp_path):
    toss = open_toss(make_video(tmp_path / "slow.avi", fps=30.0, fourcc="MJPG"))
    assert toss.fps_source == "video" and toss.fps == pytest.approx(30.0)
    assert len(toss.warnings) == 1 and "playback rate" in toss.warnings[0]


def test_video_stem_json_overrides_folder_json(tmp_path):
    a = make_video(tmp_path / "a.mp4")
    b = make_video(tmp_path / "b.mp4")
    (tmp_path / "toss.json").write_text(json.dumps({"fps": 900, "coin_diameter_mm": 24.26}))
    (tmp_path / "b.toss.json").write_text(json.dumps({"fps": 1200}))
    ta, tb = open_toss(a), open_toss(b)
    assert (ta.fps, tb.fps) == (900.0, 1200.0)
    assert ta.meta.coin_diameter_mm == tb.meta.coin_diameter_mm == 24.26


@pytest.mark.parametrize("bad", [0, -600.0, float("nan"), float("inf"), "fast"])
def test_bad_fps_option_is_an_input_error(tmp_path, bad):
    folder = make_folder(tmp_path / "t")
    with pytest.raises(InputError) as exc:
        open_toss(folder, fps=bad)
    one_line_error(exc, folder, "--fps must be a positive number")


@pytest.mark.parametrize("text", ['{"fps": 0}', '{"fps": -1}', '{"fps": "600"}', "{nope"])
def test_bad_toss_json_is_an_input_error_naming_it(tmp_path, text):
    folder = make_folder(tmp_path / "t")
    (folder / "toss.json").write_text(text)
    with pytest.raises(InputError) as exc:
        open_toss(folder)
    one_line_error(exc, folder / "toss.json")


# -- errors --------------------------------------------------------------------------------


def test_missing_path(tmp_path):
    with pytest.raises(InputError) as exc:
        open_toss(tmp_path / "nope")
    one_line_error(exc, tmp_path / "nope", "no such file or directory")


def test_directory_without_images(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "readme.txt").write_text("x")
    with pytest.raises(InputError) as exc:
        open_toss(empty)
    one_line_error(exc, empty, "no image files")


def test_folder_holding_one_video_is_a_toss(tmp_path):
    make_video(tmp_path / "v" / "clip.mp4")
    (tmp_path / "v" / "toss.json").write_text('{"fps": 480}')
    toss = open_toss(tmp_path / "v")
    assert toss.source == tmp_path / "v" / "clip.mp4" and toss.name == "v"
    assert toss.fps == 480 and toss.fps_source == "toss.json"
    assert [t.name for t in find_tosses(tmp_path)] == ["v"]


def test_directory_without_images_hints_at_video_and_batch(tmp_path):
    make_video(tmp_path / "v" / "clip.mp4")
    make_video(tmp_path / "v" / "clip2.mp4")
    with pytest.raises(InputError) as exc:
        open_toss(tmp_path / "v")
    one_line_error(exc, tmp_path / "v", "clip.mp4", "pass one of them")
    make_folder(tmp_path / "root" / "toss1")
    with pytest.raises(InputError) as exc:
        open_toss(tmp_path / "root")
    one_line_error(exc, tmp_path / "root", "coinvision batch")


@pytest.mark.parametrize("name", ["clip.gif", "data.csv", "noext"])
def test_unsupported_file_type(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(b"GIF89a")
    with pytest.raises(InputError) as exc:
        open_toss(path)
    one_line_error(exc, path, "unsupported file type")


def test_single_image_is_not_a_toss(tmp_path):
    make_folder(tmp_path / "t", n=1)
    path = tmp_path / "t" / "frame_0.png"
    with pytest.raises(InputError) as exc:
        open_toss(path)
    one_line_error(exc, path, "single image")


@pytest.mark.parametrize("content", [b"", b"\x00\x01junk" * 100])
def test_video_that_cannot_be_opened(tmp_path, content):
    path = tmp_path / "broken.mov"
    path.write_bytes(content)
    with pytest.raises(InputError) as exc:
        open_toss(path)
    one_line_error(exc, path, "cannot open the video")


def test_directory_with_several_prefixes_is_refused(tmp_path):
    folder = make_folder(tmp_path / "flat", prefix="toss27_")
    make_folder(folder, prefix="toss28-")
    with pytest.raises(InputError) as exc:
        open_toss(folder)
    one_line_error(exc, folder, "toss27", "toss28", "coinvision batch")
    with pytest.raises(InputError) as exc:  # a subfolder found by find_tosses likewise
        open_toss(TossSource(name="flat", path=folder, kind="folder"))
    one_line_error(exc, folder, "toss27", "toss28")


# -- prefixes and find_tosses ------------------------------------------------------------------


@pytest.mark.parametrize(("name", "prefix"), [
    ("toss27_0001.png", "toss27"),
    ("toss27-0001.png", "toss27"),
    ("2007_06_toss_12.tif", "2007_06_toss"),
    ("a-b_3.jpg", "a-b"),
    ("frame0001.png", None),
    ("0001.png", None),
    ("_0001.png", None),
    ("toss27_final.png", None),
])
def test_toss_prefix(name, prefix):
    assert toss_prefix(name) == prefix


def test_split_by_prefix_orders_groups_and_files():
    names = ["toss27_10.png", "toss3_1.png", "toss27_2.png", "toss28-1.png", "x.png"]
    groups = split_by_prefix(names)
    assert list(groups) == ["", "toss3", "toss27", "toss28"]
    assert [p.name for p in groups["toss27"]] == ["toss27_2.png", "toss27_10.png"]
    assert [p.name for p in groups[""]] == ["x.png"]


def test_find_tosses_flat_prefix_directory(tmp_path):
    root = tmp_path / "flat"
    make_folder(root, n=3, prefix="toss27_", start=8)  # 8, 9, 10: natural order matters
    make_folder(root, n=2, prefix="toss3-")
    make_folder(root, n=2, prefix="toss28_")
    (root / "toss28.toss.json").write_text(json.dumps({"fps": 1400}))
    (root / "toss.json").write_text(json.dumps({"fps": 700}))
    found = find_tosses(root)
    assert [s.name for s in found] == ["toss3", "toss27", "toss28"]
    assert all(s.kind == "prefix" and s.path == root for s in found)
    assert [p.name for p in found[1].files] == ["toss27_8.png", "toss27_9.png", "toss27_10.png"]
    toss = open_toss(found[1])
    assert isinstance(toss.frames, PrefixGroup) and toss.name == "toss27"
    assert [f.source for f in toss.frames] == ["toss27_8.png", "toss27_9.png", "toss27_10.png"]
    np.testing.assert_array_equal(toss.frames.get_frame(2).image, frame(10))
    assert toss.fps == 700.0 and toss.fps_source == "toss.json"
    assert open_toss(found[2]).fps == 1400.0  # <prefix>.toss.json overrides toss.json


def test_find_tosses_mixed_root_and_name_collisions(tmp_path):
    root = tmp_path / "root"
    make_folder(root / "toss10")
    make_folder(root / "toss9")
    make_folder(root / "toss2" / "deeper")  # images only deeper: not a toss
    (root / "notes").mkdir()
    make_folder(root / ".hidden")
    make_folder(root / "coinvision-out")
    make_video(root / "toss9.mp4")  # collides with the folder toss9
    make_video(root / "clip.avi", fourcc="MJPG")
    make_folder(root, n=2, prefix="toss10_")  # collides with the folder toss10
    (root / "readme.txt").write_text("x")
    found = find_tosses(root)
    assert [(s.name, s.kind) for s in found] == [
        ("toss9", "folder"), ("toss10", "folder"), ("clip", "video"), ("toss9.mp4", "video"),
        ("toss10_frames", "prefix")]
    assert len({s.name for s in found}) == len(found)
    for s in found:
        toss = open_toss(s)
        assert toss.name == s.name and len(toss.frames) > 0
    assert find_tosses(root) == found  # deterministic


def test_find_tosses_unprefixed_images_are_one_group_named_after_root(tmp_path):
    root = make_folder(tmp_path / "toss33", prefix="")
    found = find_tosses(root)
    assert [(s.name, s.kind, len(s.files)) for s in found] == [("toss33", "prefix", 3)]


def test_find_tosses_errors(tmp_path):
    with pytest.raises(InputError) as exc:
        find_tosses(tmp_path / "missing")
    one_line_error(exc, tmp_path / "missing", "no such file or directory")
    f = make_video(tmp_path / "v.mp4")
    with pytest.raises(InputError) as exc:
        find_tosses(f)
    one_line_error(exc, f, "not a directory")
    (tmp_path / "empty").mkdir()
    assert find_tosses(tmp_path / "empty") == []


def test_source_for_and_hand_built_sources(tmp_path):
    folder = make_folder(tmp_path / "t1")
    assert source_for(folder) == TossSource(name="t1", path=folder, kind="folder")
    src = TossSource(name="custom", path=folder, kind="prefix", prefix="frame",
                     files=tuple(sorted(folder.glob("*.png"))))
    assert [p.name for p in src.metadata_paths] == ["toss.json", "frame.toss.json"]
    assert open_toss(src).name == "custom"


def test_relative_dot_path_is_named_after_the_directory(tmp_path, monkeypatch):
    folder = make_folder(tmp_path / "toss27")
    monkeypatch.chdir(folder)
    assert open_toss(".").name == "toss27"


# -- read-only ---------------------------------------------------------------------------------


def test_input_is_never_written(tmp_path):
    root = tmp_path / "root"
    make_folder(root / "toss1")
    (root / "toss1" / "toss.json").write_text(json.dumps({"fps": 500}))
    (root / "toss1" / "frame_9.png").write_bytes(b"")  # a bad frame: warned, not "repaired"
    make_video(root / "v.mp4")
    make_folder(root, prefix="toss5_")
    # old directory mtimes, so that even a file created and deleted again would show
    for dirpath, _, _ in os.walk(root):
        os.utime(dirpath, ns=(1_000_000_000, 1_000_000_000))
    before = snapshot(root)
    dir_mtime = os.stat(root).st_mtime_ns
    for src in find_tosses(root):
        toss = open_toss(src)
        for f in toss.frames:
            assert f.image is None or f.image.shape == (24, 32)
    open_toss(root / "toss1", fps=123.0)
    assert snapshot(root) == before
    assert os.stat(root).st_mtime_ns == dir_mtime == 1_000_000_000
