"""``comap-companion``: the onboard service of one airframe (docs/companion.md).

::

    comap-companion --scenario S --vehicle U1 --plan plan.json --mavlink udpout:127.0.0.1:14580 \\
        --zenoh-listen tcp/127.0.0.1:7447 --zenoh-connect tcp/127.0.0.1:7448 [--speed-factor 40] \\
        [--fleet NAME] [--valuation global|marginal] [--start [--launch-at T]] (--keys DIR | --insecure) \\
        [--allow-relaunch]

Loads the plan (or, without ``--plan``, fetches the pre-plan from the ``gcs/plan`` queryable over
Zenoh), waits for the autopilot's heartbeat, optionally arms / takes off / starts the mission
(``--start``; from a shared launch site at its slot, ``--launch-at`` + ``common.launch``), then runs
:class:`companion.service.CompanionService` until SIGINT / SIGTERM, or until
the mission is over, the vehicle has landed and no peer is flying (``--linger`` later). The operator is
in command: a flight mode the companion did not set pauses it until a ground-station ``resume``
(docs/companion.md); a vehicle that has landed is armed and sent up again only with
``--allow-relaunch`` and once the ground station approved it (``comap-gcs fleet relaunch``; a task it
won waits ``--approval-wait`` fleet seconds for that, then goes back to the market). Exit codes:
0 finished or stopped, 1 the autopilot or the mesh failed us (no heartbeat, start refused, no
pre-plan), 2 bad arguments or files.

The mesh is authenticated (docs/security.md): ``--keys DIR`` (``comap-gcs keys init``'s directory: the
trust file and this vehicle's identity) or ``--identity FILE --trust FILE``; without either the companion
refuses to start, unless ``--insecure`` (warned about on stderr). Messages refused by the mesh layer are
counted per reason in the status line and the summary (``security``).

The autopilot link accepts only the autopilot: the system id (``--target-system``), its component and the
address of its first heartbeat are locked (released after 10 s of silence from that address, so an
autopilot that reboots onto another port is found again); anything else is counted and dropped
(``mavlink`` in the summary, ``mav_refused=`` in the status line). ``--signing-key FILE`` (64 hex
digits, as ``comap-sitl`` and ``comap-gcs upload``) signs the link and refuses unsigned, wrongly signed,
replayed and stale frames (docs/mavlink.md, "Signing").
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import FrameType
from typing import Any

from common import keys
from common.errors import ComapError
from common.fileio import OutputError, write_atomic
from common.inputs import read_bounded
from common.launch import Heard, departure_clear, heard_airborne, launch_schedule, site_clear
from common.limits import MAX_PLAN_BYTES
from common.mavproto import MESSAGE_IDS
from common.messages import Msg, PrePlan, VehicleState
from common.plan import plan_from_json
from common.planfile import read_plan
from common.scenario import resolve_scenario
from common.version import add_version_argument
from companion.agent import Agent
from companion.autopilot_link import (
    COMPANION_STREAM_RATES_HZ,
    MAV_COMP_ID_ONBOARD_COMPUTER,
    LinkError,
    MavlinkAutopilotLink,
    StartOptions,
)
from companion.fleet import Peer
from companion.params import agent_params_for, load_profile, profile_for_kind
from companion.service import CompanionService, ServiceConfig
from mavlink_io.link import LinkSpecError, UdpLink, parse_link
from mavlink_io.signing import read_signing_key
from mesh.security import KeyFileError, add_security_arguments, rejected_summary, security_from_args
from mesh.zenoh_bus import ZenohBus, ZenohConfigError, add_zenoh_arguments, zenoh_config_from_args

FLEET_CLOCKS = ("unix", "boot", "local")
RELOCK_AFTER_S = 10.0  # wall seconds of silence from the locked autopilot address before it may change


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="comap-companion", description="The comap companion: agent + Zenoh mesh + MAVLink autopilot.")
    add_version_argument(p)
    p.add_argument("--scenario", required=True, help="scenario YAML path or builtin:NAME (origin, airframes)")
    p.add_argument("--vehicle", required=True, metavar="ID", help="this airframe's vehicle id")
    p.add_argument("--plan", type=Path, default=None, metavar="FILE",
                   help="plan file (JSON); default: fetch the pre-plan from gcs/plan over Zenoh")
    p.add_argument("--plan-timeout", type=float, default=30.0, metavar="S",
                   help="wall seconds to wait for the pre-plan over Zenoh (default 30)")
    p.add_argument("--mavlink", default="udpout:127.0.0.1:14540", metavar="SPEC",
                   help="autopilot link: udpout:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, "
                        "serial:DEVICE:BAUD or DEVICE,BAUD (e.g. /dev/ttyACM0,921600)")
    p.add_argument("--target-system", type=int, default=None, metavar="N",
                   help="the autopilot's system id (default: scenario index + 1, as comap-sitl)")
    p.add_argument("--system-id", type=int, default=None, metavar="N",
                   help="our system id (default: the autopilot's; component 191, onboard computer)")
    p.add_argument("--tlog", type=Path, default=None, metavar="FILE", help="record the MAVLink link here")
    p.add_argument("--signing-key", type=Path, default=None, metavar="FILE",
                   help="MAVLink 2 signing of the autopilot link: a file holding the key as 64 hex digits")
    add_zenoh_arguments(p)  # --zenoh-listen/-connect/-mode/-config, --multicast-scouting
    add_security_arguments(p)  # --keys DIR | --identity FILE --trust FILE | --insecure
    p.add_argument("--fleet", default="demo", help="fleet name: keys under comap/v1/FLEET/ (default demo)")
    p.add_argument("--valuation", choices=("global", "marginal"), default="global")
    p.add_argument("--profile", default=None, metavar="NAME|FILE",
                   help="parameter profile: a shipped one (fixed_wing, multirotor) or a YAML file (default: "
                        "the shipped profile of the vehicle's airframe kind; the flags here override it)")
    p.add_argument("--speed-factor", type=float, default=1.0, metavar="F",
                   help="fleet seconds per wall second (the mock autopilot's --speed; default 1)")
    p.add_argument("--fleet-clock", choices=FLEET_CLOCKS, default="unix",
                   help="fleet time: the autopilot's SYSTEM_TIME unix time (default), boot time, or local")
    p.add_argument("--telemetry-rate", action="append", default=None, metavar="MSG=HZ",
                   help="ask the autopilot to stream MSG at HZ (0: off), repeatable; default "
                        "GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ATTITUDE at 4 Hz, "
                        "GPS_RAW_INT, VFR_HUD at 1 Hz; "
                        "'none' keeps the autopilot's rates")
    p.add_argument("--progress-reports", action="store_true",
                   help="tell the autopilot the fleet time this companion has caught up with (TIMESYNC "
                        "requests, ts1): a mock autopilot run faster than real time (comap-sitl "
                        "--pace-lead) then waits for a companion the machine starves, not outrunning it")
    p.add_argument("--replan-lead", type=float, default=0.5, metavar="S",
                   help="wall seconds a new path takes to reach the autopilot (its upload); an orbit "
                        "inserted into the leg being flown turns off no sooner (x --speed-factor in fleet "
                        "time; default 0.5)")
    p.add_argument("--agent-period", type=float, default=1.0, metavar="S", help="agent step, fleet seconds")
    p.add_argument("--start", action="store_true",
                   help="upload the plan, arm, take off and start the mission before the loop")
    p.add_argument("--allow-relaunch", action="store_true",
                   help="a finished vehicle that has landed may arm and take off again for a key target it "
                        "wins, once the ground station approves (comap-gcs fleet relaunch; default: it "
                        "stays on the ground and bids for nothing)")
    p.add_argument("--approval-wait", type=float, default=300.0, metavar="S",
                   help="with --allow-relaunch: fleet seconds a task won on the ground waits for the ground "
                        "station's approval before it goes back to the market (default 300)")
    p.add_argument("--launch-at", type=float, default=None, metavar="T",
                   help="fleet time (the --fleet-clock's seconds) of the first take-off from a shared launch "
                        "site: with --start the vehicle takes off at T + its slot (common.launch, from the "
                        "scenario); required with --start when it shares a launch site")
    p.add_argument("--timeout", type=float, default=30.0, metavar="S",
                   help="wall seconds for the heartbeat and each start-up step (default 30)")
    p.add_argument("--linger", type=float, default=20.0, metavar="S",
                   help="after the mission and landing, keep gossiping this long (fleet seconds), then exit")
    p.add_argument("--settle", type=float, default=120.0, metavar="S",
                   help="finished and landed but holding a task no vehicle could take: exit after this long "
                        "(fleet seconds, with no peer flying)")
    p.add_argument("--state-dir", type=Path, default=None, metavar="DIR",
                   help="keep a state journal in DIR (<vehicle>.journal.json); a companion started with one "
                        "there goes on from it: no start sequence, no pre-plan from its start")
    p.add_argument("--lost-after", type=float, default=60.0, metavar="S",
                   help="a peer silent this long (fleet seconds) while it should be heard, or whose "
                        "liveliness is gone, is lost: its tasks are re-auctioned (default 60)")
    p.add_argument("--no-exit", action="store_true", help="keep running after the mission (until a signal)")
    p.add_argument("--max-time", type=float, default=None, metavar="S", help="stop after this fleet time")
    p.add_argument("--events", type=Path, default=None, metavar="FILE", help="append events as JSON lines")
    p.add_argument("--summary", type=Path, default=None, metavar="FILE", help="write a JSON summary at exit")
    p.add_argument("--status-period", type=float, default=5.0, metavar="S",
                   help="wall seconds between status lines on stderr (0: none)")
    return p


def _err(msg: str) -> None:
    print(f"comap-companion: {msg}", file=sys.stderr)


class _Setup(Exception):
    """A start-up failure that is not the user's input (exit 1)."""


