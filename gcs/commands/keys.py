"""``comap-gcs keys init --fleet F --vehicles U1,U2,... --out DIR [--force] [--rotate NAME ...]``.

Makes the fleet's credentials (docs/security.md): ``DIR/trust.json``, the trust root every participant
loads (members, roles, Ed25519 public keys; 0644), and one private identity file per identity, 0600:
``gcs.identity.json`` (the ground station), ``<vehicle>.identity.json`` (each companion) and
``sensor-<vehicle>.identity.json`` (each vehicle's sensor source: a perception node or the mock's world).

Existing files are never overwritten without ``--force``. ``--rotate NAME`` (repeatable) renews only those
identities of the existing ``trust.json`` (a lost or stolen key): give the new identity file to its owner
and the new ``trust.json`` to every participant. Exit codes: 0 written, 2 bad input or refusal.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from common import keys
from mesh.security import KeyFileError, identity_file_name, init_keys


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("keys", help="make the fleet's identities and trust file (mesh security)",
                              description="Fleet credentials for the authenticated mesh (docs/security.md).")
    sub = p.add_subparsers(dest="keys_command", required=True)
    q = sub.add_parser("init", help="make (or rotate) the trust file and every identity's private key")
    q.add_argument("--fleet", required=True, help="fleet name (keys under comap/v1/FLEET/)")
    q.add_argument("--vehicles", required=True, metavar="U1,U2,...", help="the fleet's vehicle ids")
    q.add_argument("--out", required=True, type=Path, metavar="DIR", help="directory to write the files to")
    q.add_argument("--force", action="store_true", help="overwrite existing credentials (a new fleet)")
    q.add_argument("--rotate", action="append", default=[], metavar="NAME",
                   help="renew only this identity of the trust file (repeatable): gcs, U1, sensor:U1")
    q.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    vehicles = [v.strip() for v in str(args.vehicles).split(",") if v.strip()]
    try:
        keys.check_chunk(args.fleet, "--fleet")
        trust = init_keys(args.out, args.fleet, vehicles, force=args.force, rotate=args.rotate)
    except (KeyFileError, keys.KeyNameError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    renewed = args.rotate or sorted(trust.members)
    print(f"fleet {trust.fleet}: trust file {args.out / 'trust.json'} ({len(trust.members)} identities)")
    for name in renewed:
        print(f"  {name:<16} {args.out / identity_file_name(name)} (0600)")
    if args.rotate:
        print("distribute the new trust.json to every participant, each identity file to its owner")
    return 0
