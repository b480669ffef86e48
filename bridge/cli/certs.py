"""``mua-nbv certs``: a private CA and one certificate per role, for mTLS and access control."""

from __future__ import annotations

import argparse

HELP = "make a CA and one TLS certificate per role (mTLS + access control; see docs/security.md)"
DESCRIPTION = (
    "Write ca.pem, ca.key and <role>.pem, <role>.key for every role into --out, with openssl, and "
    "<role>.json5: a zenoh configuration with mTLS and the shared access control (pass it as "
    "--zenoh-config). The role is each certificate's common name, which an access-control subject "
    "matches (cert_common_names). "
    "Example: mua-nbv certs --out certs --roles drone,estimator,planner,robot --host 10.0.0.2"
)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, metavar="DIR", help="folder for the files (created if needed)")
    p.add_argument(
        "--roles",
        default="drone,estimator,planner,robot",
        help="comma-separated roles, one certificate each (default: drone,estimator,planner,robot)",
    )
    p.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="NAME",
        help="extra host name or IP address in every certificate (repeatable; localhost and 127.0.0.1 "
        "are always in)",
    )
    p.add_argument("--days", type=int, default=365, help="validity of every certificate (days)")
    p.add_argument(
        "--prefix", default="mua", help="key-expression prefix the access control covers"
    )
    p.add_argument(
        "--no-zenoh-configs", action="store_true", help="write the certificates only, no <role>.json5"
    )


def run(args: argparse.Namespace) -> int:
    import sys

    from bridge.errors import SettingsError
    from bridge.tools.acl import write_role_configs
    from bridge.tools.certs import make_certs
    from bridge.wire.keys import Keys

    roles = tuple(r.strip() for r in args.roles.split(",") if r.strip())
    try:
        Keys(args.prefix)
    except ValueError as exc:
        raise SettingsError(f"--prefix {args.prefix!r}: {exc}") from None
    made = make_certs(args.out, roles, tuple(args.host), args.days)
    configs = [] if args.no_zenoh_configs else write_role_configs(args.out, roles, args.prefix)
    print(f"CA: {made.ca_certificate}", file=sys.stderr)
    for i, r in enumerate(made.roles):
        extra = f" {configs[i]}" if configs else ""
        print(f"{r.role}: {r.certificate} {r.private_key}{extra}", file=sys.stderr)
    return 0
