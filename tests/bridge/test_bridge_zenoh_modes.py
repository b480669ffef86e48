"""Router and client modes through ``--zenoh-config``: two clients that know only a router talk
through it (real sessions; the router listens on a private Unix socket)."""

from __future__ import annotations

import argparse
import queue
from pathlib import Path

from bridge.net.session import (
    ZenohSettings,
    add_zenoh_arguments,
    listening,
    open_session,
    settings_from_args,
)


def _settings(argv: list[str]) -> ZenohSettings:
    p = argparse.ArgumentParser()
    add_zenoh_arguments(p)
    return settings_from_args(p.parse_args(argv))


def test_two_clients_talk_through_a_router_configured_by_file(tmp_path: Path, endpoint: str) -> None:
    router_file = tmp_path / "router.json5"
    router_file.write_text('{ mode: "router", // a zenoh router in this process\n}\n')
    client_file = tmp_path / "client.json5"
    client_file.write_text(f'{{ mode: "client", connect: {{ endpoints: ["{endpoint}"] }} }}\n')
    router = _settings(["--zenoh-config", str(router_file), "--listen", endpoint])
    client = _settings(["--zenoh-config", str(client_file)])
    assert (router.mode, client.mode) == ("router", "client")
    got: queue.Queue[bytes] = queue.Queue()
    with open_session(router) as r:
        assert listening(r) == [endpoint]
        with open_session(client) as a, open_session(client) as b:
            assert listening(a) == [] and listening(b) == []
            sub = b.declare_subscriber("mua/v1/test/**", lambda s: got.put(s.payload.to_bytes()))
            pub = a.declare_publisher("mua/v1/test/x")
            payload = b""
            for _ in range(50):  # bounded: the subscription reaches the router, then the sample b
                pub.put(b"hello")
                try:
                    payload = got.get(timeout=0.1)
                    break
                except queue.Empty:
                    continue
            sub.undeclare()
            pub.undeclare()
            assert payload == b"hello"
            assert list(a.info.routers_zid()) == [r.zid()]
