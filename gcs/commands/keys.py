"""``comap-gcs keys init --fleet F --vehicles U1,U2,... --out DIR [--force] [--rotate NAME ...]``.

Makes the fleet's credentials (docs/security.md): ``DIR/trust.json``, the trust root every participant
loads (members, roles, Ed25519 public keys; 0644), and one private identity file per identity, 0600:
``gcs.identity.json`` (the ground station), ``<vehicle>.identity.json`` (each companion) and
``sensor-<vehicle>.identity.json`` (each vehicle's sensor source: a perception node or the mock's world).

It also makes the fleet's Zenoh mutual TLS (:mod:`mesh.tls`): ``DIR/tls/`` (a CA and one certificate
per identity, common name = identity name) and ``DIR/zenoh/<name>.json5``, a peer config with that
certificate and an ``access_control`` letting each certificate publish only its own keys.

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
from common.cli_options import add_deprecated_alias
from mesh.security import KeyFileError, identity_file_name, init_keys
from mesh.tls import init_tls, zenoh_config_file

EPILOG = """examples:
  comap-gcs keys init --fleet demo --vehicles U1,U2,U3,U4 -o keys
  comap-gcs keys init --fleet demo --vehicles U1,U2,U3,U4 -o keys --host 10.0.0.2
  comap-gcs keys init --fleet demo --vehicles U1,U2,U3,U4 -o keys --rotate U3
"""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("keys", help="make the fleet's identities and trust file (mesh security)",
                              description="Fleet credentials for the authenticated mesh (docs/security.md).",
                              epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,)
    sub = p.add_subparsers(dest="keys_command", required=True)
    q = sub.add_parser("init", help="make (or rotate) the trust file and every identity's private key",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,)
    q.add_argument("--fleet", required=True, help="fleet name (keys under comap/v1/FLEET/)")
    q.add_argument("--vehicles", required=True, metavar="U1,U2,...", help="the fleet's vehicle ids")
    q.add_argument("-o", "--output", dest="out", required=True, type=Path, metavar="DIR",
                   help="directory to write the files to")
    add_deprecated_alias(q, "--out", "--output")
    q.add_argument("--force", action="store_true", help="overwrite existing credentials (a new fleet)")
    q.add_argument("--host", action="append", default=[], metavar="HOST",
                   help="a host name or address the TLS certificates also name (repeatable; "
                        "localhost and 127.0.0.1 always)")
    q.add_argument("--rotate", action="append", default=[], metavar="NAME",
                   help="renew only this identity of the trust file (repeatable): gcs, U1, sensor:U1")
    q.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    vehicles = [v.strip() for v in str(args.vehicles).split(",") if v.strip()]
    try:
        keys.check_chunk(args.fleet, "--fleet")
        trust = init_keys(args.out, args.fleet, vehicles, force=args.force, rotate=args.rotate)
        init_tls(args.out, trust, names=args.rotate or None, hosts=args.host, new_ca=not args.rotate)
    except (KeyFileError, keys.KeyNameError, OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    renewed = args.rotate or sorted(trust.members)
    print(f"fleet {trust.fleet}: trust file {args.out / 'trust.json'} ({len(trust.members)} identities)")
    for name in renewed:
        print(f"  {name:<16} {args.out / identity_file_name(name)} (0600), "
              f"Zenoh mTLS config {zenoh_config_file(args.out, name)}")
    if args.rotate:
        print("distribute the new trust.json and zenoh/*.json5 to every participant, each identity's "
              "files to its owner")
    return 0
