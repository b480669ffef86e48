"""A certs folder moved elsewhere still works: each ``<role>.json5`` names its certificates relative to
its own folder, and a relative path in a zenoh file is read against that folder (not the working
directory). Real mTLS sessions on loopback."""

from __future__ import annotations

import json
import shutil
import time
from pathlib import Path

import pytest

from bridge.net.session import ZenohSettings, listening, load_zenoh_file, open_session
from bridge.tools.acl import write_role_configs
from bridge.tools.certs import make_certs

pytestmark = pytest.mark.bridge


def _connected(session: object, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if list(session.info.peers_zid()):  # type: ignore[attr-defined]
            return True
        time.sleep(0.05)
    return False


def test_a_moved_certs_folder_still_authenticates(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    made = tmp_path / "made" / "certs"
    make_certs(made, ("drone", "estimator"))
    write_role_configs(made, ("drone", "estimator"), "muat")
    tls = json.loads((made / "drone.json5").read_text())["transport"]["link"]["tls"]
    assert tls["root_ca_certificate"] == "ca.pem" and tls["connect_certificate"] == "drone.pem"
    moved = tmp_path / "robot" / "etc" / "mua"
    shutil.move(str(made), str(moved))
    elsewhere = tmp_path / "cwd"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)  # nothing to find by the working directory
    loaded = load_zenoh_file(moved / "drone.json5")
    assert json.loads(loaded.get_json("transport/link/tls/root_ca_certificate")) == str(moved / "ca.pem")
    server = open_session(
        ZenohSettings(listen=("tls/127.0.0.1:0",), prefix="muat", zenoh_config=str(moved / "estimator.json5"))
    )
    try:
        ep = listening(server)[0]
        client = open_session(
            ZenohSettings(connect=(ep,), prefix="muat", zenoh_config=str(moved / "drone.json5"))
        )
        try:
            assert _connected(client)
        finally:
            client.close()
    finally:
        server.close()


def test_absolute_paths_in_a_zenoh_file_are_kept(tmp_path: Path) -> None:
    cfg = tmp_path / "z.json5"
    cfg.write_text('{ transport: { link: { tls: { root_ca_certificate: "/etc/mua/ca.pem" } } } }')
    loaded = load_zenoh_file(cfg)
    assert json.loads(loaded.get_json("transport/link/tls/root_ca_certificate")) == "/etc/mua/ca.pem"
