"""``comap-gcs fleet start|hold|resume|rtl|land|relaunch|status [--vehicle ID] [--fleet F]
[--zenoh-connect EP] (--keys DIR|...) [--json]``.

The operator's word to the companions over Zenoh: a :class:`common.messages.Command` on
``comap/v1/<fleet>/gcs/command`` (:func:`common.keys.gcs_command`), signed with the ground station's
identity (docs/security.md); ``target`` is the vehicle given with ``--vehicle``, or none (every vehicle).

- ``start``: the companions start their missions (those run without ``--start``);
- ``resume``: the companion flies its plan again after the operator took the vehicle over (a flight
  mode the companion did not set pauses it; docs/companion.md "The operator in command"), or after a
  ``hold``;
- ``hold``: the companion holds the vehicle where it is (loiter) and changes nothing until ``resume``;
- ``rtl``: the companion's mission is over: it returns the vehicle to launch, hands back the tasks it
  holds, and is never sent out again;
- ``land``: as ``rtl``, but the vehicle lands where it is (the autopilot's land mode);
- ``relaunch``: the ground station's approval of one relaunch: a companion run with
  ``--allow-relaunch`` whose vehicle has landed (its plan flown) takes off again for a task it won only
  after this (``fleet status`` shows ``awaiting approval``); one approval is one relaunch (it stands until
  the vehicle next takes off, and each later relaunch needs its own); a vehicle still on its mission, one
  sent home with ``rtl``/``land``, and one without ``--allow-relaunch`` ignore it (docs/companion.md
  "Relaunch: the companion and the ground station agree");
- ``status``: nothing is sent: one line per vehicle from the ``VehicleState`` it publishes (mode,
  armed, battery, position, task and progress, peers, alarms; :mod:`gcs.monitor`), ``--json`` for the
  documented shape (docs/companion.md "Fleet status and monitor").

Zenoh keeps no history, so a command goes out only once the vehicle (without ``--vehicle``: any
vehicle of the fleet) is on the mesh (its liveliness token), then a few times (``--repeat``; each is
idempotent at the companion). The Zenoh and security options are ``comap-companion``'s. Exit codes: 0
sent (status: a state heard), 1 no such vehicle appeared within ``--timeout`` wall seconds, 2 bad input
(vehicle id, fleet name, Zenoh endpoint or config, keys). ``--json``: the status document, or for a
command ``{"fleet", "action", "command", "target", "key", "repeat", "sent", "error"}`` on stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from typing import Any

from common import keys
from common.messages import Command
from gcs.monitor import FleetView, VehicleRow, status_json, status_line
from mesh.security import GCS_ID, KeyFileError, add_security_arguments, security_from_args
from mesh.zenoh_bus import ZenohBus, ZenohConfigError, add_zenoh_arguments, zenoh_config_from_args

SENDER = GCS_ID
ACTIONS = {"start": "start", "resume": "resume", "hold": "hold", "rtl": "return", "land": "land",
           "relaunch": "relaunch"}

EPILOG = """examples:
  comap-gcs fleet status --keys keys --zenoh-connect tcp/127.0.0.1:7447
  comap-gcs fleet status --json --keys keys --zenoh-connect tcp/127.0.0.1:7447 > status.json
  comap-gcs fleet rtl --vehicle U2 --keys keys --zenoh-connect tcp/127.0.0.1:7447
  comap-gcs fleet resume --vehicle U2 --keys keys --zenoh-connect tcp/127.0.0.1:7447
  comap-gcs fleet relaunch --vehicle U2 --json --keys keys --zenoh-connect tcp/127.0.0.1:7447
  comap-gcs fleet land --vehicle U3 --fleet demo --keys keys --zenoh-connect tcp/10.0.0.2:7447
