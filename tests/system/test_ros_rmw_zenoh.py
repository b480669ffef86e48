"""``mua-nbv ros`` in rmw_zenoh mode with real estimator and planner processes, seen as rmw_zenoh's tools
see it: its liveliness tokens list the plan service, and a GetPlan call made the way an rmw_zenoh client
makes it (a get with target ALL_COMPLETE, CDR request, the ``<qqB16s`` attachment) is answered with CDR
and the attachment copied back, and the path is the Zenoh plan query's answer for the same inputs."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
import zenoh

from bridge.clients import ZenohEstimatorPort, ZenohPlannerPort
from bridge.wire.ros_keys import decode_attachment, encode_attachment
from bridge.wire.ros_plan import GET_PLAN_HASH, decode_get_plan_response, encode_get_plan_request
from bridge.wire.ros_sensors import R_from_quaternion
from mapping.geometry import planar_T
from planner import PlanRequest
from planner.request import plan_seed

pytestmark = [pytest.mark.system, pytest.mark.timeout(180)]
HERE = Path(__file__).parent
ID = "rzep"


def _T(pose) -> np.ndarray:  # type: ignore[no-untyped-def]
    p, o = pose.position, pose.orientation
    T = np.eye(4)
    T[:3, :3] = R_from_quaternion(o.x, o.y, o.z, o.w)
    T[:3, 3] = [p.x, p.y, p.z]
    return T


def test_plan_service_over_rmw_zenoh_keys(services, probe_factory, tmp_path: Path) -> None:
    e_ep = services.start_service("estimator", "estimator", "--node-id", "e0").endpoints[0]
    p_ep = services.start_service(
        "planner", "planner", "--connect", e_ep, "--node-id", "p0", "--config", str(HERE / "fast.toml")
    ).endpoints[0]
    cfg = tmp_path / "rmw.toml"
    cfg.write_text(
        f'[ros]\nmode = "rmw_zenoh"\ndomain_id = 4\ntargets = ["{ID}"]\nrobots = ["{ID}"]\n'
        "plan_timeout_s = 30.0\nplan_limits = [1.0, 1.6]\n"
    )
    g_ep = services.start_service(
        "ros", "ros", "--connect", e_ep, "--connect", p_ep, "--config", str(cfg), "--node-id", "gw"
    ).endpoints[0]
    probe = probe_factory([e_ep, p_ep, g_ep])
    est = ZenohEstimatorPort(probe.session, probe.keys, ID, timeout_s=10.0)
    for i in range(5):
        est.update(0.2 * i, np.array([0.1 * i, 0.0]))
    est.close()

    deadline = time.monotonic() + 20.0  # the gateway's tokens reach a new peer shortly after it connects
    while True:
        got = probe.session.liveliness().get("@ros2_lv/4/**", timeout=3.0)
        tokens = [str(r.ok.key_expr) for r in got if r.ok]
        ss = [t for t in tokens if "/SS/" in t]
        if ss or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert len(ss) == 1 and f"%{probe.keys.prefix}%v1%robot%{ID}%plan/nav_msgs::srv::dds_::GetPlan_/" in ss[0]
    assert any("/NN/%/%/mua_nbv_gw" in t for t in tokens)

    robot, t_s = (0.4, -1.2, np.pi / 2), 0.8
    request = encode_get_plan_request(planar_T(*robot), t_s, t_s + 1.0)
    gid = bytes(range(16))
    # the exact key, as rmw_zenoh's client asks it: a complete queryable answers ALL_COMPLETE only for
    # queries its key includes (a wildcard get would find none)
    service = f"4/{probe.keys.root}/robot/{ID}/plan/nav_msgs::srv::dds_::GetPlan_/{GET_PLAN_HASH}"
    replies = list(
        probe.session.get(
            service,
            payload=request,
            attachment=encode_attachment(42, 123, gid),
            target=zenoh.QueryTarget.ALL_COMPLETE,
            consolidation=zenoh.ConsolidationMode.NONE,
            timeout=40.0,
        )
    )
    oks = [r.ok for r in replies if r.ok is not None]
    assert len(oks) == 1, [r.err.payload.to_bytes() for r in replies if r.err is not None]
    seq, _, echoed = decode_attachment(oks[0].attachment.to_bytes())
    assert seq == 42 and echoed == gid
    path = decode_get_plan_response(oks[0].payload.to_bytes()).plan
    assert len(path.poses) == 2

    port = ZenohPlannerPort(probe.session, probe.keys, ID, 30.0, 0, outcome_timeout_s=0.0)
    ours = port.plan(
        PlanRequest(
            t_s=t_s, dt_s=1.0, robot_pose=robot, limits=(1.0, 1.6), rng_seed=plan_seed(0, 1), iteration=1
        )
    )
    port.close()
    x, y, yaw = ours.best.base_pose
    np.testing.assert_allclose(_T(path.poses[0].pose), planar_T(x, y, yaw), atol=1e-9)
    np.testing.assert_allclose(_T(path.poses[1].pose), ours.best.T_world_cam, atol=1e-9)
