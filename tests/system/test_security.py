"""Authenticated and authorized links with real processes: mTLS and access control by role (the files
``mua-nbv certs`` writes), and the checks that hold without them (a rogue plan replier, a fake
estimator token). Who may put the map pose, the fusion outcome and the ROS 2 keys is checked by role."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from system_stack import FAST_CONFIG, read_run

from bridge.clients import ZenohPlannerPort
from bridge.net.session import ZenohSettings, listening, open_session
from bridge.tools.acl import write_role_configs
from bridge.tools.certs import make_certs
from bridge.wire.codecs import POSITION_JSON_ENCODING, PositionMsg, encode_position
from bridge.wire.keys import Keys
from bridge.wire.messages import EVERY, MESSAGES, Message
from bridge.wire.plans import encode_plan_request
from bridge.wire.pose import POSE_JSON_ENCODING, PoseMsg, encode_pose
from bridge.wire.ros_keys import RosConfig, RosKeys
from planner import PlanRequest

pytestmark = [pytest.mark.system, pytest.mark.timeout(150)]

ROLES = ("drone", "estimator", "planner", "robot", "sim", "ros")
TLS0 = "tls/127.0.0.1:0"


@pytest.fixture
def certs(tmp_path: Path, prefix: str) -> Path:
    d = tmp_path / "certs"
    make_certs(d, ROLES)
    write_role_configs(d, ROLES, prefix)
    return d


def _cfg(certs: Path, role: str) -> str:
    return str(certs / f"{role}.json5")


def _connected(session: object, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if list(session.info.peers_zid()):  # type: ignore[attr-defined]
            return True
        time.sleep(0.05)
    return False


def _put_fixes(session: object, keys: Keys, target: str, n: int, t0: float = 0.0) -> None:
    for i in range(n):
        msg = PositionMsg(t=t0 + i, x=0.5 * i, y=0.0, sigma=0.1, seq=int(t0) + i)
        session.put(keys.position(target), encode_position(msg), encoding=POSITION_JSON_ENCODING)  # type: ignore[attr-defined]
        time.sleep(0.02)


def test_certs_command_writes_a_ca_and_one_certificate_per_role(tmp_path: Path) -> None:
    out = tmp_path / "c"
    done = subprocess.run(
        [sys.executable, "-m", "bridge", "certs", "--out", str(out), "--roles", "drone,robot"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    assert {p.name for p in out.iterdir()} == {
        "ca.pem", "ca.key", "drone.pem", "drone.key", "drone.json5", "robot.pem", "robot.key", "robot.json5"
    }  # fmt: skip
    assert (out / "drone.key").stat().st_mode & 0o077 == 0
    text = subprocess.run(
        ["openssl", "x509", "-in", str(out / "drone.pem"), "-noout", "-subject", "-ext", "subjectAltName"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "CN = drone" in text and "IP Address:127.0.0.1" in text
    ok = subprocess.run(
        ["openssl", "verify", "-CAfile", str(out / "ca.pem"), str(out / "robot.pem")],
        capture_output=True,
        text=True,
    )
    assert ok.returncode == 0, ok.stderr
    cfg = json.loads((out / "robot.json5").read_text())
    assert cfg["access_control"]["default_permission"] == "deny"
    bad = subprocess.run(
        [sys.executable, "-m", "bridge", "certs", "--out", str(out), "--roles", "a b"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert bad.returncode == 2 and "not a plain name" in bad.stderr


def test_positions_only_from_the_drone_and_no_link_without_a_certificate(
    services, probe_factory, certs: Path, prefix: str
) -> None:
    est = services.start_service(
        "estimator", "estimator", "--node-id", "e0", "--zenoh-config", _cfg(certs, "estimator"),
        listen=TLS0, probe_config=_cfg(certs, "planner"),
    )  # fmt: skip
    ep = est.endpoints[0]
    assert ep.startswith("tls/127.0.0.1:")
    keys = Keys(prefix)
    probe = probe_factory([ep], _cfg(certs, "planner"))

    # No certificate: the TLS handshake fails, no link, nothing arrives.
    with open_session(ZenohSettings(connect=(ep,), prefix=prefix)) as anon:
        assert not _connected(anon, 2.0)
        _put_fixes(anon, keys, "t1", 3)
    # A valid certificate of a role that may not put positions: linked, but every fix is dropped.
    with open_session(
        ZenohSettings(connect=(ep,), prefix=prefix, zenoh_config=_cfg(certs, "robot"))
    ) as robot:
        assert _connected(robot)
        _put_fixes(robot, keys, "t1", 5)
        time.sleep(1.0)
    quiet = probe.status("estimator", "e0", timeout_s=5.0)
    assert quiet["counters"].get("received", 0) == 0, quiet
    assert "t1" not in quiet.get("targets", [])
    # The drone's fixes go through (the same payloads: only the sender's role differs).
    with open_session(
        ZenohSettings(connect=(ep,), prefix=prefix, zenoh_config=_cfg(certs, "drone"))
    ) as drone:
        assert _connected(drone)
        _put_fixes(drone, keys, "t1", 5)
        got = probe.status(
            "estimator", "e0", timeout_s=10.0, until=lambda s: s["counters"].get("accepted", 0) >= 5
        )
    assert got["counters"]["received"] == 5


def test_map_poses_only_from_the_planner_role(services, probe_factory, certs: Path, prefix: str) -> None:
    est = services.start_service(
        "estimator", "estimator", "--node-id", "e0", "--zenoh-config", _cfg(certs, "estimator"),
        listen=TLS0, probe_config=_cfg(certs, "planner"),
    )  # fmt: skip
    ep = est.endpoints[0]
    keys = Keys(prefix)
    probe = probe_factory([ep], _cfg(certs, "planner"))
    with open_session(ZenohSettings(connect=(ep,), prefix=prefix, zenoh_config=_cfg(certs, "drone"))) as d:
        assert _connected(d)
        _put_fixes(d, keys, "t1", 5)  # the target exists, so a pose from anyone allowed is applied
        probe.status("estimator", "e0", timeout_s=10.0, until=lambda s: s["counters"].get("accepted", 0) >= 5)
    pose = encode_pose(
        PoseMsg(t=4.0, x=2.05, y=0.0, yaw=0.1, cov=(0.01, 0.0, 0.0, 0.01, 0.0, 0.004), source="p0", seq=0)
    )

    def put_pose(role: str) -> None:
        settings = ZenohSettings(connect=(ep,), prefix=prefix, zenoh_config=_cfg(certs, role))
        with open_session(settings) as peer:
            assert _connected(peer)
            time.sleep(0.5)  # the estimator's pose subscriber is known to the peer
            for _ in range(3):
                peer.put(keys.pose("t1"), pose, encoding=POSE_JSON_ENCODING)
                time.sleep(0.05)
            time.sleep(1.0)

    put_pose("robot")  # a valid certificate, but a robot may not publish the map pose
    quiet = probe.status("estimator", "e0", timeout_s=5.0)["counters"]
    assert quiet.get("received_poses", 0) == 0 and quiet.get("accepted_poses", 0) == 0, quiet
    put_pose("planner")  # the same payload from the planner's role: heard (once; the copies are duplicates)
    got = probe.status(
        "estimator", "e0", timeout_s=10.0, until=lambda s: s["counters"].get("received_poses", 0) >= 3
    )["counters"]
    assert got["received_poses"] == 3 and got["accepted_poses"] == 1, got


def _heard_from(certs: Path, prefix: str, key: str, roles: tuple[str, ...]) -> list[str]:
    """Which of ``roles`` (in turn, each its own mTLS session) get a put on ``key`` through to a
    listening session (role ``estimator``, which may receive anything the ACL lets in)."""
    import queue

    got: queue.Queue[str] = queue.Queue()
    listener_settings = ZenohSettings(listen=(TLS0,), prefix=prefix, zenoh_config=_cfg(certs, "estimator"))
    with open_session(listener_settings) as listener:
        sub = listener.declare_subscriber(key, lambda s: got.put(s.payload.to_bytes().decode()))
        for role in roles:
            settings = ZenohSettings(
                connect=tuple(listening(listener)), prefix=prefix, zenoh_config=_cfg(certs, role)
            )
            with open_session(settings) as peer:
                assert _connected(peer), role
                time.sleep(0.5)  # the subscription reached the peer
                for _ in range(3):
                    peer.put(key, role.encode())
                    time.sleep(0.05)
                time.sleep(0.5)
        sub.undeclare()
    heard: list[str] = []
    while not got.empty():
        heard.append(got.get())
    return sorted(set(heard))


def test_ros_keys_and_planner_outputs_only_from_their_roles(certs: Path, prefix: str) -> None:
    keys = Keys(prefix)
    rmw = RosKeys(RosConfig(mode="rmw_zenoh", domain_id=0, distro="humble"))
    from bridge.wire.ros import ODOMETRY, POINT_STAMPED
    from bridge.wire.ros_sensors import IMAGE, POSE_STAMPED

    rows = [  # key, the roles trying it, who gets through
        (rmw.publication(keys.position("w"), POINT_STAMPED), ("robot", "planner", "drone"), ["drone"]),
        (rmw.publication(f"{keys.root}/robot/r1/depth/image", IMAGE), ("drone", "robot"), ["robot"]),
        (f"{keys.root}/robot/r1/depth/image", ("planner", "robot"), ["robot"]),  # ros2dds: our key
        (rmw.publication(f"{keys.root}/robot/r1/view", POSE_STAMPED), ("robot", "planner"), ["planner"]),
        (rmw.publication(keys.odom("w"), ODOMETRY), ("drone", "planner", "ros"), ["ros"]),
        (keys.position("w"), ("robot", "ros"), ["ros"]),  # the gateway relays ROS positions
        (f"{keys.root}/robot/r1/fusion", ("robot", "drone", "planner"), ["planner"]),
        (f"{keys.root}/robot/r1/plan/log", ("robot", "planner"), ["planner"]),
    ]
    for key, roles, allowed in rows:
        assert _heard_from(certs, prefix, key, roles) == allowed, key


def _put_rows() -> list[Message]:
    return [m for m in MESSAGES if "put" in m.sends and m.producers != EVERY]


@pytest.mark.parametrize("message", _put_rows(), ids=[m.name for m in _put_rows()])
def test_each_message_of_the_table_gets_through_only_from_its_producers(
    message: Message, certs: Path, prefix: str
) -> None:
    """Real mTLS sessions with the written configs: one producer and one other role put on the key."""
    key = message.key_expr(Keys(prefix).root).replace("*", "x1")
    producer = message.producers[0]
    outsider = next(r for r in ROLES if r not in message.producers)
    assert _heard_from(certs, prefix, key, (outsider, producer)) == [producer], key


def test_the_acl_names_the_ros_keys_of_the_configured_bridge() -> None:
    import zenoh

    from bridge.tools.acl import access_control

    def rules(ros: RosConfig | None) -> dict[str, list[str]]:
        table = access_control("mua", ros=ros)
        for r in table["rules"]:
            for k in r["key_exprs"]:
                zenoh.KeyExpr(k)  # every one a valid key expression (raises otherwise)
        return {r["id"]: r["key_exprs"] for r in table["rules"]}

    both = rules(None)
    assert "*/mua/v1/target/*/position/geometry_msgs::msg::dds_::PointStamped_/*" in both["position"]
    assert "@ros2_lv/**" in both["common"] and both["odom_ros"]
    ns = rules(RosConfig(mode="ros2dds", namespace="fleet"))
    assert "fleet/mua/v1/target/*/position" in ns["position"] and "odom_ros" not in ns
    assert "fleet/mua/v1/robot/*/map" in ns["map"] and "@ros2_lv/**" not in ns["common"]
    dom = rules(RosConfig(mode="rmw_zenoh", domain_id=3))
    assert dom["odom_ros"] == ["3/mua/v1/target/*/odom/nav_msgs::msg::dds_::Odometry_/*"]
    off = rules(RosConfig())
    outside = [k for ks in off.values() for k in ks if not k.startswith(("mua/v1/", "@adv/", "**"))]
    assert outside == [] and "odom_ros" not in off
    for table in (both, ns, dom, off):  # the map pose and the fusion outcome: their own rules only
        assert table["pose"] == ["mua/v1/target/*/pose"] and table["fusion"] == ["mua/v1/robot/*/fusion"]
        assert not any(
            k.endswith(("/pose", "/fusion"))
            for r, ks in table.items()
            if r not in ("pose", "fusion", "declarations", "egress")
            for k in ks
        )


def test_plan_replies_only_from_the_planner_role(services, certs: Path, prefix: str) -> None:
    """A peer with a valid certificate but not the planner's role answers plan queries: dropped."""
    plan = services.start_service(
        "planner", "planner", "--node-id", "p0", "--zenoh-config", _cfg(certs, "planner"),
        listen=TLS0, probe_config=_cfg(certs, "robot"),
    )  # fmt: skip
    planner_zid = json.loads((services.log_dir / "planner.ready").read_text())["zid"]
    keys = Keys(prefix)
    robot_settings = ZenohSettings(
        listen=(TLS0,), connect=(plan.endpoints[0],), prefix=prefix, zenoh_config=_cfg(certs, "robot")
    )
    with open_session(robot_settings) as robot:
        rogue_settings = ZenohSettings(
            connect=tuple(listening(robot)), prefix=prefix, zenoh_config=_cfg(certs, "drone")
        )
        with open_session(rogue_settings) as rogue:
            asked = []

            def answer(query):  # type: ignore[no-untyped-def]
                asked.append(1)
                query.reply(query.key_expr, b'{"rogue": true}')

            qbl = rogue.declare_queryable(keys.plan("r1"), answer)
            time.sleep(1.0)
            request = PlanRequest(
                t_s=0.0, dt_s=1.0, robot_pose=(0.0, -1.7, 1.57), limits=(1.0, 1.6), rng_seed=1
            )
            import zenoh

            replies = robot.get(
                keys.plan("r1"),
                payload=encode_plan_request(request, "r1"),
                timeout=20.0,
                target=zenoh.QueryTarget.ALL,
                consolidation=zenoh.ConsolidationMode.NONE,
            )
            repliers = [str(r.replier_id.zid) for r in replies if r.replier_id is not None]
            qbl.undeclare()
    assert asked, "the rogue never saw the query: the test proves nothing"
    assert repliers == [planner_zid]


