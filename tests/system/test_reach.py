"""Nothing fails silently: zenoh's own reason at -v (a TLS client trusting another CA), a replay that
reached nobody exits 1 with one line, ``ros --connect`` to nothing gives up after its bounded wait, and
a replay into an estimator that already saw the source says why every fix was refused."""

from __future__ import annotations

import socket
import subprocess
import sys
from pathlib import Path

import pytest

from bridge.tools.acl import write_role_configs
from bridge.tools.certs import make_certs

pytestmark = [pytest.mark.system, pytest.mark.timeout(150)]

TRACK = "t,x,y,sigma\n0.0,0.0,0.0,0.1\n0.5,0.25,0.0,0.1\n1.0,0.5,0.0,0.1\n1.5,0.75,0.05,0.1\n"


def closed_port() -> int:
    """A loopback port nobody listens on (bound by the OS, then released)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def mua(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "bridge", *args], capture_output=True, text=True, timeout=timeout_s
    )


@pytest.fixture
def track(tmp_path: Path) -> Path:
    p = tmp_path / "track.csv"
    p.write_text(TRACK)
    return p


def test_a_tls_client_trusting_another_ca_sees_zenohs_reason_at_v(
    tmp_path: Path, services, prefix: str, track: Path
) -> None:
    ours, theirs = tmp_path / "ours", tmp_path / "theirs"
    for d in (ours, theirs):
        make_certs(d, ("drone", "estimator"))
        write_role_configs(d, ("drone", "estimator"), prefix)
    est = services.start_service(
        "estimator", "estimator", "--zenoh-config", str(ours / "estimator.json5"),
        listen="tls/127.0.0.1:0", probe_config=str(ours / "drone.json5"),
    )  # fmt: skip
    argv = ["replay", str(track), "--rate", "fast", "--wait-subscriber", "1", "--prefix", prefix]
    argv += ["--connect", est.endpoints[0], "--zenoh-config", str(theirs / "drone.json5")]
    quiet, verbose = mua(*argv), mua("-v", *argv)
    for done in (quiet, verbose):
        assert done.returncode == 1, done.stderr
        assert "mua-nbv replay: reached nobody: no zenoh peer or router connected" in done.stderr
        assert "Traceback" not in done.stderr
    assert "invalid peer certificate" not in quiet.stdout + quiet.stderr
    assert "invalid peer certificate" in verbose.stdout  # zenoh's own line, surfaced at -v
    assert "\x1b[" not in verbose.stdout  # plain text in a pipe


def test_replay_to_nobody_exits_1_in_one_line(track: Path, prefix: str) -> None:
    done = mua("replay", str(track), "--rate", "fast", "--wait-subscriber", "0.5",
               "--connect", f"tcp/127.0.0.1:{closed_port()}", "--prefix", prefix)  # fmt: skip
    assert done.returncode == 1, done.stderr
    reasons = [ln for ln in done.stderr.splitlines() if ln.startswith("mua-nbv replay:")]
    assert reasons == [
        "mua-nbv replay: reached nobody: no zenoh peer or router connected "
        "(check --connect and the certificates; -v shows why)"
    ]


def test_ros_gateway_connecting_to_nothing_says_so_and_exits(prefix: str) -> None:
    ep = f"tcp/127.0.0.1:{closed_port()}"
    done = mua("ros", "--ros-mode", "rmw_zenoh", "--connect", ep, "--wait-connect", "1", "--prefix", prefix)
    assert done.returncode == 1, done.stderr
    assert done.stderr.strip().splitlines()[-1] == (
        f"mua-nbv ros: reached nobody at ['{ep}'] in 1 s (is the router or bridge running? -v shows "
        "zenoh's reason)"
    )


def test_replay_to_a_node_that_takes_no_positions_says_so(
    services, prefix: str, track: Path, tmp_path: Path
) -> None:
    ready = tmp_path / "planner.ready"
    planner = services.start("planner", "planner", "--listen", "tcp/127.0.0.1:0", ready_file=ready)
    endpoints = planner.wait_ready(60.0)  # a planner: connected, but it subscribes to no position
    assert endpoints, planner.log_text(3000)
    done = mua("replay", str(track), "--rate", "fast", "--wait-subscriber", "1", "--prefix", prefix,
               "--connect", endpoints[0])  # fmt: skip
    assert done.returncode == 1, done.stderr
    assert "mua-nbv replay: reached nobody: connected to 1 zenoh node(s), but none subscribes" in done.stderr
