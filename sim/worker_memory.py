"""glibc malloc settings for episodes run inside Dask workers.

A Dask nanny starts each worker with ``MALLOC_TRIM_THRESHOLD_=65536`` (so that idle workers hand memory
back to the OS). Setting any malloc threshold turns off glibc's dynamic mmap threshold, so every numpy
temporary above 128 KiB is a fresh ``mmap`` whose pages fault in zeroed on first touch and are
returned on free. An episode allocates such temporaries all the time (fusion over the voxel grid,
scoring of candidates x samples x ellipsoids): measured here, its CPU time inside a worker was 1.3-1.6x
the same episode's in a plain spawned process, and a plain process given the same variable was as
slow. ``tune_malloc`` sets the thresholds the dynamic rule grows to by itself in a long-running
process (mmap above 32 MiB only, trim above 64 MiB), which gave the plain process's CPU time back.
"""

from __future__ import annotations

import ctypes
import logging
from collections.abc import Callable
from typing import TypeVar

log = logging.getLogger(__name__)

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024  # glibc's largest dynamic mmap threshold on 64-bit Linux
TRIM_THRESHOLD_BYTES = 2 * MMAP_THRESHOLD_BYTES  # what the dynamic rule sets beside it

_tuned: bool | None = None
T = TypeVar("T")
R = TypeVar("R")


def tune_malloc() -> bool:
    """Set the thresholds once per process; False (and nothing changed) where libc has no ``mallopt``."""
    global _tuned
    if _tuned is None:
        try:
            mallopt = ctypes.CDLL("libc.so.6").mallopt
            _tuned = bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
                mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
            )
        except (OSError, AttributeError):  # not glibc (musl, macOS): leave the allocator alone
            _tuned = False
        log.debug("malloc thresholds tuned: %s", _tuned)
    return _tuned


def with_tuned_malloc(fn: Callable[[T], R], arg: T) -> R:
    """``fn(arg)`` after ``tune_malloc()``: the Dask task wrapper (module level, so workers import it)."""
    tune_malloc()
    return fn(arg)
