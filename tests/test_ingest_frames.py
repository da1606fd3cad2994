"""Frame readers: natural order, formats and bit depths, grey conversion, laziness, bad frames,
size checks, and the video reader."""

from __future__ import annotations

import logging
import pickle
import random
import re

import cv2
import numpy as np
import pytest

from coinvision.errors import InputError
from coinvision.ingest import frames as frames_mod
from coinvision.ingest.frames import (
    Frame,
    ImageFiles,
    ImageFolder,
    PrefixGroup,
    VideoFile,
    list_images,
    natural_key,
    natural_sorted,
    to_grey,
)

# -- helpers -------------------------------------------------------------------------------


def smooth_image(rng, shape=(48, 64), dtype=np.uint8):
    """A smooth random grey image spanning the dtype's range (codec-friendly)."""
    noise = rng.random(shape).astype(np.float32)
    im = cv2.GaussianBlur(noise, (0, 0), 3)
    im = (im - im.min()) / (im.max() - im.min())
    return np.round(im * np.iinfo(dtype).max).astype(dtype)


def write(path, image):
    assert cv2.imwrite(str(path), image), path
    return path


def bgr_to_grey_reference(bgr):
    """ITU-R BT.601 luma, computed independently of OpenCV."""
    b, g, r = (bgr[..., k].astype(np.float64) for k in range(3))
    return 0.299 * r + 0.587 * g + 0.114 * b


# -- natural order ---------------------------------------------------------------------------


@pytest.mark.parametrize(("names", "expected"), [
    (["frame_10.png", "frame_2.png", "frame_1.png"], ["frame_1.png", "frame_2.png",
                                                     "frame_10.png"]),
    (["b.png", "A.png", "a2.png", "a10.png"], ["A.png", "a2.png", "a10.png", "b.png"]),
    (["t9_x100", "t10_x2", "t9_x20"], ["t9_x20", "t9_x100", "t10_x2"]),
    (["img", "img0", "img00"], ["img", "img0", "img00"]),
])
def test_natural_sorted_examples(names, expected):
    assert [p.name for p in natural_sorted(names)] == expected


def test_natural_order_matches_numeric_order_for_shuffled_names(rng):
    numbers = sorted(set(rng.integers(0, 100_000, size=300).tolist()))
    names = [f"toss27_{n}.png" for n in numbers]
    shuffled = names.copy()
    random.Random(7).shuffle(shuffled)
    assert [p.name for p in natural_sorted(shuffled)] == names
    padded = [f"frame_{n:06d}.png" for n in numbers]  # zero padding sorts the same
    assert sorted(padded, key=natural_key) == padded


def test_list_images_only_images_not_hidden_not_subfolders(tmp_path, rng):
    im = smooth_image(rng)
    for name in ["f_2.png", "f_10.PNG", "f_1.jpg", "f_3.tiff", "f_4.bmp", "f_5.tif",
                 "f_6.jpeg"]:
        write(tmp_path / name, im)
    (tmp_path / "notes.txt").write_text("x")
    (tmp_path / "toss.json").write_text("{}")
    (tmp_path / "._f_0.png").write_bytes(b"\0" * 10)  # macOS resource fork
    (tmp_path / "sub.png").mkdir()  # a directory with an image suffix
    write(tmp_path / "sub.png" / "f_0.png", im)
    assert [p.name for p in list_images(tmp_path)] == [
        "f_1.jpg", "f_2.png", "f_3.tiff", "f_4.bmp", "f_5.tif", "f_6.jpeg", "f_10.PNG"]


# -- formats, depths, grey -------------------------------------------------------------------


@pytest.mark.parametrize("ext", [".png", ".tif", ".tiff"])
@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
def test_lossless_formats_round_trip_exactly(tmp_path, rng, ext, dtype):
    images = [smooth_image(rng, dtype=dtype) for _ in range(3)]
    for k, im in enumerate(images):
        write(tmp_path / f"frame_{k}{ext}", im)
    seq = ImageFolder(tmp_path, fps=500.0)
    assert len(seq) == 3 and seq.shape == (48, 64) and seq.dtype == dtype
    for k, frame in enumerate(seq):
        assert frame.ok and frame.error is None and frame.index == k
        assert frame.image.dtype == dtype and frame.image.ndim == 2
        np.testing.assert_array_equal(frame.image, images[k])
        assert frame.t == pytest.approx(k / 500.0)
        assert frame.source == f"frame_{k}{ext}"