"""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "fleet", help="tell the companions (or one) to start, hold, resume, return or land, approve a "
        "relaunch; or their status",
        description="Send a signed ground-station command to every companion, or one, over Zenoh; or "
        "(status) print what each vehicle says of itself on the mesh.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("action", choices=[*sorted(ACTIONS), "status"], help="start: begin the mission; resume: "
                   "fly the plan again; hold: loiter; rtl: return to launch, mission over; land: land where "
                   "it is, mission over; relaunch: approve one relaunch of a landed vehicle (companions "
                   "run with --allow-relaunch); status: one line per vehicle (nothing sent)")
    p.add_argument("--vehicle", default=None, metavar="ID", help="one vehicle (default: every vehicle)")
    add_fleet_argument(p)
    add_zenoh_arguments(p)
    add_security_arguments(p)
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="wall seconds to wait for the vehicle on the mesh (default 10)")
    p.add_argument("--repeat", type=int, default=3, metavar="N",
                   help="send the command N times, 0.3 s apart (default 3)")
    p.add_argument("--wait", type=float, default=2.0, metavar="S",
                   help="status: wall seconds to listen for the other vehicles once one is heard (default 2)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON document (status: the vehicles; a command: what was sent) instead "
                        "of lines")
    p.set_defaults(func=run)


def add_fleet_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--fleet", default="demo", help="fleet name: keys under comap/v1/FLEET/ (default demo)")


def open_gcs_bus(args: argparse.Namespace, subscriptions: Sequence[str]) -> ZenohBus:
    """The ground station's Zenoh session (no liveliness token of its own; follows the vehicles');
    ValueError / KeyFileError / ZenohConfigError on bad input (exit 2 for the callers)."""
    keys.check_chunk(args.fleet, "fleet")
    if getattr(args, "vehicle", None) is not None:
        keys.check_chunk(args.vehicle, "--vehicle")
    zcfg = zenoh_config_from_args(args)
    channel = security_from_args(args, args.fleet, [GCS_ID], warn=lambda s: print(s, file=sys.stderr))
    return ZenohBus(SENDER, fleet=args.fleet, config=zcfg, subscriptions=subscriptions, announce=False,
                    watch_liveliness=True, security=channel)


def pump(bus: ZenohBus, view: FleetView, now_s: float) -> None:
    """Everything the bus received and every liveliness change since the last call, into ``view``."""
    for vid, alive in bus.pop_liveliness():
        view.liveliness(vid, alive)
    for key, msg in bus.drain_keyed():
        try:
            named = keys.parse(key).name
        except ValueError:
            named = None
        view.feed(msg, now_s, named)


def collect_status(bus: ZenohBus, view: FleetView, *, vehicle: str | None, timeout_s: float,
                   listen_s: float) -> tuple[list[VehicleRow], float]:
    """Listen until the vehicle (or any) has sent a state (at most ``timeout_s``), then ``listen_s`` more
    (less once every vehicle on the mesh has been heard); the rows and the wall seconds listened."""
    t0 = time.monotonic()
    deadline = t0 + timeout_s
    while time.monotonic() < deadline:
        pump(bus, view, time.monotonic())
        heard = view.heard()
        if (vehicle in heard) if vehicle is not None else bool(heard):
            break
        time.sleep(0.05)
    end = min(deadline, time.monotonic() + listen_s) if view.heard() else time.monotonic()
    while time.monotonic() < end:
        pump(bus, view, time.monotonic())
        on_mesh = bus.alive() if vehicle is None else {vehicle}
        if on_mesh and on_mesh <= view.heard():
            break
        time.sleep(0.05)
    now = time.monotonic()
    pump(bus, view, now)
    return view.rows(now), now - t0


def command_message(action: str, vehicle: str | None, seq: int, sent_s: float) -> Command:
    """The ``gcs/command`` message of a ``comap-gcs fleet`` action for one vehicle (None: every one)."""
    return Command(SENDER, seq, sent_s, ACTIONS[action], vehicle)  # type: ignore[arg-type]


def run(args: argparse.Namespace) -> int:
    if not args.timeout > 0 or args.repeat < 1 or not args.wait >= 0:
        print("error: --timeout must be > 0, --repeat >= 1 and --wait >= 0", file=sys.stderr)
        return 2
    status = args.action == "status"
    try:
        bus = open_gcs_bus(args, [keys.all_vehicles(args.fleet, "state")] if status else ())
    except ZenohConfigError as exc:
        print(f"error: zenoh: {exc}", file=sys.stderr)
        return 2
    except (ValueError, KeyFileError) as exc:  # KeyNameError, credentials
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if status:
        return _status(args, bus)
    key = keys.gcs_command(args.fleet)
    try:
        deadline = time.monotonic() + args.timeout
        who = f"vehicle {args.vehicle}" if args.vehicle is not None else "no vehicle"
        while not (args.vehicle in bus.alive() if args.vehicle is not None else bus.alive()):
            if time.monotonic() >= deadline:
                error = (f"{who} is not on the mesh of fleet {args.fleet} "
                         f"(no liveliness within {args.timeout:g} s): nothing sent")
                print(f"error: {error}", file=sys.stderr)
                if args.json:
                    print(json.dumps(sent_json(args, key, False, error), indent=2))
                return 1
            time.sleep(0.05)
        for i in range(args.repeat):
            bus.publish(key, command_message(args.action, args.vehicle, i + 1, time.time()))
            if i + 1 < args.repeat:
                time.sleep(0.3)
    finally:
        bus.close()
    if args.json:
        print(json.dumps(sent_json(args, key, True), indent=2))
    else:
        print(f"sent {ACTIONS[args.action]} to {args.vehicle or 'every vehicle'} on {key} ({args.repeat}x)")
    return 0


def sent_json(args: argparse.Namespace, key: str, sent: bool, error: str | None = None) -> dict[str, Any]:
    """``comap-gcs fleet ACTION --json`` for a command: what was sent (or why nothing was)."""
    return {"fleet": args.fleet, "action": args.action, "command": ACTIONS[args.action],
            "target": args.vehicle, "key": key, "repeat": args.repeat if sent else 0, "sent": sent,
            "error": error}


def _status(args: argparse.Namespace, bus: ZenohBus) -> int:
    only = None if args.vehicle is None else [args.vehicle]
    view = FleetView(only or (), only=only)
    try:
        rows, listened = collect_status(bus, view, vehicle=args.vehicle, timeout_s=args.timeout,
                                        listen_s=args.wait)
    finally:
        bus.close()
    if args.json:
        print(json.dumps(status_json(args.fleet, rows, listened), indent=2))
    else:
        for row in rows:
            print(status_line(row))
    if not view.heard():
        who = f"vehicle {args.vehicle}" if args.vehicle is not None else "any vehicle"
        print(f"error: no state from {who} on the mesh of fleet {args.fleet} within {args.timeout:g} s",
              file=sys.stderr)
        return 1
    return 0
