"""``comap-gcs command start|hold|resume|return [--target U1] --fleet F (--keys DIR | --insecure) ...``.

Sends one :class:`common.messages.Command` on ``comap/v1/<fleet>/gcs/command``, signed with the ground
station's identity (docs/security.md), a few times over ``--repeat`` wall seconds (the mesh keeps no
history: a companion not yet connected would miss a single put). Zenoh options as ``comap-gcs serve``;
with no endpoint it connects nowhere and listens on ``tcp/127.0.0.1:7447``. Exit codes: 0 sent, 2 bad input.
"""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

from common import keys
from common.messages import Command
from mesh.security import GCS_ID, KeyFileError, add_security_arguments, security_from_args
from mesh.zenoh_bus import ZenohBus, ZenohConfigError, add_zenoh_arguments, zenoh_config_from_args

COMMANDS = ("start", "hold", "resume", "return")


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("command", help="send start, hold, resume or return to the fleet (gcs/command)")
    p.add_argument("command", choices=COMMANDS)
    p.add_argument("--target", default=None, metavar="ID", help="one vehicle (default: every vehicle)")
    p.add_argument("--fleet", default="demo", help="fleet name: keys under comap/v1/FLEET/ (default demo)")
    p.add_argument("--repeat", type=float, default=2.0, metavar="S",
                   help="keep re-sending for S wall seconds (default 2)")
    add_zenoh_arguments(p)
    add_security_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        keys.check_chunk(args.fleet, "fleet")
        if args.target is not None:
            keys.check_chunk(args.target, "--target")
        zcfg = zenoh_config_from_args(args, default_listen=("tcp/127.0.0.1:7447",))
        channel = security_from_args(args, args.fleet, [GCS_ID], warn=lambda s: print(s, file=sys.stderr))
    except (ValueError, KeyFileError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not 0 <= args.repeat <= 600:
        print(f"error: --repeat must be in [0, 600] s, got {args.repeat:g}", file=sys.stderr)
        return 2
    try:
        bus = ZenohBus(GCS_ID, fleet=args.fleet, config=zcfg, subscriptions=(), announce=False,
                       watch_liveliness=False, security=channel)
    except ZenohConfigError as exc:
        print(f"error: zenoh: {exc}", file=sys.stderr)
        return 2
    key = keys.gcs_command(args.fleet)
    sent = 0
    try:
        deadline = time.monotonic() + args.repeat
        while True:
            bus.publish(key, Command(GCS_ID, sent + 1, time.time(), args.command, args.target))
            sent += 1
            if time.monotonic() >= deadline:
                break
            time.sleep(0.25)
    finally:
        bus.close()
    print(f"sent {args.command} to {args.target or 'every vehicle'} on {key} ({sent} times)")
    return 0
