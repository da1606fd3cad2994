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

Start-up. numba is imported when a kernel is first called (or its dispatcher's attributes
are first read), not when a module defines one: a process that calls no kernel (``--help``,
an input error, the tables) never pays numba's import (≈ 0.4 s). At that first call, every
kernel of the same module becomes its numba dispatcher at once, and the module's own names
are rebound to the dispatchers: a kernel calling another kernel of its module (its global
name) is then compiled against the callee's dispatcher, as with a plain ``numba.njit``, and
the module's calls go straight to numba. A kernel calls only kernels of its own module (the
disk cache is keyed by the kernel's own file).

Loading the first cached kernel into a process costs more than the others: numba sets up
its compiler (its typing registries, LLVM). The first kernel made in a process does that at
once, by loading the smallest kernel (:func:`set_up`). numba's set-up also checks for a
BLAS, importing ``scipy.linalg`` (≈ 0.3 s a process, which a single toss does not otherwise
import); the check only decides whether numba's ``np.correlate``/``np.convolve`` inside a
kernel call BLAS, which no kernel here uses, so :func:`set_up` makes that one import fail
while numba sets up (a ``None`` entry in ``sys.modules``, removed right after; a kernel
that calls ``np.dot`` or ``np.linalg`` still finds scipy's BLAS when it is compiled).
numba's import itself imports ``scipy`` only to check its version (≈ 15 ms of CPU) and
``yaml`` only to read a ``.numba_config.yaml`` in the working directory (≈ 18 ms):
:func:`import_numba` makes those two fail in the importing thread while numba is imported
(:func:`declined`; other threads import as usual, and a process that needs scipy imports
it later as usual; ``yaml`` is declined only where there is no such file).
:func:`warm_up` runs the set-up, and loads the kernels that declared an example call
(``kernel(warm=...)``), so that the batch's workers, forked after it, start with all of it
in place. A single toss's analysis starts the set-up in a thread instead
(:func:`set_up_in_background`), beside the decoding of its frames; the first kernel call
waits for it. The garbage collector is paused while numba sets up, and numba's objects
(≈ 10⁵, alive for the process) are then moved out of its generations (``gc.freeze``), so
that no later collection scans them.

Conventions and where each kernel lives: ``docs/architecture.md`` (section "Compiled
kernels").
"""

from __future__ import annotations

import contextlib
import gc
import logging
import os
import stat
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any, TypeVar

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
    """Compile ``fn`` with numba's ``njit`` and the project's options, at its first call.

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
    Kernel
        The kernel (a :class:`Kernel`, calling its numba dispatcher; a decorator when ``fn``
        is not given).
    """
    opts = {**KERNEL_OPTIONS, **options}

    def make(f: Callable[..., Any]) -> Kernel:
        global made
        k = Kernel(f, opts)
        made += 1
        if warm is not None:
            WARM_CALLS.append(lambda: warm(k))
        return k

    if fn is None:
        return make
    return make(fn)


_make_lock = threading.RLock()


class Kernel:
    """A kernel whose numba dispatcher is made at its first use (module docstring).

    Calling it calls the dispatcher; any other attribute (``signatures``,
    ``targetoptions``, ...) is the dispatcher's. ``py_func`` is the plain function.
    """

    def __init__(self, fn: Callable[..., Any], options: dict[str, Any]) -> None:
        self._dispatcher: Any = None
        self.py_func = fn
        self.options = options
        self.__name__ = fn.__name__
        self.__qualname__ = fn.__qualname__
        self.__module__ = fn.__module__
        self.__doc__ = fn.__doc__
        self.__wrapped__ = fn

    @property
    def dispatcher(self) -> Any:
        """The numba dispatcher (``fn`` itself under ``NUMBA_DISABLE_JIT=1``), made now if
        not yet, with every other kernel of ``fn``'s module."""
        d = self._dispatcher
        return d if d is not None else self._make()

    def _make(self) -> Any:
        join_background()  # outside the lock, which the set-up's thread holds
        with _make_lock:
            if self._dispatcher is None and self is not _first:
                set_up()
            if self._dispatcher is None:
                namespace = getattr(self.py_func, "__globals__", None)
                if namespace is None:  # pragma: no cover - a callable without globals
                    self._dispatcher = _njit(self.py_func, self.options)
                else:
                    # the module's kernels together, each module name rebound to its
                    # dispatcher, before any is compiled (kernels calling kernels)
                    mine = [(name, k) for name, k in list(namespace.items())
                            if isinstance(k, Kernel) and k._dispatcher is None
                            and getattr(k.py_func, "__globals__", None) is namespace]
                    if not any(k is self for _, k in mine):
                        mine.append(("", self))
                    for name, k in mine:
                        k._dispatcher = _njit(k.py_func, k.options)
                        if name:
                            namespace[name] = k._dispatcher
        return self._dispatcher

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        d = self._dispatcher
        if d is None:
            d = self._make()
        return d(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:  # only for names not found on the Kernel
        if name.startswith("_"):  # (and never before __init__ ran: copy, pickle)
            raise AttributeError(name)
        return getattr(self.dispatcher, name)

    def __repr__(self) -> str:
        state = "made" if self._dispatcher is not None else "not made yet"
        return f"<coinvision.jit.Kernel {self.__qualname__} ({state})>"


def _compile(fn: Callable[..., Any], opts: dict[str, Any]) -> Any:
    import numba

    return numba.njit(**opts)(fn)


def _njit(fn: Callable[..., Any], opts: dict[str, Any]) -> Any:
    """``numba.njit(**opts)(fn)``; where ``cache`` is asked for but numba finds no writable
    cache directory (it raises RuntimeError when the kernel is made), a private temporary
    one, else no cache."""
    import numba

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


_first = Kernel(_first_py, KERNEL_OPTIONS)

#: The module whose import numba's BLAS check is kept from making (module docstring).
_BLAS_CHECK = "scipy.linalg.cython_blas"
#: The modules numba's import imports only for a version check and for a config file it
#: reads from the working directory (module docstring), and that file's name.
_VERSION_CHECK = "scipy"
_CONFIG_READER = "yaml"
_NUMBA_CONFIG_FILE = ".numba_config.yaml"


class _Declined:
    """A finder for ``sys.meta_path`` (the protocol of ``importlib.abc.MetaPathFinder``,
    not imported for it) that fails the imports of ``names`` made in one thread
    (``thread``, an identifier from :func:`threading.get_ident`) and leaves every other
    import to the finders after it."""

    def __init__(self, names: frozenset[str], thread: int) -> None:
        self.names = names
        self.thread = thread

    def find_spec(self, fullname: str, path: Any = None, target: Any = None) -> None:
        """Raise ModuleNotFoundError for a declined name in the thread; else None."""
        if fullname in self.names and threading.get_ident() == self.thread:
            raise ModuleNotFoundError(f"{fullname} is not imported while numba sets up "
                                      "(coinvision.jit.declined)", name=fullname)
        return None


def _first_missing(name: str) -> str | None:
    """The first of ``name``'s packages (``a``, ``a.b``, ``a.b.c``) not imported yet, or
    None: where that one fails, the import of ``name`` fails before any package of it is
    imported."""
    parts = name.split(".")
    for i in range(1, len(parts) + 1):
        head = ".".join(parts[:i])
        if head not in sys.modules:
            return head
    return None


@contextlib.contextmanager
def declined(*names: str) -> Iterator[None]:
    """The imports of the dotted module ``names`` fail in this thread during the block
    (ModuleNotFoundError, which an optional import catches; other threads import as usual);
    a module already imported stays usable, and one whose package is imported but not the
    module itself fails at the first missing part. Nothing is left behind: after the block
    every import works as before."""
    heads = frozenset(h for h in map(_first_missing, names) if h is not None)
    if not heads:
        yield
        return
    finder = _Declined(heads, threading.get_ident())
    sys.meta_path.insert(0, finder)
    try:
        yield
    finally:
        sys.meta_path.remove(finder)

_set_up_done = False

#: The thread :func:`set_up_in_background` started (None: none started) and what it raised.
_background: threading.Thread | None = None
_background_error: BaseException | None = None
_background_lock = threading.Lock()


@contextlib.contextmanager
def collector_paused() -> Iterator[None]:
    """The garbage collector paused for the block, and what is alive after it frozen
    (``gc.freeze``: left out of later collections); a collector the caller had disabled is
    left alone. For imports, whose objects live for the process: collecting while they are
    made finds nothing, and scanning them later neither (a single toss's imports: ≈ 10–20 ms
    of collections).
    """
    paused = gc.isenabled()
    if paused:
        gc.disable()
    try:
        yield
    finally:
        if paused:
            gc.freeze()
            gc.enable()


def set_up() -> None:
    """Import numba and set its compiler up in this process (once), by loading the
    smallest kernel, without the ``scipy.linalg`` import of numba's BLAS check (module
    docstring). Under ``NUMBA_DISABLE_JIT=1`` only numba's import.

    Where :func:`set_up_in_background` started the set-up, this waits for it, and raises
    what it raised (once; a later call tries again here). numba is imported by
    :func:`import_numba` (its own imports of ``scipy`` and ``yaml`` declined in this
    thread).

    The garbage collector is paused meanwhile (the objects numba makes, ≈ 10⁵, live for
    the process: collecting while they are made finds nothing), and they, with everything
    else alive at that moment, are then moved out of the collected generations
    (``gc.freeze``): no later collection scans them again, nor the one at the process's
    exit. (A collector the caller had disabled is left alone.)
    """
    global _set_up_done, _background_error
    join_background()
    with _make_lock:
        if _set_up_done:
            return
        if _background_error is not None:  # (set only after the background's set_up returned)
            error, _background_error = _background_error, None
            raise error
        import numpy as np

        with collector_paused():
            import_numba()
            blocked = _BLAS_CHECK not in sys.modules
            if blocked:  # import -> ImportError, without importing scipy or scipy.linalg
                sys.modules[_BLAS_CHECK] = None  # type: ignore[assignment]
            try:
                _first.dispatcher(np.zeros(1))
            finally:
                if blocked and sys.modules.get(_BLAS_CHECK, False) is None:
                    del sys.modules[_BLAS_CHECK]
        _set_up_done = True


def import_numba() -> Any:
    """``import numba``, without the two imports its own import makes that a run has no
    use for (module docstring): ``scipy`` (a version check) and, where the working directory
    has no ``.numba_config.yaml`` for numba to read, ``yaml`` (both declined in this thread
    only, :func:`declined`). Returns the module (the one already imported, if it is)."""
    if "numba" not in sys.modules:
        names = [_VERSION_CHECK]
        if not os.path.isfile(_NUMBA_CONFIG_FILE):
            names.append(_CONFIG_READER)
        with declined(*names):
            import numba
    import numba  # (waits for another thread's import of it, if one is under way)

    return numba


def set_up_in_background() -> bool:
    """Start :func:`set_up` in a thread, if not done or started yet (a toss's analysis calls
    this first, and reads its frames meanwhile).

    numba's import and set-up are Python, holding the interpreter's lock most of the
    time; what the caller's thread does meanwhile that releases it (decoding frames,
    OpenCV calls) runs beside them. The first kernel call waits for the thread
    (:meth:`Kernel.__call__` → :func:`set_up`) and raises what the thread raised. The
    thread is not a daemon: a process that ends before using a kernel waits for it at its
    exit. While it runs, ``scipy.linalg`` cannot be imported (the BLAS check kept from
    importing it, :func:`set_up`): nothing the pipeline does before its first kernel call
    imports it. The imports :func:`import_numba` declines fail only in that thread.

    Returns
    -------
    bool
        True if this call started the thread.
    """
    global _background
    with _background_lock:
        if _set_up_done or _background is not None:
            return False
        _background = threading.Thread(target=_set_up_thread, name="coinvision-numba-set-up")
        _background.start()
        return True


def _set_up_thread() -> None:
    global _background_error
    try:
        set_up()
    except BaseException as exc:  # raised again at the first kernel call
        _background_error = exc


def join_background() -> None:
    """Wait for the thread :func:`set_up_in_background` started, unless called from it."""
    thread = _background
    if thread is not None and thread is not threading.current_thread():
        thread.join()


def warm_up() -> float:
    """Set numba's compiler up in this process and load every kernel that declared an
    example call (from the disk cache; compiling it if not cached yet).

    Does nothing when no imported module made a kernel (nothing to set up for).

    Returns
    -------
    float
        The time it took, s.
    """
    t0 = time.perf_counter()
    if not made:
        return 0.0
    set_up()
    for call in WARM_CALLS:
        call()
    return time.perf_counter() - t0
