"""``comap-gcs fleet start|hold|resume|rtl [--vehicle ID] [--fleet F] [--zenoh-connect EP] (--keys DIR|...)``.

The operator's word to the companions over Zenoh: a :class:`common.messages.Command` on
``comap/v1/<fleet>/gcs/command`` (:func:`common.keys.gcs_command`), signed with the ground station's
identity (docs/security.md); ``target`` is the vehicle given with ``--vehicle``, or none (every vehicle).

- ``start``: the companions start their missions (those run without ``--start``);

- ``resume``: the companion flies its plan again after the operator took the vehicle over (a flight
  mode the companion did not set pauses it; docs/companion.md "The operator in command"), or after a
  ``hold``;
- ``hold``: the companion holds the vehicle where it is (loiter) and changes nothing until ``resume``;
- ``rtl``: the companion's mission is over: it returns the vehicle to launch and is never sent out again.

Zenoh keeps no history, so the command goes out only once the vehicle (without ``--vehicle``: any
vehicle of the fleet) is on the mesh (its liveliness token), then a few times (``--repeat``; each is
idempotent at the companion). The Zenoh and security options are ``comap-companion``'s. Exit codes: 0
sent, 1 no such vehicle appeared within ``--timeout`` wall seconds, 2 bad input (vehicle id, fleet
name, Zenoh endpoint or config, keys).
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

SENDER = GCS_ID
ACTIONS = {"start": "start", "resume": "resume", "hold": "hold", "rtl": "return"}


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "fleet", help="tell the companions (or one) to start, hold, resume or return (gcs/command)",
        description="Send a signed ground-station command to every companion, or one, over Zenoh.",
    )
    p.add_argument("action", choices=sorted(ACTIONS), help="start: begin the mission; resume: fly the plan "
                   "again; hold: loiter; rtl: return to launch, mission over")
    p.add_argument("--vehicle", default=None, metavar="ID", help="one vehicle (default: every vehicle)")
    p.add_argument("--fleet", default="demo", help="fleet name: keys under comap/v1/FLEET/ (default demo)")
    add_zenoh_arguments(p)
    add_security_arguments(p)
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="wall seconds to wait for the vehicle on the mesh (default 10)")
    p.add_argument("--repeat", type=int, default=3, metavar="N",
                   help="send the command N times, 0.3 s apart (default 3)")
    p.set_defaults(func=run)


def command_message(action: str, vehicle: str | None, seq: int, sent_s: float) -> Command:
    """The ``gcs/command`` message of a ``comap-gcs fleet`` action for one vehicle (None: every one)."""
    return Command(SENDER, seq, sent_s, ACTIONS[action], vehicle)  # type: ignore[arg-type]


def run(args: argparse.Namespace) -> int:
    try:
        keys.check_chunk(args.fleet, "fleet")
        if args.vehicle is not None:
            keys.check_chunk(args.vehicle, "--vehicle")
        zcfg = zenoh_config_from_args(args)
        channel = security_from_args(args, args.fleet, [GCS_ID], warn=lambda s: print(s, file=sys.stderr))
    except (ValueError, KeyFileError) as exc:  # KeyNameError, ZenohConfigError, credentials
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if not args.timeout > 0 or args.repeat < 1:
        print("error: --timeout must be > 0 and --repeat >= 1", file=sys.stderr)
        return 2
    try:
        bus = ZenohBus(SENDER, fleet=args.fleet, config=zcfg, subscriptions=(), announce=False,
                       watch_liveliness=True, security=channel)
    except ZenohConfigError as exc:
        print(f"error: zenoh: {exc}", file=sys.stderr)
        return 2
    key = keys.gcs_command(args.fleet)
    try:
        deadline = time.monotonic() + args.timeout
        who = f"vehicle {args.vehicle}" if args.vehicle is not None else "no vehicle"
        while not (args.vehicle in bus.alive() if args.vehicle is not None else bus.alive()):
            if time.monotonic() >= deadline:
                print(f"error: {who} is not on the mesh of fleet {args.fleet} "
                      f"(no liveliness within {args.timeout:g} s): nothing sent", file=sys.stderr)
                return 1
            time.sleep(0.05)
        for i in range(args.repeat):
            bus.publish(key, command_message(args.action, args.vehicle, i + 1, time.time()))
            if i + 1 < args.repeat:
                time.sleep(0.3)
    finally:
        bus.close()
    print(f"sent {ACTIONS[args.action]} to {args.vehicle or 'every vehicle'} on {key} ({args.repeat}x)")
    return 0
