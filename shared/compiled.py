"""Compiled loops (numba) shared by the stages: the decorator that caches their machine code.

The stages compile the few per-point or per-cell loops that numpy would spread over many calls
and temporaries (geometry's projection and clustering, fusion's ray clearing). Each stage keeps
its own kernels and a ``warm_up`` that compiles (or loads) them before its service reports
ready; this module only holds what they have in common.
"""

from __future__ import annotations

import numba


def kernel(fn):
    """``numba.njit`` with its machine code cached on disk where a writable cache directory
    exists (``NUMBA_CACHE_DIR``, the package's ``__pycache__``, the user's cache), compiled
    afresh in each process where none does (a read-only container without ``NUMBA_CACHE_DIR``)
    instead of numba's error."""
    try:
        return numba.njit(cache=True)(fn)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return numba.njit(fn)
