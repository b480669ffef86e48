"""``mua-nbv record --out FILE.mcap``: the project's keys recorded as ROS 2 channels of one MCAP file."""

from __future__ import annotations

import argparse

HELP = "record the project's keys as ROS 2 channels (schemas included) in one MCAP file"
DESCRIPTION = (
    "Subscribes to <prefix>/v1/** and writes positions (PointStamped), beliefs (String JSON) and odometry "
    "(Odometry), depth frames (Image 32FC1 + CameraInfo + camera PoseStamped), chosen views and goals "
    "(PoseStamped), maps (PointCloud2), plan logs (String JSON) and pose measurements when they exist, "
    "each as a ROS 2 topic named after its key, with its ros2msg schema: the file opens in Foxglove and "
    "`ros2 bag`. Stops on Ctrl-C or after --duration-s. `mua-nbv replay FILE.mcap` puts the inputs back. "
    "Zenoh peers do not forward for each other: connect to every participant whose data you want "
    "(or record inside the simulator with `mua-nbv sim --record`)."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from bridge.net.session import add_zenoh_arguments

    parser.add_argument(
        "--out", required=True, metavar="FILE.mcap|DIR",
        help="FILE.mcap: one MCAP file; any other path: a new rosbag2 directory (metadata.yaml + .mcap)",
    )
    parser.add_argument(
        "--duration-s", type=float, default=None, help="stop after this long (s; default: at Ctrl-C)"
    )
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    import sys

    from bridge.cli.launcher import stop_on_signals
    from bridge.net.session import open_session, settings_from_args
    from bridge.tools.record import record

    settings = settings_from_args(args)
    with stop_on_signals() as stop, open_session(settings) as session:
        print(f"record: {settings.keys.root}/** -> {args.out} (Ctrl-C stops)", file=sys.stderr, flush=True)
        stats = record(session, settings.keys, args.out, stop, duration_s=args.duration_s)
    total = sum(stats.written.values())
    print(
        f"record: wrote {total} messages on {len(stats.written)} channels to {args.out}; "
        f"skipped {sum(stats.skipped.values())} {dict(stats.skipped) or ''}",
        file=sys.stderr,
    )
    return 0
