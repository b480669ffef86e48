"""``mua-nbv experiment``: run one of the paper's experiments in pybullet and write its report folder.

A thin wrapper over ``sim.runner`` (in-process ports, no Zenoh).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "run a paper experiment preset in pybullet (results.json, plots, table.md, PLY)"


def description() -> str:
    """The help text, with the presets and methods read from their registries."""
    from sim.experiments import METHOD_NAMES
    from sim.presets import PRESETS

    return (
        "Run an experiment preset over seeds and methods (local processes or a Dask cluster) and write "
        "results.json, completeness.png, table.md, PLY reconstructions and the effective config.toml "
        f"into --out. Presets: {', '.join(PRESETS)}. Methods: {', '.join(METHOD_NAMES)}. "
        "Example: mua-nbv experiment --preset smoke --out reports/smoke"
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", required=True, help="experiment preset name (see above)")
    p.add_argument(
        "--seeds",
        type=int,
        default=None,
        help="seeds per setting and method (default: %(default)s = the preset's)",
    )
    p.add_argument("--iterations", type=int, default=None, help="planning iterations per episode")
    p.add_argument(
        "--object", default=None, help="target: bunny, duck, teddy, random_urdfs/NNN or a .obj/.urdf path"
    )
    p.add_argument(
        "--trajectory",
        default=None,
        help="cv_random, circle, figure8, line, wiggle or s_curve (default: %(default)s = the preset's)",
    )
    p.add_argument(
        "--methods", default=None, help="comma-separated methods (default: %(default)s = the preset's)"
    )
    p.add_argument(
        "--out", type=Path, default=None, help="report folder (default: %(default)s = reports/<preset>)"
    )
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        help="TOML file overriding the preset's base config; an [experiment] table (methods, seeds, "
        "settings = [{label, overrides}]) replaces the preset's grid",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="worker processes, local pool or dask LocalCluster (default: 2; 1 with local: this process)",
    )
    p.add_argument(
        "--executor",
        choices=("local", "dask"),
        default=None,
        help="where episodes run: local process pool (default) or a Dask cluster",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        help="dask: address of an existing scheduler (tcp://HOST:8786); none: a LocalCluster here",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    from bridge.cli.launcher import SERVICE_TABLES, load_tables
    from sim.runner import ExperimentRequest, run_preset

    tables = {k: v for k, v in load_tables(args.config).items() if k not in SERVICE_TABLES}
    methods = [m.strip() for m in args.methods.split(",") if m.strip()] if args.methods else None
    request = ExperimentRequest(
        preset=args.preset,
        tables=tables,
        seeds=args.seeds,
        iterations=args.iterations,
        target=args.object,
        trajectory=args.trajectory,
        methods=methods,
        out=args.out,
        workers=args.workers,
        executor=args.executor,
        scheduler=args.scheduler,
        progress=not args.no_progress,
    )
    outcome = run_preset(request, announce=lambda line: print(line, file=sys.stderr))
    print(outcome.table_path.read_text())
    if outcome.failures:
        print(
            f"mua-nbv experiment: {len(outcome.failures)} of {outcome.runs} runs failed (see results.json)",
            file=sys.stderr,
        )
        return 1
    return 0
