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
def atomic_path(target: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; rename it onto ``target`` on success.

    The temporary file exists (empty) when the block starts and is removed if it raises.
    """
    target = Path(target)
    fd, tmp_path = _create_temp(target)
    os.close(fd)
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def atomic_write_bytes(target: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``target`` atomically (a temporary file beside it, then a rename:
    open, write, close, rename — and a mkdir if the folder is missing)."""
    target = Path(target)
    fd, tmp_path = _create_temp(target)
    try:
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(fd, view):]
        finally:
            os.close(fd)
        os.replace(tmp_path, target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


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
        return _plain(obj)
    return _with_numpy(obj, np)


def _plain(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_plain(v) for v in obj]
    if isinstance(obj, bool):
        return obj
    if isinstance(obj, int):
        return int(obj)
    if isinstance(obj, float):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj


def _with_numpy(obj: Any, np: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _with_numpy(v, np) for k, v in obj.items()}
    if isinstance(obj, list | tuple | np.ndarray):
        return [_with_numpy(v, np) for v in obj]
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    return obj
