"""Zenoh's own log (TLS handshakes, refused connections, access control) surfaced at ``-v``.

zenoh-python 1.10 logs through Rust's ``tracing`` to stdout, and only once
``zenoh.init_log_from_env_or(filter)`` is called; without it a TLS or access-control failure prints
nothing. The launcher sets the verbosity (``set_verbosity``), and ``open_session`` calls ``init_once``
before the first session opens. ``RUST_LOG``, when set, takes precedence (zenoh's own convention).

What each level shows (zenoh 1.10.2, measured on loopback):

- ``-v``: zenoh's warnings (a TLS listener's ``received fatal alert: DecryptError``) and the
  connection attempts with their reason (``Unable to connect to configured peer tls/...: invalid peer
  certificate: BadSignature``, ``Connection refused``), logged by zenoh at debug level;
- ``-vv``: zenoh's info and every access-control decision (zenoh logs ``... is unauthorized to Put
  (ingress) on KEY`` at trace level, together with one line per authorized message).
"""

from __future__ import annotations

import os
import sys

#: tracing filters per verbosity (EnvFilter syntax); the gossip warning is zenoh's notice about a
#: setting this project turns off on purpose, so it is kept below -vv
FILTERS = {
    1: "warn,zenoh::net::routing::hat=error,zenoh::net::runtime::orchestrator=debug",
    2: "info,zenoh::net::runtime::orchestrator=debug,zenoh::net::routing::interceptor::access_control=trace",
}

_state = {"verbosity": 0, "started": False}


def set_verbosity(verbose: int) -> None:
    """The ``-v`` count of the command (0: zenoh's log stays off unless ``RUST_LOG`` is set)."""
    _state["verbosity"] = max(0, int(verbose))


def log_filter(verbose: int) -> str | None:
    """The tracing filter for ``verbose`` (None: no zenoh log)."""
    return FILTERS[min(verbose, 2)] if verbose > 0 else None


def init_once() -> None:
    """Start zenoh's log for this process once, at the level set by ``set_verbosity`` (or ``RUST_LOG``)."""
    if _state["started"]:
        return
    _state["started"] = True
    level = log_filter(int(_state["verbosity"]))
    if level is None and not os.environ.get("RUST_LOG"):
        return
    if not sys.stdout.isatty():
        os.environ.setdefault("NO_COLOR", "1")  # plain lines in log files and pipes
    import zenoh

    zenoh.init_log_from_env_or(level or "warn")
