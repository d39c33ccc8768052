"""The one switch for ibrl's optional compiled kernels (numba, the ``fast`` extra).

:data:`AVAILABLE` is True when numba imports and the environment variable
``IBRL_NO_NUMBA`` is unset (or ``0``).  Every compiled kernel in ibrl (the
k-d tree, the top-K suffix index, the agents' per-step arithmetic) is
decorated with :func:`jit` and has a pure-numpy twin used when it is
False; the two give the same results bit for bit, and the tests run both.

For developers: numba caches compiled kernels next to their sources
(``__pycache__/*.nbi``, ``*.nbc``) and notices a change to a kernel's own
file only.  A kernel compiled into another module's (``_topk_query`` calls
``_topk_kernels._add``) keeps the old code until that module's file
changes too: after editing a kernel, touch the files that call it, or
delete the ``*.nb*`` files.  Installs are unaffected (new files, new stamps).
"""

from __future__ import annotations

import os

try:  # optional: the ``fast`` extra
    if os.environ.get("IBRL_NO_NUMBA", "") not in ("", "0"):
        raise ImportError("IBRL_NO_NUMBA is set")
    import numba
except ImportError:  # pragma: no cover - depends on the install
    numba = None

#: Whether compiled kernels can be used (numba installed and not disabled by ``IBRL_NO_NUMBA``).
AVAILABLE = numba is not None


def jit(fn=None, **options):
    """``numba.njit(cache=True, nogil=True, **options)`` when :data:`AVAILABLE`, else ``fn`` itself (plain Python).

    Usable bare (``@jit``) or with options (``@jit(inline="always")``).
    """
    def wrap(f):
        return numba.njit(cache=True, nogil=True, **options)(f) if AVAILABLE else f

    return wrap if fn is None else wrap(fn)


__all__ = ["AVAILABLE", "jit", "numba"]
