"""``mua-nbv estimator``: the estimator service (one fixed-lag smoother per target id) over Zenoh."""

from __future__ import annotations

import argparse
import logging
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from estimator import SmootherConfig

HELP = "run the estimator service: position measurements in, beliefs and belief/at answers out"
DESCRIPTION = (
    "Subscribe to <prefix>/v1/target/*/position, keep one fixed-lag GP smoother per target, publish the "
    "current + one-step predictive belief and a ROS 2 Odometry mirror after every accepted measurement, "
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
    add_zenoh_arguments(p)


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
    node = EstimatorNode(
        settings,
        smoother_config,
        args.node_id,
        predict_dt_s=args.predict_dt,
        status_period_s=args.status_period,
        frame=args.frame,
    )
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
