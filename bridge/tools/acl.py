"""Zenoh configurations for mTLS and access control by role (what ``mua-nbv certs`` writes per role).

Zenoh checks a message twice, at each end of a link: on *egress* against the receiver's subject and on
*ingress* against the sender's. Every node here allows all egress (the receiver decides) and checks
ingress by the sender's role, so a node accepts from a peer only what that peer's role may send:

    positions (put, and replies from a source's cache)  from: drone, sim, ros
    depth frames and ROS 2 depth parts (put)            from: robot, sim, ros
    plan queries                                        from: robot, sim
    plan replies                                        from: planner
    beliefs, odometry (put), belief/at replies          from: estimator
    the estimator's / the planner's liveliness token    from: estimator / planner
    belief/at queries                                   from: planner, robot, sim
    planner outputs: view, goal, map, plan log, fusion  from: planner
      outcome, the map pose (target/*/pose)
    odometry on its ROS 2 key (rmw_zenoh)               from: ros
    status, other tokens, declarations, ROS 2 graph     from: every role
      tokens (rmw_zenoh's @ros2_lv)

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

from bridge.wire import ros as ros_msgs
from bridge.wire import ros_sensors as sensors
from bridge.wire.keys import Keys
from bridge.wire.ros_keys import RosConfig, RosKeys, dds_type_name

ROLES = ("drone", "robot", "estimator", "planner", "sim", "ros")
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
_DEPTH_PARTS = {
    "image": sensors.IMAGE,
    "camera_info": sensors.CAMERA_INFO,
    "camera_pose": sensors.POSE_STAMPED,
}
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


def access_control(
    prefix: str = "mua", roles: tuple[str, ...] = ROLES, ros: RosConfig | None = None
) -> dict[str, Any]:
    """The ``access_control`` table for the key prefix ``prefix`` (the same table on every node) and
    the ROS 2 keys of ``ros``'s bridge (both bridges when None)."""
    k = Keys(prefix)
    root = k.root

    def ros_of(key: str, msgtype: str) -> list[str]:
        return ros_key_exprs(key, msgtype, ros)

    # Zenoh's ``**`` never matches a chunk starting with '@': the advanced pub/sub keys are named apart.
    adv = ["@adv/**", f"{root}/**/@adv/**"]
    graph = [_ROS_GRAPH] if ros is None or ros.mode == "rmw_zenoh" else []
    ros_positions = ros_of(k.position("*"), ros_msgs.POINT_STAMPED)
    parts = [f"{root}/robot/*/depth/{part}" for part in _DEPTH_PARTS]
    ros_parts = [x for part, t in _DEPTH_PARTS.items() for x in ros_of(f"{root}/robot/*/depth/{part}", t)]
    planner_leaves = ("view", "goal", "map", "plan/log", "fusion")
    ros_planner = [
        *ros_of(f"{root}/robot/*/view", sensors.POSE_STAMPED),
        *ros_of(f"{root}/robot/*/goal", sensors.POSE_STAMPED),
        *ros_of(f"{root}/robot/*/map", sensors.POINT_CLOUD2),
    ]
    # Only rmw_zenoh needs the gateway to put odometry (zenoh-bridge-ros2dds routes our key as it is).
    ros_odom = ros_of(k.odom("*"), ros_msgs.ODOMETRY) if graph else []
    ros_keys = [*ros_positions, *ros_parts, *ros_planner, *ros_odom]
    rules = [
        {
            "id": "egress",
            "permission": "allow",
            "flows": ["egress"],
            "messages": _ALL_MESSAGES,
            "key_exprs": ["**", *adv, *graph],
        },
        _ingress("declarations", _DECLARATIONS, [f"{root}/**", *adv, *ros_keys, *graph]),
        _ingress(
            "common",
            ["put", "liveliness_token", "reply"],
            [f"{root}/status/**", f"{root}/alive/sim/*", f"{root}/alive/replay/*", *adv, *graph],
        ),
        _ingress("positions", ["put", "reply"], [k.position("*"), *ros_positions]),
        _ingress("depth", ["put"], [k.depth("*"), *parts, *ros_parts]),
        _ingress("plan_queries", ["query"], [k.plan("*")]),
        _ingress("belief_at_query", ["query"], [k.belief_at("*")]),
        _ingress("plan_replies", ["reply"], [k.plan("*")]),
        _ingress(
            "planner_outputs",
            ["put", "liveliness_token"],
            [
                *(f"{root}/robot/*/{leaf}" for leaf in planner_leaves),
                *ros_planner,
                k.pose("*"),
                k.alive("planner", "*"),
            ],
        ),
        _ingress(
            "estimator_outputs",
            ["put", "reply", "liveliness_token"],
            [k.belief("*"), k.odom("*"), k.belief_at("*"), k.alive("estimator", "*")],
        ),
        _ingress("ros_outputs", ["put"], ros_odom),
    ]
    rules = [r for r in rules if r["key_exprs"]]  # ros_outputs is empty without rmw_zenoh
    subjects = [{"id": r, "cert_common_names": [r]} for r in roles]
    everyone = list(roles)

    def only(*names: str) -> list[str]:
        return [n for n in names if n in roles]

    policies = [
        {"id": "everyone", "rules": ["egress", "declarations", "common"], "subjects": everyone},
        {"id": "sources", "rules": ["positions"], "subjects": only("drone", "sim", "ros")},
        {"id": "cameras", "rules": ["depth"], "subjects": only("robot", "sim", "ros")},
        {"id": "robots", "rules": ["plan_queries"], "subjects": only("robot", "sim")},
        {"id": "belief_readers", "rules": ["belief_at_query"], "subjects": only("planner", "robot", "sim")},
        {"id": "planner", "rules": ["plan_replies", "planner_outputs"], "subjects": only("planner")},
        {"id": "estimator", "rules": ["estimator_outputs"], "subjects": only("estimator")},
        {"id": "ros", "rules": ["ros_outputs"], "subjects": only("ros")},
    ]
    present = {r["id"] for r in rules}
    policies = [{**p, "rules": [r for r in p["rules"] if r in present]} for p in policies if p["subjects"]]
    policies = [p for p in policies if p["rules"]]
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
    beside them; ``bridge.zenoh_files`` resolves them there), so the folder can be copied anywhere.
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
