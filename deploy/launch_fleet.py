"""Launch a whole simulated fleet on one machine: the mock autopilots with the world publisher, and one
``comap-companion`` process per vehicle, over MAVLink/UDP and a Zenoh full mesh on 127.0.0.1.

::

    python -m deploy.launch_fleet --scenario builtin:paper-4x12 --plan out/plan.json --out out/fleet \\
        --speed 40 [--timeout 600] [--sitl-process] [--plan-over-zenoh] \\
        [--kill U4@600 [--restart-after 60]] [--allow-relaunch]

    from deploy.launch_fleet import launch_fleet
    result = launch_fleet("builtin:paper-4x12", "out/plan.json", "out/fleet", speed_factor=40, timeout_s=600)
    result["vehicles"]["U1"]["summary"]["completed"], result["tracks"]["U1"]   # (t, x, y, z, ...) rows

Ports are generated (free ones): vehicle ``i`` of the scenario has MAVLink port ``B + i`` (the mock listens,
the companion sends there, as ``comap-sitl --base-port``); the world listens on a Zenoh port and each
companion listens on its own and connects to the world's and every earlier companion's (a full mesh:
peers do not relay with gossip off). Logs go to ``OUT/<vehicle>.log``, events to
``OUT/<vehicle>.events.jsonl``, summaries to ``OUT/<vehicle>.summary.json``; ``OUT/fleet.json`` is the
result without tracks, ``OUT/tracks_<vehicle>.csv`` the mock's flown tracks. Ctrl-C stops everything.

``--plan-over-zenoh`` (``plan_over_zenoh=True``) deploys the plan as the ground station does: a
``comap-gcs serve PLAN`` process (log ``OUT/gcs.log``, started first) answers on ``gcs/plan``; every
companion connects to it too and starts without ``--plan``, fetching its pre-plan from there. A server
that does not serve within 30 s stops the launch (``RuntimeError`` naming its log). ``result["gcs"]``:
the server's exit code, log, endpoint, the plan id it served and the number of queries it answered. By
default each companion reads the plan file.

By default the mock runs in this process (a :class:`sitl_mock.server.MockFleet` thread with the
:class:`sitl_mock.world_zenoh.WorldPublisher`), so the flown tracks come back in the result;
``--sitl-process`` runs the ``comap-sitl`` command instead (no tracks then). The in-process mock's clock
starts once every companion is up (:func:`_start_clock`) and every companion takes off at one fleet time,
``launch_delay_s`` wall seconds after that (from a shared launch site: at its slot after it).

The mesh is authenticated (docs/security.md): the launcher makes the run's credentials
(``comap-gcs keys init`` into ``OUT/keys``, fresh each run) and gives each companion its vehicle's
identity, the ground station its own and the world every vehicle's sensor identity. ``--insecure``
(``insecure=True``) runs every participant unauthenticated, with their warnings. ``--tls`` (``tls=True``)
also runs the mesh over Zenoh mutual TLS with the run's per-identity certificates and ACL
(:mod:`mesh.tls`): ``tls/`` endpoints, each participant with its ``OUT/keys/zenoh/<name>.json5`` (the
world with ``sensors.json5``). ``attacker`` (a callable, tests) is called with the run's endpoints, keys,
output directory and fleet clock (``fleet_now``) once the companions are started.

Network faults (``--loss P``, ``--mavlink-loss P``, ``--delay S``, ``--duplicate P``, ``--partition
START:END:A,B/C,D``, ``--fault-seed N``): a seeded :class:`mavlink_io.faultproxy.FaultProxy` in this
process is put on every companion-to-companion Zenoh link (one TCP route per pair; the companions run
with gossip off so they cannot go round it) and between each companion and its autopilot (a UDP
route), never on the world's or the ground station's links. ``--loss`` applies to both, ``--mavlink-loss``
overrides it on MAVLink; duplicates are MAVLink only (TCP has none). Delays and the TCP retransmission
hold (0.2 s) are fleet seconds, divided by the speed factor, so a run at 40x sees the network a fleet at
1x would; partition windows are in mission seconds (simulated time since the first vehicle took off, as
``comap-sim run --partition``; with ``--sitl-process``, since the companions were started).
``result["faults"]``: the settings and each route's counters. ``--mavlink-signing`` signs every
autopilot link (a fresh key in ``OUT/keys/mavlink.key``, the mock and each companion ``--signing-key``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any

from common import keys as mesh_keys
from common.fileio import write_atomic
from common.launch import launch_schedule
from common.messages import Command, VehicleState
from common.planfile import read_plan
from common.scenario import resolve_scenario
from mavlink_io.faultproxy import FaultProxy, Faults, Partition
from mesh.security import GCS_ID, init_keys, load_channel, sensor_id
from mesh.tls import SENSORS_CN, init_tls, zenoh_config_file
from mesh.zenoh_bus import ZenohBus, ZenohConfig, free_tcp_port
from sitl_mock.faults import parse_fail
from sitl_mock.server import MockFleet, free_udp_block
from sitl_mock.world_zenoh import WorldPublisher

LAUNCH_DELAY_S = 10.0
PACE_LEAD_S = 2.0  # fleet seconds the mock's clock may run ahead of the slowest companion (pacing)
"""Wall seconds from the start of the in-process mock's clock (with ``--sitl-process``: from starting the
companions, shared launch sites only) to the first take-off (each companion must have met its autopilot
and uploaded its mission by then)."""
START_WAIT_S = 90.0
"""Longest wall wait for every companion to be up before the in-process mock's clock starts anyway; each
companion's own start-up bound (``comap-companion --timeout``) is given this much more."""
TCP_RETRANSMIT_S = 0.2  # fleet seconds a lost TCP segment is held (Linux's minimum RTO)
TRACK_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "heading_rad", "pitch_rad", "speed_m_s", "turn_rate_rad_s",
                 "pitch_rate_rad_s", "airborne", "mission_seq")


