"""A demo recorded (``--record``, ``--viewer save``) and played back.

The MCAP's channels carry ROS 2 schemas that the independent ``mcap_ros2`` decoder reads; the .rrd
holds the entity paths of the view; and the recording replayed into fresh services gives the same plans.
"""

from __future__ import annotations

import subprocess
import sys
import uuid
from pathlib import Path

import pytest

pytestmark = [pytest.mark.system, pytest.mark.timeout(300)]

FAST = Path(__file__).with_name("fast.toml")
EXPECTED_TYPES = {
    "position": "geometry_msgs/msg/PointStamped",
    "belief": "std_msgs/msg/String",
    "odom": "nav_msgs/msg/Odometry",
    "image": "sensor_msgs/msg/Image",
    "camera_info": "sensor_msgs/msg/CameraInfo",
    "camera_pose": "geometry_msgs/msg/PoseStamped",
    "view": "geometry_msgs/msg/PoseStamped",
    "goal": "geometry_msgs/msg/PoseStamped",
    "map": "sensor_msgs/msg/PointCloud2",
    "log": "std_msgs/msg/String",
}


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("rec") / "demo"
    prefix = f"muat{uuid.uuid4().hex[:10]}"
    cmd = [
        *(
            sys.executable,
            "-m",
            "bridge",
            "demo",
            "--out",
            str(out),
            "--config",
            str(FAST),
            "--prefix",
            prefix,
        ),
        *("--viewer", "save", str(out / "session.rrd"), "--record", str(out / "session.mcap")),
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=200)
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return out


