"""``mua-nbv ros``: the gateway between our keys and a ROS 2 graph (zenoh-bridge-ros2dds or rmw_zenoh)."""

from __future__ import annotations

import argparse

HELP = "translate between the project's keys and ROS 2 topics (zenoh-bridge-ros2dds or rmw_zenoh)"
DESCRIPTION = (
    "Reads the [ros] table of --config (mode = ros2dds | rmw_zenoh, domain_id, namespace, distro). "
    "In: ROS 2 PointStamped positions (rmw_zenoh keys) and depth as Image + CameraInfo + camera "
    "PoseStamped on <prefix>/v1/robot/<id>/depth/{image,camera_info,camera_pose}, joined into our depth "
    "frames. Out: the estimator's Odometry on rmw_zenoh's key with its attachment. Connect it where both "
    "sides reach it (e.g. to rmw_zenoh's router, with the services connected there too)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from bridge.net.session import add_zenoh_arguments

    parser.add_argument("--config", metavar="FILE.toml", default=None, help="TOML config with a [ros] table")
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
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import logging
    import sys

    from bridge.cli.launcher import load_tables, stop_on_signals
    from bridge.net.session import open_session, settings_from_args
    from bridge.tools.reach import wait_connected
    from bridge.tools.ros_gateway import RosGateway
    from bridge.wire.ros_keys import ros_config
    from mua_config import ConfigFileError

    settings = settings_from_args(args)
    ros = ros_config(load_tables(args.config), args.config)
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
        if settings.connect and not wait_connected(session, args.wait_connect, stop):
            if stop.is_set():
                return 0
            print(
                f"mua-nbv ros: reached nobody at {list(settings.connect)} in {args.wait_connect:g} s "
                "(is the router or bridge running? -v shows zenoh's reason)",
                file=sys.stderr,
            )
            return 1
        gateway = RosGateway(session, settings.keys, ros, args.node_id)
        gateway.run(stop)
    logging.getLogger(__name__).info("ros gateway stopped: %s", dict(gateway.counters))
    return 0
