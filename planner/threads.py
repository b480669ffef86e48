"""Single-threaded BLAS for the planner's hot paths.

Every matrix product here is small (at most a few thousand rows by 9 columns). Multi-threaded
OpenBLAS only adds synchronisation to such products, and on a loaded 2-core machine it made a 3 ms
scoring step take 80 ms (measured). ``single_threaded_blas()`` limits BLAS to one thread for the
duration of a planning call and restores the previous setting afterwards. The library scan behind
it (reading the process's loaded libraries, ~0.1-1 ms) runs once per process, not once per call.
"""

from __future__ import annotations

from contextlib import AbstractContextManager
from typing import Any

from threadpoolctl import ThreadpoolController

_CONTROLLER: ThreadpoolController | None = None


def single_threaded_blas() -> AbstractContextManager[Any]:
    """Context manager: BLAS limited to one thread inside, the previous limits restored on exit."""
    global _CONTROLLER
    if _CONTROLLER is None:
        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api="blas")
