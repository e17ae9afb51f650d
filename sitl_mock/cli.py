"""``comap-sitl``: mock PX4-flavoured autopilots for a scenario's vehicles over MAVLink 2 (UDP, TCP, serial).

Examples::

    comap-sitl --scenario builtin:paper-4x12 --vehicle U1                 # sends to 127.0.0.1:14540
    comap-sitl --scenario s.yaml --all --connect udpout:127.0.0.1 --base-port 14540 --speed-factor 20
    comap-sitl --scenario s.yaml --all --listen udpin:0.0.0.0:14580       # one port, system ids 1..N
    comap-sitl --scenario s.yaml --vehicle U1 --listen serial:/dev/pts/5  # a serial port (a pty end)
    comap-sitl --scenario s.yaml --all --listen tcpin:127.0.0.1 --base-port 5760  # U1 5760, U2 5761...

Vehicle ``i`` of the scenario (0-based, in file order) has system id ``i + 1``; with
``--base-port B`` its endpoints use port ``B + i`` (so ``--base-port 14540`` matches PX4's
multi-vehicle SITL, whose instance 0 sends to 14540). See ``docs/sitl.md``.
"""

from __future__ import annotations

import argparse
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from types import FrameType

from common.cli_options import add_deprecated_alias
from common.errors import ComapError
from common.scenario import resolve_scenario
from common.version import add_version_argument
from mavlink_io.signing import read_signing_key
from sitl_mock.params import SPEC_BY_NAME
from sitl_mock.server import EndpointError, MockFleet
from sitl_mock.world_zenoh import add_world_arguments, start_world


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="comap-sitl", description="Mock PX4-flavoured autopilot(s) over MAVLink 2 (UDP, TCP, serial)."
    )
    add_version_argument(p)
    p.add_argument("--scenario", required=True, help="scenario YAML path or builtin:NAME")
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--vehicle", action="append", metavar="ID", help="simulate this vehicle (repeatable)")
    who.add_argument("--all", action="store_true", help="simulate every vehicle of the scenario")
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="LINK",
        help="send to this address (PX4 SITL style: udpout:HOST:PORT), connect (tcp:HOST:PORT) or open a "
        "serial port (serial:DEVICE:BAUD); default udpout:127.0.0.1:14540",
    )
    p.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="LINK",
        help="bind this address and answer whoever sends to it (udpin:HOST:PORT), serve TCP clients "
        "(tcpin:HOST:PORT) or serve a serial port (serial:/dev/pts/N, DEVICE,BAUD)",
    )
    p.add_argument(
        "--base-port",
        type=int,
        default=None,
        help="vehicle i (0-based scenario index) uses port BASE+i on every network endpoint "
        "(vehicles given a serial port share it)",
    )
    p.add_argument("--speed-factor", dest="speed", type=float, default=1.0, metavar="F",
                   help="simulated seconds per wall second (default 1)")
    add_deprecated_alias(p, "--speed", "--speed-factor")
    p.add_argument("--pace-lead", type=float, default=None, metavar="S",
                   help="simulated seconds the clock may run ahead of the slowest companion's progress "
                        "report (comap-companion --progress-reports); default: never wait")
    p.add_argument("--dt", type=float, default=0.1, help="simulation step, simulated seconds (default 0.1)")
    p.add_argument(
        "--signing-key",
        type=Path,
        default=None,
        metavar="FILE",
        help="MAVLink 2 signing: a file holding the key as 64 hex digits; unsigned, wrongly signed, "
        "replayed and stale input is refused, telemetry goes only to peers that sign",
    )
    p.add_argument("--tlog", default=None, metavar="FILE", help="append every frame in and out to this .tlog")
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="initial parameter value (repeatable), e.g. NAV_DLL_ACT=2",
    )
    p.add_argument("--duration", type=float, default=None, help="stop after this many wall seconds")
    add_world_arguments(p)  # --world-zenoh ENDPOINT: publish each vehicle's detections (docs/companion.md)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        scenario = resolve_scenario(args.scenario)
        params: dict[str, float] = {}
        for item in args.param:
            name, sep, value = item.partition("=")
            if not sep or name.strip() not in SPEC_BY_NAME:
                known = ", ".join(sorted(SPEC_BY_NAME))
                print(
                    f"comap-sitl: --param {item!r}: expected NAME=VALUE with NAME one of {known}",
                    file=sys.stderr,
                )
                return 2
            params[name.strip()] = float(value)
        key = read_signing_key(args.signing_key) if args.signing_key is not None else None
        fleet = MockFleet.from_scenario(
            scenario,
            None if args.all else args.vehicle,
            connect=args.connect or None,
            listen=args.listen or None,
            base_port=args.base_port,
            speed_factor=args.speed,
            dt_s=args.dt,
            signing_key=key,
            tlog=args.tlog,
            params=params,
            pace_lead_s=args.pace_lead,
        )
    except ComapError as exc:
        print(f"comap-sitl: {exc}", file=sys.stderr)
        return 2
    except (EndpointError, KeyError, ValueError, OSError) as exc:
        print(
            f"comap-sitl: {exc.args[0] if isinstance(exc, KeyError) and exc.args else exc}", file=sys.stderr
        )
        return 2
    for ap in fleet.autopilots:
        ends = ", ".join(
            spec if spec.startswith("serial:") else f"{spec} (local {h}:{p})"
            for spec, h, p in fleet.addresses()
            if (h, p) in fleet.endpoints_of(ap.system_id)
        )
        print(
            f"comap-sitl: {ap.vehicle_id} sysid {ap.system_id} {ap.sim.vehicle.kind} on {ends}",
            file=sys.stderr,
        )
    print(
        f"comap-sitl: speed x{args.speed:g}, step {args.dt:g} s{', signed' if key else ''}; Ctrl-C stops",
        file=sys.stderr,
    )

    def _stop(signum: int, frame: FrameType | None) -> None:
        fleet._running.clear()

    signal.signal(signal.SIGTERM, _stop)
    try:
        world = start_world(args, fleet, scenario)
    except Exception as exc:  # a bad endpoint or fleet name, a port in use
        fleet.stop()
        print(f"comap-sitl: --world-zenoh: {exc}", file=sys.stderr)
        return 2
    if world is not None:
        print(f"comap-sitl: world publishing detections on {args.world_zenoh} (fleet {args.world_fleet})",
              file=sys.stderr)
    try:
        fleet.run_forever(args.duration)
    except KeyboardInterrupt:
        pass
    finally:
        if world is not None:
            world.stop()
        fleet.stop()
        s = fleet.stats
        photos = ", ".join(f"{ap.sim.vehicle.id} {len(ap.sim.camera_triggers)}" for ap in fleet.autopilots)
        print(
            f"comap-sitl: {int(s['steps'])} steps, {int(s['messages_in'])} messages in, "
            f"{int(s['messages_out'])} out, {int(s['malformed'])} malformed, "
            f"{int(s['signing_rejected'])} refused by signing ({int(s['signing_replay'])} replays, "
            f"{int(s['signing_stale'])} stale, {int(s['signing_bad_signature'])} bad signatures, "
            f"{int(s['signing_unsigned'])} unsigned); photos {photos}",
            file=sys.stderr,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
