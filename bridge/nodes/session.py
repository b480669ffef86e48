"""Zenoh settings: one frozen dataclass, one helper that turns CLI flags / a ``[zenoh]`` TOML table into it,
and one function that turns it into a ``zenoh.Config``.

Defaults (zenoh 1.10, measured on loopback): multicast scouting off (explicit endpoints only), shared
memory off (it silently carries large payloads between processes on one host, which hides TCP
behaviour), a 1 s lease and a 100–500 ms connect backoff so a restarted peer is found again within
~0.3 s and a dead one is noticed within about a second.
Precedence: defaults < ``--zenoh-config`` file < explicit CLI flags.
"""

from __future__ import annotations

import argparse
import json
import logging
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from bridge.errors import CodecError, SessionError, SettingsError
from bridge.wire.keys import Keys

if TYPE_CHECKING:
    import zenoh

log = logging.getLogger(__name__)

MODES = ("peer", "client")
# proto/address, e.g. tcp/127.0.0.1:7447, udp/[::1]:7447, unixsock-stream//tmp/sock
_ENDPOINT = re.compile(r"^[a-z][a-z0-9-]*/\S+$")


@dataclass(frozen=True)
class ZenohSettings:
    """Middleware settings, kept apart from algorithm parameters (these change per deployment)."""

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    shared_memory: bool = False
    lease_ms: int = 1000
    retry_period_init_ms: int = 100
    retry_period_max_ms: int = 500
    prefix: str = "mua"

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise SettingsError(f"zenoh mode must be one of {list(MODES)}, got {self.mode!r}")
        object.__setattr__(self, "listen", tuple(self.listen))
        object.__setattr__(self, "connect", tuple(self.connect))
        for ep in (*self.listen, *self.connect):
            if not isinstance(ep, str) or not _ENDPOINT.match(ep):
                raise SettingsError(
                    f"zenoh endpoint {ep!r} is not of the form proto/address, e.g. tcp/127.0.0.1:7447"
                )
        if self.mode == "client" and not self.connect:
            raise SettingsError("zenoh client mode needs at least one --connect endpoint (a router or peer)")
        for name in ("lease_ms", "retry_period_init_ms", "retry_period_max_ms"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise SettingsError(f"zenoh {name} must be a positive integer, got {value!r}")
        if self.retry_period_init_ms > self.retry_period_max_ms:
            raise SettingsError(
                f"zenoh retry_period_init_ms ({self.retry_period_init_ms}) exceeds retry_period_max_ms "
                f"({self.retry_period_max_ms})"
            )
        try:
            Keys(self.prefix)
        except CodecError as exc:
            raise SettingsError(f"zenoh prefix {self.prefix!r}: {exc}") from None

    @property
    def keys(self) -> Keys:
        """The key expressions under this prefix."""
        return Keys(self.prefix)


def add_zenoh_arguments(parser: argparse.ArgumentParser) -> None:
    """The Zenoh flags every command shares (an omitted flag leaves no attribute: given flags override)."""
    g = parser.add_argument_group("zenoh")
    g.add_argument(
        "--listen",
        action="append",
        metavar="EP",
        default=argparse.SUPPRESS,
        help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    g.add_argument(
        "--connect",
        action="append",
        metavar="EP",
        default=argparse.SUPPRESS,
        help="endpoint to connect to, e.g. tcp/10.0.0.2:7447 (repeatable)",
    )
    g.add_argument(
        "--mode", choices=MODES, default=argparse.SUPPRESS, help="zenoh session mode (default: peer)"
    )
    g.add_argument("--prefix", default=argparse.SUPPRESS, help="key-expression prefix (default: mua)")
    g.add_argument(
        "--zenoh-config",
        metavar="FILE.toml",
        default=argparse.SUPPRESS,
        help="TOML file with a [zenoh] table of ZenohSettings fields; flags override it",
    )


def settings_from_mapping(table: dict[str, Any], where: str = "zenoh") -> ZenohSettings:
    """``ZenohSettings`` from a ``[zenoh]`` table (strict: unknown keys and bad types are one-line errors)."""
    from mua_config import from_mapping

    return from_mapping(ZenohSettings, table, where)


def settings_from_args(args: argparse.Namespace) -> ZenohSettings:
    """Defaults, then the ``[zenoh]`` table of ``--zenoh-config``, then explicit flags."""
    from mua_config import ConfigFileError, load_toml

    settings = ZenohSettings()
    path = getattr(args, "zenoh_config", None)
    if path:
        data = load_toml(path)
        table = data.get("zenoh")
        if not isinstance(table, dict):
            raise ConfigFileError(f"{path}: no [zenoh] table")
        settings = settings_from_mapping(table, f"{path}: zenoh")
    overrides: dict[str, Any] = {}
    for name in ("listen", "connect"):
        value = getattr(args, name, None)
        if value:
            overrides[name] = tuple(value)
    for name in ("mode", "prefix"):
        value = getattr(args, name, None)
        if value is not None:
            overrides[name] = value
    if overrides:
        fields = {**settings.__dict__, **overrides}
        settings = ZenohSettings(**fields)
    return settings


def to_zenoh_config(s: ZenohSettings) -> zenoh.Config:
    """A ``zenoh.Config`` carrying exactly these settings (an empty ``listen`` keeps zenoh's default)."""
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", json.dumps(s.mode))
    if s.listen:
        c.insert_json5("listen/endpoints", json.dumps(list(s.listen)))
    if s.connect:
        c.insert_json5("connect/endpoints", json.dumps(list(s.connect)))
    c.insert_json5("scouting/multicast/enabled", json.dumps(s.multicast_scouting))
    c.insert_json5("transport/shared_memory/enabled", json.dumps(s.shared_memory))
    c.insert_json5("transport/link/tx/lease", json.dumps(s.lease_ms))
    retry = {
        "period_init_ms": s.retry_period_init_ms,
        "period_max_ms": s.retry_period_max_ms,
        "period_increase_factor": 2.0,
    }
    c.insert_json5("connect/retry", json.dumps(retry))
    # A peer whose connect target is not up yet keeps redialling in the background instead of failing
    # to open: services may start in any order.
    if s.mode == "peer":
        c.insert_json5("connect/exit_on_failure", "false")
    return c


def open_session(s: ZenohSettings) -> zenoh.Session:
    """Open a session; use it as ``with open_session(s) as session:``.

    Raises ``SessionError`` (one line) when zenoh refuses, e.g. a listen endpoint already in use.
    """
    import zenoh

    if not s.listen and not s.connect and not s.multicast_scouting:
        log.warning("zenoh session with no --listen/--connect endpoint and scouting off reaches nobody")
    try:
        return zenoh.open(to_zenoh_config(s))
    except zenoh.ZError as exc:
        # zenoh appends the Rust source location after " at /"; keep the human part on one line.
        reason = str(exc).split(" at /", 1)[0].replace("\n", " ").strip()
        raise SessionError(
            f"cannot open a zenoh {s.mode} session (listen={list(s.listen)}, "
            f"connect={list(s.connect)}): {reason}"
        ) from None
