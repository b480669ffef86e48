"""rmw_zenoh's graph: the liveliness tokens ``ros2 topic list`` / ``ros2 service list`` read.

From rmw_zenoh's design document (docs/ros2-rmw-zenoh.md has the examples we test against):

- node: ``@ros2_lv/<domain>/<zid>/<nid>/<nid>/NN/<enclave>/<namespace>/<node>``;
- entity: ``@ros2_lv/<domain>/<zid>/<nid>/<eid>/<MP|MS|SS|SC>/<enclave>/<namespace>/<node>/<name>/
  <dds type>/<type hash>/<qos>``.

Names are written with ``/`` as ``%`` (``/chatter`` is ``%chatter``), an empty enclave or namespace is
``%``: no chunk may be empty. The QoS chunk is ``<reliability>:<durability>:<history>,<depth>:<deadline
s>,<ns>:<lifespan s>,<ns>:<liveliness>,<s>,<ns>`` with rmw's enum values and every default left empty
(reliable, volatile, keep last): ``::,10:,:,:,,`` is the default with depth 10; best effort (2) with depth
5 is ``2::,5:,:,:,,``; transient local (1) with depth 1 is ``:1:,1:,:,:,,``.
"""

from __future__ import annotations

import re

from bridge.errors import CodecError

KINDS = ("MP", "MS", "SS", "SC")
_SRVTYPE = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)/srv/([A-Za-z][A-Za-z0-9_]*)$")
BEST_EFFORT, TRANSIENT_LOCAL = 2, 1


def mangle(name: str) -> str:
    """A ROS name as one token chunk: ``/`` -> ``%``; empty (or ``/`` alone) -> ``%``."""
    text = str(name)
    if text in ("", "/"):
        return "%"
    return text.replace("/", "%")


def qos_chunk(reliable: bool = True, transient_local: bool = False, depth: int = 10) -> str:
    """rmw_zenoh's QoS text for a keep-last profile (defaults left empty, as rmw_zenoh writes them)."""
    if isinstance(depth, bool) or not isinstance(depth, int) or depth < 0:
        raise CodecError("bad_value", f"QoS depth must be an integer >= 0, got {depth!r}")
    rel = "" if reliable else str(BEST_EFFORT)
    dur = str(TRANSIENT_LOCAL) if transient_local else ""
    return f"{rel}:{dur}:,{depth}:,:,:,,"


def service_dds_type(srvtype: str) -> str:
    """``nav_msgs/srv/GetPlan`` -> ``nav_msgs::srv::dds_::GetPlan_``."""
    m = _SRVTYPE.match(str(srvtype))
    if m is None:
        raise CodecError("bad_type", f"{srvtype!r} is not a ROS 2 service type pkg/srv/Name")
    return f"{m.group(1)}::srv::dds_::{m.group(2)}_"


def node_token(domain: int, zid: str, nid: int, node: str, namespace: str = "/", enclave: str = "") -> str:
    """The liveliness key of a node."""
    return (
        f"@ros2_lv/{int(domain)}/{zid}/{int(nid)}/{int(nid)}/NN/{mangle(enclave)}/{mangle(namespace)}/{node}"
    )


def entity_token(
    domain: int,
    zid: str,
    nid: int,
    eid: int,
    kind: str,
    node: str,
    name: str,
    dds_type: str,
    type_hash: str,
    qos: str,
    namespace: str = "/",
    enclave: str = "",
) -> str:
    """The liveliness key of a publisher (MP), subscription (MS), service server (SS) or client (SC)."""
    if kind not in KINDS:
        raise CodecError("bad_value", f"entity kind {kind!r} is not one of {list(KINDS)}")
    head = f"@ros2_lv/{int(domain)}/{zid}/{int(nid)}/{int(eid)}/{kind}/{mangle(enclave)}/{mangle(namespace)}"
    return f"{head}/{node}/{mangle(name)}/{dds_type}/{type_hash}/{qos}"
