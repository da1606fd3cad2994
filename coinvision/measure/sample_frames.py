"""A clip's frames with the background model's sample decoded once.

:func:`coinvision.measure.background.choose_segmentation` reads a sample of K frames spread
over the clip (``background_frames``, :func:`~coinvision.measure.background.sample_indices`)
and :func:`coinvision.measure.measure_frames` then reads every frame in order: without a
cache, the sample is decoded twice. :class:`SampleFrames` wraps the clip's lazy frame
sequence and keeps each sample frame from its first read until the measurement's pass
reaches it, and no longer: at most K decoded frames are held at any time, whatever the
clip's length, and none after a whole pass; every other frame is read from the sequence
when it is needed, as before. The frames handed out are the sequence's own (the same
objects, the same pixels): the results do not change.

Pure bookkeeping (no I/O of its own); frames are read through the wrapped sequence.
"""

from __future__ import annotations

import operator
from collections.abc import Iterable, Iterator
from typing import Any

from coinvision.measure.background import sample_indices
from coinvision.measure.config import MeasureConfig


class SampleFrames:
    """A lazy frame sequence whose frames at ``indices`` are decoded only once.

    Parameters
    ----------
    frames : sequence of Frame
        ``len(frames)`` and ``frames[i]`` (e.g. a :class:`coinvision.ingest.frames.
        FrameSequence`); read only when a frame is asked for.
    indices : iterable of int
        The frames to hold once read (the background model's sample), 0 ≤ i < len(frames).

    Notes
    -----
    ``sf[i]`` reads frame ``i`` from ``frames`` (once, for a sample frame, which is then held);
    iterating yields every frame in order, a held frame from the cache (released there:
    iterating again reads it from ``frames``), the others read one at a time. Any other
    attribute is the wrapped sequence's (``shape``, ``fps``, ...).
    """

    def __init__(self, frames: Any, indices: Iterable[int]) -> None:
        self._frames = frames
        self._keep = {operator.index(i) for i in indices}
        self._held: dict[int, Any] = {}

    def __len__(self) -> int:
        return len(self._frames)

    def __getitem__(self, i: int) -> Any:
        i = operator.index(i)
        if i < 0:
            i += len(self._frames)
        fr = self._held.get(i)
        if fr is None:
            fr = self._frames[i]
            if i in self._keep:
                self._held[i] = fr
        return fr

    def __iter__(self) -> Iterator[Any]:
        for i in range(len(self._frames)):
            fr = self._held.pop(i, None)
            if fr is not None:
                self._keep.discard(i)   # a later pass reads it again: nothing stays held
                yield fr
            else:
                yield self._frames[i]

    @property
    def held(self) -> int:
        """How many decoded frames are held now."""
        return len(self._held)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._frames, name)


def hold_sample(frames: Any, cfg: MeasureConfig) -> Any:
    """``frames`` as the pipeline measures them: wrapped in :class:`SampleFrames` over the
    background model's sample (``cfg.background_frames`` frames, :func:`~coinvision.measure.
    background.sample_indices`) where :func:`~coinvision.measure.background.
    choose_segmentation` will read it (``cfg.background`` not ``"off"``, ``frames`` of known
    length); else ``frames`` itself."""
    if cfg.background == "off":
        return frames
    try:
        n = len(frames)
    except TypeError:
        return frames
    return SampleFrames(frames, sample_indices(n, cfg.background_frames))
