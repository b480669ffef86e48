"""The compiled (numba) free-space carve of ``mapping.fusion``, with the numpy code as fallback.

Projecting every voxel centre in numpy costs about ten whole-grid float32 temporaries per frame (the
same at every image size); one compiled pass over the grid does the same float32 operations in the
same order (no fastmath), skips lines of voxels wholly behind the camera, and never builds the
temporaries. ``MUA_NBV_NUMBA=0`` in the environment, or numba missing, selects the numpy code.
Compiled code is cached on disk in the same folder as the planner's kernels (``NUMBA_CACHE_DIR``, else
``$XDG_CACHE_HOME/mua-nbv/numba``).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)

_KERNELS: dict[str, Callable[..., Any]] | None = None
_TRIED = False


def _cache_dir() -> Path:
    explicit = os.environ.get("NUMBA_CACHE_DIR")
    if explicit:
        return Path(explicit).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path("~/.cache").expanduser())
    return Path(base) / "mua-nbv" / "numba"


def get() -> dict[str, Callable[..., Any]] | None:
    """The compiled kernels by name (``carve``, ``sampled_hits``, ``pooled_table``), or None (numpy)."""
    global _KERNELS, _TRIED
    if not _TRIED:
        _TRIED = True
        if os.environ.get("MUA_NBV_NUMBA", "1") != "0":
            os.environ.setdefault("NUMBA_CACHE_DIR", str(_cache_dir()))  # read once, at numba's import
            try:
                from mapping import _fusion_kernels as fk
            except ImportError as exc:
                log.info("numba unavailable (%s): fusion carves in numpy", exc)
            else:
                _KERNELS = {
                    "carve": fk.carve,
                    "sampled_hits": fk.sampled_hits,
                    "pooled_table": fk.pooled_table,
                    "returns": fk.returns,
                }
    return _KERNELS
