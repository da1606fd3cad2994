"""Atomic output files: write to a temporary file beside the target, then rename.

An interrupted run therefore never leaves a half-written output file behind.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

_TEMP_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
_counter = itertools.count()


def _create_temp(target: Path) -> tuple[int, Path]:
    """Create a new, empty temporary file beside ``target``: (open descriptor, path).

    Its name is ``.<target name>.<pid>.<n>.tmp`` (hidden, unique in this process; another
    process's or an old leftover's name is skipped); its mode is that of any new file,
    0o666 less the umask (applied by the OS: no umask call, which would not be thread-safe).
    The folder is made if missing.
    """
    made_dir = False
    for _ in range(1000):
        tmp = target.with_name(f".{target.name}.{os.getpid()}.{next(_counter)}.tmp")
        try:
            return os.open(tmp, _TEMP_FLAGS, 0o666), tmp
        except FileExistsError:
            continue
        except FileNotFoundError:
            if made_dir:
                raise
            target.parent.mkdir(parents=True, exist_ok=True)
            made_dir = True
    raise FileExistsError(f"{target}: no free temporary file name beside it")


@contextlib.contextmanager
def _replacing(tmp_path: Path, target: Path) -> Iterator[None]:
    """On success of the block, rename ``tmp_path`` onto ``target``; if it raises, remove
    ``tmp_path``."""
    try:
        yield
        os.replace(tmp_path, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` on success.

    The temporary file exists (empty) when the block starts and is removed if it raises.
    """
    target = Path(target)
    fd, tmp_path = _create_temp(target)
    os.close(fd)
    with _replacing(tmp_path, target):
        yield tmp_path


def atomic_write_bytes(target: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``target`` atomically (a temporary file beside it, then a rename:
    open, write, close, rename — and a mkdir if the folder is missing)."""
    target = Path(target)
    fd, tmp_path = _create_temp(target)
    with _replacing(tmp_path, target):
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
        finally:
            os.close(fd)


def atomic_write_text(target: str | os.PathLike[str], text: str) -> None:
    """Write UTF-8 ``text`` to ``target`` atomically."""
    atomic_write_bytes(target, text.encode("utf-8"))


def atomic_write_json(target: str | os.PathLike[str], obj: Any) -> None:
    """Write ``obj`` as indented JSON (NaN written as null) to ``target`` atomically."""
    atomic_write_text(target, json.dumps(to_jsonable(obj), indent=2) + "\n")


def to_jsonable(obj: Any) -> Any:
    """Plain JSON types: numpy scalars and arrays to Python, NaN and inf to None, paths to str.

    numpy is not imported here: if it has not been imported, no numpy object can exist.
    """
    np = sys.modules.get("numpy")
    if np is None:
        return _jsonable(obj, (list, tuple), (bool,), (int,), (float,))
    return _jsonable(obj, (list, tuple, np.ndarray), (bool, np.bool_), (int, np.integer),
                     (float, np.floating))


def _jsonable(obj: Any, seqs: tuple[type, ...], bools: tuple[type, ...],
              ints: tuple[type, ...], floats: tuple[type, ...]) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v, seqs, bools, ints, floats) for k, v in obj.items()}
    if isinstance(obj, seqs):
        return [_jsonable(v, seqs, bools, ints, floats) for v in obj]
    if isinstance(obj, bools):
        return bool(obj)
    if isinstance(obj, ints):
        return int(obj)
    if isinstance(obj, floats):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj
