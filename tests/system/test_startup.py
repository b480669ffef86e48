"""Start-up without races: services bind the ports they report, peers that need no listener listen
nowhere, a service that cannot bind says so at once, and the helpers fail with the service's log."""

from __future__ import annotations

import json
import socket
import time
from pathlib import Path

import pytest

from bridge.net.session import ZenohSettings, listening, open_session
from bridge.tools.procs import ServiceProcess, ServiceStartError, bridge_command, wait_for_log

pytestmark = [pytest.mark.system, pytest.mark.timeout(90)]


def listening_tcp_ports(pid: int) -> set[int]:
    """TCP ports the process ``pid`` has in LISTEN state (its socket inodes matched in /proc/net/tcp*)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = fd.readlink().as_posix()
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    ports = set()
    for table in ("tcp", "tcp6"):
        for line in Path(f"/proc/{pid}/net/{table}").read_text().splitlines()[1:]:
            cols = line.split()
            if cols[3] == "0A" and cols[9] in inodes:  # 0A: TCP_LISTEN
                ports.add(int(cols[1].rsplit(":", 1)[1], 16))
    return ports


def test_port_zero_is_bound_by_the_service_and_reported_everywhere(services, probe_factory) -> None:
    est = services.start_service("estimator", "estimator", "--node-id", "e0")
    (ep,) = est.endpoints
    host, port = ep.removeprefix("tcp/").rsplit(":", 1)
    assert host == "127.0.0.1" and int(port) > 0
    assert est.pid is not None and listening_tcp_ports(est.pid) == {int(port)}
    ready = json.loads((services.log_dir / "estimator.ready").read_text())
    assert ready["listen"] == [ep] and ready["pid"] == est.pid and len(ready["zid"]) >= 16
    assert f"listening on {ep}" in est.log_text()  # visible at the default log level
    probe = probe_factory([ep])
    status = probe.status("estimator", "e0")
    assert status["listen"] == [ep]


def test_peers_started_with_only_connect_listen_nowhere(services, tmp_path: Path) -> None:
    est = services.start_service("estimator", "estimator", "--node-id", "e0")
    e_ep = est.endpoints[0]
    plan = services.start(
        "planner", "-v", "planner", "--connect", e_ep, "--node-id", "p0", ready_file=tmp_path / "p.ready"
    )
    assert plan.wait_ready(30) == []
    # It reached the estimator through the link it dialled (gossip off: no other peer is involved).
    assert wait_for_log(plan, "estimator available", 30), plan.log_text(2000)
    assert plan.pid is not None and listening_tcp_ports(plan.pid) == set()
    # A test-side session with only connect listens nowhere either (sim, probes, clients, replay).
    with open_session(ZenohSettings(connect=(e_ep,))) as session:
        assert listening(session) == []


def test_a_busy_listen_endpoint_is_one_line_and_exit_at_once(services, tmp_path: Path) -> None:
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        ep = f"tcp/127.0.0.1:{holder.getsockname()[1]}"
        t0 = time.monotonic()
        plan = services.start("planner", "planner", "--listen", ep, ready_file=tmp_path / "p.ready")
        with pytest.raises(ServiceStartError) as err:
            plan.wait_ready(30)
        assert time.monotonic() - t0 < 20.0  # an exit, not a silent wait (a loose bound: shared machine)
    assert plan.returncode() == 2
    lines = [ln for ln in plan.log_text().splitlines() if ln.startswith("mua-nbv planner:")]
    assert len(lines) == 1 and "Address already in use" in lines[0], plan.log_text()
    assert "Traceback" not in plan.log_text()
    assert "exited with code 2 before it was ready" in str(err.value) and lines[0] in str(err.value)


def test_start_service_fails_with_the_services_own_log(services) -> None:
    with pytest.raises(ServiceStartError) as err:
        services.start_service("estimator", "estimator", "--backend", "nosuch")
    assert "estimator exited with code 2" in str(err.value)
    assert "nosuch" in str(err.value)  # the service's own reason, from its log
    assert "----- estimator (exited 2)" in services.log_tails()


def test_restart_on_the_reported_endpoint(services, probe_factory, tmp_path: Path) -> None:
    """A restarted service asks for the port it had; a connected peer finds it again."""
    est = services.start_service("estimator", "estimator", "--node-id", "e0")
    ep = est.endpoints[0]
    probe = probe_factory([ep])
    assert probe.wait_alive("estimator", 10)
    est.kill9()
    again = services.start_service("estimator", "estimator", "--node-id", "e0", listen=ep)
    assert again.endpoints == [ep]
    assert probe.status("estimator", "e0", timeout_s=10.0)["listen"] == [ep]


def test_service_process_without_ready_file_cannot_wait_ready(tmp_path: Path) -> None:
    p = ServiceProcess("x", bridge_command("--help"), tmp_path / "x.log")
    with pytest.raises(ValueError):
        p.wait_ready(1.0)
