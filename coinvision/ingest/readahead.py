"""A clip's frames decoded ahead, in a thread, for its first pass in order.

A single toss's run begins with numba's import and set-up (a few tenths of a second, in
:func:`coinvision.jit.set_up_in_background`'s thread), and then measures its frames in
order. Decoding a frame (OpenCV's ``imread``, a camera file's unpacking) releases the
interpreter's lock, so a thread can decode the clip meanwhile: :class:`ReadAhead` does,
and its first iteration hands out those frames, in order, as the reader's own iteration
would (the same :class:`~coinvision.ingest.frames.Frame` objects, the same warnings, and
an error such as a frame of another size raised at that frame).

Only readers whose frames are independent of each other are read ahead (image files,
camera files: :func:`reads_ahead`); a video decodes in sequence and would seek back and
forth between the read-ahead and the random reads of the segmentation's sample frames.
At most ``max_bytes`` of decoded frames wait (at least one frame): a long clip never sits
in memory whole.
"""

from __future__ import annotations

import collections
import operator
import threading
from collections.abc import Iterator
from types import TracebackType
from typing import Any

from coinvision.ingest.frames import Frame, FrameSequence, ImageFiles

#: Decoded frames that may wait for the first pass, bytes (toss27's whole clip: 7.7 MB; a
#: batch worker holds this much more at most).
MAX_BYTES = 32 * 2**20
#: Frames read at random ahead of the thread that are kept for it (the segmentation's sample
#: is 12).
_EARLY = 64


def reads_ahead(frames: Any) -> bool:
    """Whether :class:`ReadAhead` decodes ``frames`` ahead: image files and camera files
    (each frame read on its own, at any position); not videos or other sequences."""
    if isinstance(frames, ImageFiles):
        return True
    from coinvision.ingest.readers.base import CameraFile

    return isinstance(frames, CameraFile)


