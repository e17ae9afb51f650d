"""Launch a whole simulated fleet on one machine: the mock autopilots with the world publisher, and one
``comap-companion`` process per vehicle, over MAVLink/UDP and a Zenoh full mesh on 127.0.0.1.

::

    python -m deploy.launch_fleet --scenario builtin:paper-4x12 --plan out/plan.json --out out/fleet \\
        --speed 40 [--timeout 600] [--sitl-process] [--plan-over-zenoh]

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
``--sitl-process`` runs the ``comap-sitl`` command instead (no tracks then).

The mesh is authenticated (docs/security.md): the launcher makes the run's credentials
(``comap-gcs keys init`` into ``OUT/keys``, fresh each run) and gives each companion its vehicle's
identity, the ground station its own and the world every vehicle's sensor identity. ``--insecure``
(``insecure=True``) runs every participant unauthenticated, with their warnings. ``--tls`` (``tls=True``)
also runs the mesh over Zenoh mutual TLS with the run's per-identity certificates and ACL
(:mod:`mesh.tls`): ``tls/`` endpoints, each participant with its ``OUT/keys/zenoh/<name>.json5`` (the
world with ``sensors.json5``). ``attacker`` (a callable, tests) is called with the run's endpoints once
the companions are started.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import IO, Any

from common.fileio import write_atomic
from common.launch import launch_schedule
from common.planfile import read_plan
from common.scenario import resolve_scenario
from mesh.security import GCS_ID, init_keys, load_channel, sensor_id
from mesh.tls import SENSORS_CN, init_tls, zenoh_config_file
from mesh.zenoh_bus import ZenohBus, ZenohConfig, free_tcp_port
from sitl_mock.server import MockFleet
from sitl_mock.world_zenoh import WorldPublisher

LAUNCH_DELAY_S = 10.0
"""Wall seconds from starting the companions to the first take-off from a shared launch site (each must
have started, met its autopilot and uploaded its mission by its slot)."""
TRACK_COLUMNS = ("t_s", "x_m", "y_m", "z_m", "heading_rad", "pitch_rad", "speed_m_s", "turn_rate_rad_s",
                 "pitch_rate_rad_s", "airborne", "mission_seq")


def free_udp_block(n: int, host: str = "127.0.0.1", tries: int = 200) -> int:
    """A base port B such that UDP ports B .. B + n - 1 are free right now."""
    for _ in range(tries):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind((host, 0))
            base = int(s.getsockname()[1])
        if base + n > 65535:
            continue
        socks: list[socket.socket] = []
        try:
            for k in range(n):
                t = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(t)
                t.bind((host, base + k))
            return base
        except OSError:
            continue
        finally:
            for t in socks:
                t.close()
    raise RuntimeError(f"no block of {n} free UDP ports found")


def _companion_cmd(scenario_arg: str, plan_path: Path | None, vid: str, mav_port: int, listen: str,
                   connect: Sequence[str], speed: float, fleet: str, out: Path, valuation: str,
                   extra: Sequence[str], security: Sequence[str] = ("--insecure",)) -> list[str]:
    """``plan_path`` None: no ``--plan``, the companion fetches its pre-plan from ``gcs/plan``."""
    cmd = [sys.executable, "-m", "companion.cli", "--scenario", scenario_arg, "--vehicle", vid,
           *(["--plan", str(plan_path)] if plan_path is not None else []),
           "--mavlink", f"udpout:127.0.0.1:{mav_port}", "--zenoh-listen", listen,
           "--speed-factor", f"{speed:g}", "--fleet", fleet, "--fleet-clock", "boot", "--start",
           "--valuation", valuation, "--events", str(out / f"{vid}.events.jsonl"),
           "--summary", str(out / f"{vid}.summary.json"), "--status-period", "5", *security]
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


def _stop(proc: subprocess.Popen[bytes], timeout_s: float = 10.0) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def launch_fleet(
    scenario_arg: str, plan_path: str | os.PathLike[str], out_dir: str | os.PathLike[str],
    speed_factor: float = 40.0, timeout_s: float = 600.0, *, fleet: str = "demo", valuation: str = "global",
    sitl_process: bool = False, vehicles: Sequence[str] | None = None, companion_args: Sequence[str] = (),
    quiet: bool = False, plan_over_zenoh: bool = False, insecure: bool = False,
    attacker: Callable[[dict[str, Any]], None] | None = None, tls: bool = False,
    launch_delay_s: float = LAUNCH_DELAY_S,
) -> dict[str, Any]:
    """Run the fleet to completion (every companion exits) or ``timeout_s`` wall seconds; the result:
    ``vehicles`` (per vehicle: ``exit_code``, ``summary`` = the companion's JSON summary, ``log``),
    ``tracks`` (per vehicle: rows of :data:`TRACK_COLUMNS`, in-process mock only), ``first_seen`` (key
    target -> ``[(sim time, vehicle)]``), ``sim_time_s``, ``wall_s``, ``timed_out``, ``mock`` stats, and
    ``gcs`` (``plan_over_zenoh``: the ``comap-gcs serve`` process's ``exit_code``, ``log``, ``endpoint``,
    ``plan_id`` served, ``queries_answered``; else None), and ``launch_at_s`` (the fleet time of the
    first take-off given to every companion when vehicles share a launch site; else None)."""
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
    if tls and insecure:
        raise ValueError("--tls needs the run's keys: it excludes --insecure")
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

    mock: Any = None
    world: Any = None
    sitl: subprocess.Popen[bytes] | None = None
    sitl_log: IO[bytes] | None = None
    gcs: subprocess.Popen[bytes] | None = None
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs: dict[str, IO[bytes]] = {}
    t0 = time.monotonic()
    timed_out = False
    try:
        if z_gcs is not None:  # started first: it imports while the mock and the companions start
            gcs = start_plan_server(scenario_arg, plan_path, z_gcs, fleet, out / "gcs.log", sec + _zc(GCS_ID))
        if sitl_process:
            sitl_log = (out / "sitl.log").open("wb")
            cmd = [sys.executable, "-m", "sitl_mock.cli", "--scenario", scenario_arg,
                   *sum((["--vehicle", v] for v in ids), []), "--listen", "udpin:127.0.0.1",
                   "--base-port", str(base), "--speed-factor", f"{speed_factor:g}", "--world-zenoh", z_world,
                   "--world-fleet", fleet,
                   *(["--world-insecure"] if insecure else ["--world-keys", str(keys_dir)])]
            if tls:
                raise ValueError("--tls runs the mock in this process (no --sitl-process)")
            sitl = subprocess.Popen(cmd, stdout=sitl_log, stderr=subprocess.STDOUT)
            say(f"comap-sitl pid {sitl.pid}, log {out / 'sitl.log'}")
        else:
            mock = MockFleet.from_scenario(scenario, ids, listen="udpin:127.0.0.1", base_port=base,
                                           speed_factor=speed_factor, record_track=True)
            wcfg = str(zenoh_config_file(keys_dir, SENSORS_CN)) if tls else None
            bus = ZenohBus("world", fleet=fleet, config=ZenohConfig(listen=(z_world,), config_file=wcfg),
                           subscriptions=(),
                           announce=False, watch_liveliness=False, security=world_channel)
            mock.start()
            world = WorldPublisher(mock, scenario, bus, fleet=fleet).start()
            say(f"mock autopilots in-process (x{speed_factor:g}), world on {z_world}")
        earlier = [z_world]
        launch_at: float | None = None
        if launch_schedule(scenario).shared:
            # every companion takes off at its slot after one common fleet time (common.launch): far
            # enough ahead for all of them to start, connect and upload first
            now_sim = mock.sim_time_s if mock is not None else (time.monotonic() - t0) * speed_factor
            launch_at = round(now_sim + launch_delay_s * speed_factor, 1)
            say(f"shared launch site: first take-off at fleet time {launch_at:g} "
                f"(in {launch_delay_s:g} s wall)")
        if gcs is not None and z_gcs is not None:
            earlier.append(z_gcs)
            say(f"comap-gcs serve pid {gcs.pid}: pre-plan on gcs/plan, zenoh {z_gcs}, log {out / 'gcs.log'}")
        for vid in ids:
            port = base + order.index(vid)
            extra = [*companion_args, *(["--launch-at", f"{launch_at:g}"] if launch_at is not None else [])]
            cmd = _companion_cmd(scenario_arg, None if plan_over_zenoh else plan_path, vid, port, z_comp[vid],
                                 list(earlier), speed_factor, fleet, out, valuation, extra,
                                 sec + _zc(vid))
            logs[vid] = (out / f"{vid}.log").open("wb")
            procs[vid] = subprocess.Popen(cmd, stdout=logs[vid], stderr=subprocess.STDOUT)
            earlier.append(z_comp[vid])
            say(f"{vid}: companion pid {procs[vid].pid}, MAVLink udp {port}, zenoh {z_comp[vid]}, "
                f"log {out / (vid + '.log')}")
        if gcs is not None:  # the companions ask again until it answers (--plan-timeout)
            wait_serving(gcs, out / "gcs.log")
        if attacker is not None:
            attacker({"fleet": fleet, "endpoints": list(earlier), "keys": None if insecure else keys_dir,
                      "vehicles": list(ids), "gcs": GCS_ID})
        while any(p.poll() is None for p in procs.values()):
            if time.monotonic() - t0 > timeout_s:
                timed_out = True
                say(f"timeout after {timeout_s:g} s: stopping")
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

    result: dict[str, Any] = {"scenario": scenario.name, "plan": str(plan_path), "speed_factor": speed_factor,
                              "fleet": fleet, "timed_out": timed_out, "wall_s": time.monotonic() - t0,
                              "vehicles": {}, "tracks": {}, "first_seen": {}, "sim_time_s": None, "mock": {},
                              "gcs": None, "secure": not insecure,
                              "launch_at_s": launch_at}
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
    p.add_argument("--timeout", type=float, default=600.0, help="wall seconds")
    p.add_argument("--fleet", default="demo")
    p.add_argument("--valuation", choices=("global", "marginal"), default="global")
    p.add_argument("--sitl-process", action="store_true", help="run comap-sitl as a process (no tracks)")
    p.add_argument("--tls", action="store_true",
                   help="also run the mesh over Zenoh mutual TLS with per-identity certificates and ACL")
    p.add_argument("--insecure", action="store_true",
                   help="run every participant unauthenticated (no keys; warned about)")
    p.add_argument("--launch-delay", type=float, default=LAUNCH_DELAY_S, metavar="S",
                   help="shared launch sites: wall seconds from starting the companions to the first "
                        "take-off "
                        f"(default {LAUNCH_DELAY_S:g})")
    p.add_argument("--plan-over-zenoh", action="store_true",
                   help="serve the plan with comap-gcs serve; companions fetch it from gcs/plan (no --plan)")
    p.add_argument("--allow-relaunch", action="store_true",
                   help="companions may arm and take off a landed vehicle again "
                        "(comap-companion --allow-relaunch)")
    args = p.parse_args(argv)
    try:
        res = launch_fleet(args.scenario, args.plan, args.out, args.speed, args.timeout, fleet=args.fleet,
                           valuation=args.valuation, sitl_process=args.sitl_process,
                           plan_over_zenoh=args.plan_over_zenoh, insecure=args.insecure, tls=args.tls,
                           launch_delay_s=args.launch_delay,
                           companion_args=["--allow-relaunch"] if args.allow_relaunch else [])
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
    print(f"fleet: {res['wall_s']:.1f} s wall, sim {res['sim_time_s']}, results in {args.out / 'fleet.json'}")
    ok = not res["timed_out"] and all(v["exit_code"] == 0 for v in res["vehicles"].values())
    ok = ok and (res["gcs"] is None or res["gcs"]["exit_code"] == 0)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
