"""``comap-gcs upload plan.json --link U1=udpin:127.0.0.1:14540 [--link U2=/dev/ttyACM0,921600] [--start]``.

For each vehicle named by a ``--link``: wait for its heartbeat, upload the mission that
:func:`common.mission.mission_for_vehicle` makes of its plan lines, download it back and compare
(the upload is verified only if the vehicle hands back the same mission). A transient failure (a
timeout) starts the whole upload again, up to ``--tries`` times; a refusal (an error ack) does not.
``--start`` then arms, takes off to the start altitude, waits until airborne, and switches to
AUTO.MISSION. Vehicles run in parallel, one thread and one link each. Starting vehicles is the
operator's decision: on a terminal ``--start`` lists the vehicles and asks ``Start N vehicles? [y/N]``
before anything is sent; ``--yes`` skips the question; without a terminal on stdin and without
``--yes`` it refuses (exit 2, nothing sent).

Timing: ``--timeout`` and ``--retry-timeout`` are wall seconds at any ``--speed-factor`` (a round trip
takes the same wall time however fast the vehicle's clock runs); the speed factor only sets the
clock telemetry is stamped with (the vehicles' simulated seconds for a mock autopilot).

The origin and vehicles come from the scenario (``--scenario``, else the one the plan names).
Exit codes: 0 every vehicle verified (and started), 1 any vehicle failed, 2 bad input (plan,
scenario, a ``--link`` that is malformed, names no vehicle of the plan, or cannot be opened;
``--start`` for vehicles that share a launch site, which would all take off at once: their companions
start them at their slots, ``comap-companion --start --launch-at``; ``--start`` without a terminal on
stdin and without ``--yes``). An operator's "no" to the question is exit 1, nothing sent.

``--json`` prints, instead of the table, one JSON document (:func:`upload_json`; docs/mavlink.md
"comap-gcs upload --json"): ``{"version": 1, "ok": ..., "started": ..., "vehicles": [...]}`` with one
entry per vehicle (system id, items, tries, resends, upload result, verified, started, seconds, detail).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from common.cli_options import add_deprecated_alias
from common.errors import PlanError
from common.launch import launch_schedule
from common.mavproto import MissionItem, MissionStatus, Timing
from common.mission import compare_missions, home_of, mission_for_vehicle
from common.plan import Plan, VehiclePlan
from common.planfile import read_plan, scenario_of
from common.types import Scenario, Vehicle
from mavlink_io import (
    GCS_SYSTEM_ID,
    Link,
    LinkSpecError,
    LinkTimeout,
    MavlinkClient,
    ScaledClock,
    parse_link,
)
from mavlink_io.link import LinkSpec
from mavlink_io.signing import read_signing_key

TRANSIENT = (MissionStatus.TIMEOUT, MissionStatus.ERROR, MissionStatus.INVALID_SEQUENCE,
             MissionStatus.CANCELLED, MissionStatus.PROTOCOL_ERROR)


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "upload", help="upload each vehicle's mission over MAVLink, verify it, optionally start",
        description="Upload a plan's missions to the vehicles over MAVLink and verify them by download.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("plan", type=Path, metavar="PLAN", help="plan file (JSON)")
    p.add_argument("--link", action="append", default=[], metavar="VEHICLE=SPEC", required=True,
                   help="a vehicle's MAVLink link (repeat): U1=udpin:HOST:PORT, udpout:HOST:PORT, "
                        "tcp:HOST:PORT, tcpin:HOST:PORT, serial:DEVICE:BAUD or DEVICE,BAUD")
    p.add_argument("--scenario", default=None, help="scenario of the plan (default: the one it names)")
    p.add_argument("--airframes", metavar="DIR", action="append", type=Path, default=None,
                   help="directory of airframe profiles (repeatable)")
    p.add_argument("--start", action="store_true",
                   help="after verifying: arm, take off and start the mission (asks on a terminal)")
    p.add_argument("--yes", action="store_true",
                   help="with --start: start without asking (needed when stdin is not a terminal)")
    p.add_argument("--timeout", type=float, default=30.0, metavar="S",
                   help="wait this long for a heartbeat, for take-off and for the mode change (default 30)")
    p.add_argument("--retry-timeout", type=float, default=1.0, metavar="S",
                   help="longest protocol resend timeout, clock seconds (default 1.0)")
    p.add_argument("--retries", type=int, default=5,
                   help="patience: give up after (retries + 1) x retry-timeout without progress (default 5)")
    p.add_argument("--fixed-timing", action="store_true",
                   help="resend after exactly --retry-timeout (default: adaptive, from the round trip)")
    p.add_argument("--tries", type=int, default=3,
                   help="whole upload+verify attempts per vehicle (default 3)")
    p.add_argument("--speed-factor", type=float, default=1.0,
                   help="the vehicles' clock runs this much faster than wall time (a mock autopilot's "
                        "--speed-factor): telemetry is stamped in vehicle seconds; --timeout and "
                        "--retry-timeout stay wall seconds (default 1)")
    p.add_argument("--system-id", type=int, default=GCS_SYSTEM_ID,
                   help=f"our system id (default {GCS_SYSTEM_ID})")
    p.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                   help="MAVLink 2 signing: a file holding the key as 64 hex digits")
    p.add_argument("--tlog", dest="tlog_dir", type=Path, default=None, metavar="DIR",
                   help="record every frame in and out to DIR/<vehicle>.tlog")
    add_deprecated_alias(p, "--tlog-dir", "--tlog")
    p.add_argument("--json", action="store_true", help="print the outcome as one JSON document (stdout)")
    p.set_defaults(func=run)


EPILOG = """examples:
  comap-gcs upload plan.json --link U1=udpout:127.0.0.1:14540 --link U2=udpout:127.0.0.1:14541
  comap-gcs upload plan.json --link U1=/dev/ttyACM0,921600 --start
  comap-gcs upload plan.json --link U1=tcp:192.168.1.20:5760 --start --yes --json > upload.json
