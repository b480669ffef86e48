"""``mua-nbv record --out DIR``: a rosbag2 directory (``metadata.yaml`` beside the ``.mcap``) that
rosbags' ``AnyReader`` (what ``ros2 bag info`` reads) opens with every topic, type and count, holding the
same messages as the single-file MCAP, which replay reads either way; recorded live from a Zenoh session."""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from bridge.errors import BridgeError
from bridge.net.session import ZenohSettings, open_session
from bridge.tools.record import STRING, encode_string, record
from bridge.tools.record_bag import is_rosbag2, open_recorder
from bridge.tools.replay_mcap import read_messages
from bridge.wire import codecs, ros

pytestmark = pytest.mark.bridge


def _messages() -> list[tuple[str, str, bytes, int, int]]:
    log = json.dumps({"request": {"t_s": 0.0}, "best_index": 3})
    return [
        ("/mua/v1/target/a/position", ros.POINT_STAMPED, ros.encode_point_stamped(0.0, 1.0, 2.0), 10, 0),
        ("/mua/v1/target/a/position", ros.POINT_STAMPED, ros.encode_point_stamped(1.0, 1.5, 2.0), 20, 1),
        ("/mua/v1/robot/a/plan/log", STRING, encode_string(log), 21, 21),
    ]


def test_the_same_messages_as_the_mcap_file(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    paths = [tmp_path / "s.mcap", tmp_path / "bag"]
    for p in paths:
        rec = open_recorder(p)
        for m in _messages():
            rec.write(*m)
        rec.close()
    bag = paths[1]
    assert is_rosbag2(bag) and not is_rosbag2(paths[0])
    assert (bag / "metadata.yaml").is_file() and len(list(bag.glob("*.mcap"))) == 1
    with AnyReader([bag]) as reader:
        types = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        assert reader.message_count == 3
    assert types == {
        "/mua/v1/target/a/position": (ros.POINT_STAMPED, 2),
        "/mua/v1/robot/a/plan/log": (STRING, 1),
    }
    assert read_messages(bag) == read_messages(paths[0])
    with pytest.raises(BridgeError, match="exists"):
        open_recorder(bag)


def test_recorded_live_into_a_rosbag2_directory(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader

    settings = ZenohSettings(listen=("tcp/127.0.0.1:0",), prefix=f"bag{time.monotonic_ns() % 10**8}")
    keys = settings.keys
    out = tmp_path / "live"
    with open_session(settings) as session:
        stop, ready = threading.Event(), threading.Event()
        result: dict = {}
        worker = threading.Thread(target=lambda: result.update(stats=record(session, keys, out, stop, ready)))
        worker.start()
        assert ready.wait(5.0)
        for i in range(5):
            msg = codecs.PositionMsg(t=0.1 * i, x=float(i), y=0.0)
            session.put(
                keys.position("t1"), codecs.encode_position_cdr(msg), encoding=codecs.POSITION_CDR_ENCODING
            )
        time.sleep(0.5)
        stop.set()
        worker.join(10.0)
    assert result["stats"].written == {f"/{keys.root}/target/t1/position": 5}
    with AnyReader([out]) as reader:
        (conn,) = reader.connections
        xs = [reader.deserialize(raw, c.msgtype).point.x for c, _, raw in reader.messages()]
    assert conn.msgtype == ros.POINT_STAMPED and xs == [0.0, 1.0, 2.0, 3.0, 4.0]
    assert np.all(np.diff([t for *_, t in read_messages(out)]) >= 0)
