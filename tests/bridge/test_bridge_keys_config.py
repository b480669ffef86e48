"""Key expressions, Zenoh settings (TOML table, CLI flags, precedence) and the zenoh.Config they produce."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest
from bridge_strategies import IDS
from hypothesis import given, settings

from bridge.errors import CodecError, SettingsError
from bridge.net.session import ZenohSettings, add_zenoh_arguments, settings_from_args, to_zenoh_config
from bridge.nodes.counters import Counters
from bridge.wire.keys import Keys
from sim.config import ConfigFileError


def test_keys_follow_the_v1_contract() -> None:
    k = Keys()
    assert k.position("ep1") == "mua/v1/target/ep1/position"
    assert k.belief("ep1") == "mua/v1/target/ep1/belief"
    assert k.belief_at("ep1") == "mua/v1/target/ep1/belief/at"
    assert k.odom("ep1") == "mua/v1/target/ep1/odom"
    assert k.depth("r1") == "mua/v1/robot/r1/depth"
    assert k.plan("r1") == "mua/v1/robot/r1/plan"
    assert k.status("estimator", "0") == "mua/v1/status/estimator/0"
    assert k.alive("planner", "a") == "mua/v1/alive/planner/a"
    assert k.position("*") == "mua/v1/target/*/position"
    assert k.alive("estimator", "*") == "mua/v1/alive/estimator/*"
    assert Keys("lab/room2").belief("x") == "lab/room2/v1/target/x/belief"


@settings(max_examples=200, deadline=None)
@given(IDS, IDS)
def test_parse_inverts_every_key(target: str, robot: str) -> None:
    k = Keys("site/a")
    for key in (k.position(target), k.belief(target), k.belief_at(target), k.odom(target)):
        assert k.parse_target(key) == target
    for key in (k.depth(robot), k.plan(robot)):
        assert k.parse_robot(key) == robot
    assert k.parse_alive(k.alive("planner", robot)) == ("planner", robot)


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "x$y", "q?", "h#", "**", " sp"])
def test_ids_must_be_one_plain_chunk(bad: str) -> None:
    with pytest.raises(CodecError) as e:
        Keys().position(bad)
    assert e.value.reason == "bad_key"


@pytest.mark.parametrize(
    "key",
    [
        "mua/v2/target/a/position",
        "other/v1/target/a/position",
        "mua/v1/target/a",
        "mua/v1/target/*/position",
        "mua/v1/robot/a/depth",
    ],
)
def test_parse_target_rejects_foreign_keys(key: str) -> None:
    with pytest.raises(CodecError):
        Keys().parse_target(key)


def _args(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_zenoh_arguments(p)
    return p.parse_args(argv)


def test_settings_defaults_are_safe_for_failover() -> None:
    s = settings_from_args(_args([]))
    assert s == ZenohSettings()
    assert (s.mode, s.multicast_scouting, s.shared_memory, s.lease_ms) == ("peer", False, False, 1000)
    c = to_zenoh_config(s)
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False
    assert json.loads(c.get_json("transport/shared_memory/enabled")) is False
    assert json.loads(c.get_json("transport/link/tx/lease")) == 1000
    retry = json.loads(c.get_json("connect/retry"))
    assert (retry["period_init_ms"], retry["period_max_ms"]) == (100, 500)


def test_toml_table_then_flags(tmp_path: Path) -> None:
    f = tmp_path / "z.toml"
    f.write_text(
        '[zenoh]\nmode = "peer"\nlisten = ["tcp/127.0.0.1:7001"]\nconnect = ["tcp/127.0.0.1:7002"]\n'
        'lease_ms = 3000\nprefix = "lab"\nshared_memory = true\n'
    )
    s = settings_from_args(_args(["--zenoh-config", str(f)]))
    assert (
        s.listen == ("tcp/127.0.0.1:7001",) and s.lease_ms == 3000 and s.prefix == "lab" and s.shared_memory
    )
    s2 = settings_from_args(
        _args(
            [
                "--zenoh-config",
                str(f),
                "--connect",
                "tcp/10.0.0.2:7460",
                "--connect",
                "tcp/10.0.0.3:7460",
                "--prefix",
                "mua",
            ]
        )
    )
    assert s2.connect == ("tcp/10.0.0.2:7460", "tcp/10.0.0.3:7460") and s2.prefix == "mua"
    assert s2.listen == ("tcp/127.0.0.1:7001",) and s2.lease_ms == 3000  # untouched by the flags
    c = to_zenoh_config(s2)
    assert json.loads(c.get_json("connect/endpoints")) == ["tcp/10.0.0.2:7460", "tcp/10.0.0.3:7460"]
    assert json.loads(c.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7001"]


@pytest.mark.parametrize(
    ("toml", "needle"),
    [
        ('[zenoh]\nlisten_on = ["tcp/1.2.3.4:1"]\n', "zenoh.listen_on: unknown key"),
        ("[zenoh]\nlease_ms = 'long'\n", "lease_ms"),
        ('[zenoh]\nmode = "ship"\n', "mode"),
        ("[other]\nx = 1\n", "no [zenoh] table"),
    ],
)
def test_bad_toml_is_one_line_naming_the_key(tmp_path: Path, toml: str, needle: str) -> None:
    f = tmp_path / "z.toml"
    f.write_text(toml)
    with pytest.raises(ConfigFileError) as e:
        settings_from_args(_args(["--zenoh-config", str(f)]))
    assert needle in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"mode": "ship"},
        {"listen": ("127.0.0.1:7460",)},
        {"mode": "client"},
        {"lease_ms": 0},
        {"retry_period_init_ms": 600},
        {"prefix": "a/*"},
        {"lease_ms": True},
    ],
)
def test_bad_settings_raise_settings_error(kwargs: dict[str, object]) -> None:
    with pytest.raises(SettingsError):
        ZenohSettings(**kwargs)  # type: ignore[arg-type]


def test_counters_are_consistent_under_threads() -> None:
    import threading

    c = Counters("estimator", "0")

    def work() -> None:
        for i in range(2000):
            c.incr("received")
            c.reject("non_finite" if i % 2 else "bad_type")

    threads = [threading.Thread(target=work) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    snap = json.loads(c.to_json(extra=1))
    assert snap["counters"]["received"] == 8000 and snap["counters"]["rejected"] == 8000
    assert c.rejected_by_reason() == {"non_finite": 4000, "bad_type": 4000}
    assert snap["node"] == "estimator" and snap["extra"] == 1


def test_a_peer_listens_only_where_told_and_gossip_is_off() -> None:
    c = to_zenoh_config(ZenohSettings(connect=("tcp/127.0.0.1:7002",)))
    assert json.loads(c.get_json("listen/endpoints")) == []
    assert json.loads(c.get_json("scouting/gossip/enabled")) is False
    assert json.loads(c.get_json("adminspace/enabled")) is False
    # Port 0: the session reads the port it got back from its (read-only) admin space.
    c0 = to_zenoh_config(ZenohSettings(listen=("tcp/127.0.0.1:0",)))
    assert json.loads(c0.get_json("adminspace/enabled")) is True


ZENOH_JSON5 = """{
  // zenoh's own format: comments, unquoted keys, trailing commas
  mode: "client",
  connect: { endpoints: ["tls/10.0.0.9:7460"], },
  scouting: { gossip: { enabled: true } },
  transport: {
    link: {
      tx: { lease: 4000 },
      tls: { root_ca_certificate: "/etc/mua/ca.pem", enable_mtls: true },
    },
  },
  access_control: { enabled: true, default_permission: "deny", rules: [], subjects: [], policies: [] },
}
"""


def test_zenoh_json5_file_then_flags(tmp_path: Path) -> None:
    f = tmp_path / "z.json5"
    f.write_text(ZENOH_JSON5)
    s = settings_from_args(_args(["--zenoh-config", str(f)]))
    assert s.mode == "client" and s.zenoh_config == str(f) and s.connect == ()
    c = to_zenoh_config(s)
    assert json.loads(c.get_json("connect/endpoints")) == ["tls/10.0.0.9:7460"]  # the file's
    assert json.loads(c.get_json("scouting/gossip/enabled")) is True  # configured: kept
    assert json.loads(c.get_json("transport/link/tx/lease")) == 4000
    assert json.loads(c.get_json("transport/link/tls/enable_mtls")) is True
    assert json.loads(c.get_json("access_control/default_permission")) == "deny"
    assert json.loads(c.get_json("scouting/multicast/enabled")) is False  # not in the file: ours
    assert json.loads(c.get_json("transport/shared_memory/enabled")) is False
    flags = [
        "--zenoh-config",
        str(f),
        "--connect",
        "tls/10.0.0.2:7460",
        "--mode",
        "peer",
        "--listen",
        "tls/0.0.0.0:7460",
    ]
    s2 = settings_from_args(_args(flags))
    c2 = to_zenoh_config(s2)
    assert json.loads(c2.get_json("mode")) == "peer"
    assert json.loads(c2.get_json("connect/endpoints")) == ["tls/10.0.0.2:7460"]
    assert json.loads(c2.get_json("listen/endpoints")) == ["tls/0.0.0.0:7460"]
    assert json.loads(c2.get_json("transport/link/tx/lease")) == 4000  # untouched by the flags


@pytest.mark.parametrize(
    ("text", "needle"),
    [("{ mode: 'peer', listen_on: [] }", "listen_on"), ("{ mode: ", "z.json5"), ("{ mode: 'ship' }", "ship")],
)
def test_bad_zenoh_json5_is_one_line_naming_the_file(tmp_path: Path, text: str, needle: str) -> None:
    f = tmp_path / "z.json5"
    f.write_text(text)
    with pytest.raises(SettingsError) as e:
        to_zenoh_config(settings_from_args(_args(["--zenoh-config", str(f)])))
    assert needle in str(e.value) and "\n" not in str(e.value)
    with pytest.raises(SettingsError, match="no such file"):
        settings_from_args(_args(["--zenoh-config", str(tmp_path / "missing.json5")]))
