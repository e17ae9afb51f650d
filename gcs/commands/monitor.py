"""``comap-gcs monitor [--fleet F] [--vehicle ID ...] [--scenario S] [--once [--json]] (--keys DIR|...)``.

A live terminal view of the fleet from the mesh (:mod:`gcs.monitor`): one row per vehicle with its
flight mode, armed, battery, position, speed, the task it is flying and the plan's progress, the peers it
hears, how old its last state is, and the alarms (lost link, stale state, low battery, paused by the
operator). It sends nothing. Redrawn every ``--refresh`` wall seconds until Ctrl-C (exit 0) or ``--duration``
seconds. ``--once`` listens like ``comap-gcs fleet status`` (until every vehicle on the mesh was heard, at
most ``--timeout`` + ``--wait`` seconds), prints one frame and exits (``--json``: the status document).
``--scenario`` lists the vehicles to expect, so one never heard shows up (``stale state``). Exit codes:
0, 1 (``--once``: no vehicle heard), 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from typing import Any

from rich.console import Console
from rich.live import Live

from common import keys
from gcs.commands.fleet import add_fleet_argument, collect_status, open_gcs_bus, pump
from gcs.monitor import LOW_BATTERY_FRAC, STALE_S, FleetView, render, status_json
from mesh.security import KeyFileError, add_security_arguments
from mesh.zenoh_bus import ZenohConfigError, add_zenoh_arguments

EPILOG = """examples:
  comap-gcs monitor --keys out/fleet/keys --zenoh-connect tcp/127.0.0.1:7447
  comap-gcs monitor --scenario builtin:paper-4x12 --keys keys --zenoh-connect tcp/127.0.0.1:7447
  comap-gcs monitor --once --keys keys --zenoh-connect tcp/127.0.0.1:7447 > frame.txt
  comap-gcs monitor --once --json --vehicle U2 --keys keys --zenoh-connect tcp/127.0.0.1:7447
"""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "monitor", help="live view of every vehicle from the mesh (mode, battery, task, progress, alarms)",
        description="A live terminal view of the fleet from the vehicles' states on the mesh "
        "(sends nothing).",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--vehicle", action="append", default=None, metavar="ID",
                   help="show only this vehicle (repeatable; default every vehicle heard)")
    p.add_argument("--scenario", default=None, metavar="FILE|builtin:NAME",
                   help="expect this scenario's vehicles (one never heard is shown, with an alarm)")
    add_fleet_argument(p)
    add_zenoh_arguments(p)
    add_security_arguments(p)
    p.add_argument("--once", action="store_true", help="listen, print one frame and exit")
    p.add_argument("--json", action="store_true",
                   help="with --once: the status document (as fleet status --json)")
    p.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="--once: wall seconds to wait for a first vehicle (default 10)")
    p.add_argument("--wait", type=float, default=2.0, metavar="S",
                   help="--once: wall seconds to listen for the others once one is heard (default 2)")
    p.add_argument("--refresh", type=float, default=0.5, metavar="S",
                   help="redraw period, wall seconds (default 0.5)")
    p.add_argument("--duration", dest="for_s", type=float, default=None, metavar="S",
                   help="stop after S wall seconds (default: until Ctrl-C)")
    p.add_argument("--stale", type=float, default=STALE_S, metavar="S",
                   help=f"alarm when a vehicle's last state is older than S wall seconds "
                   f"(default {STALE_S:g})")
    p.add_argument("--low-battery", type=float, default=LOW_BATTERY_FRAC, metavar="FRAC",
                   help=f"alarm at or below this battery fraction (default {LOW_BATTERY_FRAC:g})")
    p.set_defaults(func=run)


def _console() -> Console:
    """stdout; not a terminal (a file, a pipe): wide enough for every column."""
    return Console(highlight=False, width=None if sys.stdout.isatty() else 160)


def _bad(msg: str) -> int:
    print(f"error: {msg}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    for name, v, ok in (("--timeout", args.timeout, args.timeout > 0),
                        ("--wait", args.wait, args.wait >= 0),
                        ("--refresh", args.refresh, args.refresh > 0),
                        ("--stale", args.stale, args.stale > 0),
                        ("--low-battery", args.low_battery, 0 <= args.low_battery <= 1),
                        ("--duration", args.for_s, args.for_s is None or args.for_s > 0)):
        if not ok:
            return _bad(f"{name} {v}: out of range")
    if args.json and not args.once:
        return _bad("--json needs --once (a live view is for a terminal)")
    try:
        for vid in args.vehicle or ():
            keys.check_chunk(vid, "--vehicle")
    except ValueError as exc:
        return _bad(str(exc))
    expected: list[str] = list(args.vehicle or ())
    if args.scenario is not None:
        from common.scenario import resolve_scenario

        scenario = resolve_scenario(args.scenario)  # bad file: ComapError -> exit 2 (gcs.cli)
        expected += [v.id for v in scenario.vehicles if v.id not in expected]
    view = FleetView(expected, stale_s=args.stale, low_battery_frac=args.low_battery, only=args.vehicle)
    args_one = argparse.Namespace(**{**vars(args), "vehicle": None})
    try:
        bus = open_gcs_bus(args_one, [keys.all_vehicles(args.fleet, "state")])
    except ZenohConfigError as exc:
        return _bad(f"zenoh: {exc}")
    except (ValueError, KeyFileError) as exc:
        return _bad(str(exc))
    title = f"comap fleet {args.fleet}"
    try:
        if args.once:
            one = args.vehicle[0] if args.vehicle and len(args.vehicle) == 1 else None
            rows, listened = collect_status(bus, view, vehicle=one, timeout_s=args.timeout,
                                            listen_s=args.wait)
            if args.json:
                print(json.dumps(status_json(args.fleet, rows, listened), indent=2))
            else:
                _console().print(render(rows, title=title))
            return 0 if view.heard() else 1
        t0 = time.monotonic()
        with Live(render(view.rows(t0), title=title), refresh_per_second=max(1.0, 1.0 / args.refresh),
                  console=_console()) as live:
            while args.for_s is None or time.monotonic() - t0 < args.for_s:
                time.sleep(args.refresh)
                now = time.monotonic()
                pump(bus, view, now)
                live.update(render(view.rows(now), title=title))
    except KeyboardInterrupt:
        pass
    finally:
        bus.close()
    return 0
