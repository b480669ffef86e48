"""Settings of the estimator service: the ``[estimator_node]`` table, one set of defaults.

``EstimatorNodeConfig`` holds every setting of the service apart from the smoother's (``[estimator]``,
``SmootherConfig``) and the middleware's (``[zenoh]``). Its defaults are what ``mua-nbv estimator``
runs with; the measurement checks' defaults are ``estimator.track.TrackPolicy``'s. A field with a
``flag`` in its metadata is also a command-line flag, whose help text is built from the field's
``help`` and default (``bridge.cli.estimator``), so a default is written once, here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any

from bridge.errors import SettingsError
from bridge.wire.fields import MAX_ABS_COORD_M
from estimator.track import TrackPolicy, chi2_threshold

_CHECKS = TrackPolicy()


def _opt(default: Any, help: str, flag: str | None = None, metavar: str | None = None) -> Any:
    meta = {"help": help, "flag": flag, "metavar": metavar}
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class EstimatorNodeConfig:
    """The estimator service's behaviour (``[estimator_node]``); validated on construction."""

    predict_dt_s: float = _opt(1.0, "look-ahead of the published predictive belief (s)", "--predict-dt", "S")
    status_period_s: float = _opt(1.0, "seconds between status publications", "--status-period", "S")
    frame: str = _opt("world", "the only frame id accepted in measurements", "--frame", "ID")
    max_time_jump_s: float = _opt(
        _CHECKS.max_time_jump_s,
        "refuse a fix more than S seconds from its track's latest (time_jump)",
        "--max-time-jump",
        "S",
    )
    restart_after: int = _opt(
        _CHECKS.restart_after,
        "N consistent refused fixes in a row (jumps or outliers) restart the track",
        "--restart-after",
        "N",
    )
    gate_p: float | None = _opt(
        _CHECKS.gate_p,
        "chi-square innovation gate probability on 2 dof (outlier), or off",
        "--gate-p",
        "P|off",
    )
    min_sigma_m: float = _opt(
        _CHECKS.min_sigma_m,
        "refuse a fix whose sigma or covariance claims less than M metres (sigma_floor)",
        "--min-sigma",
        "M",
    )
    queue_size: int = _opt(
        1000,  # ~1 s of fixes at the saturation rate
        "queued fixes; beyond it the oldest is dropped, never the newest",
        "--queue-size",
        "N",
    )
    coalesce_max: int = _opt(
        64,
        "under a backlog, fuse up to N queued fixes of one target and publish one belief, the last "
        "one's (1: a belief after every fix)",
        "--coalesce",
        "N",
    )
    batch_max: int = _opt(
        64,
        "fuse up to N accepted fixes of a coalesced backlog in one smoother update, each checked against "
        "the belief carried past the ones before it (1: one update per fix, bit for bit)",
        "--batch",
        "N",
    )
    share_group: str | None = _opt(
        None,
        "split the targets with the other estimators of share group G by a hash rule (docs/scale-out.md); "
        "off: this estimator takes every target",
        "--share",
        "G",
    )
    max_targets: int = _opt(256, "tracked targets", "--max-targets", "N")
    track_timeout_s: float = _opt(
        30.0,
        "a track is idle (and may be evicted for a new target) after S s without a fix",
        "--track-timeout",
        "S",
    )
    peer_wait_s: float = _opt(
        2.0,
        "at start, wait up to S s for the peers to settle before subscribing (a quieter start: the "
        "subscription's history brings the caches; cache recovery does not need it, 0 starts at once)",
        "--peer-wait",
        "S",
    )
    state_dir: str | None = _opt(
        None,
        "folder for track checkpoints (tracks.ckpt), restored at start; off when not given",
        "--state-dir",
        "DIR",
    )
    checkpoint_s: float = _opt(5.0, "seconds between track checkpoints (with state_dir)")
    max_queued_queries: int = _opt(256, "belief/at queries queued; past that refused (overloaded)")
    max_predict_s: float = _opt(3600.0, "a belief/at time further past the latest fix is out_of_range")
    history: bool = _opt(True, "ask the sources for their caches when subscribing (false: a plain one)")
    log_period_s: float = _opt(10.0, "rate limit of the refusal log lines: period (s) ...")
    log_burst: int = _opt(5, "... and lines per reason and period")

    def __post_init__(self) -> None:
        positive = (
            "status_period_s",
            "max_time_jump_s",
            "min_sigma_m",
            "max_predict_s",
            "log_period_s",
            "checkpoint_s",
        )
        for name in (*positive, "predict_dt_s", "track_timeout_s", "peer_wait_s"):
            v = getattr(self, name)
            zero_ok = name not in positive
            if not (
                isinstance(v, int | float)
                and not isinstance(v, bool)
                and math.isfinite(v)
                and (v > 0 or (zero_ok and v == 0))
            ):
                raise SettingsError(f"{name} must be finite and {'>=' if zero_ok else '>'} 0, got {v!r}")
        for name in (
            "max_targets",
            "queue_size",
            "coalesce_max",
            "batch_max",
            "max_queued_queries",
            "restart_after",
            "log_burst",
        ):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise SettingsError(f"{name} must be an integer >= 1, got {v!r}")
        if self.gate_p is not None:
            try:
                chi2_threshold(self.gate_p)
            except ValueError as exc:
                raise SettingsError(f"gate_p: {exc}") from None

    def policy(self) -> TrackPolicy:
        """The measurement checks these settings ask for (coordinates bounded as the wire bounds them)."""
        return TrackPolicy(
            max_time_jump_s=float(self.max_time_jump_s),
            gate_p=self.gate_p,
            restart_after=self.restart_after,
            min_sigma_m=float(self.min_sigma_m),
            max_abs_coord_m=MAX_ABS_COORD_M,
        )


def flag_fields() -> list[Any]:
    """The fields that are command-line flags, in declaration order."""
    return [f for f in fields(EstimatorNodeConfig) if f.metadata.get("flag")]