def _companion_cmd(scenario_arg: str, plan_path: Path | None, vid: str, mav_port: int, listen: str,
                   connect: Sequence[str], speed: float, fleet: str, out: Path, valuation: str,
                   extra: Sequence[str], security: Sequence[str] = ("--insecure",)) -> list[str]:
    """``plan_path`` None: no ``--plan``, the companion fetches its pre-plan from ``gcs/plan``."""
    cmd = [sys.executable, "-m", "companion.cli", "--scenario", scenario_arg, "--vehicle", vid,
           *(["--plan", str(plan_path)] if plan_path is not None else []),
           "--mavlink", f"udpout:127.0.0.1:{mav_port}", "--zenoh-listen", listen,
           "--speed-factor", f"{speed:g}", "--fleet", fleet, "--fleet-clock", "boot", "--start",
           "--valuation", valuation, "--events", str(out / f"{vid}.events.jsonl"),
           "--summary", str(out / f"{vid}.summary.json"), "--status-period", "5",
           "--state-dir", str(out / "state"), *security]
    for c in connect:
        cmd += ["--zenoh-connect", c]
    return cmd + list(extra)


def start_plan_server(scenario_arg: str, plan_path: Path, endpoint: str, fleet: str,
                      log_path: Path, security: Sequence[str] = ("--insecure",)) -> subprocess.Popen[bytes]:
    """Start ``comap-gcs serve`` on ``endpoint``, its output to ``log_path`` (:func:`wait_serving` next)."""
    cmd = [sys.executable, "-m", "gcs.cli", "serve", str(plan_path), "--scenario", scenario_arg,
           "--fleet", fleet, "--zenoh-listen", endpoint, *security]
    with log_path.open("wb") as log:
        return subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)


def wait_serving(proc: subprocess.Popen[bytes], log_path: Path, timeout_s: float = 30.0) -> None:
    """Wait until the server says it serves; ``RuntimeError`` (with its log) if it exits or stays silent
    (it is killed then)."""
    deadline = time.monotonic() + timeout_s
    while True:
        text = log_path.read_text(errors="replace")
        if "serving pre-plan" in text:
            return
        if proc.poll() is not None or time.monotonic() > deadline:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            raise RuntimeError(f"comap-gcs serve (exit {proc.returncode}) did not serve the plan: "
                               f"{text.strip() or 'no output'} (log {log_path})")
        time.sleep(0.05)


def _mission_clock(mock: MockFleet | None, speed_factor: float) -> Callable[[], float]:
    """Mission time for partition windows: simulated seconds since the first vehicle left the ground (-1
    before), as ``comap-sim run --partition`` counts from the start; without an in-process mock, fleet
    seconds since now."""
    if mock is None:
        t0 = time.monotonic()
        return lambda: (time.monotonic() - t0) * speed_factor
    first: list[float] = []

    def clock() -> float:
        if not first:
            if not any(ap.sim.airborne for ap in mock.autopilots):
                return -1.0
            first.append(mock.sim_time_s)
        return mock.sim_time_s - first[0]

    return clock


def _start_clock(mock: MockFleet, bus: ZenohBus, ids: Sequence[str],
                 procs: dict[str, subprocess.Popen[bytes]], timeout_s: float | None = None) -> frozenset[str]:
    """Start the in-process mock's clock once every companion is up: its Zenoh liveliness token is on the
    mesh (it has read its files, opened its session and is about to wait for its autopilot's heartbeat),
    or it has exited, or :data:`START_WAIT_S` wall seconds have passed. Until then the mock is silent and
    its clock reads 0, so no vehicle's time runs while another companion is still importing on a loaded
    machine. Returns the companions that were up."""
    deadline = time.monotonic() + (START_WAIT_S if timeout_s is None else timeout_s)
    while True:
        up = bus.alive() & frozenset(ids)
        if all(vid in up or procs[vid].poll() is not None for vid in ids) or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    mock.start()
    return up


