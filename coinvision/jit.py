"""The one switch for the compiled kernels: numba's ``njit``, with the project's options.

Every compiled kernel in coinvision is written once, in numba-compatible Python, and
decorated with :func:`kernel`. Kernels are cached on disk (``cache=True``) beside their
module, so only the first run after an install compiles them; ``NUMBA_DISABLE_JIT=1`` runs
the same source as plain Python (for a debugger or a coverage run). ``fastmath`` stays off:
a kernel must give the same numbers as its plain-Python run, to rounding.

Where the cache lives. numba writes it into ``__pycache__`` beside the module when that is
writable, else into the user's cache directory (``~/.cache/numba``), or into
``NUMBA_CACHE_DIR`` when that is set. Where none of these is writable (a read-only install
and no writable home), :func:`kernel` falls back to a private folder in the system's
temporary directory, and, failing that, compiles without a cache (each run then compiles
the kernels it calls; a warning says so once): a run never fails because the cache cannot be
written.

Start-up. Loading the first cached kernel into a process costs more than the others
(numba sets up its compiler: its typing registries, LLVM, and the BLAS check that imports
``scipy.linalg``); :func:`warm_up` pays that, and loads the kernels that declared an example
call (``kernel(warm=...)``), so that the batch's workers, forked after it, start with all of
it in place.

Conventions and where each kernel lives: ``docs/architecture.md`` (section "Compiled
kernels").
"""

from __future__ import annotations

import logging
import os
import stat
import tempfile
import time
from collections.abc import Callable
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])

log = logging.getLogger(__name__)

#: Options every kernel is compiled with.
KERNEL_OPTIONS: dict[str, Any] = {"cache": True, "nogil": True, "fastmath": False}

#: The example calls of the kernels that declared one (``kernel(warm=...)``), in the order
#: the kernels were made; :func:`warm_up` runs them.
WARM_CALLS: list[Callable[[], Any]] = []

#: How many kernels the imported modules made (this module's own excluded).
made = 0

_uncached_warned = False


def kernel(fn: F | None = None, /, *, warm: Callable[[Any], Any] | None = None,
           **options: Any) -> Any:
    """Compile ``fn`` with numba's ``njit`` and the project's options.

    Parameters
    ----------
    fn
        The function (numba-compatible Python). Used bare (``@kernel``) or with extra
        numba options (``@kernel(inline="always")``), which override :data:`KERNEL_OPTIONS`.
    warm
        Optional example call, ``warm(k)`` calling the compiled kernel ``k`` once on tiny
        arguments of exactly the types the pipeline passes (the same dtypes, dimensions and
        contiguity: another type would compile, and cache, a second specialisation).
        :func:`warm_up` runs it, so that the batch's workers inherit the loaded kernel.
    **options
        Extra ``numba.njit`` options.

    Returns
    -------
    The compiled dispatcher (or a decorator, when ``fn`` is not given).
    """
    opts = {**KERNEL_OPTIONS, **options}

    def make(f: Callable[..., Any]) -> Any:
        global made
        dispatcher = _njit(f, opts)
        made += 1
        if warm is not None:
            WARM_CALLS.append(lambda: warm(dispatcher))
        return dispatcher

    if fn is None:
        return make
    return make(fn)


def _compile(fn: Callable[..., Any], opts: dict[str, Any]) -> Any:
    return numba.njit(**opts)(fn)


def _njit(fn: Callable[..., Any], opts: dict[str, Any]) -> Any:
    """``numba.njit(**opts)(fn)``; where ``cache`` is asked for but numba finds no writable
    cache directory (it raises RuntimeError when the kernel is made), a private temporary
    one, else no cache."""
    try:
        return _compile(fn, opts)
    except RuntimeError:
        if not opts.get("cache"):
            raise
    folder = fallback_cache_dir()
    if folder is not None:
        previous = numba.config.CACHE_DIR
        numba.config.CACHE_DIR = folder  # read when the kernel's cache locator is made
        try:
            return _compile(fn, opts)
        except RuntimeError:
            pass
        finally:
            numba.config.CACHE_DIR = previous
    global _uncached_warned
    if not _uncached_warned:
        _uncached_warned = True
        log.warning("no writable folder for numba's cache of compiled kernels (set "
                    "NUMBA_CACHE_DIR to one): the kernels are compiled on every run")
    return _compile(fn, {**opts, "cache": False})


def fallback_cache_dir() -> str | None:
    """A cache folder private to this user in the system's temporary directory, made if
    needed (mode 0700); None if it cannot be made, or exists but is not this user's own
    private folder (a cache is executable code: never one another user could write)."""
    try:
        uid = os.getuid()
    except AttributeError:  # pragma: no cover - Windows has no uid; numba's home cache works
        return None
    try:
        # gettempdir raises FileNotFoundError where no temporary directory is writable
        path = os.path.join(tempfile.gettempdir(), f"coinvision-numba-cache-{uid}")
        os.makedirs(path, mode=0o700, exist_ok=True)
        st = os.lstat(path)
        if (not stat.S_ISDIR(st.st_mode) or st.st_uid != uid
                or st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)):
            return None
        tempfile.TemporaryFile(dir=path).close()
    except OSError:
        return None
    return path


def _first_py(x: Any) -> float:  # pragma: no cover - compiled
    """The smallest kernel: loading it sets numba's compiler up in this process."""
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i]
    return s


_first = _njit(_first_py, KERNEL_OPTIONS)


def warm_up() -> float:
    """Set numba's compiler up in this process and load every kernel that declared an
    example call (from the disk cache; compiling it if not cached yet).

    Does nothing when no imported module made a kernel (nothing to set up for).

    Returns
    -------
    float
        The time it took, s.
    """
    import numpy as np

    t0 = time.perf_counter()
    if not made:
        return 0.0
    _first(np.zeros(1))
    for call in WARM_CALLS:
        call()
    return time.perf_counter() - t0
