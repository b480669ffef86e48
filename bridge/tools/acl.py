"""Zenoh configurations for mTLS and access control by role (what ``mua-nbv certs`` writes per role).

Zenoh checks a message twice, at each end of a link: on *egress* against the receiver's subject and on
*ingress* against the sender's. Every node here allows all egress (the receiver decides) and checks
ingress by the sender's role, so a node accepts from a peer only what that peer's role may send:

    positions (put, and replies from a source's cache)  from: drone, sim
    depth frames (put) and plan queries                 from: robot, sim
    plan replies                                        from: planner
    beliefs, odometry (put), belief/at replies          from: estimator
    the estimator's / the planner's liveliness token    from: estimator / planner
    belief/at queries                                   from: planner, robot, sim
    status, other tokens, declarations, planner outputs from: every role

Everything else is denied (``default_permission: deny``). Roles are certificate common names
(``cert_common_names``); ``sim`` is a simulator playing both the drone and the robot.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from bridge.wire.keys import Keys

ROLES = ("drone", "robot", "estimator", "planner", "sim")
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


def _ingress(rule_id: str, messages: list[str], keys: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "permission": "allow",
        "flows": ["ingress"],
        "messages": messages,
        "key_exprs": keys,
    }


def access_control(prefix: str = "mua", roles: tuple[str, ...] = ROLES) -> dict[str, Any]:
    """The ``access_control`` table for the key prefix ``prefix`` (the same table on every node)."""
    k = Keys(prefix)
    root = k.root
    # Zenoh's ``**`` never matches a chunk starting with '@': the advanced pub/sub keys are named apart.
    adv = ["@adv/**", f"{root}/**/@adv/**"]
    rules = [
        {
            "id": "egress",
            "permission": "allow",
            "flows": ["egress"],
            "messages": _ALL_MESSAGES,
            "key_exprs": ["**", *adv],
        },
        _ingress("declarations", _DECLARATIONS, [f"{root}/**", *adv]),
        _ingress(
            "common",
            ["put", "liveliness_token", "reply"],
            [f"{root}/status/**", f"{root}/alive/sim/*", f"{root}/alive/replay/*", *adv],
        ),
        _ingress("positions", ["put", "reply"], [k.position("*")]),
        _ingress("robot", ["put", "query"], [k.depth("*"), k.plan("*")]),
        _ingress("belief_at_query", ["query"], [k.belief_at("*")]),
        _ingress("plan_replies", ["reply"], [k.plan("*")]),
        _ingress(
            "planner_outputs", ["put", "liveliness_token"], [f"{root}/robot/*/*", k.alive("planner", "*")]
        ),
        _ingress(
            "estimator_outputs",
            ["put", "reply", "liveliness_token"],
            [k.belief("*"), k.odom("*"), k.belief_at("*"), k.alive("estimator", "*")],
        ),
    ]
    subjects = [{"id": r, "cert_common_names": [r]} for r in roles]
    everyone = list(roles)

    def only(*names: str) -> list[str]:
        return [n for n in names if n in roles]

    policies = [
        {"id": "everyone", "rules": ["egress", "declarations", "common"], "subjects": everyone},
        {"id": "sources", "rules": ["positions"], "subjects": only("drone", "sim")},
        {"id": "robots", "rules": ["robot"], "subjects": only("robot", "sim")},
        {"id": "belief_readers", "rules": ["belief_at_query"], "subjects": only("planner", "robot", "sim")},
        {"id": "planner", "rules": ["plan_replies", "planner_outputs"], "subjects": only("planner")},
        {"id": "estimator", "rules": ["estimator_outputs"], "subjects": only("estimator")},
    ]
    policies = [p for p in policies if p["subjects"]]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def role_config(
    role: str, cert_dir: Path, prefix: str = "mua", roles: tuple[str, ...] = ROLES
) -> dict[str, Any]:
    """A zenoh configuration for one role: mTLS with its certificate, the shared access control.

    Endpoints come from the command line (``--listen tls/HOST:PORT``, ``--connect tls/HOST:PORT``).
    """
    d = Path(cert_dir).resolve()
    tls = {
        "root_ca_certificate": str(d / "ca.pem"),
        "enable_mtls": True,
        "listen_certificate": str(d / f"{role}.pem"),
        "listen_private_key": str(d / f"{role}.key"),
        "connect_certificate": str(d / f"{role}.pem"),
        "connect_private_key": str(d / f"{role}.key"),
        "verify_name_on_connect": True,
    }
    return {
        "transport": {"link": {"tls": tls}},
        "access_control": access_control(prefix, roles),
    }


def write_role_configs(
    cert_dir: Path, roles: tuple[str, ...], prefix: str = "mua", acl_roles: tuple[str, ...] = ROLES
) -> list[Path]:
    """``<role>.json5`` beside the certificates, one per role (zenoh reads JSON as JSON5)."""
    known = tuple(dict.fromkeys((*acl_roles, *roles)))
    paths = []
    for role in roles:
        path = Path(cert_dir) / f"{role}.json5"
        path.write_text(json.dumps(role_config(role, cert_dir, prefix, known), indent=2) + "\n")
        paths.append(path)
    return paths