def test_an_episode_completes_under_mtls_and_access_control(services, certs: Path, tmp_path: Path) -> None:
    cfg = str(FAST_CONFIG)
    est = services.start_service(
        "estimator", "estimator", "--config", cfg, "--zenoh-config", _cfg(certs, "estimator"),
        listen=TLS0, probe_config=_cfg(certs, "planner"),
    )  # fmt: skip
    e_ep = est.endpoints[0]
    plan = services.start_service(
        "planner", "planner", "--connect", e_ep, "--config", cfg, "--zenoh-config", _cfg(certs, "planner"),
        listen=TLS0, probe_config=_cfg(certs, "robot"),
    )  # fmt: skip
    out = tmp_path / "out"
    sim = services.start_sim(
        (e_ep, plan.endpoints[0]), cfg, "--seed", "2", "--out", str(out), "--zenoh-config", _cfg(certs, "sim")
    )
    assert sim.wait(120) == 0, sim.log_text(3000)
    run = read_run(out)
    assert len(run["completeness"]) >= 2 and run["completeness"][-1] > run["completeness"][0]
    # every plan had its belief through the access control: degraded only where no view was in reach
    reasons = [it.get("degraded_reason") for it in run["iterations"][1:] if it.get("degraded")]
    assert all(r.startswith("no candidate reachable") for r in reasons), reasons


