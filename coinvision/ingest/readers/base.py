"""The common part of the camera-file readers: a memory-mapped file of fixed-size frames.

A :class:`CameraFile` parses its header at construction (nothing is decoded, and the file is
checked against the header: a truncated file, or a header whose sizes do not fit the file, is an
:class:`~coinvision.errors.InputError` naming the file), then memory-maps the file read-only on
first use and decodes one frame at a time: a 4 GB recording never sits in memory whole. Frames
come at the camera's full bit depth (``uint16`` for more than 8 bits), rows top-down
(docs/conventions.md §1),
``Frame.t`` from the camera's per-frame clock where the file has one.
"""

from __future__ import annotations

import os
from abc import abstractmethod
from pathlib import Path
from typing import Any

import numpy as np

from coinvision.errors import InputError
from coinvision.ingest.frames import DEFAULT_FPS, FrameSequence


class CameraFile(FrameSequence):
    """Base class of the camera-file readers (``.cine``, ``.mraw``, ``.seq``).

    Subclasses implement :meth:`_parse` (read the header, set the attributes below, check the
    file's size) and :meth:`_decode` (frame ``i`` from the memory map).

    Parameters
    ----------
    path : path
        The camera file.
    fps : float, optional
        Frames per second for t = index / fps where the file has no timestamps; None: the
        rate measured from the timestamps, else the header's, else 600.

    Attributes
    ----------
    header : dict
        What the header says, by field name (documented per format in docs/file-formats.md).
    """

    format_name = "camera"

    def __init__(self, path: str | os.PathLike[str], *, fps: float | None = None) -> None:
        self.path = Path(path)
        self.header: dict[str, Any] = {}
        self._n = 0
        self._height = 0
        self._width = 0
        self._file_bits = 8
        self._header_fps: float | None = None
        self._times: np.ndarray | None = None
        self._exposure: float | None = None
        self._model: str | None = None
        self._mm: np.ndarray | None = None
        try:
            self._size = self.path.stat().st_size
        except OSError as exc:
            raise InputError(f"{self.path}: cannot read: {exc.strerror or exc}") from None
        try:
            self._parse()
        except InputError:
            raise
        except (OSError, ValueError, IndexError, KeyError) as exc:
            raise InputError(f"{self.path}: not a readable {self.format_name} file "
                             f"({type(exc).__name__}: {exc})") from None
        if self._n <= 0:
            raise InputError(f"{self.path}: the header says the file holds no frames")
        from coinvision.ingest.frames import timestamp_rate

        rate = fps if fps is not None else (timestamp_rate(self._times) or self._header_fps
                                            or DEFAULT_FPS)
        super().__init__(fps=rate)
        self._bits = self._file_bits

    # -- to implement -------------------------------------------------------------------
    @abstractmethod
    def _parse(self) -> None:
        """Read the header; set ``_n``, ``_height``, ``_width``, ``_file_bits`` and what else
        the header has; raise InputError if the file does not fit it."""

    @abstractmethod
    def _decode(self, mm: np.ndarray, i: int) -> np.ndarray:
        """Frame ``i`` as a 2-D ``uint8``/``uint16`` array, rows top-down."""

    # -- FrameSequence ------------------------------------------------------------------
    @property
    def name(self) -> str:
        return str(self.path)

    def __len__(self) -> int:
        return self._n

    def _describe(self, i: int) -> tuple[str, str]:
        return f"{self.path.name}#{i}", f"{self.path} frame {i}"

    def _read(self, i: int) -> tuple[np.ndarray | None, str | None]:
        if self._mm is None:
            self._mm = np.memmap(self.path, dtype=np.uint8, mode="r")
        return self._decode(self._mm, i), None

    @property
    def header_fps(self) -> float | None:
        return self._header_fps

    @property
    def timestamps(self) -> np.ndarray | None:
        return self._times

    @property
    def frame_shape(self) -> tuple[int, int]:
        """(height, width) in px, from the header (nothing decoded)."""
        return self._height, self._width

    def info(self) -> dict[str, Any]:
        d = super().info()
        d.update(exposure_s=self._exposure, model=self._model,
                 header={k: v for k, v in self.header.items() if v is not None})
        return d

    def close(self) -> None:
        """Drop the memory map (it is made again if frames are read again)."""
        self._mm = None

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_mm"] = None
        return state

    # -- helpers for the parsers --------------------------------------------------------
    def _fail(self, what: str) -> InputError:
        return InputError(f"{self.path}: {what}")

    def _need(self, end: int, what: str) -> None:
        """InputError unless the file holds ``end`` bytes (``what`` says what ends there)."""
        if end > self._size:
            raise self._fail(f"truncated: {what} needs {end} bytes, the file has {self._size}")

    def _check_bits(self, sample: np.ndarray, i: int = 0) -> None:
        """InputError if decoded frame ``i`` holds values above the header's bit depth."""
        top = int(sample.max()) if sample.size else 0
        if top >= (1 << self._file_bits):
            raise self._fail(f"the header says {self._file_bits}-bit samples but frame {i} "
                             f"holds values up to {top}")