def _stop(proc: subprocess.Popen[bytes], timeout_s: float = 10.0) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


class RelaunchApprover:
    """The ground station's operator who approves every relaunch (``approve_relaunch``): a ground-station
    Zenoh session listening on ``endpoint`` (the companions connect to it) that sends ``relaunch`` to a
    vehicle whose ``VehicleState`` says it is awaiting approval, as ``comap-gcs fleet relaunch --vehicle
    ID`` would (at most every ``every_s`` wall seconds per vehicle). ``approvals`` counts them."""

    def __init__(self, fleet: str, endpoint: str, security: Any, config_file: str | None = None,
                 every_s: float = 0.5) -> None:
        self.fleet = fleet
        self.every_s = float(every_s)
        zcfg = ZenohConfig(listen=(endpoint,), config_file=config_file)
        self.bus = ZenohBus(GCS_ID, fleet=fleet, config=zcfg,
                            subscriptions=[mesh_keys.all_vehicles(fleet, "state")], announce=False,
                            watch_liveliness=False, security=security)
        self.approvals: dict[str, int] = {}
        self._last: dict[str, float] = {}
        self._seq = 0

    def pump(self) -> None:
        now = time.monotonic()
        for msg in self.bus.drain():
            if not (isinstance(msg, VehicleState) and msg.awaiting_approval):
                continue
            vid = msg.sender
            if now - self._last.get(vid, -math.inf) < self.every_s:
                continue
            self._last[vid] = now
            self._seq += 1
            self.bus.publish(mesh_keys.gcs_command(self.fleet), Command(GCS_ID, self._seq, time.time(),
                                                                        "relaunch", vid))
            self.approvals[vid] = self.approvals.get(vid, 0) + 1

    def close(self) -> None:
        self.bus.close()