def test_a_rogue_plan_queryable_is_ignored(services, prefix: str) -> None:
    """No ACL: two rogues answer the robot's plan query (one at once, one 0.3 s after the planner) with
    a pose far out of reach; the client keeps the bound planner's reply."""
    e_ep = services.start_service("estimator", "estimator", "--node-id", "e0").endpoints[0]
    plan = services.start_service("planner", "planner", "--node-id", "p0", "--connect", e_ep)
    keys = Keys(prefix)
    robot_settings = ZenohSettings(
        listen=("tcp/127.0.0.1:0",), connect=(plan.endpoints[0], e_ep), prefix=prefix
    )
    with open_session(robot_settings) as robot:
        _put_fixes(robot, keys, "r2", 3)  # the target the planner asks the estimator about
        rogue_settings = ZenohSettings(connect=tuple(listening(robot)), prefix=prefix)
        with open_session(rogue_settings) as rogue:
            from bridge.wire.plans import encode_plan_reply

            port = ZenohPlannerPort(robot, keys, "r2", timeout_s=20.0, retries=0)
            request = PlanRequest(
                t_s=0.0, dt_s=1.0, robot_pose=(0.0, -1.7, 1.57), limits=(1.0, 1.6), rng_seed=1
            )
            genuine = port.plan(request)  # the planner alone, to forge a plausible reply from
            far = genuine.best.__class__(**{**genuine.best.__dict__, "base_pose": (99.0, -99.0, 3.0)})
            forged = encode_plan_reply(
                genuine.__class__(**{**genuine.__dict__, "best": far, "degraded": False})
            )
            asked = []

            def early(query):  # type: ignore[no-untyped-def]
                asked.append("early")
                query.reply(query.key_expr, forged)

            def late(query):  # type: ignore[no-untyped-def]
                asked.append("late")
                time.sleep(0.3)
                query.reply(query.key_expr, forged)

            queryables = [
                rogue.declare_queryable(keys.plan("r2"), early),
                rogue.declare_queryable(keys.plan("r2"), late),
            ]
            time.sleep(0.5)
            for _ in range(3):
                result = port.plan(request)
                x, y, _yaw = result.best.base_pose
                assert np.hypot(x - 0.0, y + 1.7) <= 1.0 + 1e-6, result.best.base_pose
            for q in queryables:
                q.undeclare()
            port.close()
    assert "early" in asked and "late" in asked
    assert port.refused["foreign"] >= 3


def test_a_dead_estimator_with_a_fake_token_is_reported_lost(services, probe_factory, prefix: str) -> None:
    est = services.start_service("estimator", "estimator", "--node-id", "e0")
    plan = services.start_service(
        "planner", "planner", "-v", "--connect", est.endpoints[0], "--node-id", "p0"
    )
    probe = probe_factory([plan.endpoints[0]])
    up = probe.status("planner", "p0", timeout_s=10.0, until=lambda s: s["estimator_alive"])
    assert up["counters"]["estimator_up"] == 1
    keys = Keys(prefix)
    with open_session(ZenohSettings(connect=(plan.endpoints[0],), prefix=prefix)) as rogue:
        token = rogue.liveliness().declare_token(keys.alive("estimator", "fake"))
        time.sleep(0.5)
        est.kill9()
        t_kill = time.monotonic()
        lost = probe.status("planner", "p0", timeout_s=10.0, until=lambda s: not s["estimator_alive"])
        waited = time.monotonic() - t_kill
        token.undeclare()
    assert lost["counters"]["estimator_lost"] == 1
    assert waited < 8.0  # within the silence window (3 s) plus a status period, on a loaded machine
    assert "estimator lost (a liveliness token but nothing from it for" in plan.log_text()
