"""``mua-nbv sim``: the pybullet simulator running one episode through the Zenoh services."""

from __future__ import annotations

import argparse

HELP = "run one simulated episode against the estimator and planner services over Zenoh"
DESCRIPTION = (
    "Waits for an estimator and a planner (liveliness), then runs the same episode loop as "
    "`mua-nbv experiment` with the Zenoh ports: measurements to the estimator, depth frames and plan "
    "queries to the planner. Writes the report folder (results.json, plots, PLY) and network.json. "
    "A --config TOML file is read for the [sim], [episode], [trajectory], [measurement], [camera], "
    "[estimator], [map] and [planner] tables (others are ignored)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from bridge.net.session import add_zenoh_arguments
    from bridge.viewer import add_viewer_argument

    parser.add_argument("--config", metavar="FILE.toml", default=None, help="TOML config file")
    parser.add_argument("--seed", type=int, default=0, help="episode seed")
    parser.add_argument("--out", default=None, help="report folder (none: no report written)")
    parser.add_argument("--episode-id", default=None, help="episode id (default: fresh per run)")
    parser.add_argument("--plan-timeout-s", type=float, default=10.0, help="timeout of one plan query (s)")
    parser.add_argument("--plan-retries", type=int, default=3, help="plan query retries after a timeout")
    parser.add_argument(
        "--estimator-timeout-s",
        type=float,
        default=5.0,
        help="how long to wait for the belief of a measurement (s)",
    )
    parser.add_argument(
        "--wait-services-s",
        type=float,
        default=30.0,
        help="how long to wait for the estimator and planner to appear (s)",
    )
    parser.add_argument(
        "--step-period-s",
        type=float,
        default=0.0,
        help="minimum wall time between planning steps (s; 0: as fast as possible)",
    )
    parser.add_argument(
        "--record", metavar="FILE.mcap|DIR", default=None, help="record the session (MCAP; DIR: rosbag2)"
    )
    add_viewer_argument(parser)
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from bridge.cli.launcher import SIM_TABLES, load_tables
    from bridge.errors import BridgeError
    from bridge.net.session import settings_from_args
    from bridge.tools.sim_node import SimNodeOptions, run_sim
    from bridge.viewer import ViewerSpec, make_viewer
    from sim.settings import system_config_from_mapping

    viewer_spec = ViewerSpec.parse(args.viewer)  # a missing viewer extra stops here, before any work
    settings = settings_from_args(args)
    data = load_tables(args.config)
    config = system_config_from_mapping({k: v for k, v in data.items() if k in SIM_TABLES})
    options = SimNodeOptions(
        seed=args.seed,
        episode_id=args.episode_id,
        estimator_timeout_s=args.estimator_timeout_s,
        plan_timeout_s=args.plan_timeout_s,
        plan_retries=args.plan_retries,
        wait_services_s=args.wait_services_s,
        step_period_s=args.step_period_s,
        record_path=args.record,
    )

    def progress(k: int, total: int) -> None:
        print(f"[sim] iteration {k}/{total} done", flush=True)

    print(
        f"[sim] seed {args.seed}: waiting for estimator and planner (connect={list(settings.connect)})",
        flush=True,
    )
    viewer = make_viewer(viewer_spec, recording_id=args.viewer_recording)
    try:
        result, net = run_sim(
            settings, config, options, Path(args.out) if args.out else None, progress, viewer
        )
    except BridgeError as exc:  # the episode started and a service failed it: exit 1, not a usage error
        print(f"[sim] failed: {exc}", file=sys.stderr, flush=True)
        return 1
    finally:
        viewer.close()
    degraded = sum(1 for p in net["plans"] if p["degraded"])
    retried = sum(1 for p in net["plans"] if p["attempts"] > 1)
    print(
        f"[sim] episode {net['episode_id']} done: {len(net['plans'])} plans "
        f"({degraded} degraded, {retried} retried)",
        flush=True,
    )
    curve = " ".join(f"{c:.1f}" for c in result.completeness)
    print(f"[sim] completeness per iteration (%): {curve}", flush=True)
    if args.out:
        print(f"[sim] report written to {args.out}", flush=True)
    return 0
