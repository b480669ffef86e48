"""``mua-nbv replay FILE.csv``: publish recorded positions over Zenoh like a drone would."""

from __future__ import annotations

import argparse
import math
from typing import Any

HELP = "replay a CSV of positions (t, x, y[, sigma]) like a drone, or a recording (FILE.mcap or rosbag2 DIR)"
DESCRIPTION = (
    "Publish the rows of FILE.csv (columns t, x, y and optionally sigma; an optional header line names "
    "them; '#' starts a comment) on <prefix>/v1/target/<id>/position, as JSON or ROS 2 CDR PointStamped. "
    "Malformed lines are skipped and reported at the end. "
    "Example: mua-nbv replay track.csv --target-id drone1 --rate fast --connect tcp/127.0.0.1:7460. "
    "FILE.mcap (from `mua-nbv record` or `sim --record`): its positions, depth frames and plan queries go "
    "back in log-time order (--rate: realtime, fast or a factor), each plan reply compared with the "
    "recorded choice; exit 1 if any differs."
)


def parse_rate(text: str) -> float | None:
    """``realtime`` -> 1.0, ``fast`` -> None (no pacing), a number -> that speed-up factor."""
    if text == "realtime":
        return 1.0
    if text == "fast":
        return None
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"rate must be realtime, fast or a positive number, got {text!r}"
        ) from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"rate must be a positive number, got {text!r}")
    return value


def add_arguments(p: argparse.ArgumentParser) -> None:
    from bridge.net.session import add_zenoh_arguments

    p.add_argument(
        "file", metavar="FILE.csv|FILE.mcap|DIR", help="rows t, x, y[, sigma] (s, m, m, m), or a recording"
    )
    p.add_argument("--target-id", default="replay", help="target id in the position key")
    p.add_argument(
        "--rate",
        type=parse_rate,
        default=1.0,
        metavar="realtime|fast|X",
        help="pace of the source (realtime), no pacing (fast), or X times the source pace",
    )
    p.add_argument("--cdr", action="store_true", help="publish ROS 2 CDR PointStamped instead of JSON")
    p.add_argument("--frame", default="world", help="frame id put in every measurement")
    p.add_argument(
        "--wait-subscriber",
        type=float,
        default=5.0,
        metavar="S",
        help="wait up to S seconds for a subscriber before publishing",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar (none when not a terminal)")
    p.add_argument(
        "--cache-s",
        type=float,
        default=10.0,
        metavar="S",
        help="keep at least the last S seconds of fixes (1,000 minimum) for an estimator that (re)joins late",
    )
    add_zenoh_arguments(p)


def run(args: argparse.Namespace) -> int:
    import sys

    from bridge.cli.launcher import stop_on_signals
    from bridge.net.session import open_session, settings_from_args
    from bridge.tools.replay import read_rows, replay
    from bridge.wire.keys import check_id

    settings = settings_from_args(args)
    from bridge.tools.record_bag import is_rosbag2

    if str(args.file).endswith(".mcap") or is_rosbag2(args.file):
        return _run_mcap(args, settings)
    check_id(args.target_id, "target id", allow_wildcard=False)
    rows, skipped = read_rows(args.file)
    with stop_on_signals() as stop, open_session(settings) as session:
        stats = replay(
            session,
            settings.keys,
            args.target_id,
            rows,
            rate=args.rate,
            cdr=args.cdr,
            frame=args.frame,
            wait_subscriber_s=args.wait_subscriber,
            stop=stop,
            progress=not args.no_progress and sys.stderr.isatty(),
            cache_s=args.cache_s,
        )
    stats.skipped = skipped
    print(
        f"replay {args.file}: published {stats.published} of {len(rows)} rows to "
        f"{settings.keys.position(args.target_id)} in {stats.wall_s:.2f} s; skipped {len(skipped)} malformed "
        f"line(s){' (stopped early)' if stats.stopped_early else ''}",
        file=sys.stderr,
    )
    for line in stats.estimator_lines():
        print(f"  {line}", file=sys.stderr)
    for s in skipped[:20]:
        print(f"  line {s.line}: {s.reason}", file=sys.stderr)
    if len(skipped) > 20:
        print(f"  ... and {len(skipped) - 20} more", file=sys.stderr)
    nobody = stats.nobody_reason()
    if nobody is not None:
        print(f"mua-nbv replay: reached nobody: {nobody}", file=sys.stderr)
        return 1
    if stats.refused_as_seen():
        return 1
    return 0 if stats.published or not rows else 1


def _run_mcap(args: argparse.Namespace, settings: Any) -> int:
    import sys
    from pathlib import Path

    from bridge.cli.launcher import stop_on_signals
    from bridge.net.session import open_session
    from bridge.tools.replay_mcap import replay_mcap
    from bridge.tools.replay_seen import SeenWatch
    from mua_config import ConfigFileError

    if not Path(args.file).is_file():
        raise ConfigFileError(f"{args.file}: no such file")
    with stop_on_signals() as stop, open_session(settings) as session:
        if args.wait_subscriber > 0:
            from bridge.net.presence import Presence

            for node in ("estimator", "planner"):
                presence = Presence(session, settings.keys, node)
                try:
                    alive = presence.wait_alive(args.wait_subscriber)
                finally:
                    presence.close()
                if not alive:
                    print(
                        f"mua-nbv replay: reached nobody: no {node} alive after {args.wait_subscriber:g} s "
                        f"(connect={list(settings.connect)}; -v shows zenoh's reason)",
                        file=sys.stderr,
                    )
                    return 1
        watch = SeenWatch(session, settings.keys)
        try:
            bar = not args.no_progress and sys.stderr.isatty()
            stats = replay_mcap(session, settings.keys, args.file, rate=args.rate, stop=stop, progress=bar)
            watch.settle()  # the services' status after the replay: what they refused as already seen
            seen = watch.lines()
        finally:
            watch.close()
    same = sum(p.same for p in stats.plans)
    print(
        f"replay {args.file}: {stats.positions} positions, {stats.frames} depth frames, "
        f"{len(stats.plans)} plans "
        f"({same} same as recorded) in {stats.wall_s:.2f} s; {stats.beliefs_missed} beliefs not seen, "
        f"{stats.skipped} messages skipped",
        file=sys.stderr,
    )
    for p in stats.plans:
        if not p.same:
            print(
                f"  robot {p.robot_id} iteration {p.iteration}: "
                f"recorded {p.recorded_index} {p.recorded_pose}, "
                f"replayed {p.replayed_index} {p.replayed_pose} {p.error}",
                file=sys.stderr,
            )
    for line in seen:
        print(f"  {line}", file=sys.stderr)
    return 0 if same == len(stats.plans) else 1
