"""coinvision.ingest.readahead: a clip's first pass decoded ahead in a thread gives what the
reader's own iteration gives, in order, errors at the same frame; the thread is bounded in
memory and always stopped."""

from __future__ import annotations

import logging
import threading
from pathlib import Path

import cv2
import numpy as np
import pytest

from coinvision.errors import InputError
from coinvision.ingest.frames import FrameSequence, ImageFolder
from coinvision.ingest.readahead import ReadAhead, reads_ahead


def _folder(tmp_path: Path, rng: np.random.Generator, n: int = 12,
            shape: tuple[int, int] = (24, 32)) -> Path:
    for k in range(n):
        assert cv2.imwrite(str(tmp_path / f"f_{k:03d}.png"),
                           rng.integers(0, 256, shape, dtype=np.uint8))
    return tmp_path


def _same(a, b) -> None:
    assert (a.index, a.t, a.source, a.error, a.bit_depth) == \
        (b.index, b.t, b.source, b.error, b.bit_depth)
    if a.image is None or b.image is None:
        assert a.image is None and b.image is None
    else:
        np.testing.assert_array_equal(a.image, b.image)
        assert a.image.dtype == b.image.dtype


def test_the_first_pass_is_the_readers_own_with_random_reads_between(tmp_path, rng):
    folder = _folder(tmp_path, rng)
    plain = list(ImageFolder(folder, fps=500.0))
    with ReadAhead(ImageFolder(folder, fps=500.0)) as frames:
        # the segmentation's sample frames are read while the thread decodes
        _same(frames[7], plain[7])
        _same(frames.get_frame(-1), plain[-1])
        assert len(frames) == 12 and frames.shape == (24, 32) and frames.fps == 500.0
        got = list(frames)
        again = list(frames)  # a second pass decodes now
    assert len(got) == len(again) == 12
    for a, b, c in zip(got, again, plain):
        _same(a, c)
        _same(b, c)


def test_a_frame_of_another_size_raises_at_that_frame(tmp_path, rng):
    folder = _folder(tmp_path, rng, n=6)
    assert cv2.imwrite(str(folder / "f_003.png"), np.zeros((10, 10), np.uint8))
    seen = []
    with ReadAhead(ImageFolder(folder)) as frames:
        with pytest.raises(InputError, match=r"f_003\.png: frame is 10x10 px"):
            for fr in frames:
                seen.append(fr.index)
    assert seen == [0, 1, 2]  # as the reader's own iteration: the error at frame 3


def test_an_unreadable_frame_comes_flagged_and_is_warned_about_once(tmp_path, rng, caplog):
    folder = _folder(tmp_path, rng, n=5)
    (folder / "f_002.png").write_bytes(b"")
    with caplog.at_level(logging.WARNING, logger="coinvision.ingest.frames"):
        with ReadAhead(ImageFolder(folder)) as frames:
            got = list(frames)
            assert frames[2].image is None  # read again: no second warning
    assert [fr.image is None for fr in got] == [False, False, True, False, False]
    assert got[2].error
    assert sum("f_002.png" in r.getMessage() for r in caplog.records) == 1