def _load(args: argparse.Namespace) -> tuple[Any, Any, Any, int]:
    """Scenario, vehicle, plan file (or None), target system; raises on bad input."""
    scenario = resolve_scenario(args.scenario)
    ids = [v.id for v in scenario.vehicles]
    if args.vehicle not in ids:
        raise ValueError(f"--vehicle {args.vehicle!r}: scenario {scenario.name} has {', '.join(ids)}")
    vehicle = scenario.vehicle(args.vehicle)
    plan = None
    if args.plan is not None:
        try:
            plan = read_plan(args.plan)
        except OSError as exc:
            raise ValueError(f"--plan {args.plan}: {exc.strerror or exc}") from exc
        if args.vehicle not in plan.vehicles:
            raise ValueError(f"--plan {args.plan}: no lines for vehicle {args.vehicle}")
    target = args.target_system if args.target_system is not None else ids.index(args.vehicle) + 1
    if not 1 <= target <= 254:
        raise ValueError(f"--target-system must be in 1..254, got {target}")
    for name in ("speed_factor", "agent_period"):
        v = getattr(args, name)
        if not v > 0:
            raise ValueError(f"--{name.replace('_', '-')} must be > 0, got {v}")
    if not (math.isfinite(args.approval_wait) and args.approval_wait > 0):
        raise ValueError(f"--approval-wait must be > 0 s, got {args.approval_wait}")
    if not (math.isfinite(args.lost_after) and args.lost_after > 0):
        raise ValueError(f"--lost-after must be > 0 s, got {args.lost_after}")
    if args.state_dir is not None and args.state_dir.exists() and not args.state_dir.is_dir():
        raise ValueError(f"--state-dir {args.state_dir}: not a directory")
    if not (math.isfinite(args.replan_lead) and args.replan_lead >= 0):
        raise ValueError(f"--replan-lead must be >= 0, got {args.replan_lead}")
    if args.launch_at is not None and not math.isfinite(args.launch_at):
        raise ValueError(f"--launch-at must be a finite fleet time, got {args.launch_at}")
    if args.start and args.launch_at is None:
        slot = launch_schedule(scenario).slot(args.vehicle)
        if slot.group is not None:
            group = launch_schedule(scenario).groups[slot.group]
            others = ", ".join(v for v in group if v != args.vehicle)
            raise ValueError(f"--launch-at is required with --start: {args.vehicle} shares a launch site "
                             f"with {others} (scenario {scenario.name}); "
                             "give every companion of the fleet the same fleet time of the first take-off")
    return scenario, vehicle, plan, target


