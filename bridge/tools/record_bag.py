"""Recordings as rosbag2 directories (``metadata.yaml`` beside one ``.mcap``), which ``ros2 bag info``,
``ros2 bag play`` and rosbags' ``AnyReader`` open; ``mua-nbv record --out DIR`` (a path without the
``.mcap`` suffix) writes one, ``--out FILE.mcap`` the single MCAP file as before. The channels and
messages are the same (``bridge.tools.record``); rosbag2 keeps one time per message (the arrival time,
ns), so a message's own stamp stays in its header only.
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


def open_recorder(path: str | Path) -> Any:
    """A ``.mcap`` path: one MCAP file; any other path: a rosbag2 directory."""
    from bridge.tools.record import McapRecorder

    return McapRecorder(path) if str(path).endswith(".mcap") else Rosbag2Recorder(path)


def is_rosbag2(path: str | Path) -> bool:
    """True for a rosbag2 directory (it has ``metadata.yaml``)."""
    return Path(path).is_dir() and (Path(path) / "metadata.yaml").is_file()


def read_rosbag2(path: str | Path) -> list[tuple[str, str, bytes, int]]:
    """``[(topic, msgtype, cdr, log_time_ns)]`` of a rosbag2 directory, in time order."""
    from rosbags.highlevel import AnyReader

    with AnyReader([Path(path)], default_typestore=ros_msgs.typestore()) as reader:
        return [(c.topic, c.msgtype, bytes(raw), int(t)) for c, t, raw in reader.messages()]
