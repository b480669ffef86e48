"""Zenoh settings: one frozen dataclass, one helper that turns CLI flags (and a ``--zenoh-config`` file)
into it, and one function that turns it into a ``zenoh.Config``.

Defaults (zenoh 1.10, measured on loopback): multicast scouting and gossip off (a peer talks only to the
endpoints it is given), shared memory off (it silently carries large payloads between processes on one
host, which hides TCP behaviour), a 1 s lease and a 100-500 ms connect backoff so a restarted peer is found
again within ~0.3 s and a dead one is noticed within about a second. A session with no listen endpoint
listens nowhere (zenoh's own default is every interface on a random port).

``--zenoh-config FILE.json5`` is zenoh's own configuration format (TLS, mTLS, access control, router or
client mode); a ``.toml`` file is read as a ``[zenoh]`` table of ``ZenohSettings`` fields instead.
Precedence: zenoh's defaults < ours < the file < explicit CLI flags. Ours apply to a setting only where
the file leaves zenoh's default (docs/security.md).

A listen endpoint with port 0 is bound by the session itself; ``open_session`` learns the port it got
(from the session's admin space), logs ``listening on ...`` and, with ``ready_file`` set, writes
``{"zid", "listen", "pid"}`` there, so callers never pick a port for a service.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from bridge.errors import CodecError, SessionError, SettingsError
from bridge.wire.keys import Keys

if TYPE_CHECKING:
    import zenoh

log = logging.getLogger(__name__)
# The one line a service writes once it listens, visible at the default (WARNING) level of the CLI.
listen_log = logging.getLogger("bridge.listening")
listen_log.setLevel(logging.INFO)

MODES = ("peer", "client", "router")
# proto/address, e.g. tcp/127.0.0.1:7460, udp/[::1]:7460, unixsock-stream//tmp/sock
_ENDPOINT = re.compile(r"^[a-z][a-z0-9-]*/\S+$")
_PORT_ZERO = re.compile(r":0(?:#.*)?$")


@dataclass(frozen=True)
class ZenohSettings:
    """Middleware settings, kept apart from algorithm parameters (these change per deployment).

    ``zenoh_config`` is the path of a zenoh JSON5 configuration (``""``: none); ``ready_file`` the path
    where an opened session writes the endpoints it listens on (``""``: none). ``max_message_bytes``
    bounds a message the session reassembles (0: zenoh's default, 1 GiB): a larger one is dropped by
    the transport before it is held in memory, and the link stays up.
    """

    mode: str = "peer"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    multicast_scouting: bool = False
    gossip: bool = False
    shared_memory: bool = False
    lease_ms: int = 1000
    retry_period_init_ms: int = 100
    retry_period_max_ms: int = 500
    prefix: str = "mua"
    zenoh_config: str = ""
    ready_file: str = ""
    max_message_bytes: int = 0

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise SettingsError(f"zenoh mode must be one of {list(MODES)}, got {self.mode!r}")
        object.__setattr__(self, "listen", tuple(self.listen))
        object.__setattr__(self, "connect", tuple(self.connect))
        for ep in (*self.listen, *self.connect):
            if not isinstance(ep, str) or not _ENDPOINT.match(ep):
                raise SettingsError(
                    f"zenoh endpoint {ep!r} is not of the form proto/address, e.g. tcp/127.0.0.1:7460"
                )
        if self.mode == "client" and not self.connect and not self.zenoh_config:
            raise SettingsError("zenoh client mode needs at least one --connect endpoint (a router or peer)")
        if (
            isinstance(self.max_message_bytes, bool)
            or not isinstance(self.max_message_bytes, int)
            or (self.max_message_bytes < 0)
        ):
            raise SettingsError(
                f"zenoh max_message_bytes must be an integer >= 0, got {self.max_message_bytes!r}"
            )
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
        help="endpoint to listen on, e.g. tcp/127.0.0.1:7460; port 0: any free port, reported once bound "
        "(repeatable; without it the process listens nowhere)",
    )
    g.add_argument(
        "--connect",
        action="append",
        metavar="EP",
        default=argparse.SUPPRESS,
        help="endpoint to connect to, e.g. tcp/10.0.0.2:7460 (repeatable)",
    )
    g.add_argument(
        "--mode", choices=MODES, default=argparse.SUPPRESS, help="zenoh session mode (default: peer)"
    )
    g.add_argument("--prefix", default=argparse.SUPPRESS, help="key-expression prefix (default: mua)")
    g.add_argument(
        "--zenoh-config",
        metavar="FILE.json5",
        default=argparse.SUPPRESS,
        help="zenoh's own configuration (TLS, mTLS, access control, modes; see docs/security.md), or a "
        "TOML file with a [zenoh] table of our settings; flags override it",
    )
    g.add_argument(
        "--ready-file",
        metavar="PATH",
        default=argparse.SUPPRESS,
        help="once the session is open, write {zid, listen, pid} as JSON here (the ports actually bound)",
    )


def settings_from_mapping(table: dict[str, Any], where: str = "zenoh") -> ZenohSettings:
    """``ZenohSettings`` from a ``[zenoh]`` table (strict: unknown keys and bad types are one-line errors)."""
    from mua_config import from_mapping

    return from_mapping(ZenohSettings, table, where)


def load_zenoh_file(path: str | Path) -> zenoh.Config:
    """``zenoh.Config.from_file``, with a refusal as a one-line ``SettingsError`` naming the file."""
    import zenoh

    if not Path(path).is_file():
        raise SettingsError(f"--zenoh-config {path}: no such file")
    from bridge.net.zenoh_files import resolve_tls_paths

    try:
        config = zenoh.Config.from_file(str(path))
        resolve_tls_paths(config, path)  # certificate paths relative to the file's own folder
    except (zenoh.ZError, ValueError) as exc:
        raise SettingsError(f"--zenoh-config {path}: {_human(exc)}") from None
    return config


def settings_from_args(args: argparse.Namespace) -> ZenohSettings:
    """Defaults, then ``--zenoh-config`` (a ``[zenoh]`` TOML table, or zenoh's JSON5), then explicit flags."""
    from mua_config import ConfigFileError, load_toml

    settings = ZenohSettings()
    path = getattr(args, "zenoh_config", None)
    if path and Path(path).suffix == ".toml":
        data = load_toml(path)
        table = data.get("zenoh")
        if not isinstance(table, dict):
            raise ConfigFileError(f"{path}: no [zenoh] table")
        settings = settings_from_mapping(table, f"{path}: zenoh")
    elif path:
        file_mode = json.loads(load_zenoh_file(path).get_json("mode"))
        settings = ZenohSettings(mode=file_mode or "peer", zenoh_config=str(path))
    overrides: dict[str, Any] = {}
    for name in ("listen", "connect"):
        value = getattr(args, name, None)
        if value:
            overrides[name] = tuple(value)
    for name in ("mode", "prefix", "ready_file"):
        value = getattr(args, name, None)
        if value is not None:
            overrides[name] = value
    if overrides:
        fields = {**settings.__dict__, **overrides}
        settings = ZenohSettings(**fields)
    return settings


def to_zenoh_config(s: ZenohSettings) -> zenoh.Config:
    """A ``zenoh.Config``: zenoh's defaults, ours where the file (if any) leaves zenoh's, then the flags."""
    import zenoh

    c = load_zenoh_file(s.zenoh_config) if s.zenoh_config else zenoh.Config()
    pristine = zenoh.Config()

    def ours(key: str, value: Any) -> None:
        if c.get_json(key) == pristine.get_json(key):
            c.insert_json5(key, json.dumps(value))

    c.insert_json5("mode", json.dumps(s.mode))
    # Listen only where told: zenoh's default is every interface on a random port.
    if s.listen:
        c.insert_json5("listen/endpoints", json.dumps(list(s.listen)))
    else:
        ours("listen/endpoints", [])
    if s.connect:
        c.insert_json5("connect/endpoints", json.dumps(list(s.connect)))
    ours("scouting/multicast/enabled", s.multicast_scouting)
    # Gossip makes peers connect to peers they were never told about.
    ours("scouting/gossip/enabled", s.gossip)
    ours("transport/shared_memory/enabled", s.shared_memory)
    ours("transport/link/tx/lease", s.lease_ms)
    if s.max_message_bytes:
        ours("transport/link/rx/max_message_size", s.max_message_bytes)
    retry = {
        "period_init_ms": s.retry_period_init_ms,
        "period_max_ms": s.retry_period_max_ms,
        "period_increase_factor": 2.0,
    }
    ours("connect/retry", retry)
    # A peer whose connect target is not up yet keeps redialling in the background instead of failing
    # to open: services may start in any order. A listen endpoint that cannot be bound fails the open.
    if s.mode == "peer":
        ours("connect/exit_on_failure", False)
    ours("listen/exit_on_failure", True)
    if any(_PORT_ZERO.search(ep) for ep in _listen_endpoints(c)):
        # The port the OS gave is read back from the session's admin space (read-only).
        ours("adminspace/enabled", True)
    return c


def _listen_endpoints(c: zenoh.Config) -> list[str]:
    value = json.loads(c.get_json("listen/endpoints"))
    if isinstance(value, dict):  # per-mode form {"router": [...], "peer": [...], "client": [...]}
        mode = json.loads(c.get_json("mode")) or "peer"
        value = value.get(mode, [])
    return [str(ep) for ep in value]


def _human(exc: BaseException) -> str:
    # zenoh appends the Rust source location after " at /"; keep the human part on one line.
    return str(exc).split(" at /", 1)[0].replace("\n", " ").strip()


_LISTENING: dict[str, list[str]] = {}


def listening(session: zenoh.Session) -> list[str]:
    """The endpoints ``session`` (opened by ``open_session``) listens on, with the ports actually bound."""
    return list(_LISTENING.get(str(session.zid()), []))


def _bound_endpoints(session: zenoh.Session, requested: list[str]) -> list[str]:
    if not any(_PORT_ZERO.search(ep) for ep in requested):
        return requested
    zid = str(session.zid())
    for reply in session.get(f"@/{zid}/*", timeout=5.0):
        if reply.ok is None:
            continue
        try:
            doc = json.loads(reply.ok.payload.to_bytes())
        except ValueError:  # other admin-space entries are not JSON
            continue
        if isinstance(doc, dict) and isinstance(doc.get("locators"), list):
            return [str(loc) for loc in doc["locators"]]
    raise SessionError(f"zenoh session {zid}: could not read back the ports it bound for {requested}")


def _write_ready_file(path: str, zid: str, endpoints: list[str]) -> None:
    target = Path(path)
    tmp = target.with_name(target.name + ".tmp")
    tmp.write_text(json.dumps({"zid": zid, "listen": endpoints, "pid": os.getpid()}))
    tmp.replace(target)  # atomic: a reader sees the whole file or none


def open_session(s: ZenohSettings) -> zenoh.Session:
    """Open a session; use it as ``with open_session(s) as session:``.

    Raises ``SessionError`` (one line) when zenoh refuses, e.g. a listen endpoint already in use.
    """
    import zenoh

    from bridge.net.zenoh_log import init_once

    init_once()  # zenoh's own log at -v (TLS, refused connections, access control)
    config = to_zenoh_config(s)
    requested = _listen_endpoints(config)
    if not requested and not s.connect and not s.multicast_scouting and not s.zenoh_config:
        log.warning("zenoh session with no --listen/--connect endpoint and scouting off reaches nobody")
    try:
        session = zenoh.open(config)
    except zenoh.ZError as exc:
        raise SessionError(
            f"cannot open a zenoh {s.mode} session (listen={requested}, connect={list(s.connect)}): "
            f"{_human(exc)}"
        ) from None
    try:
        endpoints = _bound_endpoints(session, requested)
        zid = str(session.zid())
        _LISTENING[zid] = endpoints
        if endpoints:
            listen_log.info("zenoh session %s listening on %s", zid, " ".join(endpoints))
        if s.ready_file:
            _write_ready_file(s.ready_file, zid, endpoints)
    except BaseException:
        session.close()
        raise
    return session
