"""Our keys as ROS 2 sees them, through zenoh-bridge-ros2dds or rmw_zenoh (a ``[ros]`` table picks one).

- ``ros2dds`` (zenoh-bridge-ros2dds): a ROS topic ``/a/b`` is the zenoh key ``a/b`` (under the bridge's
  optional ``namespace``); payloads are raw CDR with no zenoh encoding. Our key ``mua/v1/target/whale/
  position`` is therefore the ROS topic ``/mua/v1/target/whale/position``.
- ``rmw_zenoh``: a topic is the key ``<domain>/<topic without slashes at the ends>/<DDS type>/<type
  hash>``, the DDS type ``pkg::msg::dds_::Name_`` and the hash ``RIHS01_<sha256 hex>`` (``TypeHashNot
  Supported`` on Humble). We subscribe with ``*`` in place of the hash; what we publish carries the
  attachment rmw_zenoh reads: int64 LE sequence number, int64 LE source timestamp (ns), the 16-byte
  publisher GID as a zenoh-serialized byte array (LEB128 length 16, then the bytes).

Ids must then be valid ROS name tokens: letters, digits and ``_``, not starting with a digit.
"""

from __future__ import annotations

import functools
import hashlib
import math
import os
import re
import struct
from dataclasses import dataclass
from typing import Any

from bridge.errors import CodecError

MODES = ("off", "ros2dds", "rmw_zenoh")
DISTROS = ("humble", "jazzy")
GID_SIZE = 16
ATTACHMENT_SIZE = 8 + 8 + 1 + GID_SIZE
_ATTACHMENT = struct.Struct(f"<qqB{GID_SIZE}s")
_TOKEN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_MSGTYPE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)/(msg)/([A-Za-z][A-Za-z0-9_]*)$")
HASH_NOT_SUPPORTED = "TypeHashNotSupported"


def check_ros_token(value: str, what: str = "id") -> str:
    """``value`` if it is a valid ROS 2 name token (``[A-Za-z_][A-Za-z0-9_]*``), else ``CodecError``."""
    if not isinstance(value, str) or not _TOKEN.match(value):
        raise CodecError("bad_key", f"{what} {value!r} is not a ROS 2 name token ([A-Za-z_][A-Za-z0-9_]*)")
    return value


def topic_of_key(key: str) -> str:
    """The ROS 2 topic name of one of our keys (``mua/v1/x`` -> ``/mua/v1/x``); every chunk a token."""
    chunks = str(key).strip("/").split("/")
    for chunk in chunks:
        check_ros_token(chunk, "key chunk")
    return "/" + "/".join(chunks)


def dds_type_name(msgtype: str) -> str:
    """``geometry_msgs/msg/PointStamped`` -> ``geometry_msgs::msg::dds_::PointStamped_``."""
    m = _MSGTYPE.match(str(msgtype))
    if m is None:
        raise CodecError("bad_type", f"{msgtype!r} is not a ROS 2 message type pkg/msg/Name")
    return f"{m.group(1)}::msg::dds_::{m.group(3)}_"


@functools.lru_cache(maxsize=64)
def type_hash(msgtype: str, distro: str = "jazzy") -> str:
    """The type hash rmw_zenoh puts in the key: RIHS01 of the Jazzy definition, or Humble's placeholder."""
    if distro == "humble":
        return HASH_NOT_SUPPORTED
    from rosbags.typesys import Stores, get_typestore

    return str(get_typestore(Stores.ROS2_JAZZY).hash_rihs01(msgtype))


