"""``mua-nbv estimator``: the estimator service (one fixed-lag smoother per target id) over Zenoh."""

from __future__ import annotations

import argparse
import logging
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from estimator import SmootherConfig

HELP = "run the estimator service: position measurements in, beliefs and belief/at answers out"
DESCRIPTION = (
    "Subscribe to <prefix>/v1/target/*/position, keep one fixed-lag GP smoother per target, publish the "
    "current + one-step predictive belief and a ROS 2 Odometry mirror after every accepted measurement "
    "(under a backlog, after the last of a target's queued fixes: --coalesce), "
    "and answer <prefix>/v1/target/<id>/belief/at?t=<s>. Smoother settings: defaults, then the [estimator] "
    "table of --config, then flags. Example: mua-nbv estimator --listen tcp/127.0.0.1:7447"
)

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    from bridge.nodes.session import add_zenoh_arguments

    p.add_argument(
        "--config",
        metavar="FILE.toml",
        default=argparse.SUPPRESS,
        help="TOML file whose [estimator] table sets SmootherConfig fields (other services' tables ignored)",
    )
    p.add_argument(
        "--backend",
        default=argparse.SUPPRESS,
        help="smoother backend: isam2, batch or kalman (default isam2)",
    )
    p.add_argument(
        "--q-c",
        type=float,
        default=argparse.SUPPRESS,
        help="WNOA motion-prior power spectral density (default 0.01)",
    )
    p.add_argument(
        "--meas-sigma",
        type=float,
        default=argparse.SUPPRESS,
        help="position measurement sigma in m (default 0.1)",
    )
    p.add_argument(
        "--window", type=int, default=argparse.SUPPRESS, help="number of states in the fixed lag (default 10)"
    )
    p.add_argument(
        "--predict-dt", type=float, default=1.0, help="look-ahead of the published predictive belief (s)"
    )
    p.add_argument("--node-id", default="0", help="id in the liveliness and status keys")
    p.add_argument("--status-period", type=float, default=1.0, help="seconds between status publications")
    p.add_argument("--frame", default="world", help="the only frame id accepted in measurements")
    g = p.add_argument_group("field limits (README: rejection reasons and counters)")
    g.add_argument(
        "--max-time-jump",
        type=float,
        default=60.0,
        metavar="S",
        help="refuse a fix more than S seconds from its track's latest (time_jump)",
    )
    g.add_argument(
        "--restart-after",
        type=int,
        default=3,
        metavar="N",
        help="N consistent refused fixes in a row (jumps or outliers) restart the track",
    )
    g.add_argument(
        "--gate-p",
        type=_gate_p,
        default=0.9999,
        metavar="P|off",
        help="chi-square innovation gate probability on 2 dof (outlier), or off",
    )
    g.add_argument(
        "--min-sigma",
        type=float,
        default=1e-4,
        metavar="M",
        help="refuse a fix whose sigma or covariance claims less than M metres (sigma_floor)",
    )
    g.add_argument(
        "--queue-size",
        type=int,
        default=1000,
        metavar="N",
        help="queued fixes; beyond it the oldest is dropped, never the newest",
    )
    g.add_argument(
        "--coalesce",
        type=int,
        default=64,
        metavar="N",
        help="under a backlog, fuse up to N queued fixes of one target and publish one belief, the last "
        "one's (1: a belief after every fix)",
    )
    g.add_argument("--max-targets", type=int, default=256, metavar="N", help="tracked targets")
    g.add_argument(
        "--track-timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="a track is idle (and may be evicted for a new target) after S s without a fix",
    )
    g.add_argument(
        "--peer-wait",
        type=float,
        default=2.0,
        metavar="S",
        help="at start, wait up to S s for the peers to settle before subscribing (a quieter start: the "
        "subscription's history brings the caches; not needed for correctness, 0 starts at once)",
    )
    g.add_argument(
        "--state-dir",
        default=None,
        metavar="DIR",
        help="checkpoint the tracks in DIR every 5 s and rebuild them from it at start (default: off)",
    )
    add_zenoh_arguments(p)


def _gate_p(text: str) -> float | None:
    if text == "off":
        return None
    try:
        p = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"gate probability must be in (0, 1) or off, got {text!r}") from None
    if not 0.0 < p < 1.0:
        raise argparse.ArgumentTypeError(f"gate probability must be in (0, 1) or off, got {text!r}")
    return p


def smoother_config_from_args(args: argparse.Namespace) -> SmootherConfig:
    """Defaults, then the ``[estimator]`` table of ``--config`` (strict), then explicit flags."""
    from bridge.cli.launcher import load_tables, table
    from estimator import SmootherConfig
    from mua_config import from_mapping, replace_from_mapping

    path = getattr(args, "config", None)
    cfg = from_mapping(SmootherConfig, table(load_tables(path), "estimator", path), "estimator")
    given = {k: getattr(args, k) for k in ("backend", "q_c", "meas_sigma", "window") if hasattr(args, k)}
    return replace_from_mapping(cfg, given, "estimator") if given else cfg


def run(args: argparse.Namespace) -> int:
    import sys

    from bridge.cli.launcher import stop_on_signals
    from bridge.nodes.estimator import EstimatorNode
    from bridge.nodes.session import settings_from_args

    settings = settings_from_args(args)
    smoother_config = smoother_config_from_args(args)
    try:
        node = _node(EstimatorNode, settings, smoother_config, args)
    except ValueError as exc:
        from bridge.errors import SettingsError

        raise SettingsError(str(exc)) from None
    print(
        f"estimator {args.node_id}: backend={smoother_config.backend} listen={list(settings.listen)} "
        f"connect={list(settings.connect)} prefix={settings.prefix}",
        file=sys.stderr,
        flush=True,
    )
    with stop_on_signals() as stop:
        log.info("estimator %s starting", args.node_id)
        node.run(stop)
    return 0


def _node(cls: Any, settings: Any, smoother_config: Any, args: argparse.Namespace) -> Any:
    return cls(
        settings,
        smoother_config,
        args.node_id,
        predict_dt_s=args.predict_dt,
        status_period_s=args.status_period,
        frame=args.frame,
        max_time_jump_s=args.max_time_jump,
        restart_after=args.restart_after,
        gate_p=args.gate_p,
        min_sigma_m=args.min_sigma,
        queue_size=args.queue_size,
        coalesce_max=args.coalesce,
        max_targets=args.max_targets,
        track_timeout_s=args.track_timeout,
        peer_wait_s=args.peer_wait,
        state_dir=args.state_dir,
    )
