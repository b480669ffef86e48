"""Separate hosts: estimator, planner and simulator in three Linux network namespaces on one bridged
LAN (10.77.0.0/24, created inside the namespaces only), completing an episode over real veth links —
with the same result as the in-process episode. Skipped with the reason where `ip netns` is not allowed."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from system_stack import FAST_CONFIG, first_difference, in_process_run, network_log, read_run

from bridge.tools.netns import NetnsLan, netns_unavailable_reason
from bridge.tools.procs import wait_for_log

pytestmark = [pytest.mark.system, pytest.mark.timeout(150)]


@pytest.fixture
def lan() -> Iterator[NetnsLan]:
    reason = netns_unavailable_reason()
    if reason:
        pytest.skip(reason)
    net = NetnsLan(3).up()
    try:
        yield net
    finally:
        net.down()


def test_episode_across_three_network_namespaces(lan: NetnsLan, services, tmp_path: Path) -> None:
    e_ep, p_ep = f"tcp/{lan.address(0)}:7460", f"tcp/{lan.address(1)}:7461"
    cfg = str(FAST_CONFIG)
    services.start(
        "estimator", "estimator", "--listen", e_ep, "--config", cfg, prefix=tuple(lan.exec_prefix(0))
    )
    services.start(
        "planner",
        "planner",
        "--listen",
        p_ep,
        "--connect",
        e_ep,
        "--config",
        cfg,
        prefix=tuple(lan.exec_prefix(1)),
    )
    out = tmp_path / "out"
    sim = services.start_sim(
        (e_ep, p_ep), cfg, "--seed", "5", "--out", str(out), prefix=tuple(lan.exec_prefix(2))
    )
    assert sim.wait(100) == 0, sim.log_text(4000)
    assert all(p.running() for p in services.procs[:2])

    net = network_log(out)
    assert net["endpoints"]["connect"] == [e_ep, p_ep]
    assert not any(p["degraded"] or p["attempts"] > 1 for p in net["plans"])
    remote, local = read_run(out), in_process_run(FAST_CONFIG, seed=5)
    assert remote == local, first_difference(remote, local)


def _log_time(line: str) -> float:
    """Epoch seconds of a log line stamped by the CLI's logging format (local time, milliseconds)."""
    stamp, ms = line[:23].split(",")
    return time.mktime(time.strptime(stamp, "%Y-%m-%d %H:%M:%S")) + int(ms) / 1000.0


def test_planner_notices_a_dead_link_within_two_seconds(lan: NetnsLan, services) -> None:
    """No FIN, no RST: the estimator's link goes down, only the 1 s lease can tell. Then it comes back."""
    e_ep, p_ep = f"tcp/{lan.address(0)}:7460", f"tcp/{lan.address(1)}:7461"
    services.start("estimator", "estimator", "--listen", e_ep, prefix=tuple(lan.exec_prefix(0)))
    plan = services.start(
        "planner", "-v", "planner", "--listen", p_ep, "--connect", e_ep, prefix=tuple(lan.exec_prefix(1))
    )
    assert wait_for_log(plan, "planner p0 up", 30), plan.log_text(3000)
    assert "estimator available" in plan.log_text()  # it waits for the estimator before announcing itself

    t_down = time.time()
    lan.set_link(0, up=False)
    assert wait_for_log(plan, "estimator lost", 10), plan.log_text(3000)
    line = next(ln for ln in plan.log_text().splitlines() if "estimator lost" in ln)
    assert _log_time(line) - t_down < 2.0, f"lost after {_log_time(line) - t_down:.2f} s"

    lan.set_link(0, up=True)
    deadline = time.monotonic() + 15
    while time.monotonic() < deadline and plan.log_text().count("estimator available") < 2:
        time.sleep(0.1)
    assert plan.log_text().count("estimator available") == 2, plan.log_text(3000)
    assert plan.running()
