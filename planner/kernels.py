"""Compiled (numba) versions of the planner's two loop-bound kernels, with the numpy code as fallback.

* Khachiyan's MVEE iterations: the batched numpy loop spends its time in ~25 small array calls per
  iteration (~150 iterations per plan); one compiled loop per cluster does the same arithmetic.
* The projected, image-clipped area of every (view, ellipsoid) pair: ~60 whole-array temporaries per
  pair in numpy; one pass per pair compiled.

Both follow the numpy code operation by operation (no fastmath), so they agree with it to rounding
(tested). numba is imported on first use only (the kernels live in ``planner._numba_kernels``);
``MUA_NBV_NUMBA=0`` in the environment, or numba missing, selects the numpy code. Compiled code is
cached on disk (``cache=True``) in ``cache_dir()``: ``NUMBA_CACHE_DIR`` when set, else
``$XDG_CACHE_HOME/mua-nbv/numba`` (``~/.cache/mua-nbv/numba``), a folder the user can write even when
the package itself is installed read-only. The first process ever compiles (about 5 s on the 2-core
machine, more under load); ``mua-nbv warmup`` (run by ``make setup`` and the Docker image) does it
ahead of time, and the planner service does it before it declares itself alive, so no first plan
waits for the compiler. Later processes import numba and load the cache (about 0.35 s).
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Callable
from pathlib import Path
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


def cache_dir() -> Path:
    """Where compiled kernels are cached: ``NUMBA_CACHE_DIR``, else the user's cache folder."""
    explicit = os.environ.get("NUMBA_CACHE_DIR")
    if explicit:
        return Path(explicit).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path("~/.cache").expanduser())
    return Path(base) / "mua-nbv" / "numba"


def _build() -> dict[str, Callable[..., Any]]:
    # numba reads NUMBA_CACHE_DIR once, when it is first imported: set it before that
    os.environ["NUMBA_CACHE_DIR"] = str(cache_dir())
    if "numba" in sys.modules:
        log.debug("numba was imported before the planner kernels: its own cache dir applies")
    from planner import _numba_kernels as nk  # imports numba

    return {
        "khachiyan": nk.khachiyan,
        "project_pairs": nk.project_pairs,
        "inv4": nk.inv4,
        "rank_weights": nk.rank_weights,
    }