"""
JSON_VERSION = 1


def upload_json(rows: list[VehicleOutcome], start: bool) -> dict[str, Any]:
    """``upload --json``: a stable shape (extended, never broken)."""
    return {"version": JSON_VERSION, "ok": all(r.ok for r in rows), "start": start,
            "vehicles": [{**asdict(r), "time_s": round(r.time_s, 3), "ok": r.ok} for r in rows]}


@dataclass(frozen=True)
class VehicleOutcome:
    vehicle: str
    system_id: int | None = None
    items: int = 0
    tries: int = 0
    resends: int = 0
    upload: str = "-"
    verified: bool = False
    started: bool | None = None  # None: not asked
    time_s: float = 0.0
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.verified and self.started is not False


@dataclass(frozen=True)
class UploadOptions:
    start: bool = False
    timeout_s: float = 30.0
    timing: Timing = Timing()
    tries: int = 3
    speed_factor: float = 1.0

    @property
    def wall_timeout_s(self) -> float:
        """``timeout_s`` (wall seconds) on the client's clock, which runs ``speed_factor`` x wall time."""
        return self.timeout_s * self.speed_factor


def scaled_timing(retry_timeout_s: float, retries: int, adaptive: bool, speed_factor: float) -> Timing:
    """Protocol timing on a clock running ``speed_factor`` x wall time that resends after
    ``retry_timeout_s`` *wall* seconds (and an adaptive floor of 50 ms wall): a round trip to the
    vehicle takes the same wall time whatever its simulated clock does."""
    return Timing(timeout_s=retry_timeout_s * speed_factor, retries=retries, adaptive=adaptive,
                  min_timeout_s=Timing().min_timeout_s * speed_factor)


def parse_links(specs: list[str], plan: Plan) -> dict[str, LinkSpec]:
    """``["U1=udpin:127.0.0.1:14540", ...]`` -> ``{vehicle: LinkSpec}``; errors name the offending spec."""
    links: dict[str, LinkSpec] = {}
    for text in specs:
        vid, sep, spec = text.partition("=")
        vid = vid.strip()
        if not sep or not vid:
            raise LinkSpecError(f"--link {text!r}: must be VEHICLE=LINK, e.g. U1=udpin:127.0.0.1:14540, "
                                "U1=tcp:HOST:PORT or U1=serial:/dev/ttyACM0:921600")
        if vid not in plan.vehicles:
            raise LinkSpecError(f"--link {text!r}: the plan has no vehicle {vid!r} "
                                f"(it has {', '.join(sorted(plan.vehicles))})")
        if vid in links:
            raise LinkSpecError(f"--link {text!r}: vehicle {vid} has two links")
        try:
            links[vid] = parse_link(spec)
        except LinkSpecError as exc:
            raise LinkSpecError(f"--link {text!r}: {exc}") from None
    return links