def test_bmp_round_trips_exactly(tmp_path, rng):
    im = smooth_image(rng)
    write(tmp_path / "a_1.bmp", im)
    np.testing.assert_array_equal(ImageFolder(tmp_path).get_frame(0).image, im)


@pytest.mark.parametrize(("ext", "dtype"), [
    (".png", np.uint8), (".png", np.uint16), (".tif", np.uint8), (".tif", np.uint16),
    (".bmp", np.uint8), (".jpg", np.uint8),  # BMP and baseline JPEG are 8-bit only
])
def test_colour_becomes_grey_keeping_depth(tmp_path, rng, ext, dtype):
    bgr = np.dstack([smooth_image(rng, dtype=dtype) for _ in range(3)])
    write(tmp_path / f"c_1{ext}", bgr)
    frame = ImageFolder(tmp_path).get_frame(0)
    assert frame.image.ndim == 2 and frame.image.dtype == dtype
    diff = np.abs(frame.image.astype(np.float64) - bgr_to_grey_reference(bgr))
    if ext == ".jpg":  # lossy (and chroma-subsampled): only on average
        assert diff.mean() < 2.0
    else:
        # output rounding (0.5) + OpenCV's fixed-point arithmetic with 14-bit weights
        # (weight error ≤ 2e-5 of full scale in total)
        assert diff.max() <= 1.0 + 2e-5 * np.iinfo(dtype).max


def test_bgra_png_becomes_grey(tmp_path, rng):
    bgr = np.dstack([smooth_image(rng) for _ in range(3)])
    alpha = np.full(bgr.shape[:2], 200, np.uint8)
    write(tmp_path / "a_1.png", np.dstack([bgr, alpha]))
    image = ImageFolder(tmp_path).get_frame(0).image
    assert image.ndim == 2
    assert np.abs(image - bgr_to_grey_reference(bgr)).max() <= 1.0


def test_grey_jpeg_is_close_to_written(tmp_path, rng):
    im = smooth_image(rng)
    assert cv2.imwrite(str(tmp_path / "a_1.jpg"), im, [cv2.IMWRITE_JPEG_QUALITY, 95])
    image = ImageFolder(tmp_path).get_frame(0).image
    assert image.dtype == np.uint8 and image.shape == im.shape
    assert np.abs(image.astype(int) - im).mean() < 1.5


def test_to_grey_layouts_and_rejections(rng):
    g = smooth_image(rng)
    assert to_grey(g) is g
    np.testing.assert_array_equal(to_grey(g[:, :, None]), g)
    two = np.dstack([g, np.full_like(g, 7)])  # grey + alpha
    np.testing.assert_array_equal(to_grey(two), g)
    with pytest.raises(InputError, match=r"x\.tif: unsupported pixel type float32"):
        to_grey(g.astype(np.float32), source="x.tif")
    with pytest.raises(InputError, match="unsupported image layout"):
        to_grey(np.zeros((4, 4, 5), np.uint8))


# -- laziness ------------------------------------------------------------------------------


@pytest.fixture
def thousand_frames(tmp_path_factory):
    folder = tmp_path_factory.mktemp("thousand")
    im = np.zeros((8, 8), np.uint8)
    for k in range(1000):
        im[0, 0] = k % 256
        write(folder / f"f_{k}.png", im)
    return folder