def _fetch_plan(bus: Any, fleet: str, vehicle_id: str, timeout_s: float) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        for msg in bus.query(keys.gcs_plan(fleet), timeout_s=min(1.0, max(deadline - time.monotonic(), 0.1))):
            if not isinstance(msg, PrePlan):
                continue
            try:
                plan = plan_from_json(json.loads(msg.plan_json))
            except (ValueError, ComapError) as exc:
                _err(f"pre-plan {msg.plan_id} from {msg.sender} is not a valid plan: {exc}")
                continue
            if vehicle_id in plan.vehicles:
                _err(f"pre-plan {msg.plan_id} from {msg.sender}: {len(plan.vehicles)} vehicles")
                return plan
            _err(f"pre-plan {msg.plan_id} has no lines for {vehicle_id}")
        time.sleep(0.2)
    raise _Setup(f"no pre-plan on {keys.gcs_plan(fleet)} within {timeout_s:g} s")


class _SiteWatch:
    """A shared launch site as the companion sees it over the mesh (docs/companion.md "Shared launch
    sites"): the take-off gate of the autopilot link. The first take-off (``launch_at_s`` the fleet time
    of the group's first) is judged by ``common.launch.departure_clear`` on the states heard while
    :meth:`MavlinkAutopilotLink.start` blocks (``link.on_poll`` = :meth:`pump`: it hears the mesh itself,
    keeping what arrives for the agent, :meth:`kept`, and publishes this vehicle's own state, so a vehicle
    climbing out of the site is seen before its agent runs); a relaunch, once the agent runs
    (:attr:`agent`), by ``common.launch.site_clear`` on the agent's neighbours. A state older than
    ``stale_s`` fleet seconds says nothing (``heard_airborne``)."""

    STATE_PERIOD_S = 0.5  # fleet seconds, the agent's VehicleState rate
    KEEP = 20000  # messages kept for the agent at most

    def __init__(self, bus: Any, link: MavlinkAutopilotLink, scenario: Any, vehicle: Any, fleet: str,
                 stale_s: float) -> None:
        self.bus, self.link, self.vehicle, self.fleet = bus, link, vehicle, fleet
        self.params = scenario.launch
        self.vehicles = {v.id: v for v in scenario.vehicles if v.id != vehicle.id}
        group = launch_schedule(scenario).slot(vehicle.id).group
        self.site = {vid for vid in self.vehicles if launch_schedule(scenario).slot(vid).group == group}
        self.stale_s = float(stale_s)
        self.schedule = launch_schedule(scenario)
        self.launch_at_s: float | None = None
        self.states: dict[str, VehicleState] = {}
        self.airborne_since: dict[str, float] = {}
        self.agent: Any = None
        self._kept: list[tuple[str, Msg]] = []
        self._next_pump = -math.inf
        self._next_state = -math.inf
        self._seq = 0

    def now(self) -> float:
        t = self.link.fleet_time()
        return time.time() if t is None else t

    def pump(self) -> None:
        wall = time.monotonic()
        if wall < self._next_pump:
            return
        self._next_pump = wall + 0.02
        for key, msg in self.bus.drain_keyed():
            if isinstance(msg, VehicleState) and msg.sender in self.vehicles:
                cur = self.states.get(msg.sender)
                if cur is None or msg.t_s >= cur.t_s:
                    self.states[msg.sender] = msg
                    if not msg.airborne:
                        self.airborne_since.pop(msg.sender, None)
                    else:
                        self.airborne_since.setdefault(msg.sender, msg.t_s)  # no later than its take-off
            if len(self._kept) < self.KEEP:
                self._kept.append((key, msg))
        now = self.now()
        own = self.link.own_state(now)
        if own is None or now < self._next_state:
            return
        self._next_state = now + self.STATE_PERIOD_S
        self._seq += 1
        v = own.speed_m_s * math.cos(own.pitch_rad)
        vel = (v * math.cos(own.heading_rad), v * math.sin(own.heading_rad),
               own.speed_m_s * math.sin(own.pitch_rad))
        self.bus.publish(keys.vehicle_state(self.fleet, self.vehicle.id), VehicleState(
            self.vehicle.id, self._seq, now, own.t_s, own.position_m, vel, own.heading_rad, own.pitch_rad,
            safety_radius_m=float(self.vehicle.safety_radius_m), mode=own.mode, armed=own.armed,
            airborne=bool(own.airborne), battery_frac=min(1.0, max(0.0, float(own.battery_frac)))))

    def clear(self) -> bool:
        """May this vehicle leave the ground now (its site clear of every airborne vehicle heard)?"""
        now = self.now()
        alive = getattr(self.bus, "alive", None)
        if self.agent is None and alive is not None and set(alive()) & self.site - set(self.states):
            return False  # a companion of the fleet is on the mesh and has not said where it is yet
        if self.agent is not None or self.launch_at_s is None:
            states = self.agent.neighbours.values() if self.agent is not None else self.states.values()
            airborne = heard_airborne(states, self.vehicles, now, self.stale_s)
            return site_clear(self.vehicle, airborne, self.params)
        heard = [Heard(self.vehicles[vid], st.position_m, bool(st.airborne), self.airborne_since.get(vid),
                       bool(st.armed)) for vid, st in self.states.items() if now - st.t_s <= self.stale_s]
        return departure_clear(self.vehicle, self.schedule, self.launch_at_s, now, heard)

    def kept(self) -> list[tuple[str, Msg]]:
        out, self._kept = self._kept, []
        return out


