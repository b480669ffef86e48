"""Durable maps with real processes: a planner killed with -9 and restarted on its ``--state-dir``
carries on from its checkpoint, and its final map equals, voxel for voxel, the map of a planner that
fused the same frames without a crash (on a machine with every core busy); a torn checkpoint is
refused, counted, and the map starts empty."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from system_payloads import synthetic_frame

from bridge.clients import ZenohEstimatorPort, ZenohPlannerPort
from mapping import MapConfig
from mapping.checkpoint import decode

pytestmark = [pytest.mark.system, pytest.mark.timeout(150)]

ROBOT = "rob"


def _planner(services: Any, name: str, e_ep: str, state: Path, config: Path, listen: str = "tcp/127.0.0.1:0"):  # type: ignore[no-untyped-def]
    args = (
        "planner",
        "--connect",
        e_ep,
        "--node-id",
        name,
        "--state-dir",
        str(state),
        "--config",
        str(config),
    )
    return services.start_service(name, *args, listen=listen)


def _send(est: Any, port: Any, ks: range) -> None:
    for k in ks:
        xy = (0.1 * k, 0.0)
        est.update(float(k), np.array(xy))
        port.integrate(synthetic_frame(t_s=float(k), object_xy=xy, seq=k))


def test_kill9_of_the_planner_restores_its_map_and_loses_no_frame(
    services: Any, probe_factory: Any, tmp_path: Path, cpu_hog: Any
) -> None:
    config = tmp_path / "planner.toml"
    config.write_text("[planner_node]\ncheckpoint_frames = 2\ncheckpoint_s = 60.0\n")
    e_ep = services.start_service("estimator", "estimator", "--node-id", "e0").endpoints[0]
    crash, calm = tmp_path / "crash", tmp_path / "calm"
    p0 = _planner(services, "p0", e_ep, crash, config)
    p1 = _planner(services, "p1", e_ep, calm, config)  # the same frames, never killed
    probe = probe_factory([e_ep, p0.endpoints[0], p1.endpoints[0]])
    est = ZenohEstimatorPort(probe.session, probe.keys, ROBOT, timeout_s=5.0)
    port = ZenohPlannerPort(probe.session, probe.keys, ROBOT, 20.0, 0, outcome_timeout_s=0.0)
    fused = lambda n: lambda s: s["robots"].get(ROBOT, {}).get("frames_fused") == n  # noqa: E731

    assert port.presence.wait_alive(30.0)  # else the first frames are only kept for resending
    _send(est, port, range(4))
    probe.status("planner", "p0", timeout_s=30.0, until=fused(4))
    assert (crash / f"map-{ROBOT}.ckpt").exists()
    p0.kill9()
    services.procs.remove(p0)
    p0 = _planner(services, "p0", e_ep, crash, config, listen=p0.endpoints[0])
    probe.status("planner", "p0", timeout_s=30.0)  # the probe's link to the new p0 is up
    _send(est, port, range(4, 6))
    after = probe.status("planner", "p0", timeout_s=30.0, until=fused(6))
    probe.status("planner", "p1", timeout_s=30.0, until=fused(6))
    assert after["counters"]["checkpoint.restored"] == 1, after
    # When the client sends frames 0..3 again to the restarted planner (it does once it sees the planner
    # come back), the checkpoint holds them: refused as duplicates, never fused twice.
    dups = after["counters"].get("depth.rejected.duplicate", 0)
    assert dups in (0, 4) and after["robots"][ROBOT]["frames_handled"] == 6 + dups, after
    for p in (p0, p1):
        assert p.stop(10.0) == 0  # SIGTERM: the last checkpoint is written
    cfg = MapConfig()
    got, meta = decode((crash / f"map-{ROBOT}.ckpt").read_bytes(), cfg)
    ref, _ = decode((calm / f"map-{ROBOT}.ckpt").read_bytes(), cfg)
    assert meta["frames_fused"] == 6 and got.n_frames == ref.n_frames == 6
    assert np.array_equal(got.log_odds, ref.log_odds) and np.array_equal(got.labels, ref.labels)

    # A torn checkpoint (truncated): refused with its reason, counted, the robot starts from an empty map.
    path = crash / f"map-{ROBOT}.ckpt"
    path.write_bytes(path.read_bytes()[:1000])
    p2 = _planner(services, "p2", e_ep, crash, config)
    probe2 = probe_factory([e_ep, p2.endpoints[0]])
    port2 = ZenohPlannerPort(probe2.session, probe2.keys, ROBOT, 20.0, 0, outcome_timeout_s=0.0)
    port2.integrate(synthetic_frame(t_s=5.0, object_xy=(0.5, 0.0), seq=10))
    fresh = probe2.status("planner", "p2", timeout_s=30.0, until=fused(1))
    assert fresh["counters"]["checkpoint.rejected.torn"] == 1, fresh
    assert "checkpoint.restored" not in fresh["counters"], fresh
    est.close()
    port.close()
    port2.close()
