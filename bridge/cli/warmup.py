"""``mua-nbv warmup``: compile the planner's kernels into the user's cache before the first plan."""

from __future__ import annotations

import argparse

HELP = "compile the planner's numba kernels ahead of time (make setup and the Docker image run it)"
DESCRIPTION = (
    "Plans once on a synthetic scene so that numba compiles every planner kernel into its cache "
    "(NUMBA_CACHE_DIR, else $XDG_CACHE_HOME/mua-nbv/numba, i.e. ~/.cache/mua-nbv/numba), which works "
    "for a read-only install. Without it the first process compiles (about 5 s, more under load); the "
    "planner service also warms up before it declares itself alive. Example: mua-nbv warmup"
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    del parser  # no flags: the cache folder is chosen by the environment


def run(args: argparse.Namespace) -> int:
    from planner import kernels
    from planner.warmup import warmup

    wall_s = warmup()
    if not kernels.enabled():
        print("mua-nbv warmup: numba unavailable or disabled (MUA_NBV_NUMBA=0): the numpy code runs")
        return 0
    print(f"mua-nbv warmup: planner kernels ready in {wall_s:.2f} s, cached in {kernels.cache_dir()}")
    return 0