class _Counting(ImageFolder):
    """An image folder that records how many decoded frames wait in the read-ahead."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.waiting: list[int] = []
        self.owner: ReadAhead | None = None

    def get_frame(self, i: int):
        if self.owner is not None and threading.current_thread().name == "coinvision-read-ahead":
            self.waiting.append(len(self.owner._queue))
        return super().get_frame(i)


def test_at_most_max_bytes_of_frames_wait(tmp_path, rng):
    folder = _folder(tmp_path, rng, n=10, shape=(20, 30))  # 600 bytes a frame
    reader = _Counting(folder)
    frames = ReadAhead(reader, max_bytes=1300)
    reader.owner = frames
    with frames:
        got = []
        for fr in frames:
            got.append(fr.index)
            threading.Event().wait(0.002)  # a slow consumer: the thread runs ahead
    assert got == list(range(10))
    # another frame is decoded only while fewer than 1300 bytes wait: at most two (1200)
    assert max(reader.waiting) <= 2
    assert max(reader.waiting) >= 1  # it did run ahead of the slow consumer
    frames = ReadAhead(_Counting(folder), max_bytes=0)
    with frames:
        assert [fr.index for fr in frames] == list(range(10))  # one frame at a time


def test_close_stops_the_thread_mid_pass_and_a_new_pass_decodes_now(tmp_path, rng):
    folder = _folder(tmp_path, rng, n=30)
    frames = ReadAhead(ImageFolder(folder), max_bytes=1).start()
    it = iter(frames)
    assert next(it).index == 0
    frames.close()
    assert frames._thread is not None and not frames._thread.is_alive()
    with pytest.raises(RuntimeError, match="read-ahead closed"):
        list(it)
    assert [fr.index for fr in frames] == list(range(30))


def test_the_thread_is_stopped_when_the_pass_is_abandoned_by_an_error(tmp_path, rng):
    folder = _folder(tmp_path, rng, n=30)
    with pytest.raises(ZeroDivisionError):
        with ReadAhead(ImageFolder(folder), max_bytes=1) as frames:
            for fr in frames:
                if fr.index == 3:
                    raise ZeroDivisionError
    assert not frames._thread.is_alive()


class _Sequential(FrameSequence):
    """A reader of the kind that decodes in sequence (as a video): never read ahead."""

    def __init__(self) -> None:
        super().__init__(fps=100.0)

    def __len__(self) -> int:
        return 3

    def _read(self, i: int):
        return np.full((4, 4), i, np.uint8), None

    def _describe(self, i: int):
        return f"seq#{i}", "seq"

    @property
    def name(self) -> str:
        return "seq"


def test_only_readers_of_independent_frames_are_read_ahead(tmp_path, rng):
    folder = _folder(tmp_path, rng, n=2)
    assert reads_ahead(ImageFolder(folder))
    seq = _Sequential()
    assert not reads_ahead(seq)
    with ReadAhead(seq) as frames:
        assert frames._thread is None
        assert [int(fr.image[0, 0]) for fr in frames] == [0, 1, 2]


def test_analyse_toss_returns_the_toss_it_was_given(tmp_path):
    from coinvision.ingest.toss import open_toss
    from coinvision.pipeline import analyse_toss
    from coinvision.pipeline_config import load_pipeline

    for k in range(3):
        assert cv2.imwrite(str(tmp_path / f"f_{k}.png"), np.full((40, 40), 200, np.uint8))
    toss = open_toss(tmp_path)
    analysis = analyse_toss(toss, load_pipeline("default"))
    assert analysis.toss is toss
    assert not [t for t in threading.enumerate() if t.name == "coinvision-read-ahead"]


def test_a_pass_abandoned_without_close_does_not_keep_the_process_alive(tmp_path, rng):
    import subprocess
    import sys

    folder = _folder(tmp_path, rng, n=20)
    script = (f"import sys; sys.path.insert(0, {str(Path(__file__).parents[1])!r})\n"
              "from coinvision.ingest.frames import ImageFolder\n"
              "from coinvision.ingest.readahead import ReadAhead\n"
              f"frames = ReadAhead(ImageFolder({str(folder)!r}), max_bytes=1).start()\n"
              "print(next(iter(frames)).index)\n")
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "0"


class _Slow(ImageFolder):
    """An image folder whose decoding takes 5 ms (the interpreter's lock released, as
    OpenCV's decoder does), recording the order in which frames are decoded."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.order: list[int] = []

    def get_frame(self, i: int):
        threading.Event().wait(0.005)
        self.order.append(i)
        return super().get_frame(i)


def test_a_random_read_goes_before_the_threads_next_frame(tmp_path, rng):
    # the segmentation reads a sample spread over the clip while the thread decodes from the
    # start: each read is served after the frame the thread is decoding, not after the
    # thread has reached it (it waited for most of the clip before: the thread took the
    # reader again at once after each frame)
    folder = _folder(tmp_path, rng, n=40)
    reader = _Slow(folder)
    plain = list(ImageFolder(folder))
    with ReadAhead(reader) as frames:
        threading.Event().wait(0.012)   # the thread is under way
        for i in (39, 30, 20):
            before = len(reader.order)
            _same(frames[i], plain[i])
            # at most the thread's frame first (and one more it may have begun before this
            # read was announced, on a loaded machine); before: 39 − before frames
            assert reader.order.index(i) <= before + 2
        got = list(frames)
    assert [fr.index for fr in got] == list(range(40))
    assert sorted(reader.order) == list(range(40))   # each frame decoded once
    for a, b in zip(got, plain):
        _same(a, b)
