"""Work functions for the executor tests (importable by spawned and Dask worker processes)."""

from __future__ import annotations

import os
from typing import Any

from sim.runs import RunSpec


def square_or_die(spec: RunSpec) -> tuple[int, Any]:
    """Seed 1 kills its worker process outright (as a native crash or the OOM killer would)."""
    if spec.seed == 1:
        os._exit(3)
    return spec.index, {"seed": spec.seed, "value": spec.seed**2, "pid": os.getpid()}


def square_or_raise(spec: RunSpec) -> tuple[int, Any]:
    """Seed 1 raises inside the task (a bug that escaped run_one_safely)."""
    if spec.seed == 1:
        raise RuntimeError("boom in seed 1")
    return spec.index, {"seed": spec.seed, "value": spec.seed**2}


def malloc_tuned(spec: RunSpec) -> tuple[int, Any]:
    """Whether the task ran after ``tune_malloc`` in its worker process."""
    from sim import worker_memory

    return spec.index, {"tuned": worker_memory._tuned, "pid": os.getpid()}