@dataclass(frozen=True)
class RosConfig:
    """The ``[ros]`` table: which bridge maps our keys to ROS 2 topics, and its settings."""

    mode: str = "off"  # off | ros2dds | rmw_zenoh
    domain_id: int = 0  # rmw_zenoh: ROS_DOMAIN_ID
    namespace: str = ""  # ros2dds: the bridge's --namespace (empty: none)
    distro: str = "jazzy"  # rmw_zenoh: humble keys carry no type hash
    map_period_s: float = 2.0  # planner: the map as PointCloud2 at most this often (0: never)
    # the native node (``mua-nbv ros --rmw dds``); each is also its ROS parameter of the same name
    targets: tuple[str, ...] = ("target0",)  # target ids whose topics it carries (DDS has no wildcards)
    robots: tuple[str, ...] = ("robot0",)  # robot ids: depth triples in, view/goal/map/markers out, plan
    sensor_depth: int = 5  # history depth of the best-effort sensor topics (positions, depth triples)
    depth_reliable: bool = False  # depth triples reliable: only reliable publishers match, none is lost
    sync_tolerance_s: float = 0.0  # depth triple: stamps of image, info and pose within this (0: equal)
    sync_window_s: float = 1.0  # a part with no partners this far behind the newest stamp is dropped
    max_image_bytes: int = 16 * 1024 * 1024  # a larger Image is refused (counted) before decoding
    plan_timeout_s: float = 10.0  # one plan query; the service answers within this plus 6 s, always
    plan_dt_s: float = 1.0  # a GetPlan whose goal carries no stamp executes this far after start
    plan_limits: tuple[float, float] = (0.5, 1.5708)  # (v_max_mps, omega_max_radps) of a GetPlan
    plan_seed: int = 0  # the n-th plan's rng_seed: planner.request.plan_seed(plan_seed, n), n = 1, 2, ...

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"ros.mode must be one of {list(MODES)}, got {self.mode!r}")
        if self.distro not in DISTROS:
            raise ValueError(f"ros.distro must be one of {list(DISTROS)}, got {self.distro!r}")
        if isinstance(self.domain_id, bool) or not isinstance(self.domain_id, int):
            raise ValueError(f"ros.domain_id must be an integer, got {self.domain_id!r}")
        if not 0 <= self.domain_id <= 232:
            raise ValueError(f"ros.domain_id must be in 0..232, got {self.domain_id}")
        for chunk in [c for c in self.namespace.strip("/").split("/") if c]:
            check_ros_token(chunk, "ros.namespace chunk")
        if not self.map_period_s >= 0.0:
            raise ValueError(f"ros.map_period_s must be >= 0, got {self.map_period_s!r}")
        for ident in (*self.targets, *self.robots):
            check_ros_token(ident, "ros target/robot id")
        if not (self.sensor_depth >= 1 and self.max_image_bytes >= 1):
            raise ValueError("ros.sensor_depth and ros.max_image_bytes must be >= 1")
        for name in ("sync_tolerance_s", "sync_window_s", "plan_timeout_s", "plan_dt_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0) or (name != "sync_tolerance_s" and value == 0.0):
                raise ValueError(f"ros.{name} must be a finite number > 0 (tolerance: >= 0), got {value!r}")


def ros_config(tables: dict[str, Any], path: Any = None) -> RosConfig:
    """The ``[ros]`` table of a shared config file (defaults without one); a bad key is one line."""
    from mua_config import ConfigFileError, from_mapping

    where = f"{path}: " if path else ""
    table = dict(tables.get("ros", {}))
    env = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if "domain_id" not in table and env:  # ROS 2's own variable, as every ROS tool reads it
        try:
            table["domain_id"] = int(env)
        except ValueError:
            raise ConfigFileError(f"ROS_DOMAIN_ID must be an integer, got {env!r}") from None
    return from_mapping(RosConfig, table, f"{where}ros")


class RosKeys:
    """Zenoh keys of our topics on the ROS side, for the configured bridge."""

    def __init__(self, config: RosConfig) -> None:
        self.config = config

    def subscription(self, key: str, msgtype: str) -> str:
        """What to subscribe to for ROS 2 publications on our ``key`` (a ``*`` id chunk is allowed)."""
        chunks = [c if c == "*" else check_ros_token(c, "key chunk") for c in key.strip("/").split("/")]
        topic = "/".join(chunks)
        if self.config.mode == "ros2dds":
            ns = self.config.namespace.strip("/")
            return f"{ns}/{topic}" if ns else topic
        if self.config.mode == "rmw_zenoh":
            return f"{self.config.domain_id}/{topic}/{dds_type_name(msgtype)}/*"
        raise CodecError("bad_config", "ros.mode is off: no ROS keys")

    def publication(self, key: str, msgtype: str) -> str:
        """The key to publish a ROS 2 message of ``msgtype`` on our ``key`` (no wildcards)."""
        topic = topic_of_key(key)[1:]
        if self.config.mode == "ros2dds":
            ns = self.config.namespace.strip("/")
            return f"{ns}/{topic}" if ns else topic
        if self.config.mode == "rmw_zenoh":
            h = type_hash(msgtype, self.config.distro)
            return f"{self.config.domain_id}/{topic}/{dds_type_name(msgtype)}/{h}"
        raise CodecError("bad_config", "ros.mode is off: no ROS keys")

    def our_key(self, ros_key: str) -> str:
        """Inverse of ``publication`` / a concrete key matched by ``subscription``: our key back."""
        chunks = str(ros_key).split("/")
        if self.config.mode == "ros2dds":
            ns = [c for c in self.config.namespace.strip("/").split("/") if c]
            if chunks[: len(ns)] != ns:
                raise CodecError(
                    "bad_key", f"{ros_key!r} is not under the namespace {self.config.namespace!r}"
                )
            return "/".join(chunks[len(ns) :])
        if self.config.mode == "rmw_zenoh":
            if len(chunks) < 4 or chunks[0] != str(self.config.domain_id) or "::dds_::" not in chunks[-2]:
                raise CodecError(
                    "bad_key", f"{ros_key!r} is not an rmw_zenoh topic key of domain {self.config.domain_id}"
                )
            return "/".join(chunks[1:-2])
        raise CodecError("bad_config", "ros.mode is off: no ROS keys")

    @property
    def needs_attachment(self) -> bool:
        return self.config.mode == "rmw_zenoh"


def make_gid(*names: str) -> bytes:
    """A stable 16-byte publisher GID from names (rmw_zenoh hashes its liveliness key; any 16 bytes do)."""
    return hashlib.blake2b("/".join(names).encode(), digest_size=GID_SIZE).digest()


def encode_attachment(seq: int, t_ns: int, gid: bytes) -> bytes:
    """rmw_zenoh's publication attachment: int64 LE seq, int64 LE source time (ns), len 16 + GID."""
    if len(gid) != GID_SIZE:
        raise CodecError("bad_value", f"GID must be {GID_SIZE} bytes, got {len(gid)}")
    for name, v in (("seq", seq), ("t_ns", t_ns)):
        if isinstance(v, bool) or not isinstance(v, int) or not -(2**63) <= v < 2**63:
            raise CodecError("out_of_range", f"{name} {v!r} is not an int64")
    return _ATTACHMENT.pack(seq, t_ns, GID_SIZE, bytes(gid))


def decode_attachment(data: bytes) -> tuple[int, int, bytes]:
    """``(seq, t_ns, gid)`` of an rmw_zenoh attachment; ``CodecError`` if it is not one."""
    raw = bytes(data)
    if len(raw) != ATTACHMENT_SIZE:
        raise CodecError("bad_shape", f"attachment of {len(raw)} bytes, rmw_zenoh's has {ATTACHMENT_SIZE}")
    seq, t_ns, n, gid = _ATTACHMENT.unpack(raw)
    if n != GID_SIZE:
        raise CodecError("bad_value", f"attachment GID length {n}, expected {GID_SIZE}")
    return seq, t_ns, gid
