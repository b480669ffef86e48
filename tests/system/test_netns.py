"""Separate hosts: estimator, planner and simulator in three Linux network namespaces on one bridged
LAN (10.77.0.0/24, created inside the namespaces only), completing an episode over real veth links —
with the same result as the in-process episode. Skipped with the reason where `ip netns` is not allowed."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from system_stack import FAST_CONFIG, first_difference, in_process_run, network_log, read_run

from bridge.procs import NetnsLan, netns_unavailable_reason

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
    e_ep, p_ep = f"tcp/{lan.address(0)}:7447", f"tcp/{lan.address(1)}:7448"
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
    sim = services.start(
        "sim",
        "sim",
        "--connect",
        e_ep,
        "--connect",
        p_ep,
        "--config",
        cfg,
        "--seed",
        "5",
        "--out",
        str(out),
        prefix=tuple(lan.exec_prefix(2)),
    )
    assert sim.wait(100) == 0, sim.log_text(4000)
    assert all(p.running() for p in services.procs[:2])

    net = network_log(out)
    assert net["endpoints"]["connect"] == [e_ep, p_ep]
    assert not any(p["degraded"] or p["attempts"] > 1 for p in net["plans"])
    remote, local = read_run(out), in_process_run(FAST_CONFIG, seed=5)
    assert remote == local, first_difference(remote, local)
