"""``mua-nbv experiment``: run one of the paper's experiments in pybullet and write its report folder.

A thin wrapper over ``sim.runner`` (in-process ports, no Zenoh). ``--power RESULTS.json`` instead
prints the seeds each pre-stated comparison needs, from a pilot's paired differences (``sim.power``).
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
        "Example: mua-nbv experiment --preset smoke --out reports/smoke. "
        "With --power RESULTS.json (no --preset): the seeds a paired t test needs per comparison "
        "(mc40 vs nonpredictive, tracking, mean) from that pilot, e.g. mua-nbv experiment --power "
        "results/paper-process-noise/results.json --delta 2,3 --power-seeds 40"
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--preset", default=None, help="experiment preset name (see above); required unless --power"
    )
    p.add_argument(
        "--seeds",
        type=int,
        default=None,
        help="seeds per setting and method (default: the preset's)",
    )
    p.add_argument("--iterations", type=int, default=None, help="planning iterations per episode")
    p.add_argument(
        "--object", default=None, help="target: bunny, duck, teddy, random_urdfs/NNN or a .obj/.urdf path"
    )
    p.add_argument(
        "--trajectory",
        default=None,
        help="a trajectory kind (cv_random, circle, figure8, line, wiggle, s_curve, bounce, stop_and_go, "
        "forward_backward, curved_bounce) or a recorded track PATH.csv with rows t,x,y[,yaw] (header "
        "optional; t in s, x y in m, yaw in rad; see docs/experiments.md) (default: the preset's)",
    )
    p.add_argument(
        "--methods", default=None, help="comma-separated methods (default: the preset's)"
    )
    p.add_argument(
        "--out", type=Path, default=None, help="report folder (default: reports/<preset>)"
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
    _add_power_arguments(p)


def _add_power_arguments(p: argparse.ArgumentParser) -> None:
    """The power analysis's flags (``--power``: seed counts from a pilot's results)."""
    g = p.add_argument_group("power (seed counts from a pilot; runs nothing)")
    g.add_argument(
        "--power",
        type=Path,
        action="append",
        default=None,
        metavar="RESULTS_JSON",
        help="a pilot's results.json (repeat for several): print per setting and comparison the SD of the "
        "paired differences and the seeds needed",
    )
    g.add_argument(
        "--endpoint",
        action="append",
        default=None,
        help="run field to compare (a number, or a per-iteration curve: its mean over iterations 1..K); "
        "repeatable (default: mean_completeness = area under the completeness curve, plus every "
        "per-iteration F-score curve the runs have)",
    )
    g.add_argument("--delta", default="2,3", help="detectable differences in points (default: %(default)s)")
    g.add_argument(
        "--power-seeds",
        type=int,
        default=30,
        help="seeds for the 95 %% half-width column (default: %(default)s)",
    )
    g.add_argument("--alpha", type=float, default=0.05, help="two-sided level (default: %(default)s)")
    g.add_argument("--target-power", type=float, default=0.8, help="power (default: %(default)s)")


def run_power(args: argparse.Namespace) -> int:
    """Print the power tables of every ``--power`` pilot."""
    import json

    from sim.errors import SimConfigError
    from sim.power import default_endpoints, markdown, power_rows

    try:
        deltas = [float(x) for x in args.delta.split(",") if x.strip()]
    except ValueError:
        raise SimConfigError(f"--delta: expected comma-separated numbers, got {args.delta!r}") from None
    if not deltas or any(not d > 0 for d in deltas) or args.power_seeds < 2:
        raise SimConfigError("--delta must be positive numbers and --power-seeds >= 2")
    if not (0.0 < args.alpha < 1.0 and args.alpha / 2.0 < args.target_power < 1.0):
        raise SimConfigError(
            f"--alpha must be in (0, 1) and --target-power in (alpha/2, 1), got {args.alpha}, "
            f"{args.target_power}"
        )
    for path in args.power:
        try:
            runs = json.loads(Path(path).read_text())["runs"]
        except (ValueError, KeyError, TypeError):
            raise SimConfigError(f"{path}: not a results.json with runs") from None
        endpoints = args.endpoint or default_endpoints(runs)
        rows = power_rows(runs, endpoints, deltas, args.power_seeds, args.alpha, args.target_power)
        print(f"## {path}\n")
        print(markdown(rows, args.alpha, args.target_power))
    return 0


def run(args: argparse.Namespace) -> int:
    from bridge.cli.launcher import SERVICE_TABLES, load_tables
    from sim.errors import SimConfigError
    from sim.runner import ExperimentRequest, run_preset

    if args.power:
        return run_power(args)
    if args.preset is None:
        raise SimConfigError("--preset is required (or --power RESULTS.json for seed counts)")

    tables = {k: v for k, v in load_tables(args.config).items() if k not in SERVICE_TABLES}
    executor = args.executor or dict(tables.get("experiment") or {}).get("executor")
    if executor == "dask":  # before any run starts, not after the first ones
        from mua_config.extras import require_extra

        require_extra("dask", "executor 'dask'")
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
