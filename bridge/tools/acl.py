"""Zenoh configurations for mTLS and access control by role (what ``mua-nbv certs`` writes per role).

Zenoh checks a message twice, at each end of a link: on *egress* against the receiver's subject and on
*ingress* against the sender's. Every node here allows all egress (the receiver decides) and checks
ingress by the sender's role, so a node accepts from a peer only what that peer's role may send: for
each row of the message table (``bridge.wire.messages``), what its producers send on its key (and on
its ROS 2 key), and the queries of those who may query it; everyone may declare subscribers,
queryables and liveliness subscribers inside our keys and send on zenoh's advanced pub/sub keys and
rmw_zenoh's graph tokens.

Everything else is denied (``default_permission: deny``). Roles are certificate common names
(``cert_common_names``); ``sim`` is a simulator playing both the drone and the robot; ``ros`` is what
carries ROS 2 traffic into our keys (``mua-nbv ros``, or a zenoh-bridge-ros2dds).

The ROS 2 keys (``bridge.wire.ros_keys``) are covered for the bridge a ``RosConfig`` names (its domain
or namespace); without one, for both bridges at once: rmw_zenoh's keys of any domain, and
zenoh-bridge-ros2dds without a namespace (whose topics are our keys as they are).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from bridge.wire.keys import Keys
from bridge.wire.messages import EVERY, MESSAGES, ROLES, Message
from bridge.wire.ros_keys import RosConfig, RosKeys, dds_type_name

__all__ = ["ROLES", "access_control", "role_config", "ros_key_exprs", "write_role_configs"]

_ALL_MESSAGES = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]
_DECLARATIONS = [
    "declare_subscriber",
    "declare_queryable",
    "declare_liveliness_subscriber",
    "liveliness_query",
]
#: rmw_zenoh's graph: every node, publisher and subscriber is a liveliness token under this key
_ROS_GRAPH = "@ros2_lv/**"


def _ingress(rule_id: str, messages: list[str], keys: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": ["ingress"],
        "messages": messages,
        "key_exprs": keys,
    }


def ros_key_exprs(key: str, msgtype: str, ros: RosConfig | None = None) -> list[str]:
    """The ROS 2 keys of our ``key`` (``*`` id chunks allowed) that differ from it, for ``ros``'s
    bridge; for rmw_zenoh of any domain when ``ros`` is None (ros2dds without a namespace: none)."""
    if ros is None:
        return [f"*/{key}/{dds_type_name(msgtype)}/*"]
    if ros.mode == "off":
        return []
    ros_key = RosKeys(ros).subscription(key, msgtype)
    return [] if ros_key == key else [ros_key]


def _ros_keys_of(m: Message, root: str, ros: RosConfig | None, rmw: bool) -> list[str]:
    if m.ros_key is None or m.ros_type is None or (m.ros_key.rmw_only and not rmw):
        return []
    return ros_key_exprs(m.key_expr(root), m.ros_type, ros)


def access_control(
    prefix: str = "mua", roles: tuple[str, ...] = ROLES, ros: RosConfig | None = None
) -> dict[str, Any]:
    """The ``access_control`` table for the key prefix ``prefix`` (the same table on every node) and
    the ROS 2 keys of ``ros``'s bridge (both bridges when None): one rule per message of the table
    (and one for its queries), each for the roles the table names."""
    root = Keys(prefix).root
    # Zenoh's ``**`` never matches a chunk starting with '@': the advanced pub/sub keys are named apart.
    adv = ["@adv/**", f"{root}/**/@adv/**"]
    graph = [_ROS_GRAPH] if ros is None or ros.mode == "rmw_zenoh" else []
    every: list[dict[str, Any]] = []  # rules for every role
    own: list[tuple[dict[str, Any], tuple[str, ...]]] = []  # rules for some roles
    all_ros_keys: list[str] = []
    for m in MESSAGES:
        ros_keys = _ros_keys_of(m, root, ros, bool(graph))
        all_ros_keys += ros_keys
        ours = _ingress(m.name, list(m.sends), [m.key_expr(root)])
        if m.ros_key is not None and m.ros_key.producers != m.producers:  # another role puts the ROS key
            own.append((_ingress(f"{m.name}_ros", ["put"], ros_keys), m.ros_key.producers))
        else:
            ours["key_exprs"] += ros_keys
        if m.producers == EVERY:
            every.append(ours)
        else:
            own.append((ours, m.producers))
        if m.queriers:
            own.append((_ingress(f"{m.name}_query", ["query"], [m.key_expr(root)]), m.queriers))
    rules = [
        {
            "id": "egress",
            "permission": "allow",
            "flows": ["egress"],
            "messages": _ALL_MESSAGES,
            "key_exprs": ["**", *adv, *graph],
        },
        _ingress("declarations", _DECLARATIONS, [f"{root}/**", *adv, *all_ros_keys, *graph]),
        _ingress("common", ["put", "liveliness_token", "reply"], [*adv, *graph]),
        *every,
        *(rule for rule, _ in own),
    ]
    present = {r["id"] for r in rules if r["key_exprs"]}  # a ROS 2 rule is empty without its bridge
    rules = [r for r in rules if r["id"] in present]
    subjects = [{"id": r, "cert_common_names": [r]} for r in roles]
    everyone = ["egress", "declarations", "common", *(r["id"] for r in every)]
    policies = [{"id": "everyone", "rules": [r for r in everyone if r in present], "subjects": list(roles)}]
    for rule, who in own:
        names = [n for n in who if n in roles]
        if rule["id"] in present and names:
            policies.append({"id": rule["id"], "rules": [rule["id"]], "subjects": names})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def role_config(
    role: str,
    cert_dir: Path,
    prefix: str = "mua",
    roles: tuple[str, ...] = ROLES,
    ros: RosConfig | None = None,
) -> dict[str, Any]:
    """A zenoh configuration for one role: mTLS with its certificate, the shared access control.

    Endpoints come from the command line (``--listen tls/HOST:PORT``, ``--connect tls/HOST:PORT``).
    The certificate paths are file names relative to the folder of the file (``<role>.json5`` lies
    beside them; ``bridge.net.zenoh_files`` resolves them there), so the folder can be copied anywhere.
    """
    del cert_dir  # the configuration lies in the certificates' folder: names alone locate them
    tls = {
        "root_ca_certificate": "ca.pem",
        "enable_mtls": True,
        "listen_certificate": f"{role}.pem",
        "listen_private_key": f"{role}.key",
        "connect_certificate": f"{role}.pem",
        "connect_private_key": f"{role}.key",
        "verify_name_on_connect": True,
    }
    return {
        "transport": {"link": {"tls": tls}},
        "access_control": access_control(prefix, roles, ros),
    }


def write_role_configs(
    cert_dir: Path,
    roles: tuple[str, ...],
    prefix: str = "mua",
    acl_roles: tuple[str, ...] = ROLES,
    ros: RosConfig | None = None,
) -> list[Path]:
    """``<role>.json5`` beside the certificates, one per role (zenoh reads JSON as JSON5)."""
    known = tuple(dict.fromkeys((*acl_roles, *roles)))
    paths = []
    for role in roles:
        path = Path(cert_dir) / f"{role}.json5"
        path.write_text(json.dumps(role_config(role, cert_dir, prefix, known, ros), indent=2) + "\n")
        paths.append(path)
    return paths