class _Replay:
    """The bus, whose first drain also gives what the site watch heard before the agent ran."""

    def __init__(self, bus: Any, items: list[tuple[str, Msg]]) -> None:
        self._bus = bus
        self._items = items

    def drain_keyed(self) -> list[tuple[str, Msg]]:
        items, self._items = self._items, []
        return items + list(self._bus.drain_keyed())

    def __getattr__(self, name: str) -> Any:
        return getattr(self._bus, name)


def _stream_rates(values: Sequence[str] | None) -> dict[str, float]:
    """``--telemetry-rate`` values as ``{message: Hz}`` (the defaults when none, ``{}`` for 'none')."""
    if not values:
        return dict(COMPANION_STREAM_RATES_HZ)
    if [v.strip().lower() for v in values] == ["none"]:
        return {}
    out: dict[str, float] = {}
    for v in values:
        name, sep, hz = v.partition("=")
        name = name.strip().upper()
        if not sep or name not in MESSAGE_IDS:
            raise ValueError(f"--telemetry-rate {v!r}: expected MSG=HZ, MSG one of {sorted(MESSAGE_IDS)}")
        try:
            rate = float(hz)
        except ValueError:
            raise ValueError(f"--telemetry-rate {v!r}: {hz!r} is not a number of Hz") from None
        if not (math.isfinite(rate) and rate >= 0.0):
            raise ValueError(f"--telemetry-rate {v!r}: the rate must be >= 0 Hz")
        out[name] = rate
    return out


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        scenario, vehicle, plan, target = _load(args)
        args.profile_params = (load_profile(args.profile) if args.profile is not None
                               else profile_for_kind(vehicle.kind))
        keys.check_chunk(args.fleet, "fleet")
        spec = parse_link(args.mavlink)
        zcfg = zenoh_config_from_args(args)
        args.rates = _stream_rates(args.telemetry_rate)
        args.channel = security_from_args(args, args.fleet, [args.vehicle], warn=_err)
        args.mav_key = read_signing_key(args.signing_key) if args.signing_key is not None else None
    except (ComapError, ValueError, KeyError, KeyFileError) as exc:
        _err(str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc))
        return 2

    stop = threading.Event()

    def _stop(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    return _run(args, scenario, vehicle, plan, target, spec, zcfg, stop)


def _run(args: argparse.Namespace, scenario: Any, vehicle: Any, plan: Any, target: int, spec: Any, zcfg: Any,
         stop: threading.Event) -> int:
    bus = None
    link = None
    events_file = None
    svc: CompanionService | None = None
    code = 0
    try:
        try:
            bus = ZenohBus(args.vehicle, fleet=args.fleet, config=zcfg, security=args.channel)
        except ZenohConfigError as exc:
            _err(f"zenoh: {exc}")
            return 2
        try:
            udp = UdpLink(spec, system_id=args.system_id or target, component_id=MAV_COMP_ID_ONBOARD_COMPUTER,
                          tlog=args.tlog, signing_key=args.mav_key, lock_system=target,
                          relock_after_s=RELOCK_AFTER_S)
        except (LinkSpecError, OSError) as exc:
            _err(f"--mavlink {args.mavlink}: {exc}")
            return 2
        if plan is None:
            _err(f"fetching the pre-plan from {args.fleet}/gcs/plan ...")
            plan = _fetch_plan(bus, args.fleet, args.vehicle, args.plan_timeout)
        vplan = plan.vehicles[args.vehicle]
        link = MavlinkAutopilotLink(udp, vehicle, scenario.origin, target_system=target,
                                    speed_factor=args.speed_factor, speed_m_s=vplan.speed_m_s,
                                    time_source="boot" if args.fleet_clock == "boot" else "unix",
                                    allow_relaunch=args.allow_relaunch,
                                    progress_reports=args.progress_reports)
        watch: _SiteWatch | None = None
        if launch_schedule(scenario).slot(args.vehicle).group is not None:
            watch = _SiteWatch(bus, link, scenario, vehicle, args.fleet, args.lost_after)
            link.takeoff_gate = watch.clear  # a late first take-off and every relaunch wait for a clear site
            link.on_poll = watch.pump  # until the agent runs: hear the site, say where this vehicle is
        link.wait_heartbeat(args.timeout)
        if args.rates:
            refused = [k for k, v in link.set_stream_rates(args.rates).items() if v.value != "accepted"]
            if refused:
                _err(f"{args.vehicle}: the autopilot kept its own rate for {', '.join(refused)}")
        if args.fleet_clock != "local":
            deadline = time.monotonic() + min(args.timeout, 5.0)
            while link.fleet_time() is None and time.monotonic() < deadline:
                link.poll(0.02)
            if link.fleet_time() is None:
                _err("the autopilot sends no SYSTEM_TIME: using this machine's clock as fleet time")
        if args.fleet_clock == "local":
            link.fleet_time = lambda: None  # type: ignore[method-assign]
        _err(f"{args.vehicle}: autopilot system {target} on {spec} ({link.telemetry.flight_mode})")
        if args.state_dir is not None:
            try:
                args.state_dir.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                _err(f"--state-dir {args.state_dir}: {exc.strerror or exc}")
                return 2
        journal_path = None if args.state_dir is None else args.state_dir / f"{args.vehicle}.journal.json"
        journal = _read_journal(journal_path) if journal_path is not None else None
        if journal is not None:
            _err(f"{args.vehicle}: rejoining from its state journal {journal_path} (fleet time "
                 f"{journal.get('t_s')}): no start sequence")
        if args.start and journal is None:
            takeoff_at = None
            if args.launch_at is not None:
                slot = launch_schedule(scenario).slot(args.vehicle)
                takeoff_at = args.launch_at + slot.takeoff_s
                where = "alone" if slot.group is None else f"slot {slot.order} of its shared launch site"
                _err(f"{args.vehicle}: take-off at fleet time {takeoff_at:.1f} ({where}, "
                     f"+{slot.takeoff_s:.0f} s; at its start pose +{slot.wait_s:.0f} s)")
            if watch is not None:
                watch.launch_at_s = args.launch_at
            late = link.start(vplan.lines, StartOptions(timeout_s=args.timeout), takeoff_at_s=takeoff_at)
            if late > 0.0:
                _err(f"{args.vehicle}: took off {late:.1f} s (fleet) after its launch slot")
            if link.stats["takeoff_held"]:
                held_s = link.stats["takeoff_hold_ms"] / 1e3
                _err(f"{args.vehicle}: held on the ground {held_s:.1f} s (fleet) for its site to clear")
            _err(f"{args.vehicle}: armed, airborne, AUTO.MISSION")
        params = agent_params_for(vehicle, args.profile_params, valuation=args.valuation,
                                  allow_relaunch=args.allow_relaunch, relaunch_needs_approval=True,
                                  approval_wait_s=args.approval_wait, lost_after_s=args.lost_after,
                                  replan_lead_s=args.replan_lead * args.speed_factor)
        if journal is not None:
            try:
                agent = Agent.from_journal(vehicle, vplan, journal, fleet=args.fleet, params=params)
            except ValueError as exc:
                _err(f"--state-dir: {journal_path}: {exc}")
                return 2
        else:
            agent = Agent(vehicle, vplan, fleet=args.fleet, params=params)
        agent.know_fleet(Peer(v, plan.vehicles.get(v.id)) for v in scenario.vehicles)
        agent.know_areas(scenario.areas)
        agent.know_no_fly(scenario.no_fly)
        agent.know_obstacles(scenario.known_obstacles)
        if args.events is not None:
            events_file = args.events.open("a")

        def sink(d: dict[str, Any]) -> None:
            if events_file is not None:
                events_file.write(json.dumps(d, default=str) + "\n")
                events_file.flush()

        cfg = ServiceConfig(vehicle_id=args.vehicle, fleet=args.fleet, agent_period_s=args.agent_period,
                            speed_factor=args.speed_factor, linger_s=args.linger, settle_s=args.settle,
                            exit_when_done=not args.no_exit, max_time_s=args.max_time,
                            status_period_s=args.status_period,
                            journal_path=None if journal_path is None else str(journal_path))
        def status(s: str) -> None:
            refused = rejected_summary(bus.stats) if bus is not None else ""
            mav = _mavlink_refused(udp)
            _err(f"{args.vehicle}: {s}" + (f" refused={refused}" if refused else "")
                 + (f" mav_refused={mav}" if mav else ""))

        link.on_poll = None
        if watch is not None:
            watch.agent = agent
        mesh_in = bus if watch is None else _Replay(bus, watch.kept())
        svc = CompanionService(agent, link, mesh_in, cfg, on_event=sink, status=status)
        if watch is not None and link.stats["takeoff_held"]:
            svc.events.append({"t": watch.now(), "vehicle": args.vehicle, "kind": "takeoff_held", "id": "",
                               "wait_s": link.stats["takeoff_hold_ms"] / 1e3, "relaunch": False})
            sink(svc.events[-1])
        reason = svc.run(stop)
        _err(f"{args.vehicle}: {reason} after {svc.stats['steps']} steps "
             f"({svc.stats['step_errors']} step errors, {bus.stats['malformed']} malformed messages"
             + (f"; refused {rejected_summary(bus.stats)}" if rejected_summary(bus.stats) else "") + ")")
    except _BadJournal as exc:
        _err(f"--state-dir: {exc}")
        code = 2
    except (LinkError, _Setup) as exc:
        _err(str(exc))
        code = 1
    finally:
        if args.summary is not None and svc is not None:
            try:
                write_atomic(args.summary, json.dumps(_summary(svc, link, bus), default=str, indent=1))
            except OutputError as exc:
                _err(f"--summary: {exc}")
        if events_file is not None:
            events_file.close()
        if link is not None:
            link.close()
        if bus is not None:
            bus.close()
    return code


def _mavlink_refused(udp: UdpLink) -> str:
    """``reason:count,...`` of what the autopilot link refused (the lock, signing); "" if nothing."""
    st = udp.stats
    parts = [f"{k.removeprefix('refused_')}:{v}" for k, v in sorted(st.items())
             if k.startswith("refused_") and k != "refused_before_lock" and v]  # before the lock: benign
    parts += [f"{k.removeprefix('signing_')}:{v}" for k, v in sorted(st.items())
              if k in ("signing_bad_signature", "signing_replay", "signing_stale") and v]
    return ",".join(parts)


def _read_journal(path: Path) -> dict[str, Any] | None:
    """The state journal at ``path`` (None: there is none yet); :class:`_BadJournal` if unreadable."""
    if not path.exists():
        return None
    raw, why = read_bounded(path, MAX_PLAN_BYTES * 2, "state journal")
    if raw is None:
        raise _BadJournal(why)
    try:
        doc = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise _BadJournal(f"{path}: not a state journal ({exc})") from None
    if not isinstance(doc, dict):
        raise _BadJournal(f"{path}: not a state journal")
    return doc


class _BadJournal(Exception):
    """An unreadable ``--state-dir`` journal (exit 2: the operator decides: move it away to start fresh)."""


def _summary(svc: Any, link: Any, bus: Any) -> dict[str, Any]:
    agent = svc.agent
    plan = agent.plan
    return {
        "vehicle": svc.config.vehicle_id, "reason": svc.finished_reason, "done": bool(agent.done),
        "completed": sorted(agent.completed), "point_tasks": sorted(plan.point_tasks),
        "revision": agent.revision, "events": svc.events, "service": dict(svc.stats),
        "link": dict(link.stats) if link is not None else {},
        "mavlink": dict(link.link.stats) if link is not None else {},
        "link_log": [[round(w, 3), what, detail]
                     for w, what, detail in (link.log[-300:] if link is not None else [])],
        "bus": dict(bus.stats) if bus is not None else {},
        "malformed_in_agent": dict(agent.stats.malformed), "last_error": svc.last_error,
        "refused_by_market": dict(agent.auction.stats.refused),
        "alive_at_exit": sorted(bus.alive()) if bus is not None else [],
        "security": (bus.security.stats() if bus is not None and bus.security is not None
                     else {"insecure": True}),
    }


if __name__ == "__main__":
    sys.exit(main())