def launch_fleet(
    scenario_arg: str, plan_path: str | os.PathLike[str], out_dir: str | os.PathLike[str],
    speed_factor: float = 40.0, timeout_s: float = 600.0, *, fleet: str = "demo", valuation: str = "global",
    sitl_process: bool = False, vehicles: Sequence[str] | None = None, companion_args: Sequence[str] = (),
    quiet: bool = False, plan_over_zenoh: bool = False, insecure: bool = False,
    attacker: Callable[[dict[str, Any]], None] | None = None, tls: bool = False,
    launch_delay_s: float = LAUNCH_DELAY_S, kills: Sequence[tuple[str, float]] = (),
    restart_after_s: float | None = None, loss: float = 0.0, mavlink_loss: float | None = None,
    delay_s: float = 0.0, duplicate: float = 0.0, partitions: Sequence[str | Partition] = (),
    fault_seed: int = 0, mavlink_signing: bool = False, approve_relaunch: bool = False,
    max_mission_s: float | None = None, kill_after_takeoff: bool = False,
    pace_lead_s: float | None = PACE_LEAD_S,
) -> dict[str, Any]:
    """Run the fleet to completion (every companion exits), or ``max_mission_s`` fleet seconds of mission
    time (the mock's clock since it started: a bound on the mission, whatever the machine's speed), or
    ``timeout_s`` wall seconds (a hang bound); the result:
    ``vehicles`` (per vehicle: ``exit_code``, ``summary`` = the companion's JSON summary, ``log``),
    ``tracks`` (per vehicle: rows of :data:`TRACK_COLUMNS`, in-process mock only), ``first_seen`` (key
    target -> ``[(sim time, vehicle)]``), ``sim_time_s``, ``wall_s``, ``timed_out`` (and ``limit``: which
    bound stopped it, ``mission`` or ``wall``; None), ``mock`` stats, and
    ``gcs`` (``plan_over_zenoh``: the ``comap-gcs serve`` process's ``exit_code``, ``log``, ``endpoint``,
    ``plan_id`` served, ``queries_answered``; else None), and ``launch_at_s`` (the fleet time of the
    first take-off given to every companion: always with the in-process mock, else when vehicles share a
    launch site; else None), ``faults``
    (network faults, module docstring: the settings and each route's counters; else None).

    ``kills``: ``(vehicle, T)``: that companion is killed (SIGKILL, no clean-up) at mission time ``T``
    (fleet seconds since the companions were started: with the in-process mock, its own clock, which
    starts once every companion is up) and, with ``restart_after_s``, started again that
    many fleet seconds later with the same command line (it goes on from its ``--state-dir`` journal,
    ``out/state``); ``kills`` in the result says when (mission time). ``kill_after_takeoff`` (in-process
    mock only): each ``T`` counts from that vehicle's first take-off instead, so the kill comes as far
    into its flight however late a loaded machine got it off the ground.

    ``approve_relaunch``: the launcher is also the ground station that approves every relaunch
    (:class:`RelaunchApprover`; companions run with ``--allow-relaunch`` wait for that approval before a
    landed vehicle takes off again); ``relaunch_approvals`` in the result counts them per vehicle.

    ``pace_lead_s``: the mock's clock runs at ``speed_factor`` but never more than this many fleet
    seconds ahead of the slowest companion (each runs with ``--progress-reports``, the mock with
    ``--pace-lead``; :mod:`sitl_mock.pacing`), so a loaded machine slows the run down instead of letting
    the autopilots outrun their companions; None or 0: the clock never waits."""
    say = (lambda s: None) if quiet else (lambda s: print(f"launch_fleet: {s}", file=sys.stderr))
    scenario = resolve_scenario(scenario_arg)
    plan_path = Path(plan_path).resolve()
    plan = read_plan(plan_path)
    order = [v.id for v in scenario.vehicles]
    ids = [vid for vid in order if vid in plan.vehicles and (vehicles is None or vid in vehicles)]
    if not ids:
        raise ValueError("the plan has no vehicle of the scenario")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    for vid in ids:
        for suffix in (".events.jsonl", ".summary.json"):
            (out / f"{vid}{suffix}").unlink(missing_ok=True)
        (out / "state" / f"{vid}.journal.json").unlink(missing_ok=True)  # a new run starts afresh
    for vid, _ in kills:
        if vid not in ids:
            raise ValueError(f"--kill: {vid} is not a vehicle of this fleet ({', '.join(ids)})")
    if tls and insecure:
        raise ValueError("--tls needs the run's keys: it excludes --insecure")
    parts = [p if isinstance(p, Partition) else Partition.parse(p) for p in partitions]
    for part in parts:
        unknown = sorted(part.members() - set(ids))
        if unknown:
            raise ValueError(f"--partition: {', '.join(unknown)} is no vehicle of this run "
                             f"({', '.join(ids)})")
    mav_loss = loss if mavlink_loss is None else mavlink_loss
    mesh_faults = Faults(loss=loss, delay_s=delay_s / speed_factor,
                         retransmit_s=TCP_RETRANSMIT_S / speed_factor)
    mav_faults = Faults(loss=mav_loss, delay_s=delay_s / speed_factor, duplicate=duplicate)
    faulty = bool(parts) or not (mesh_faults.none and mav_faults.none)
    base = free_udp_block(len(order))
    proto = "tls" if tls else "tcp"
    z_world = f"{proto}/127.0.0.1:{free_tcp_port()}"
    z_comp = {vid: f"{proto}/127.0.0.1:{free_tcp_port()}" for vid in ids}
    z_gcs = f"{proto}/127.0.0.1:{free_tcp_port()}" if plan_over_zenoh else None
    keys_dir = out / "keys"
    if insecure:
        say("WARNING: --insecure: the mesh is unauthenticated (anyone reaching it can command the fleet)")
        sec: list[str] = ["--insecure"]
        world_channel = None
    else:
        trust = init_keys(keys_dir, fleet, ids, force=True)
        sec = ["--keys", str(keys_dir)]
        if tls:
            init_tls(keys_dir, trust)
        world_channel = load_channel(fleet=fleet, keys_dir=keys_dir, names=[sensor_id(v) for v in ids])

    def _zc(name: str) -> list[str]:
        return ["--zenoh-config", str(zenoh_config_file(keys_dir, name))] if tls else []

    mav_key_args: list[str] = []
    mav_key: bytes | None = None
    if mavlink_signing:
        keys_dir.mkdir(parents=True, exist_ok=True)
        mav_key = os.urandom(32)
        write_atomic(keys_dir / "mavlink.key", mav_key.hex() + "\n")
        os.chmod(keys_dir / "mavlink.key", 0o600)
        mav_key_args = ["--signing-key", str(keys_dir / "mavlink.key")]
    proxy: FaultProxy | None = None
    gossip = ["--zenoh-gossip", "off"] if faulty else []

    mock: Any = None
    world: Any = None
    world_bus: ZenohBus | None = None
    sitl: subprocess.Popen[bytes] | None = None
    sitl_log: IO[bytes] | None = None
    gcs: subprocess.Popen[bytes] | None = None
    approver: RelaunchApprover | None = None
    procs: dict[str, subprocess.Popen[bytes]] = {}
    cmds: dict[str, list[str]] = {}
    logs: dict[str, IO[bytes]] = {}
    killed: dict[str, dict[str, Any]] = {}
    t0 = time.monotonic()
    timed_out = False
    limit: str | None = None
    try:
        if z_gcs is not None:  # started first: it imports while the mock and the companions start
            gcs = start_plan_server(scenario_arg, plan_path, z_gcs, fleet, out / "gcs.log", sec + _zc(GCS_ID))
        if sitl_process:
            sitl_log = (out / "sitl.log").open("wb")
            cmd = [sys.executable, "-m", "sitl_mock.cli", "--scenario", scenario_arg,
                   *sum((["--vehicle", v] for v in ids), []), "--listen", "udpin:127.0.0.1",
                   "--base-port", str(base), "--speed-factor", f"{speed_factor:g}", "--world-zenoh", z_world,
                   "--world-fleet", fleet, *mav_key_args,
                   *(["--pace-lead", f"{pace_lead_s:g}"] if pace_lead_s else []),
                   *(["--world-insecure"] if insecure else ["--world-keys", str(keys_dir)])]
            if tls:
                raise ValueError("--tls runs the mock in this process (no --sitl-process)")
            sitl = subprocess.Popen(cmd, stdout=sitl_log, stderr=subprocess.STDOUT)
            say(f"comap-sitl pid {sitl.pid}, log {out / 'sitl.log'}")
        else:
            mock = MockFleet.from_scenario(scenario, ids, listen="udpin:127.0.0.1", base_port=base,
                                           speed_factor=speed_factor, record_track=True, signing_key=mav_key,
                                           pace_lead_s=pace_lead_s or None)
            wcfg = str(zenoh_config_file(keys_dir, SENSORS_CN)) if tls else None
            bus = ZenohBus("world", fleet=fleet, config=ZenohConfig(listen=(z_world,), config_file=wcfg,
                                                                    gossip=False if faulty else None),
                           subscriptions=(),
                           announce=False, watch_liveliness=True, security=world_channel)
            world_bus = bus
            world = WorldPublisher(mock, scenario, bus, fleet=fleet).start()
            say(f"mock autopilots in-process (x{speed_factor:g}, clock held until every companion is up), "
                f"world on {z_world}")
        earlier = [z_world]
        launch_at: float | None = None
        if mock is not None:
            # the mock's clock starts when every companion is up (_start_clock): one take-off time for all,
            # on the mock's boot clock, so a companion that started slowly does not leave minutes late
            launch_at = round(launch_delay_s * speed_factor, 1)
            say(f"every companion takes off at fleet time {launch_at:g} "
                f"({launch_delay_s:g} s wall after the mock's clock starts; shared sites: at its slot)")
        elif launch_schedule(scenario).shared:
            # every companion takes off at its slot after one common fleet time (common.launch): far
            # enough ahead for all of them to start, connect and upload first
            now_sim = mock.sim_time_s if mock is not None else (time.monotonic() - t0) * speed_factor
            launch_at = round(now_sim + launch_delay_s * speed_factor, 1)
            say(f"shared launch site: first take-off at fleet time {launch_at:g} "
                f"(in {launch_delay_s:g} s wall)")
        if approve_relaunch:
            z_ok = f"{proto}/127.0.0.1:{free_tcp_port()}"
            gcs_channel = None if insecure else load_channel(fleet=fleet, keys_dir=keys_dir, names=[GCS_ID])
            approver = RelaunchApprover(fleet, z_ok, gcs_channel,
                                        str(zenoh_config_file(keys_dir, GCS_ID)) if tls else None)
            earlier.append(z_ok)
            say(f"relaunch approvals from the ground station on {z_ok}")
        if gcs is not None and z_gcs is not None:
            earlier.append(z_gcs)
            say(f"comap-gcs serve pid {gcs.pid}: pre-plan on gcs/plan, zenoh {z_gcs}, log {out / 'gcs.log'}")
        if faulty:
            proxy = FaultProxy(seed=fault_seed, clock=_mission_clock(mock, speed_factor), partitions=parts)
        peers_before: list[str] = []
        for vid in ids:
            port = base + order.index(vid)
            connect = list(earlier)
            if proxy is not None:  # the links to the autopilot and to every earlier companion: via the proxy
                port = proxy.add_udp(f"mavlink-{vid}", ("127.0.0.1", port), mav_faults,
                                     ends=(vid, "autopilot"))
                for other in peers_before:
                    target_port = int(z_comp[other].rsplit(":", 1)[1])
                    rp = proxy.add_tcp(f"mesh-{other}-{vid}", ("127.0.0.1", target_port), mesh_faults,
                                       ends=(other, vid))
                    connect.remove(z_comp[other])
                    connect.append(f"{proto}/127.0.0.1:{rp}")
                if vid == ids[0]:
                    proxy.start()
            extra = [*(["--timeout", f"{START_WAIT_S + 30.0:g}"] if mock is not None else []),
                     *companion_args, *(["--launch-at", f"{launch_at:g}"] if launch_at is not None else []),
                     *gossip, *mav_key_args, *(["--progress-reports"] if pace_lead_s else [])]
            cmd = _companion_cmd(scenario_arg, None if plan_over_zenoh else plan_path, vid, port, z_comp[vid],
                                 connect, speed_factor, fleet, out, valuation, extra,
                                 sec + _zc(vid))
            logs[vid] = (out / f"{vid}.log").open("wb")
            cmds[vid] = cmd
            procs[vid] = subprocess.Popen(cmd, stdout=logs[vid], stderr=subprocess.STDOUT)
            earlier.append(z_comp[vid])
            peers_before.append(vid)
            say(f"{vid}: companion pid {procs[vid].pid}, MAVLink udp {port}, zenoh {z_comp[vid]}, "
                f"log {out / (vid + '.log')}")
        if gcs is not None:  # the companions ask again until it answers (--plan-timeout)
            wait_serving(gcs, out / "gcs.log")
        if mock is not None and world_bus is not None:
            up = _start_clock(mock, world_bus, ids, procs)
            say(f"mock clock started with {len(up)} of {len(ids)} companions up "
                f"({time.monotonic() - t0:.1f} s wall after the launch)")
        def fleet_now() -> float:
            return mock.sim_time_s if mock is not None else (time.monotonic() - t0) * speed_factor

        if attacker is not None:
            attacker({"fleet": fleet, "endpoints": list(earlier), "keys": None if insecure else keys_dir,
                      "vehicles": list(ids), "gcs": GCS_ID, "out": out, "fleet_now": fleet_now})

        mission0 = 0.0 if mock is not None else fleet_now()  # the mock's clock started with the companions up
        pending = sorted(((at, vid) for vid, at in kills), reverse=True)
        took_off: dict[str, float] = {}  # vehicle -> mission time of its first take-off (kill_after_takeoff)
        restarts: list[tuple[float, str]] = []
        while any(p.poll() is None for p in procs.values()) or restarts:
            t_m = fleet_now() - mission0
            if kill_after_takeoff and mock is not None:
                for _, vid in pending:
                    if vid not in took_off and mock.autopilot(vid).sim.airborne:
                        took_off[vid] = t_m
            due = [(at, vid) for at, vid in pending
                   if t_m >= at + (took_off.get(vid, math.inf) if kill_after_takeoff else 0.0)]
            for item in due:
                pending.remove(item)
                vid = item[1]
                if procs[vid].poll() is None:
                    procs[vid].send_signal(signal.SIGKILL)  # kill -9: no clean-up, no last journal
                    procs[vid].wait()
                    killed[vid] = {"at_s": round(t_m, 1), "restarted_at_s": None}
                    say(f"{vid}: companion killed (SIGKILL) at mission time {t_m:.0f} s")
                    if restart_after_s is not None:
                        restarts.append((t_m + restart_after_s, vid))
            for item in [r for r in restarts if t_m >= r[0]]:
                restarts.remove(item)
                vid = item[1]
                logs[vid].write(f"\n--- launch_fleet: restarted at mission time {t_m:.0f} s ---\n".encode())
                logs[vid].flush()
                procs[vid] = subprocess.Popen(cmds[vid], stdout=logs[vid], stderr=subprocess.STDOUT)
                killed[vid]["restarted_at_s"] = round(t_m, 1)
                say(f"{vid}: companion restarted at mission time {t_m:.0f} s, pid {procs[vid].pid}")
            if approver is not None:
                approver.pump()
            if max_mission_s is not None and t_m > max_mission_s:
                timed_out, limit = True, "mission"
                say(f"mission time {t_m:.0f} s past {max_mission_s:g} s: stopping")
                break
            if time.monotonic() - t0 > timeout_s:
                timed_out, limit = True, "wall"
                say(f"timeout after {timeout_s:g} s wall: stopping")
                break
            time.sleep(0.2)
    except KeyboardInterrupt:
        say("interrupted: stopping")
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs.values():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        for f in logs.values():
            f.close()
        if world is not None:
            world.stop()
        if mock is not None:
            mock.stop()
        if sitl is not None:
            sitl.send_signal(signal.SIGTERM)
            try:
                sitl.wait(timeout=10)
            except subprocess.TimeoutExpired:
                sitl.kill()
                sitl.wait()
        if sitl_log is not None:
            sitl_log.close()
        if gcs is not None:
            _stop(gcs)
        if proxy is not None:
            proxy.stop()
        if approver is not None:
            approver.close()

    result: dict[str, Any] = {"scenario": scenario.name, "plan": str(plan_path), "speed_factor": speed_factor,
                              "fleet": fleet, "timed_out": timed_out, "limit": limit,
                              "wall_s": time.monotonic() - t0,
                              "vehicles": {}, "tracks": {}, "first_seen": {}, "sim_time_s": None, "mock": {},
                              "gcs": None, "secure": not insecure,
                              "launch_at_s": launch_at, "kills": killed, "faults": None,
                              "relaunch_approvals": None if approver is None else dict(approver.approvals)}
    if proxy is not None:
        result["faults"] = {"seed": fault_seed, "loss": loss, "mavlink_loss": mav_loss, "delay_s": delay_s,
                            "duplicate": duplicate,
                            "partitions": [[p.start_s, p.end_s, [sorted(g) for g in p.groups]]
                                           for p in parts],
                            "totals": proxy.totals(), "routes": proxy.stats, "errors": proxy.errors}
    if gcs is not None:
        log_text = (out / "gcs.log").read_text(errors="replace")
        m = re.search(r"stopped after answering (\d+) quer", log_text)
        pid = re.search(r"serving pre-plan (\S+)", log_text)
        result["gcs"] = {"exit_code": gcs.returncode, "log": str(out / "gcs.log"), "endpoint": z_gcs,
                         "plan_id": pid.group(1) if pid else None,
                         "queries_answered": int(m.group(1)) if m else None}
    for vid in ids:
        summary_path = out / f"{vid}.summary.json"
        try:
            summary = json.loads(summary_path.read_text())
        except (OSError, ValueError):
            summary = None
        result["vehicles"][vid] = {"exit_code": procs[vid].returncode if vid in procs else None,
                                   "summary": summary, "log": str(out / f"{vid}.log")}
    if mock is not None:
        result["sim_time_s"] = mock.sim_time_s
        result["mock"] = {k: v for k, v in mock.stats.items()}
        for vid in ids:
            track = mock.autopilot(vid).sim.track or []
            result["tracks"][vid] = [list(row) for row in track]
            rows = [",".join(TRACK_COLUMNS)] + [",".join(f"{v:.3f}" for v in row) for row in track]
            write_atomic(out / f"tracks_{vid}.csv", "\n".join(rows) + "\n")
    if world is not None:
        result["first_seen"] = {k: list(v) for k, v in world.first_seen.items()}
    write_atomic(out / "fleet.json", json.dumps({k: v for k, v in result.items() if k != "tracks"}, indent=1,
                                                default=str))
    return result


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="launch_fleet", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", required=True)
    p.add_argument("--plan", required=True, type=Path)
    p.add_argument("--out", type=Path, default=Path("out/fleet"))
    p.add_argument("--speed", type=float, default=40.0)
    p.add_argument("--timeout", type=float, default=600.0, help="wall seconds (a hang bound)")
    p.add_argument("--max-mission-time", type=float, default=None, metavar="S",
                   help="stop after S fleet seconds of mission time (the mock's clock), however long that "
                        "takes on this machine")
    p.add_argument("--pace-lead", type=float, default=PACE_LEAD_S, metavar="S",
                   help="fleet seconds the mock's clock may run ahead of the slowest companion "
                        f"(default {PACE_LEAD_S:g}; 0: it never waits)")
    p.add_argument("--fleet", default="demo")
    p.add_argument("--valuation", choices=("global", "marginal"), default="global")
    p.add_argument("--sitl-process", action="store_true", help="run comap-sitl as a process (no tracks)")
    p.add_argument("--tls", action="store_true",
                   help="also run the mesh over Zenoh mutual TLS with per-identity certificates and ACL")
    p.add_argument("--insecure", action="store_true",
                   help="run every participant unauthenticated (no keys; warned about)")
    p.add_argument("--launch-delay", type=float, default=LAUNCH_DELAY_S, metavar="S",
                   help="wall seconds from the start of the mock's clock (once every companion is up) to "
                        "the fleet's take-off; with --sitl-process, from starting the companions, shared "
                        f"launch sites only (default {LAUNCH_DELAY_S:g})")
    p.add_argument("--plan-over-zenoh", action="store_true",
                   help="serve the plan with comap-gcs serve; companions fetch it from gcs/plan (no --plan)")
    p.add_argument("--loss", type=float, default=0.0, metavar="P",
                   help="network faults: drop this fraction on MAVLink, hold it for a TCP retransmission on "
                        "the companion-to-companion mesh (a seeded fault proxy)")
    p.add_argument("--mavlink-loss", type=float, default=None, metavar="P",
                   help="loss on the companion-autopilot links only (default: --loss)")
    p.add_argument("--delay", type=float, default=0.0, metavar="S", help="fleet seconds added to each packet")
    p.add_argument("--duplicate", type=float, default=0.0, metavar="P",
                   help="fraction of MAVLink datagrams sent twice")
    p.add_argument("--partition", action="append", default=[], metavar="START:END:A,B/C,D",
                   help="mission seconds (since the first take-off) START to END the groups cannot reach "
                        "one another (repeatable)")
    p.add_argument("--fault-seed", type=int, default=0, metavar="N", help="seed of the fault proxy")
    p.add_argument("--mavlink-signing", action="store_true",
                   help="sign every autopilot link (MAVLink 2 signing, a fresh key per run)")
    p.add_argument("--allow-relaunch", action="store_true",
                   help="companions may arm and take off a landed vehicle again "
                        "(comap-companion --allow-relaunch), and this launcher, as the ground station, "
                        "approves every relaunch they wait for (comap-gcs fleet relaunch)")
    p.add_argument("--kill", action="append", default=[], metavar="VEHICLE@T",
                   help="kill -9 that companion at mission time T (fleet s since the companions started)")
    p.add_argument("--restart-after", type=float, default=None, metavar="S",
                   help="start each killed companion again S fleet seconds later, same command line "
                        "(it goes on from its --state-dir journal)")
    args = p.parse_args(argv)
    try:
        kills = [(k.vehicle, k.at_s) for k in (parse_fail(t, "--kill") for t in args.kill)]
    except ValueError as exc:
        print(f"launch_fleet: {exc}", file=sys.stderr)
        return 2
    if args.restart_after is not None and not (math.isfinite(args.restart_after) and args.restart_after > 0):
        print(f"launch_fleet: --restart-after must be > 0 s, got {args.restart_after:g}", file=sys.stderr)
        return 2
    if not (math.isfinite(args.pace_lead) and args.pace_lead >= 0):
        print(f"launch_fleet: --pace-lead must be >= 0 s, got {args.pace_lead:g}", file=sys.stderr)
        return 2
    if args.max_mission_time is not None and not (math.isfinite(args.max_mission_time)
                                                  and args.max_mission_time > 0):
        print(f"launch_fleet: --max-mission-time must be > 0 s, got {args.max_mission_time:g}",
              file=sys.stderr)
        return 2
    if args.restart_after is not None and not kills:
        print("launch_fleet: --restart-after needs --kill", file=sys.stderr)
        return 2
    try:
        res = launch_fleet(args.scenario, args.plan, args.out, args.speed, args.timeout, fleet=args.fleet,
                           valuation=args.valuation, sitl_process=args.sitl_process,
                           plan_over_zenoh=args.plan_over_zenoh, insecure=args.insecure, tls=args.tls,
                           launch_delay_s=args.launch_delay, kills=kills, restart_after_s=args.restart_after,
                           loss=args.loss, mavlink_loss=args.mavlink_loss,
                           delay_s=args.delay, duplicate=args.duplicate, partitions=args.partition,
                           fault_seed=args.fault_seed, mavlink_signing=args.mavlink_signing,
                           companion_args=["--allow-relaunch"] if args.allow_relaunch else [],
                           approve_relaunch=args.allow_relaunch, max_mission_s=args.max_mission_time,
                           pace_lead_s=args.pace_lead)
    except Exception as exc:  # noqa: BLE001 - a CLI edge: one message, exit 2
        print(f"launch_fleet: {exc}", file=sys.stderr)
        return 2
    for vid, v in res["vehicles"].items():
        s = v["summary"] or {}
        print(f"{vid}: exit {v['exit_code']} {s.get('reason', '?')} done={s.get('done')} "
              f"measured={','.join(s.get('completed', [])) or '-'} log {v['log']}")
    if res["gcs"] is not None:
        g = res["gcs"]
        print(f"gcs: comap-gcs serve exit {g['exit_code']}, answered {g['queries_answered']} queries for the "
              f"pre-plan, log {g['log']}")
    if res["faults"] is not None:
        t = res["faults"]["totals"]
        print(f"faults: {t['packets']} packets, {t['dropped']} dropped, {t['delayed']} delayed, "
              f"{t['duplicated']} duplicated, {t['partitioned']} cut and {t['resets']} links reset by "
              "partitions")
    print(f"fleet: {res['wall_s']:.1f} s wall, sim {res['sim_time_s']}, results in {args.out / 'fleet.json'}")
    gone = {vid for vid, k in res["kills"].items() if k["restarted_at_s"] is None}  # killed for good
    ok = not res["timed_out"] and all(v["exit_code"] == 0 for vid, v in res["vehicles"].items()
                                      if vid not in gone)
    ok = ok and (res["gcs"] is None or res["gcs"]["exit_code"] == 0)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
