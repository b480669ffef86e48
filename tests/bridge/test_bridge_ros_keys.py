"""Our keys as zenoh-bridge-ros2dds and rmw_zenoh keys, and rmw_zenoh's publication attachment.

The expected strings follow the formats those projects document and use: rmw_zenoh's topic key
``<domain>/<topic without outer slashes>/<pkg>::msg::dds_::<Name>_/<type hash>`` (its TopicInfo), the
RIHS01 hash of ``std_msgs/msg/String`` that appears in rmw_zenoh examples, Humble's
``TypeHashNotSupported``, and its attachment (sequence number, source timestamp, GID) written by
zenoh's own serializer (``zenoh.ext.z_serialize`` is an independent implementation of that format).
"""

from __future__ import annotations

import pytest

from bridge.errors import CodecError
from bridge.wire.keys import Keys
from bridge.wire.ros_keys import (
    ATTACHMENT_SIZE,
    RosConfig,
    RosKeys,
    check_ros_token,
    dds_type_name,
    decode_attachment,
    encode_attachment,
    make_gid,
    topic_of_key,
    type_hash,
)

STRING_JAZZY_HASH = "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"


def test_dds_type_names() -> None:
    assert dds_type_name("std_msgs/msg/String") == "std_msgs::msg::dds_::String_"
    assert dds_type_name("geometry_msgs/msg/PointStamped") == "geometry_msgs::msg::dds_::PointStamped_"
    for bad in ("String", "std_msgs//String", "std_msgs/srv/Trigger", ""):
        with pytest.raises(CodecError):
            dds_type_name(bad)


def test_type_hash_matches_rmw_zenoh_examples() -> None:
    assert type_hash("std_msgs/msg/String", "jazzy") == STRING_JAZZY_HASH
    assert type_hash("std_msgs/msg/String", "humble") == "TypeHashNotSupported"
    h = type_hash("nav_msgs/msg/Odometry")
    assert h.startswith("RIHS01_") and len(h) == 7 + 64 and h != STRING_JAZZY_HASH


def test_ros2dds_keys_are_the_topic_without_its_slash() -> None:
    keys, rk = Keys(), RosKeys(RosConfig(mode="ros2dds"))
    ours = keys.position("ep0_c491b4f3")
    assert topic_of_key(ours) == "/mua/v1/target/ep0_c491b4f3/position"
    assert rk.publication(ours, "geometry_msgs/msg/PointStamped") == ours
    assert rk.subscription(keys.position("*"), "geometry_msgs/msg/PointStamped") == "mua/v1/target/*/position"
    assert rk.our_key(ours) == ours
    ns = RosKeys(RosConfig(mode="ros2dds", namespace="/robot1"))
    assert ns.publication(ours, "x/msg/Y") == "robot1/" + ours
    assert ns.our_key("robot1/" + ours) == ours
    with pytest.raises(CodecError):
        ns.our_key(ours)


def test_rmw_zenoh_keys() -> None:
    keys = Keys()
    rk = RosKeys(RosConfig(mode="rmw_zenoh", domain_id=7))
    odom = keys.odom("whale")
    pub = rk.publication(odom, "nav_msgs/msg/Odometry")
    assert (
        pub
        == f"7/mua/v1/target/whale/odom/nav_msgs::msg::dds_::Odometry_/{type_hash('nav_msgs/msg/Odometry')}"
    )
    sub = rk.subscription(keys.position("*"), "geometry_msgs/msg/PointStamped")
    assert sub == "7/mua/v1/target/*/position/geometry_msgs::msg::dds_::PointStamped_/*"
    assert rk.our_key(pub) == odom
    assert rk.needs_attachment
    humble = RosKeys(RosConfig(mode="rmw_zenoh", distro="humble"))
    assert humble.publication(odom, "nav_msgs/msg/Odometry").endswith("::Odometry_/TypeHashNotSupported")
    for bad in (
        "8/mua/v1/target/whale/odom/nav_msgs::msg::dds_::Odometry_/x",
        "7/odom",
        "mua/v1/target/a/odom",
    ):
        with pytest.raises(CodecError):
            rk.our_key(bad)


def test_subscription_matches_a_publication_as_zenoh_sees_it() -> None:
    import zenoh

    rk = RosKeys(RosConfig(mode="rmw_zenoh"))
    sub = zenoh.KeyExpr(rk.subscription(Keys().position("*"), "geometry_msgs/msg/PointStamped"))
    pub = zenoh.KeyExpr(rk.publication(Keys().position("drone1"), "geometry_msgs/msg/PointStamped"))
    assert sub.intersects(pub)
    other = zenoh.KeyExpr(rk.publication(Keys().position("drone1"), "geometry_msgs/msg/PoseStamped"))
    assert not sub.intersects(other)


def test_ids_must_be_ros_tokens() -> None:
    assert check_ros_token("ep0_c491b4f3") == "ep0_c491b4f3"
    for bad in ("ep0-c491b4f3", "0abc", "", "a b", "a/b"):
        with pytest.raises(CodecError):
            check_ros_token(bad)
    with pytest.raises(CodecError):
        RosKeys(RosConfig(mode="ros2dds")).publication(Keys().position("ep0-c491b4f3"), "x/msg/Y")
    with pytest.raises(CodecError):
        RosKeys(RosConfig()).publication(Keys().position("a"), "x/msg/Y")  # mode off


def test_attachment_is_what_zenoh_serializer_writes() -> None:
    import zenoh
    from zenoh.ext import Int64, UInt8, z_deserialize, z_serialize

    gid = make_gid("p0", "some/key")
    assert len(gid) == 16 and gid == make_gid("p0", "some/key") and gid != make_gid("p1", "some/key")
    for seq, t_ns in ((1, 1_700_000_000_123_456_789), (2**62, -5), (0, 0)):
        ours = encode_attachment(seq, t_ns, gid)
        theirs = z_serialize((Int64(seq), Int64(t_ns), [UInt8(b) for b in gid])).to_bytes()
        assert ours == theirs and len(ours) == ATTACHMENT_SIZE
        assert decode_attachment(ours) == (seq, t_ns, gid)
        back = z_deserialize(tuple[Int64, Int64, list[UInt8]], zenoh.ZBytes(theirs))
        assert (int(back[0]), int(back[1]), bytes(int(b) for b in back[2])) == (seq, t_ns, gid)


def test_attachment_rejects_malformed() -> None:
    good = encode_attachment(1, 2, bytes(16))
    for bad in (good[:-1], good + b"\0", good[:16] + b"\x0f" + good[17:], b""):
        with pytest.raises(CodecError):
            decode_attachment(bad)
    with pytest.raises(CodecError):
        encode_attachment(1, 2, bytes(15))
    with pytest.raises(CodecError):
        encode_attachment(2**63, 0, bytes(16))


def test_config_validation() -> None:
    for bad in (
        {"mode": "dds"},
        {"distro": "iron"},
        {"domain_id": 300},
        {"domain_id": True},
        {"map_period_s": -1.0},
        {"namespace": "/1bad"},
    ):
        with pytest.raises(ValueError):
            RosConfig(**bad)  # type: ignore[arg-type]
