"""Every example runs as its README shows: the track into a real estimator (every fix accepted), the
ROS config loaded by each service's loader and the gateway started with it, and the two-host
walkthrough in two network namespaces (skipped with the reason where namespaces are not permitted)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from bridge.cli.launcher import load_tables
from bridge.tools.netns import netns_unavailable_reason
from bridge.tools.procs import ServiceProcess, bridge_command, wait_for_log
from bridge.tools.replay import read_rows
from bridge.wire.ros_keys import ros_config

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
FAST = ROOT / "tests" / "system" / "fast.toml"

pytestmark = pytest.mark.system


def _service(tmp_path: Path, name: str, *args: str) -> ServiceProcess:
    return ServiceProcess(
        name, bridge_command(*args), tmp_path / f"{name}.log", ready_file=tmp_path / f"{name}.ready"
    ).start()


@pytest.mark.timeout(120)
def test_the_track_replays_into_an_estimator(tmp_path: Path, prefix: str) -> None:
    rows, skipped = read_rows(EXAMPLES / "track.csv")
    assert len(rows) == 61 and not skipped
    est = _service(tmp_path, "estimator", "estimator", "--listen", "tcp/127.0.0.1:0", "--prefix", prefix)
    try:
        ep = est.wait_ready(60.0)
        assert ep, est.log_text(3000)
        done = subprocess.run(
            [
                *bridge_command(
                    "replay", str(EXAMPLES / "track.csv"), "--target-id", "whale", "--rate", "fast"
                ),
                *("--connect", ep[0], "--prefix", prefix),
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert done.returncode == 0, done.stderr
        assert "received 61, accepted 61, rejected 0" in done.stderr
        assert "\r" not in done.stderr and "row/s" not in done.stderr  # no progress bar into a pipe
    finally:
        est.stop(5.0)


@pytest.mark.timeout(120)
def test_the_ros_config_loads_everywhere_and_starts_the_gateway(
    tmp_path: Path, prefix: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", "3")
    tables = load_tables(EXAMPLES / "ros.toml")
    ros = ros_config(tables, EXAMPLES / "ros.toml")
    assert ros.mode == "rmw_zenoh" and ros.domain_id == 3
    est = _service(tmp_path, "estimator", "estimator", "--listen", "tcp/127.0.0.1:0", "--prefix", prefix)
    gw = None
    try:
        ep = est.wait_ready(60.0)
        assert ep, est.log_text(3000)
        gw = ServiceProcess(
            "ros",
            bridge_command(
                "ros", "--config", str(EXAMPLES / "ros.toml"), "--connect", ep[0], "--prefix", prefix
            ),
            tmp_path / "ros.log",
        ).start()
        assert wait_for_log(gw, "ros gateway ros0: mode=rmw_zenoh", 30.0), gw.log_text(3000)
        assert gw.running(), gw.log_text(3000)
    finally:
        if gw is not None:
            gw.stop(5.0)
        est.stop(5.0)


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_the_two_host_walkthrough_runs_in_network_namespaces(tmp_path: Path) -> None:
    reason = netns_unavailable_reason()
    if reason:
        pytest.skip(reason)
    out = tmp_path / "two-hosts"
    done = subprocess.run(
        [sys.executable, str(EXAMPLES / "two_hosts_netns.py"), "--out", str(out), "--config", str(FAST)],
        capture_output=True,
        text=True,
        timeout=280,
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    assert "simulator exit code 0" in done.stdout
    assert (out / "results.json").is_file()