def _read_key(path: Path | None) -> bytes | None:
    return None if path is None else read_signing_key(path)


def upload_vehicle(client: MavlinkClient, vid: str, items: tuple[MissionItem, ...], vehicle: Vehicle,
                   plan: VehiclePlan, scenario: Scenario, opts: UploadOptions) -> VehicleOutcome:
    """Heartbeat, upload + verify (with whole-transfer retries), optionally start; never raises."""
    t0 = time.monotonic()

    def out(**kw: Any) -> VehicleOutcome:
        return VehicleOutcome(vehicle=vid, items=len(items), time_s=time.monotonic() - t0, **kw)

    try:
        sysid = client.wait_heartbeat(opts.wall_timeout_s)
    except LinkTimeout as exc:
        return out(detail=str(exc), started=False if opts.start else None)
    tries = resends = 0
    status, detail, verified = "-", "", False
    while tries < opts.tries and not verified:
        tries += 1
        up = client.upload_mission(items, timing=opts.timing)
        resends += up.timeouts
        status, detail = up.status.value, up.detail
        if not up.ok and not (up.status is MissionStatus.TIMEOUT and up.all_items_sent):
            if up.status not in TRANSIENT:
                break  # the vehicle refused the mission: trying again will not help
            continue
        down = client.download_mission(timing=opts.timing)
        resends += down.timeouts
        if not down.ok:
            detail = f"verify download: {down.status.value} {down.detail}".strip()
            continue
        diffs = compare_missions(items, down.items)
        if diffs:
            detail = f"verify: {len(diffs)} difference(s), first: {diffs[0]}"
            continue
        verified, detail = True, ""
        if not up.ok:
            detail = "final ack lost; download matches"
    base = {"system_id": sysid, "tries": tries, "resends": resends, "upload": status, "verified": verified}
    if not opts.start:
        return out(**base, detail=detail)
    if not verified:
        return out(**base, started=False, detail=detail)
    try:
        _start(client, vehicle, plan, scenario, opts)
    except (LinkTimeout, _StartError) as exc:
        return out(**base, started=False, detail=str(exc))
    return out(**base, started=True, detail=detail)


class _StartError(Exception):
    pass


def _start(client: MavlinkClient, vehicle: Vehicle, plan: VehiclePlan, scenario: Scenario,
           opts: UploadOptions) -> None:
    for attempt in range(5):
        arm = client.arm()
        if arm.ok:
            break
        if attempt == 4 or arm.status.value != "temporarily_rejected":
            raise _StartError(f"arm: {arm.status.value}")
        client.pump(opts.speed_factor)  # a wall second
    home = home_of(vehicle, scenario.origin)
    takeoff_rel_m = plan.lines[0].start_m[2] - vehicle.home_m[2]
    tk = client.takeoff(home.alt_m + takeoff_rel_m)
    if not tk.ok:
        raise _StartError(f"takeoff: {tk.status.value}")
    client.wait_airborne(opts.wall_timeout_s, min_rel_alt_m=min(5.0, 0.5 * takeoff_rel_m))
    go = client.start_mission()
    if not go.ok:
        raise _StartError(f"start mission: {go.status.value}")
    client.wait_mode("AUTO.MISSION", opts.wall_timeout_s)


def print_table(rows: list[VehicleOutcome], start: bool) -> None:
    head = ["vehicle", "sysid", "items", "tries", "resends", "upload", "verified"]
    if start:
        head.append("started")
    head += ["time_s", "detail"]
    table = [head]
    for r in rows:
        row = [r.vehicle, "-" if r.system_id is None else str(r.system_id), str(r.items), str(r.tries),
               str(r.resends), r.upload, "yes" if r.verified else "no"]
        if start:
            row.append("yes" if r.started else "no")
        row += [f"{r.time_s:.1f}", r.detail]
        table.append(row)
    widths = [max(len(row[i]) for row in table) for i in range(len(head))]
    for row in table:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip())


