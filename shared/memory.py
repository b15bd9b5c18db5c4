"""The allocator policy of a service process: keep freed large buffers instead of unmapping them.

A service handles multi-megabyte buffers many times a second: fusion composes a 4 MB costmap at
5 Hz and encodes it (msgpack's buffer, the ``bytes`` it returns, Zenoh's copy), grounding and
geometry receive 1 MB camera frames and depth images. glibc serves such a buffer with its own
``mmap`` once it is above the dynamic mmap threshold, and gives the top of the heap back to the
kernel once more than the trim threshold is free. Either way the next buffer of that size is
fresh memory, and the kernel zero-fills it page by page on first touch: a 4 MB buffer is about
1000 page faults, 1 to 6 ms on the 2-core machine, which was most of fusion's encode time
(measured by ``navpatch.bench_fusion``: encode 5.9 ms median per tick with glibc's defaults,
0.8 ms with this policy; the copy itself is 0.3 ms).

``retain_freed_memory`` fixes both thresholds (``mallopt``; setting them also turns off glibc's
dynamic adjustment), so buffers up to ``MMAP_THRESHOLD_BYTES`` come from the heap and up to
``TRIM_THRESHOLD_BYTES`` of freed heap is kept for reuse. The cost is resident memory: a process
keeps what it freed, bounded by its own peak. It is what ``GLIBC_TUNABLES=glibc.malloc.
mmap_threshold=...:glibc.malloc.trim_threshold=...`` does at exec time, applied from inside the
process so that every way of starting a service (``navpatch up``, ``python -m``, a container)
gets it. On a C library other than glibc it does nothing and says so.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import platform

log = logging.getLogger(__name__)

MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024
"""Buffers below this come from the heap, not their own mmap (a 4000 x 4000 costmap is 16 MB)."""
TRIM_THRESHOLD_BYTES = 256 * 1024 * 1024
"""Freed heap kept for reuse before any is given back to the kernel."""

# glibc's <malloc.h> parameter numbers
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3


def retain_freed_memory(
    mmap_threshold: int = MMAP_THRESHOLD_BYTES, trim_threshold: int = TRIM_THRESHOLD_BYTES
) -> bool:
    """Apply the policy to this process; True when glibc took both settings."""
    if platform.libc_ver()[0] != "glibc":
        log.info("allocator policy not applied: the C library is not glibc")
        return False
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    ok = bool(libc.mallopt(_M_MMAP_THRESHOLD, mmap_threshold))
    ok &= bool(libc.mallopt(_M_TRIM_THRESHOLD, trim_threshold))
    if not ok:
        log.warning("allocator policy not applied: mallopt refused it")
    return ok
