"""The one switch for the compiled kernels: numba's ``njit``, with the project's options.

Every compiled kernel in coinvision is written once, in numba-compatible Python, and
decorated with :func:`kernel`. Kernels are cached on disk (``cache=True``) beside their
module, so only the first run after an install compiles them; ``NUMBA_DISABLE_JIT=1`` runs
the same source as plain Python (for a debugger or a coverage run). ``fastmath`` stays off:
a kernel must give the same numbers as its plain-Python run, to rounding.

Conventions and where each kernel lives: ``docs/architecture.md`` (section "Compiled
kernels").
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])

#: Options every kernel is compiled with.
KERNEL_OPTIONS: dict[str, Any] = {"cache": True, "nogil": True, "fastmath": False}


def kernel(fn: F | None = None, /, **options: Any) -> Any:
    """Compile ``fn`` with numba's ``njit`` and the project's options.

    Parameters
    ----------
    fn
        The function (numba-compatible Python). Used bare (``@kernel``) or with extra
        numba options (``@kernel(inline="always")``), which override :data:`KERNEL_OPTIONS`.
    **options
        Extra ``numba.njit`` options.

    Returns
    -------
    The compiled dispatcher (or a decorator, when ``fn`` is not given).
    """
    opts = {**KERNEL_OPTIONS, **options}
    if fn is None:
        return lambda f: numba.njit(**opts)(f)
    return numba.njit(**opts)(fn)
