"""``mua-nbv planner``: the planner service (depth frames + beliefs in, plan queries answered)."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from bridge.nodes.planner_state import PlannerNodeConfig
    from mapping import MapConfig
    from mapping.registration import RegistrationConfig
    from planner import PlannerConfig

HELP = "run the planner service (voxel map per robot, answers plan queries over Zenoh)"
DESCRIPTION = (
    "Subscribes to depth frames (robot/*/depth) and beliefs (target/*/belief), keeps one object-centric "
    "map per robot id, and answers plan queries (robot/*/plan). When the estimator is lost it answers "
    "degraded plans from the last belief. A --config TOML file may hold [map], [planner], [camera] and "
    "[planner_node] tables (the other services' tables are ignored, so one file can configure every "
    "service; an unknown table is an error)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from bridge.net.session import add_zenoh_arguments
    from bridge.viewer import add_viewer_argument
    from planner import policy_names

    parser.add_argument("--config", metavar="FILE.toml", default=None, help="TOML config file")
    parser.add_argument("--node-id", default="p0", help="id of this planner (liveliness and status keys)")
    parser.add_argument(
        "--target-id",
        default=None,
        help="fixed target id for every robot (default: the target id equals the robot id)",
    )
    parser.add_argument(
        "--policy", default=None, choices=policy_names(), help="default policy (default: [planner] policy)"
    )
    parser.add_argument(
        "--pose-wait",
        type=float,
        default=None,
        metavar="SECONDS",
        help="how long a target waits for the estimator to confirm a published registration "
        "(default: [planner_node] pose_wait_s, 1 s)",
    )
    parser.add_argument(
        "--state-dir",
        default=None,
        metavar="DIR",
        help="checkpoint each robot's map in DIR and restore it at start (default: [planner_node] "
        "state_dir, off)",
    )
    add_viewer_argument(parser)
    add_zenoh_arguments(parser)


def planner_configs(
    data: dict[str, Any], path: str | Path | None = None
) -> tuple[MapConfig, PlannerConfig, PlannerNodeConfig]:
    """``(MapConfig, PlannerConfig, PlannerNodeConfig)`` from the tables of a shared config file.

    Built from the cores' dataclasses alone (no simulator). The camera is one: a ``[planner]`` table
    without its own camera follows ``[camera]``, as the simulator's config does, so the planner renders
    candidates with the camera that took the frames; two different cameras are an error.
    """
    from bridge.cli.launcher import table
    from bridge.nodes.planner_state import PlannerNodeConfig
    from mapping import MapConfig
    from mapping.camera import Camera
    from mua_config import ConfigFileError, from_mapping
    from planner import PlannerConfig

    where = f"{path}: " if path else ""
    camera = from_mapping(Camera, table(data, "camera", path), f"{where}camera")
    map_cfg = from_mapping(MapConfig, table(data, "map", path), f"{where}map")
    planner_cfg = from_mapping(PlannerConfig, table(data, "planner", path), f"{where}planner")
    if planner_cfg.camera != camera:
        if planner_cfg.camera != Camera():
            raise ConfigFileError(
                f"{where}planner.camera differs from camera: set the camera once, in [camera]"
            )
        planner_cfg = dataclasses.replace(planner_cfg, camera=camera)
    node_cfg = from_mapping(PlannerNodeConfig, table(data, "planner_node", path), f"{where}planner_node")
    return map_cfg, planner_cfg, node_cfg


def registration_config(data: dict[str, Any], path: str | Path | None = None) -> RegistrationConfig:
    """The ``[registration]`` table (the simulator's): with ``mode = "on"`` the planner registers each
    frame to its map before fusing it and publishes the accepted poses."""
    from bridge.cli.launcher import table
    from mapping.registration import RegistrationConfig
    from mua_config import from_mapping

    where = f"{path}: " if path else ""
    return from_mapping(RegistrationConfig, table(data, "registration", path), f"{where}registration")


def with_node_flags(node_cfg: PlannerNodeConfig, args: argparse.Namespace) -> PlannerNodeConfig:
    """``[planner_node]`` with the flags that override it (``--target-id``, ``--pose-wait``)."""
    if args.target_id is not None:
        node_cfg = dataclasses.replace(node_cfg, target_id=args.target_id)
    if args.pose_wait is not None:
        node_cfg = dataclasses.replace(node_cfg, pose_wait_s=args.pose_wait)
    if getattr(args, "state_dir", None) is not None:
        node_cfg = dataclasses.replace(node_cfg, state_dir=args.state_dir)
    return node_cfg


def run(args: argparse.Namespace) -> int:
    import logging
    import sys

    from bridge.cli.launcher import load_tables, stop_on_signals
    from bridge.net.session import settings_from_args
    from bridge.nodes.plan_outputs import PlanOutputs
    from bridge.nodes.planner import PlannerNode
    from bridge.viewer import ViewerSpec, make_viewer
    from bridge.wire.ros_keys import ros_config

    viewer_spec = ViewerSpec.parse(args.viewer)  # a missing viewer extra stops here, before any work
    settings = settings_from_args(args)
    data = load_tables(args.config)
    map_cfg, planner_cfg, node_cfg = planner_configs(data, args.config)
    node_cfg = with_node_flags(node_cfg, args)
    if args.policy is not None:
        planner_cfg = dataclasses.replace(planner_cfg, policy=args.policy)
    registration = registration_config(data, args.config)
    viewer = make_viewer(viewer_spec, recording_id=args.viewer_recording)
    outputs = PlanOutputs(settings.keys, ros_config(data, args.config), viewer, args.node_id)
    node = PlannerNode(
        settings, map_cfg, planner_cfg, node_cfg, args.node_id, registration=registration, outputs=outputs
    )
    print(
        f"planner {args.node_id}: listen={list(settings.listen)} connect={list(settings.connect)} "
        f"prefix={settings.prefix} policy={planner_cfg.policy.value} "
        f"registration={registration.mode}",
        file=sys.stderr,
        flush=True,
    )
    # compiled before the session opens (so before the ready file and the liveliness token): a first
    # plan never waits for numba, whose cold compile can outlast the client's plan timeout
    from planner.warmup import warmup

    warmup()
    with stop_on_signals() as stop:
        logging.getLogger(__name__).info("planner %s starting", args.node_id)
        try:
            node.run(stop)
        finally:
            viewer.close()
    return 0
