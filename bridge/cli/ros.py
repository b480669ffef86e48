"""``mua-nbv ros``: the gateway between our keys and a ROS 2 graph (zenoh-bridge-ros2dds or rmw_zenoh)."""

from __future__ import annotations

import argparse
from typing import Any

HELP = "join a ROS 2 graph natively (--rmw dds) or translate keys for zenoh-bridge-ros2dds / rmw_zenoh"
DESCRIPTION = (
    "--rmw dds: a native rclpy node on the ROS 2 graph (needs pip install 'mua-nbv[ros]'): PointStamped "
    "positions and depth triples in, Odometry beliefs, views, goals, the map and plan markers out, the plan "
    "as the nav_msgs/srv/GetPlan service /<prefix>/v1/robot/<id>/plan; settings are the [ros] table, each "
    "also a ROS parameter (--ros-args -p plan_timeout_s:=5.0, always last). Without --rmw: "
    "Reads the [ros] table of --config (mode = ros2dds | rmw_zenoh, domain_id, namespace, distro). "
    "In: ROS 2 PointStamped positions (rmw_zenoh keys) and depth as Image + CameraInfo + camera "
    "PoseStamped on <prefix>/v1/robot/<id>/depth/{image,camera_info,camera_pose}, joined into our depth "
    "frames. Out: the estimator's Odometry on rmw_zenoh's key with its attachment. Connect it where both "
    "sides reach it (e.g. to rmw_zenoh's router, with the services connected there too)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from bridge.net.session import add_zenoh_arguments

    parser.add_argument(
        "--config",
        metavar="FILE.toml",
        default=None,
        help="TOML config with a [ros] table ([map], [planner]: the proxy markers)",
    )
    parser.add_argument(
        "--ros-mode", choices=("ros2dds", "rmw_zenoh"), default=None, help="overrides [ros] mode"
    )
    parser.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help="rmw_zenoh: the ROS domain (default: [ros] domain_id, else $ROS_DOMAIN_ID, else 0)",
    )
    parser.add_argument("--node-id", default="ros0", help="id of this gateway (its publisher GIDs)")
    parser.add_argument(
        "--wait-connect",
        type=float,
        default=10.0,
        metavar="S",
        help="with --connect: exit 1 if no zenoh peer or router is reached within S (s)",
    )
    parser.add_argument(
        "--rmw",
        choices=("dds",),
        default=None,
        help="dds: the native ROS 2 node (rclpy; RMW_IMPLEMENTATION picks the middleware, default Fast DDS)",
    )
    parser.add_argument(
        "--ros-args",
        dest="ros_args",
        nargs=argparse.REMAINDER,
        default=None,
        help="the rest is ROS's own (-p name:=value, -r from:=to); only with --rmw dds",
    )
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import logging
    import sys

    from bridge.cli.launcher import load_tables, stop_on_signals
    from bridge.net.session import open_session, settings_from_args
    from bridge.tools.ros_gateway import RosGateway
    from bridge.wire.ros_keys import ros_config
    from mua_config import ConfigFileError

    settings = settings_from_args(args)
    ros = ros_config(load_tables(args.config), args.config)
    if args.rmw == "dds":
        return _run_native(args, settings, ros)
    if args.ros_mode is not None:
        ros = dataclasses.replace(ros, mode=args.ros_mode)
    if args.domain_id is not None:
        try:
            ros = dataclasses.replace(ros, domain_id=args.domain_id)
        except ValueError as exc:
            raise ConfigFileError(f"--domain-id: {exc}") from None
    if ros.mode == "off":
        raise ConfigFileError("ros: mode is off; give --ros-mode ros2dds|rmw_zenoh or [ros] mode in --config")
    print(
        f"ros gateway {args.node_id}: mode={ros.mode} prefix={settings.prefix}", file=sys.stderr, flush=True
    )
    with stop_on_signals() as stop, open_session(settings) as session:
        code = _unreached(session, settings, args, stop, "is the router or bridge running?")
        if code is not None:
            return code
        gateway = RosGateway(session, settings.keys, ros, args.node_id)
        gateway.run(stop)
    logging.getLogger(__name__).info("ros gateway stopped: %s", dict(gateway.counters))
    return 0


def _run_native(args: argparse.Namespace, settings: Any, ros: Any) -> int:
    import logging
    import sys

    from bridge.cli.launcher import stop_on_signals
    from bridge.net.session import open_session
    from bridge.ros import load_rclpy

    load_rclpy()  # the missing extra is one line before any session opens
    from bridge.cli.launcher import load_tables
    from bridge.cli.planner import planner_configs
    from bridge.ros.node import NativeRosNode
    from bridge.ros.plan_view import PlanView

    # the proxy markers are fitted with the planner's settings: the [map] and [planner] tables, if any
    map_cfg, planner_cfg, _ = planner_configs(load_tables(args.config), args.config)
    view = PlanView(planner_cfg, map_cfg.resolution)

    ros_args = ["--ros-args", *args.ros_args] if args.ros_args else []
    print(f"ros node {args.node_id}: rmw=dds prefix={settings.prefix}", file=sys.stderr, flush=True)
    with stop_on_signals() as stop, open_session(settings) as session:
        code = _unreached(session, settings, args, stop, "are the estimator and planner running?")
        if code is not None:
            return code
        node = NativeRosNode(session, settings.keys, ros, args.node_id, ros_args, view=view)
        node.run(stop)
    logging.getLogger(__name__).info("ros node stopped: %s", dict(node.counters))
    return 0


def _unreached(session: Any, settings: Any, args: argparse.Namespace, stop: Any, hint: str) -> int | None:
    """The exit code when ``--connect`` reached nobody in ``--wait-connect`` s (0 if stopped), else None."""
    import sys

    from bridge.tools.reach import wait_connected

    if not settings.connect or wait_connected(session, args.wait_connect, stop):
        return None
    if stop.is_set():
        return 0
    print(
        f"mua-nbv ros: reached nobody at {list(settings.connect)} in {args.wait_connect:g} s "
        f"({hint} -v shows zenoh's reason)",
        file=sys.stderr,
    )
    return 1