def confirm_start(vehicles: list[str], yes: bool, stdin: Any = None, out: Any = None) -> bool:
    """The operator's go for ``--start``: True with ``yes``; on a terminal, the answer to
    ``Start N vehicles? [y/N]`` (after listing them); raises ``LinkSpecError`` (exit 2) when stdin is
    not a terminal and ``yes`` is not given."""
    if yes:
        return True
    stdin = sys.stdin if stdin is None else stdin
    out = sys.stderr if out is None else out
    isatty = getattr(stdin, "isatty", None)
    if isatty is None or not isatty():
        raise LinkSpecError("--start: stdin is not a terminal, so nobody can confirm the launch; "
                            "pass --yes to start the vehicles without asking")
    print(f"vehicles to arm, take off and start: {', '.join(vehicles)}", file=out)
    print(f"Start {len(vehicles)} vehicle{'s' if len(vehicles) != 1 else ''}? [y/N] ", end="", file=out,
          flush=True)
    answer = stdin.readline()
    return answer.strip().lower() in ("y", "yes")


def run(args: argparse.Namespace) -> int:
    try:
        plan = read_plan(args.plan)
    except IsADirectoryError:
        raise PlanError(f"{args.plan}: is a directory, not a plan file") from None
    except PermissionError:
        raise PlanError(f"{args.plan}: not readable") from None
    links = parse_links(args.link, plan)
    scenario = scenario_of(plan, args.scenario, args.airframes)
    for name, value in (("--timeout", args.timeout), ("--retry-timeout", args.retry_timeout),
                        ("--speed-factor", args.speed_factor)):
        if not value > 0:
            raise LinkSpecError(f"{name} must be > 0, got {value}")
    if args.retries < 0 or args.tries < 1:
        raise LinkSpecError("--retries must be >= 0 and --tries >= 1")
    if args.start:
        for group in launch_schedule(scenario).groups:
            here = [vid for vid in group if vid in links]
            if len(here) > 1:
                raise LinkSpecError(
                    f"--start: {', '.join(here)} share a launch site and would take off together; upload "
                    "without --start and start them with comap-companion --start --launch-at T, which "
                    "takes each off at its slot")
    key = _read_key(args.signing_key)
    if args.start and not confirm_start(sorted(links), args.yes):
        print("not started: nothing was sent (answer y to start, or pass --yes)", file=sys.stderr)
        return 1
    opts = UploadOptions(start=args.start, timeout_s=args.timeout,
                         timing=scaled_timing(args.retry_timeout, args.retries, not args.fixed_timing,
                                              args.speed_factor),
                         tries=args.tries, speed_factor=args.speed_factor)
    missions = {vid: mission_for_vehicle(plan.vehicles[vid], scenario.vehicle(vid), scenario.origin)
                for vid in links}
    if args.tlog_dir is not None:
        args.tlog_dir.mkdir(parents=True, exist_ok=True)
    opened: dict[str, Link] = {}
    try:
        for vid, spec in links.items():
            tlog = None if args.tlog_dir is None else args.tlog_dir / f"{vid}.tlog"
            try:
                opened[vid] = Link(spec, system_id=args.system_id, signing_key=key, tlog=tlog)
            except LinkSpecError as exc:
                raise LinkSpecError(f"--link {vid}={spec}: {exc}") from None
        with ThreadPoolExecutor(max_workers=len(opened)) as pool:
            futures = [
                pool.submit(upload_vehicle,
                            MavlinkClient(link, ScaledClock(opts.speed_factor), timing=opts.timing),
                            vid, missions[vid], scenario.vehicle(vid), plan.vehicles[vid], scenario, opts)
                for vid, link in opened.items()]
            rows = [f.result() for f in futures]
    finally:
        for link in opened.values():
            link.close()
    if args.json:
        print(json.dumps(upload_json(rows, args.start), indent=2))
    else:
        print_table(rows, args.start)
    failed = [r.vehicle for r in rows if not r.ok]
    if failed:
        print(f"error: {len(failed)} vehicle(s) failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0
