"""``mua-nbv experiment``: run one of the paper's experiments in pybullet and write its report folder.

A thin wrapper over ``sim.experiments`` and ``sim.report`` (in-process ports, no Zenoh).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

HELP = "run a paper experiment preset in pybullet (results.json, plots, table.md, PLY)"
DESCRIPTION = (
    "Run an experiment preset over seeds and methods with spawned worker processes and write "
    "results.json, completeness.png, table.md, PLY reconstructions and the effective config.toml into "
    "--out. Presets: paper-process-noise, paper-speed, paper-mc-ablation, paper-candidate-geometry, "
    "paper-measurement-noise, smoke. Methods: mc, mc10/mc20/mc40, mean, nonpredictive, tracking, random. "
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
    p.add_argument("--workers", type=int, default=2, help="worker processes (1: run in this process)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


#: Tables of a shared config file that belong to the services, not to the experiment (ignored here;
#: any other unknown table is still an error naming the key).
SERVICE_TABLES = ("planner_node", "zenoh")


def run(args: argparse.Namespace) -> int:
    from sim.config import ConfigFileError, load_toml
    from sim.errors import SimError
    from sim.experiments import PRESETS, FailedRun, base_config, customize, plan_runs, run_experiment
    from sim.meshes import resolve_target
    from sim.report import write_report

    exp = PRESETS.get(args.preset)
    if exp is None:
        print(
            f"mua-nbv experiment: unknown preset {args.preset!r} (known: {', '.join(PRESETS)})",
            file=sys.stderr,
        )
        return 2
    try:
        user = load_toml(args.config) if args.config else {}
        if "experiment" in user:  # a custom grid over the preset (see sim.experiments.customize)
            exp = customize(exp, user.pop("experiment"))
        for table in SERVICE_TABLES:  # one file configures every command: other services' tables
            user.pop(table, None)
        flags: dict[str, dict[str, object]] = {}
        if args.iterations is not None:
            flags.setdefault("episode", {})["iterations"] = args.iterations
        if args.object is not None:
            flags.setdefault("sim", {})["target"] = args.object
        if args.trajectory is not None:
            flags.setdefault("trajectory", {})["kind"] = args.trajectory
        for table, values in flags.items():
            user[table] = {**user.get(table, {}), **values}
        base = base_config(exp, user)
        methods = [m.strip() for m in args.methods.split(",") if m.strip()] if args.methods else None
        runs = plan_runs(exp, base, seeds=args.seeds, methods=methods)
        for target in sorted({str(r.config["sim"]["target"]) for r in runs}):
            resolve_target(target)  # a bad --object is one line now, not a failure in every run
        out = args.out or Path("reports") / exp.name
        print(f"{exp.name}: {len(runs)} runs on {args.workers} worker(s) -> {out}", file=sys.stderr)
        outcomes = run_experiment(runs, workers=args.workers, progress=not args.no_progress)
        failures = [r for r in outcomes if isinstance(r, FailedRun)]
        results = [r for r in outcomes if not isinstance(r, FailedRun)]
        write_report(
            out,
            results,
            base,
            experiment={
                **exp.describe(),
                "seeds": len({r.seed for r in runs}),
                "methods": list(methods or exp.methods),
            },
            failures=failures,
        )
    except (ConfigFileError, SimError, ValueError) as exc:
        print(f"mua-nbv experiment: {exc}", file=sys.stderr)
        return 2
    print((out / "table.md").read_text())
    if failures:
        print(
            f"mua-nbv experiment: {len(failures)} of {len(runs)} runs failed (see results.json)",
            file=sys.stderr,
        )
        return 1
    return 0
