"""Compiled (numba) versions of the planner's two loop-bound kernels, with the numpy code as fallback.

* Khachiyan's MVEE iterations: the batched numpy loop spends its time in ~25 small array calls per
  iteration (~150 iterations per plan); one compiled loop per cluster does the same arithmetic.
* The projected, image-clipped area of every (view, ellipsoid) pair: ~60 whole-array temporaries per
  pair in numpy; one pass per pair compiled.

Both follow the numpy code operation by operation (no fastmath), so they agree with it to rounding
(tested). numba is imported on first use only (the kernels live in ``planner._numba_kernels``);
``MUA_NBV_NUMBA=0`` in the environment, or numba missing, selects the numpy code. Compiled code is
cached on disk next to that module (``cache=True``): the first process ever compiles (about 5 s on
the 2-core machine), later ones import numba and load the cache (about 0.35 s).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)

_KERNELS: dict[str, Callable[..., Any]] | None = None
_TRIED = False


def enabled() -> bool:
    """True when the compiled kernels are available (numba importable and not disabled)."""
    return get() is not None


def get() -> dict[str, Callable[..., Any]] | None:
    """The compiled kernels by name, or None (numpy fallback)."""
    global _KERNELS, _TRIED
    if not _TRIED:
        _TRIED = True
        if os.environ.get("MUA_NBV_NUMBA", "1") != "0":
            try:
                _KERNELS = _build()
            except ImportError as exc:
                log.info("numba unavailable (%s): planner kernels run in numpy", exc)
    return _KERNELS


def _build() -> dict[str, Callable[..., Any]]:
    from planner import _numba_kernels as nk  # imports numba

    return {
        "khachiyan": nk.khachiyan,
        "project_pairs": nk.project_pairs,
        "inv4": nk.inv4,
        "rank_weights": nk.rank_weights,
    }
