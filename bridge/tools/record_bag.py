"""The two recording formats: one MCAP file (``--out FILE.mcap``), or a rosbag2 directory (any other
``--out`` path: ``metadata.yaml`` beside one ``.mcap``), which ``ros2 bag info``, ``ros2 bag play`` and
rosbags' ``AnyReader`` open. The channels and messages are the same (``bridge.tools.record``); rosbag2
keeps one time per message (the arrival time, ns), so a message's own stamp stays in its header only.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from bridge.wire import ros as ros_msgs


class Rosbag2Recorder:
    """Writes ROS 2 channels into a new rosbag2 directory (MCAP storage); the directory must not exist."""

    def __init__(self, path: str | Path) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.path = Path(path)
        if self.path.exists():
            from bridge.errors import BridgeError

            raise BridgeError(f"record: {self.path} exists; a rosbag2 directory is written new")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections: dict[str, Any] = {}

    def write(self, topic: str, msgtype: str, cdr: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        conn = self._connections.get(topic)
        if conn is None:
            conn = self._writer.add_connection(topic, msgtype, typestore=ros_msgs.typestore())
            self._connections[topic] = conn
        self._writer.write(conn, log_time_ns, cdr)

    def close(self) -> None:
        self._writer.close()


class McapRecorder:
    """Writes ROS 2 channels to one ``.mcap`` file (zstd chunks), schemas from the rosbags typestore."""

    def __init__(self, path: str | Path) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # closed in close()
        self._writer = Writer(self._file, compression=CompressionType.ZSTD)
        self._writer.start(profile="ros2", library="mua-nbv")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}

    def _channel(self, topic: str, msgtype: str) -> int:
        if topic not in self._channels:
            if msgtype not in self._schemas:
                text = ros_msgs.typestore().generate_msgdef(msgtype, ros_version=2)[0]
                self._schemas[msgtype] = self._writer.register_schema(msgtype, "ros2msg", text.encode())
            self._channels[topic] = self._writer.register_channel(topic, "cdr", self._schemas[msgtype])
        return self._channels[topic]

    def write(self, topic: str, msgtype: str, cdr: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        self._writer.add_message(self._channel(topic, msgtype), log_time_ns, cdr, publish_time_ns)

    def close(self) -> None:
        self._writer.finish()
        self._file.close()


def open_recorder(path: str | Path) -> Any:
    """A ``.mcap`` path: one MCAP file; any other path: a rosbag2 directory."""
    return McapRecorder(path) if str(path).endswith(".mcap") else Rosbag2Recorder(path)


def is_rosbag2(path: str | Path) -> bool:
    """True for a rosbag2 directory (it has ``metadata.yaml``)."""
    return Path(path).is_dir() and (Path(path) / "metadata.yaml").is_file()


def read_rosbag2(path: str | Path) -> list[tuple[str, str, bytes, int]]:
    """``[(topic, msgtype, cdr, log_time_ns)]`` of a rosbag2 directory, in time order."""
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(path)], default_typestore=ros_msgs.typestore()) as reader:
        return [(c.topic, c.msgtype, bytes(raw), int(t)) for c, t, raw in reader.messages()]
