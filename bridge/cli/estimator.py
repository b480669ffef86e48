"""``mua-nbv estimator``: the estimator service (one fixed-lag smoother per target id) over Zenoh."""

from __future__ import annotations

import argparse
import logging
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from bridge.nodes.estimator_settings import EstimatorNodeConfig
    from estimator import SmootherConfig

HELP = "run the estimator service: position measurements in, beliefs and belief/at answers out"
DESCRIPTION = (
    "Subscribe to <prefix>/v1/target/*/position, keep one fixed-lag GP smoother per target, publish the "
    "current + one-step predictive belief and a ROS 2 Odometry mirror after every accepted measurement "
    "(under a backlog, after the last of a target's queued fixes: --coalesce), "
    "and answer <prefix>/v1/target/<id>/belief/at?t=<s>. Settings: defaults, then the [estimator] "
    "(smoother) and [estimator_node] (service) tables of --config, then flags. "
    "Example: mua-nbv estimator --listen tcp/127.0.0.1:7460"
)

log = logging.getLogger(__name__)


#: The smoother's flags: (flag, SmootherConfig field, type, what it is); the default shown is the field's.
SMOOTHER_FLAGS: tuple[tuple[str, str, type, str], ...] = (
    ("--backend", "backend", str, "smoother backend: isam2, batch or kalman"),
    ("--q-c", "q_c", float, "WNOA motion-prior power spectral density"),
    ("--meas-sigma", "meas_sigma", float, "position measurement sigma in m"),
    ("--window", "window", int, "number of states in the fixed lag"),
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    import dataclasses

    from bridge.net.session import add_zenoh_arguments
    from bridge.nodes.estimator_settings import EstimatorNodeConfig, flag_fields
    from estimator import SmootherConfig

    p.add_argument(
        "--config",
        metavar="FILE.toml",
        default=argparse.SUPPRESS,
        help="TOML file whose [estimator] table sets SmootherConfig fields and [estimator_node] table the "
        "service's settings (other services' tables ignored)",
    )
    smoother = SmootherConfig()
    for flag, name, kind, what in SMOOTHER_FLAGS:
        default = getattr(smoother, name)
        p.add_argument(
            flag, dest=name, type=kind, default=argparse.SUPPRESS, help=f"{what} (default: {default})"
        )
    p.add_argument("--node-id", default="0", help="id in the liveliness and status keys")
    g = p.add_argument_group(
        "service settings: the [estimator_node] table, then these flags "
        "(README: rejection reasons and counters)"
    )
    node = EstimatorNodeConfig()
    for f in flag_fields():
        default = getattr(node, f.name)
        g.add_argument(
            f.metadata["flag"],
            dest=f.name,
            type=_gate_p if f.name == "gate_p" else str if default is None else type(default),
            default=argparse.SUPPRESS,
            metavar=f.metadata["metavar"],
            help=f"{f.metadata['help']} (default: {'off' if default is None else default})",
        )
    assert {f.name for f in dataclasses.fields(node)} >= {f.name for f in flag_fields()}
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
    given = {name: getattr(args, name) for _, name, _, _ in SMOOTHER_FLAGS if hasattr(args, name)}
    return replace_from_mapping(cfg, given, "estimator") if given else cfg


def node_config_from_args(args: argparse.Namespace) -> EstimatorNodeConfig:
    """``EstimatorNodeConfig`` defaults, then the ``[estimator_node]`` table of ``--config``, then flags."""
    import dataclasses

    from bridge.cli.launcher import load_tables, table
    from bridge.nodes.estimator_settings import EstimatorNodeConfig, flag_fields
    from mua_config import from_mapping

    path = getattr(args, "config", None)
    where = f"{path}: estimator_node" if path else "estimator_node"
    cfg = from_mapping(EstimatorNodeConfig, table(load_tables(path), "estimator_node", path), where)
    given = {f.name: getattr(args, f.name) for f in flag_fields() if hasattr(args, f.name)}
    return dataclasses.replace(cfg, **given) if given else cfg


def run(args: argparse.Namespace) -> int:
    import sys

    from bridge.cli.launcher import stop_on_signals
    from bridge.net.session import settings_from_args
    from bridge.nodes.estimator import EstimatorNode

    settings = settings_from_args(args)
    smoother_config = smoother_config_from_args(args)
    try:
        node = EstimatorNode(settings, smoother_config, args.node_id, node_config_from_args(args))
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