def test_mcap_channels_have_ros2_schemas_an_independent_decoder_reads(recorded: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(recorded / "session.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary is not None
        kinds = {}
        for ch in summary.channels.values():
            schema = summary.schemas[ch.schema_id]
            assert ch.message_encoding == "cdr" and schema.encoding == "ros2msg" and schema.data
            kind = ch.topic.rsplit("/", 1)[1]
            assert EXPECTED_TYPES[kind] == schema.name, ch.topic
            kinds[kind] = summary.statistics.channel_message_counts[ch.id]
        assert set(kinds) == set(EXPECTED_TYPES)
        assert kinds["view"] == kinds["log"] == 6 and kinds["image"] == 7  # fast.toml: 6 iterations
        images = 0
        for _schema, channel, _msg, ros_msg in reader.iter_decoded_messages(log_time_order=True):
            if channel.topic.endswith("/image"):
                assert ros_msg.encoding == "32FC1" and (ros_msg.height, ros_msg.width) == (240, 320)
                assert len(ros_msg.data) == ros_msg.step * ros_msg.height
                images += 1
            elif channel.topic.endswith("/position"):
                assert ros_msg.header.frame_id == "world"
        assert images == 7


def test_the_demo_as_a_rosbag2_directory_reads_as_ros2_bag_reads_it(recorded: Path, tmp_path: Path) -> None:
    """The demo's messages through the writer ``--record DIR`` uses, read back by rosbags' ``AnyReader``
    (what ``ros2 bag info`` and ``ros2 bag play`` read): every topic with its type and count, every
    message deserialized by rosbags' own CDR reader."""
    from rosbags.highlevel import AnyReader

    from bridge.tools.record_bag import open_recorder
    from bridge.tools.replay_mcap import read_messages

    messages = read_messages(recorded / "session.mcap")
    bag = tmp_path / "demo-bag"
    rec = open_recorder(bag)
    for topic, msgtype, data, log_ns in messages:
        rec.write(topic, msgtype, data, log_ns, log_ns)
    rec.close()
    counts: dict[tuple[str, str], int] = {}
    for topic, msgtype, _data, _t in messages:
        counts[(topic, msgtype)] = counts.get((topic, msgtype), 0) + 1
    with AnyReader([bag]) as reader:
        assert {(c.topic, c.msgtype): c.msgcount for c in reader.connections} == counts
        images = 0
        for conn, _t, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic.endswith("/image"):
                assert msg.encoding == "32FC1" and (msg.height, msg.width) == (240, 320)
                images += 1
    assert images == 7 and {topic.rsplit("/", 1)[1] for topic, _ in counts} == set(EXPECTED_TYPES)


def test_rrd_holds_the_view(recorded: Path) -> None:
    from rerun.chunk import RrdReader

    paths = set(RrdReader(str(recorded / "session.rrd")).store().schema().entity_paths())
    for p in (
        "/world/estimate/map/occupied",
        "/world/estimate/map/free",
        "/world/estimate/map/frontier",
        "/world/estimate/proxy/frontier",
        "/world/estimate/proxy/occupied",
        "/world/candidates",
        "/world/view",
        "/world/camera/depth",
        "/world/belief/current/ellipse",
        "/world/belief/predicted/samples",
        "/world/truth/points",
        "/metrics/completeness",
    ):
        assert p in paths, p


def test_a_replay_into_fresh_services_gives_the_same_plans(recorded: Path, services, tmp_path: Path) -> None:
    """Also: the planner service's own view (--viewer save) and its ROS 2 outputs through rmw_zenoh keys."""
    from rerun.chunk import RrdReader

    from bridge.net.session import ZenohSettings, open_session
    from bridge.wire.ros_keys import decode_attachment
    from bridge.wire.ros_sensors import decode_pose_stamped

    config = tmp_path / "ros.toml"
    config.write_text(FAST.read_text() + '\n[ros]\nmode = "rmw_zenoh"\ndomain_id = 3\nmap_period_s = 0.5\n')
    rrd = tmp_path / "planner.rrd"
    est = services.start_service("estimator", "estimator", "--config", str(config))
    plan = services.start_service(
        "planner",
        "planner",
        "--config",
        str(config),
        "--connect",
        est.endpoints[0],
        "--viewer",
        "save",
        str(rrd),
    )
    ros_view = f"3/{services.prefix}/v1/robot/*/view/geometry_msgs::msg::dds_::PoseStamped_/*"
    seen: list[tuple[str, bytes, bytes | None]] = []
    with open_session(ZenohSettings(connect=(plan.endpoints[0],), prefix=services.prefix)) as session:

        def on_view(s: object) -> None:
            att = s.attachment  # type: ignore[attr-defined]
            seen.append((str(s.key_expr), s.payload.to_bytes(), None if att is None else att.to_bytes()))  # type: ignore[attr-defined]

        sub = session.declare_subscriber(ros_view, on_view)
        cmd = [
            *(sys.executable, "-m", "bridge", "replay", str(recorded / "session.mcap"), "--rate", "fast"),
            *("--connect", est.endpoints[0], "--connect", plan.endpoints[0], "--prefix", services.prefix),
        ]
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        sub.undeclare()
    assert "6 plans (6 same as recorded)" in done.stderr, done.stderr[-3000:]
    assert done.returncode == 0

    assert len(seen) == 6
    seqs = []
    for key, payload, attachment in seen:
        assert key.endswith("/view/geometry_msgs::msg::dds_::PoseStamped_/" + key.rsplit("/", 1)[1])
        assert key.rsplit("/", 1)[1].startswith("RIHS01_")
        t_s, _, _ = decode_pose_stamped(payload)
        assert attachment is not None
        seq, t_ns, gid = decode_attachment(attachment)
        assert t_ns == round(t_s * 1e9) and len(gid) == 16
        seqs.append(seq)
    assert seqs == sorted(seqs) and len(set(seqs)) == 6

    # The same recording again into the same services: they refuse it as already seen, and say so.
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert "refused as already seen: depth.rejected.duplicate" in again.stderr, again.stderr[-3000:]
    assert "replay into freshly started services" in again.stderr

    plan.stop(10.0)  # SIGTERM: the service closes its view, so the .rrd gets its footer
    paths = set(RrdReader(str(rrd)).store().schema().entity_paths())
    for p in (
        "/world/estimate/map/occupied",
        "/world/estimate/proxy/frontier",
        "/world/candidates",
        "/world/view",
        "/world/belief/predicted/samples",
    ):
        assert p in paths, p