def test_len_and_construction_decode_nothing(thousand_frames, monkeypatch):
    calls = []
    real = cv2.imread
    monkeypatch.setattr(cv2, "imread", lambda *a: calls.append(a[0]) or real(*a))
    seq = ImageFolder(thousand_frames)
    assert len(seq) == 1000 and calls == []
    frame = seq.get_frame(700)
    assert frame.image[0, 0] == 700 % 256
    # frame 700 itself, plus frame 0 to learn the reference size
    assert sorted(calls) == sorted([str(thousand_frames / "f_700.png"),
                                    str(thousand_frames / "f_0.png")])
    calls.clear()
    values = [f.image[0, 0] for f in seq]
    assert len(calls) == 1000  # each frame decoded exactly once when iterating
    assert values == [k % 256 for k in range(1000)]


def test_iteration_is_a_generator(thousand_frames):
    it = iter(ImageFolder(thousand_frames))
    assert next(it).index == 0 and next(it).index == 1


# -- bad frames ------------------------------------------------------------------------------


def _bad_folder(tmp_path, rng):
    good = smooth_image(rng)
    write(tmp_path / "f_0.png", good)
    (tmp_path / "f_1.png").write_bytes(b"")                                  # zero bytes
    data = (tmp_path / "f_0.png").read_bytes()
    (tmp_path / "f_2.png").write_bytes(data[: len(data) // 2])               # truncated PNG
    write(tmp_path / "f_3.jpg", good)
    jpeg = (tmp_path / "f_3.jpg").read_bytes()
    (tmp_path / "f_4.jpg").write_bytes(jpeg[: int(len(jpeg) * 0.6)])         # truncated JPEG
    (tmp_path / "f_5.tif").write_bytes(b"not a tiff at all" * 10)            # garbage
    write(tmp_path / "f_6.png", good)
    return good


def test_bad_frames_are_skipped_with_one_warning_each(tmp_path, rng, caplog):
    good = _bad_folder(tmp_path, rng)
    seq = ImageFolder(tmp_path)
    with caplog.at_level(logging.WARNING, logger="coinvision.ingest"):
        first = list(seq)
        second = list(seq)  # reading again does not warn again
    assert [f.ok for f in first] == [True, False, False, True, False, False, True]
    assert [f.ok for f in second] == [f.ok for f in first]
    np.testing.assert_array_equal(first[6].image, good)
    assert "empty" in first[1].error and "0 bytes" in first[1].error
    assert "truncated" in first[2].error and "truncated JPEG" in first[4].error
    for f in first:
        assert (f.image is None) == (f.error is not None)
    bad_names = ["f_1.png", "f_2.png", "f_4.jpg", "f_5.tif"]
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == len(bad_names)
    for name, message in zip(bad_names, warnings):
        assert str(tmp_path / name) in message


def test_reference_size_is_the_first_readable_frame(tmp_path, rng, caplog):
    (tmp_path / "f_0.png").write_bytes(b"")
    write(tmp_path / "f_1.png", smooth_image(rng, shape=(30, 40)))
    write(tmp_path / "f_2.png", smooth_image(rng, shape=(30, 40)))
    seq = ImageFolder(tmp_path)
    with caplog.at_level(logging.WARNING, logger="coinvision.ingest"):
        assert seq.get_frame(2).ok
        assert seq.shape == (30, 40) and seq.dtype == np.uint8
        assert not seq.get_frame(0).ok
    assert len([r for r in caplog.records if "f_0.png" in r.getMessage()]) == 1


@pytest.mark.parametrize("read_first", [0, 2])
def test_different_size_is_an_input_error_naming_file_and_sizes(tmp_path, rng, read_first):
    write(tmp_path / "f_0.png", smooth_image(rng, shape=(48, 64)))
    write(tmp_path / "f_1.png", smooth_image(rng, shape=(48, 64)))
    write(tmp_path / "f_2.png", smooth_image(rng, shape=(50, 64)))
    seq = ImageFolder(tmp_path)
    if read_first == 0:
        seq.get_frame(0)
        seq.get_frame(1)
    with pytest.raises(InputError) as exc:
        seq.get_frame(2)
    msg = str(exc.value)
    assert str(tmp_path / "f_2.png") in msg and "64x50" in msg and "64x48" in msg
    assert "f_0.png" in msg and "\n" not in msg


def test_different_depth_is_an_input_error(tmp_path, rng):
    write(tmp_path / "f_0.png", smooth_image(rng))
    write(tmp_path / "f_1.png", smooth_image(rng, dtype=np.uint16))
    seq = ImageFolder(tmp_path)
    with pytest.raises(InputError, match=r"f_1\.png: frame is uint16 .* is uint8"):
        list(seq)


def test_no_readable_frame_is_an_input_error(tmp_path):
    (tmp_path / "f_0.png").write_bytes(b"")
    (tmp_path / "f_1.png").write_bytes(b"junk")
    seq = ImageFolder(tmp_path)
    assert [f.ok for f in seq] == [False, False]
    with pytest.raises(InputError, match="none of the 2 frames can be read"):
        _ = seq.shape


def test_folder_errors(tmp_path):
    with pytest.raises(InputError, match="not a directory"):
        ImageFolder(tmp_path / "missing")
    (tmp_path / "a.txt").write_text("x")
    with pytest.raises(InputError, match=re.escape(f"{tmp_path}: no image files")):
        ImageFolder(tmp_path)


def test_indexing_and_fps(tmp_path, rng):
    for k in range(4):
        write(tmp_path / f"f_{k}.png", smooth_image(rng))
    seq = ImageFiles(sorted(tmp_path.glob("*.png")), fps=250.0)
    assert seq.get_frame(-1).index == 3 and seq[np.int64(2)].index == 2
    assert seq.get_frame(3).t == pytest.approx(3 / 250.0)
    with pytest.raises(IndexError):
        seq.get_frame(4)
    with pytest.raises(IndexError):
        seq.get_frame(-5)
    seq.fps = 1000.0
    assert seq.get_frame(3).t == pytest.approx(0.003)
    for bad in (0.0, -5.0, float("nan"), float("inf")):
        with pytest.raises(InputError, match="fps must be a positive number"):
            seq.fps = bad
    assert isinstance(seq.get_frame(0), Frame)


def test_prefix_group_sorts_its_files(tmp_path, rng):
    for k in (10, 2, 1):
        write(tmp_path / f"toss27_{k}.png", smooth_image(rng))
    group = PrefixGroup([tmp_path / f"toss27_{k}.png" for k in (10, 2, 1)], "toss27")
    assert [f.source for f in group] == ["toss27_1.png", "toss27_2.png", "toss27_10.png"]
    assert group.prefix == "toss27"


def test_sequences_pickle(tmp_path, rng):
    for k in range(2):
        write(tmp_path / f"f_{k}.png", smooth_image(rng))
    seq = pickle.loads(pickle.dumps(ImageFolder(tmp_path, fps=300.0)))
    assert len(seq) == 2 and seq.fps == 300.0 and seq.get_frame(1).ok


# -- video -----------------------------------------------------------------------------------

VIDEO_FORMATS = [("mp4v", ".mp4"), ("MJPG", ".avi"), ("mp4v", ".mov")]


def write_video(path, images, fps, fourcc):
    h, w = images[0].shape
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (w, h), False)
    assert writer.isOpened(), f"this OpenCV build cannot write {fourcc} {path.suffix}"
    for im in images:
        writer.write(im)
    writer.release()
    return path


@pytest.fixture(scope="module")
def clip():
    rng = np.random.default_rng(4)
    return [smooth_image(rng, shape=(64, 96)) for _ in range(40)]


@pytest.mark.parametrize(("fourcc", "ext"), VIDEO_FORMATS)
def test_video_reads_frames_in_order(tmp_path, clip, fourcc, ext, monkeypatch):
    path = write_video(tmp_path / f"toss27{ext}", clip, 480.0, fourcc)
    seeks = []
    real_seek = VideoFile._seek
    monkeypatch.setattr(VideoFile, "_seek", lambda self, i: seeks.append(i) or real_seek(self, i))
    video = VideoFile(path)
    assert len(video) == len(clip)
    assert video.metadata_fps == pytest.approx(480.0) and video.fps == pytest.approx(480.0)
    assert video.shape == (64, 96) and video.dtype == np.uint8
    frames = list(video)
    assert seeks == []  # sequential reading never seeks
    stack = np.stack(clip).astype(int)
    for k, frame in enumerate(frames):
        assert frame.ok and frame.index == k and frame.source == f"toss27{ext}#{k}"
        assert frame.t == pytest.approx(k / 480.0)
        err = np.abs(stack - frame.image.astype(int)).mean(axis=(1, 2))
        assert err[k] < 3.0  # codec loss only
        assert int(np.argmin(err)) == k  # and it is this frame, not a neighbour
    video.close()


def test_video_random_access_equals_sequential(tmp_path, clip):
    path = write_video(tmp_path / "v.mp4", clip, 600.0, "mp4v")
    with VideoFile(path) as video:
        sequential = [f.image for f in video]
        for i in [31, 5, 6, 39, 0, 20, 38, 12, -1]:
            np.testing.assert_array_equal(video.get_frame(i).image, sequential[i])
    restored = pickle.loads(pickle.dumps(video))
    np.testing.assert_array_equal(restored.get_frame(17).image, sequential[17])


def test_video_fps_option_overrides_metadata(tmp_path, clip):
    path = write_video(tmp_path / "v.avi", clip[:5], 240.0, "MJPG")
    video = VideoFile(path, fps=1000.0)
    assert video.metadata_fps == pytest.approx(240.0)
    assert video.get_frame(4).t == pytest.approx(0.004)


@pytest.mark.parametrize("content", [b"", b"definitely not a video" * 50, "half"])
def test_unopenable_video_is_an_input_error(tmp_path, clip, content):
    path = tmp_path / "bad.mp4"
    if content == "half":
        data = write_video(tmp_path / "good.mp4", clip[:10], 600.0, "mp4v").read_bytes()
        content = data[: len(data) // 2]
    path.write_bytes(content)
    with pytest.raises(InputError) as exc:
        VideoFile(path)
    assert str(path) in str(exc.value) and "cannot open" in str(exc.value)


def test_read_failure_past_the_end_is_a_bad_frame(tmp_path, clip, caplog, monkeypatch):
    path = write_video(tmp_path / "v.mp4", clip[:6], 600.0, "mp4v")
    video = VideoFile(path)
    monkeypatch.setattr(video, "_n", 8)  # a container that over-counts its frames
    with caplog.at_level(logging.WARNING, logger="coinvision.ingest"):
        frames = list(video)
    assert [f.ok for f in frames] == [True] * 6 + [False] * 2
    assert all(f"{path} frame" in r.getMessage() for r in caplog.records)
    assert len(caplog.records) == 2


def test_video_without_frame_count_is_counted(tmp_path, clip, monkeypatch):
    path = write_video(tmp_path / "v.avi", clip[:9], 600.0, "MJPG")
    # a container that does not report its length: the position (0 at open) stands in
    monkeypatch.setattr(cv2, "CAP_PROP_FRAME_COUNT", cv2.CAP_PROP_POS_FRAMES)
    video = VideoFile(path)
    assert len(video) == 9
    assert [f.ok for f in video] == [True] * 9


class _SeeklessCapture:
    """A VideoCapture whose seeks fail, like a container without an index."""

    def __init__(self, *args):
        self._cap = _REAL_CAPTURE(*args)

    def set(self, prop, value):
        return False

    def __getattr__(self, name):
        return getattr(self._cap, name)


_REAL_CAPTURE = cv2.VideoCapture


def test_video_random_access_without_seeking(tmp_path, clip, monkeypatch):
    path = write_video(tmp_path / "v.mp4", clip[:30], 600.0, "mp4v")
    with VideoFile(path) as video:
        sequential = [f.image for f in video]
    monkeypatch.setattr(cv2, "VideoCapture", _SeeklessCapture)
    video = VideoFile(path)
    for i in [25, 3, 29, 0, 28, 27]:
        np.testing.assert_array_equal(video.get_frame(i).image, sequential[i])


def test_module_constants():
    assert frames_mod.DEFAULT_FPS == 600.0
    assert {".mp4", ".avi", ".mov"} == set(frames_mod.VIDEO_SUFFIXES)
