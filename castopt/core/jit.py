"""The project's single jit decorator.

Every numba kernel in castopt is compiled through :func:`jit`, so that caching and the compile
options are set in one place. ``cache=True`` stores the machine code next to the module and
avoids recompiling in every process (a lookup-table build starts many).  Running with the
environment variable ``NUMBA_DISABLE_JIT=1`` turns every kernel into plain Python (used for
coverage and for debugging); numba honours it itself.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])


def jit(func: F | None = None, **options: Any) -> Any:
    """Compile ``func`` in nopython mode with on-disk caching.

    Parameters
    ----------
    func
        The function to compile. When omitted, returns a decorator (``@jit(fastmath=False)``).
    **options
        Extra numba options; ``nopython``/``cache`` default to ``True``, ``nogil`` to ``True``.

    Returns
    -------
    The compiled dispatcher (or a decorator when ``func`` is None).
    """
    opts = {"cache": True, "nogil": True}
    opts.update(options)

    def wrap(f: F) -> Any:
        return numba.njit(**opts)(f)

    return wrap(func) if func is not None else wrap