class ReadAhead:
    """``frames`` (a FrameSequence) with its first pass in order decoded ahead in a thread.

    Everything else is the reader's: ``len``, ``shape``, ``fps``, ``get_frame`` and
    ``frames[i]`` (random reads, serialised with the thread's by a lock), and a second pass.
    Use it as a context manager (:meth:`start` on entry, :meth:`close` on exit: the thread
    is stopped and joined whatever happens), or call those two. (A thread left waiting by
    a pass abandoned without :meth:`close` ends when the interpreter does.)

    Parameters
    ----------
    frames : FrameSequence
        The reader (not read ahead unless :func:`reads_ahead`).
    max_bytes : int
        At most this many bytes of decoded frames wait (always at least one frame).
    """

    def __init__(self, frames: FrameSequence, *, max_bytes: int = MAX_BYTES) -> None:
        self.frames = frames
        self.max_bytes = int(max_bytes)
        self._lock = threading.RLock()  # the reader: one decode at a time
        self._cond = threading.Condition(threading.Lock())  # the queue below
        self._queue: collections.deque[Frame | BaseException] = collections.deque()
        self._bytes = 0
        self._stop = False
        self._done = False
        self._first_pass_taken = False
        self._thread: threading.Thread | None = None
        self._next = 0   # the next frame the thread decodes
        self._busy = -1  # the frame it is decoding now
        # frames decoded by random reads ahead of the thread (the segmentation's sample),
        # which the thread then hands on instead of decoding them again (at most _EARLY)
        self._early: dict[int, Frame] = {}
        self._reading: set[int] = set()  # random reads being decoded, for the thread to wait
        # random reads waiting for the reader or decoding: the thread lets them go first (it
        # would otherwise take the reader's lock again at once after each frame, and a
        # random read, such as the segmentation's sample, would wait for most of the clip)
        self._waiting = 0

    # -- the thread ---------------------------------------------------------------------
    def start(self) -> ReadAhead:
        """Start decoding ahead (once; nothing for a reader not read ahead)."""
        if self._thread is None and reads_ahead(self.frames):  # (a pass is taken only after)
            self._thread = threading.Thread(target=self._run, name="coinvision-read-ahead")
            self._thread.start()
        return self

    def close(self) -> None:
        """Stop the thread (after the frame it is decoding) and wait for it."""
        with self._cond:
            self._stop = True
            self._queue.clear()
            self._bytes = 0
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join()

    def __enter__(self) -> ReadAhead:
        return self.start()

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def _run(self) -> None:
        try:
            for i in range(len(self.frames)):
                with self._cond:
                    while self._queue and self._bytes >= self.max_bytes and not self._stop:
                        # a pass abandoned without close(): end with the interpreter
                        if (not self._cond.wait(timeout=0.25)
                                and not threading.main_thread().is_alive()):
                            return
                    if self._stop:
                        return
                    while (i in self._reading or self._waiting) and not self._stop:
                        self._cond.wait()   # read at random now: those reads go first
                    if self._stop:
                        return
                    early = self._early.pop(i, None)
                    self._next = i + 1
                    self._busy = i
                try:
                    item: Frame | BaseException = (early if early is not None
                                                   else self._decode(i))
                except BaseException as exc:  # raised at that frame
                    item = exc
                with self._cond:
                    self._busy = -1
                    if self._stop:
                        self._cond.notify_all()
                        return
                    self._queue.append(item)
                    self._bytes += _nbytes(item)
                    self._cond.notify_all()
                if isinstance(item, BaseException):
                    return
        finally:
            with self._cond:
                self._done = True
                self._busy = -1
                self._cond.notify_all()

    @property
    def reading_ahead(self) -> bool:
        """Whether a thread decodes the first pass ahead (started, for a reader that reads
        ahead): random reads before it are then decoded once too, so no other cache of them
        is needed."""
        return self._thread is not None

    # -- the sequence -------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.frames)

    def _decode(self, i: int) -> Frame:
        with self._lock:
            return self.frames.get_frame(i)

    def get_frame(self, i: int) -> Frame:
        """The reader's ``get_frame(i)``: a frame the thread has decoded and not yet handed
        out is that frame; otherwise it is decoded now, and, if the thread has yet to reach
        it, kept for the thread to hand on (a frame is decoded once either way)."""
        i = operator.index(i)
        if i < 0:
            i += len(self.frames)
        with self._cond:
            while self._busy == i and not self._stop:   # the thread is decoding it
                self._cond.wait()
            early = self._early.get(i)
            if early is not None:
                return early
            for item in self._queue:
                if isinstance(item, Frame) and item.index == i:
                    return item
            keep = (self._thread is not None and not self._done and not self._stop
                    and i >= self._next and len(self._early) < _EARLY
                    and i not in self._reading)
            if keep:
                self._reading.add(i)
            self._waiting += 1
        try:
            frame = self._decode(i)
        except BaseException:
            with self._cond:
                self._waiting -= 1
                if keep:
                    self._reading.discard(i)
                self._cond.notify_all()
            raise
        with self._cond:
            self._waiting -= 1
            if keep:  # kept before the thread, which waits at i meanwhile, is woken
                self._reading.discard(i)
                if not self._stop:
                    self._early[i] = frame
            self._cond.notify_all()
        return frame

    def __getitem__(self, i: int) -> Frame:
        return self.get_frame(i)

    def __iter__(self) -> Iterator[Frame]:
        """The frames in order: the first time, those decoded ahead; later, decoded now."""
        if self._thread is None or self._first_pass_taken or self._stop:
            return self._decoded_now()
        self._first_pass_taken = True
        return self._from_queue()

    def _decoded_now(self) -> Iterator[Frame]:
        for i in range(len(self.frames)):
            yield self.get_frame(i)

    def _from_queue(self) -> Iterator[Frame]:
        for _ in range(len(self.frames)):
            with self._cond:
                while not self._queue and not self._done:
                    self._cond.wait()
                if not self._queue:  # stopped (closed)
                    raise RuntimeError(f"{self.name}: read-ahead closed during its pass")
                item = self._queue.popleft()
                self._bytes -= _nbytes(item)
                self._cond.notify_all()
            if isinstance(item, BaseException):
                raise item
            yield item

    def __getattr__(self, name: str) -> Any:  # only for names not found here
        if name.startswith("__") or name in ("frames", "_lock"):  # copy, pickle
            raise AttributeError(name)
        with self._lock:  # a property may decode (shape: the first readable frame)
            return getattr(self.frames, name)

    def __repr__(self) -> str:
        return f"ReadAhead({self.frames!r})"


def _nbytes(item: Frame | BaseException) -> int:
    image = getattr(item, "image", None)
    return int(image.nbytes) if image is not None else 0
