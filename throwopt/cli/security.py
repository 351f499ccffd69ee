"""``throwopt security init DIR``: a CA, a certificate and key per role and each role's Zenoh
configuration file (mutual TLS, access control); see :mod:`throwopt.net.security`."""

from __future__ import annotations

import argparse

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "security", help="keys and Zenoh configurations for mutual TLS and access control"
    )
    actions = parser.add_subparsers(dest="security_action", metavar="ACTION", required=True)
    init = actions.add_parser(
        "init",
        help="make a CA, a certificate per role and each role's Zenoh config in DIR",
        description="Write DIR/ca.pem and ca.key (keep ca.key off the robot's machines), "
        "DIR/<role>.pem, <role>.key and <role>.json5 for the roles planner, teleop, bridge and "
        "monitor (common name = role). Refuses to overwrite any file. Then run each program "
        "with --config DIR/<role>.json5.",
    )
    init.add_argument("dir", metavar="DIR", help="where to write (created if missing)")
    init.add_argument(
        "--host",
        action="append",
        default=None,
        metavar="NAME_OR_IP",
        help="an extra DNS name or IP address in every certificate (repeatable; localhost, "
        "127.0.0.1 and ::1 are always in)",
    )
    init.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from throwopt.net.security import ROLES, init_security_dir

    files = init_security_dir(args.dir, hosts=tuple(args.host or ()))
    print(f"wrote {files.directory}: a CA (ca.pem, ca.key) and, for each role:")
    for role in ROLES:
        print(
            f"  {role:8s} {files.certificate(role).name}, {files.key(role).name}, "
            f"--config {files.configs[role]}"
        )
    print("keep ca.key off the robot's machines: no program reads it")
    return 0
