"""``mua-nbv planner``: the planner service (depth frames + beliefs in, plan queries answered)."""

from __future__ import annotations

import argparse

HELP = "run the planner service (voxel map per robot, answers plan queries over Zenoh)"
DESCRIPTION = (
    "Subscribes to depth frames (robot/*/depth) and beliefs (target/*/belief), keeps one object-centric "
    "map per robot id, and answers plan queries (robot/*/plan). When the estimator is lost it answers "
    "degraded plans from the last belief. A --config TOML file may hold [map], [planner] and "
    "[planner_node] tables (other tables are ignored, so one file can configure every service)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from bridge.nodes.session import add_zenoh_arguments

    parser.add_argument("--config", metavar="FILE.toml", default=None, help="TOML config file")
    parser.add_argument("--node-id", default="p0", help="id of this planner (liveliness and status keys)")
    parser.add_argument(
        "--target-id",
        default=None,
        help="fixed target id for every robot (default: the target id equals the robot id)",
    )
    parser.add_argument(
        "--policy", default=None, help="default policy: mc, mean, nonpredictive, tracking, random"
    )
    add_zenoh_arguments(parser)


def load_system_tables(path: str | None):  # type: ignore[no-untyped-def]
    """``(SystemConfig, raw tables)`` of a shared TOML file: the tables the simulator knows are read
    strictly (so planner and simulator agree on map, planner and camera); others are returned as is."""
    import dataclasses

    from sim.config import load_toml
    from sim.settings import SystemConfig, system_config_from_mapping

    data = load_toml(path) if path else {}
    known = {f.name for f in dataclasses.fields(SystemConfig)}
    return system_config_from_mapping({k: v for k, v in data.items() if k in known}), data


def load_planner_configs(path: str | None, target_id: str | None = None, policy: str | None = None):  # type: ignore[no-untyped-def]
    """``(MapConfig, PlannerConfig, PlannerNodeConfig)`` from the optional TOML file and flags."""
    import dataclasses

    from bridge.nodes.planner import PlannerNodeConfig
    from sim.config import from_mapping

    system, data = load_system_tables(path)
    planner_cfg = system.planner
    node_cfg = from_mapping(PlannerNodeConfig, data.get("planner_node", {}), "planner_node")
    if target_id is not None:
        node_cfg = dataclasses.replace(node_cfg, target_id=target_id)
    if policy is not None:
        planner_cfg = dataclasses.replace(planner_cfg, policy=policy)
    return system.map, planner_cfg, node_cfg


def run(args: argparse.Namespace) -> int:
    import logging
    import sys

    from bridge.errors import BridgeError
    from bridge.nodes.planner import PlannerNode
    from bridge.nodes.session import settings_from_args
    from bridge.tools.procs import stop_on_signals

    try:
        settings = settings_from_args(args)
        map_cfg, planner_cfg, node_cfg = load_planner_configs(args.config, args.target_id, args.policy)
        node = PlannerNode(settings, map_cfg, planner_cfg, node_cfg, node_id=args.node_id)
    except (BridgeError, ValueError, OSError) as exc:  # config and settings errors are all ValueErrors
        print(f"mua-nbv planner: {exc}", file=sys.stderr)
        return 2
    print(
        f"planner {args.node_id}: listen={list(settings.listen)} connect={list(settings.connect)} "
        f"prefix={settings.prefix} policy={planner_cfg.policy.value}",
        file=sys.stderr,
        flush=True,
    )
    with stop_on_signals() as stop:
        logging.getLogger(__name__).info("planner %s starting", args.node_id)
        node.run(stop)
    return 0
