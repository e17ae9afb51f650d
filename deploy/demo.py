"""``make demo``: the most complete pipeline that exists, on the built-in scenario.

1. validate the built-in scenario ``paper-4x12`` and print its summary;
2. pre-plan it with the GA (``comap-gcs plan``), write ``plan.json`` and the map + Gantt chart;
3. export one QGroundControl ``.plan`` and one ``QGC WPL 110`` file per vehicle;
4. start one mock PX4 autopilot per vehicle in a separate ``comap-sitl`` process (MAVLink 2 over
   UDP on 127.0.0.1) and upload each vehicle's mission, verifying it by download
   (``comap-gcs upload``);
5. fly the whole fleet (``deploy/launch_fleet.py --plan-over-zenoh``): the ground station serves the
   pre-plan on ``gcs/plan`` (``comap-gcs serve``), the mock autopilots hold the world's hidden truth,
   and one ``comap-companion`` process per vehicle, started without ``--plan``, fetches its pre-plan
   from the ground station over a real Zenoh mesh (127.0.0.1, scouting off), then over MAVLink starts
   its mission, discovers key targets, trades them in the local auction and flies them; the flown
   tracks are drawn over the plan; the mesh is secured (docs/security.md): the run's credentials are
   made in ``OUT/fleet/keys``, every message is signed and checked, and Zenoh runs over mutual TLS
   with per-identity certificates and ACL;
6. the same scenario in the in-process fleet simulator (``comap-sim run``): the run report of
   SCENARIO.md and its plots.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from common.errors import ComapError
from common.fileio import savefig_atomic
from common.planfile import read_plan
from common.scenario import resolve_scenario
from common.types import Scenario
from deploy.launch_fleet import launch_fleet
from experiments.sim_cli import main as sim_main
from gcs.cli import main as gcs_main
from gcs.draw import areas_from_metadata, plan_figure
from sitl_mock.server import free_udp_block

DEFAULT_SCENARIO = "builtin:paper-4x12"


def _step(title: str) -> None:
    print(f"\n=== {title}", flush=True)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="comap-demo", description="comap end-to-end demo")
    parser.add_argument("--out", type=Path, default=Path("out/demo"))
    parser.add_argument("--scenario", default=DEFAULT_SCENARIO)
    parser.add_argument("--seed", type=int, default=None)
    parser.add_argument("--plan-time", type=float, default=5.0, help="GA time limit, s (default 5)")
    parser.add_argument("--speed-factor", type=float, default=20.0,
                        help="mock autopilots' simulated seconds per wall second (default 20: a re-plan's "
                             "upload takes ~0.3-1.5 s wall on 2 cores, flown on the old path for that long "
                             "x this factor; docs/companion.md)")
    parser.add_argument("--flight-timeout", type=float, default=600.0,
                        help="give up on the fleet's flight after this many wall seconds (default 600)")
    args = parser.parse_args(argv)

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t_start = time.monotonic()

    _step("1. validate the scenario")
    if gcs_main(["validate", args.scenario]) != 0:
        return 2
    try:
        scenario = resolve_scenario(args.scenario)
    except ComapError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    seed = scenario.seed if args.seed is None else args.seed

    _step("2. pre-plan with the genetic algorithm")
    plan_path = out / "plan.json"
    rc = gcs_main(["plan", args.scenario, "-o", str(plan_path), "--seed", str(seed),
                   "--time-limit", str(args.plan_time), "--plot", str(out / "plan.png")])
    if rc != 0:
        return rc

    _step("3. export missions for QGroundControl")
    for fmt in ("qgc", "wpl"):
        rc = gcs_main(["export", str(plan_path), "--format", fmt, "-o", str(out / "missions")])
        if rc != 0:
            return rc

    _step("4. mock autopilots (comap-sitl process), upload and verify every mission over MAVLink")
    n = len(scenario.vehicles)
    base = free_udp_block(n)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    with (out / "sitl.log").open("w") as sitl_log:
        sitl = subprocess.Popen(
            [sys.executable, "-m", "sitl_mock.cli", "--scenario", args.scenario, "--all",
             "--listen", "udpin:127.0.0.1", "--base-port", str(base),
             "--speed-factor", str(args.speed_factor)],
            stdout=sitl_log, stderr=subprocess.STDOUT, env=env,
        )
        try:
            upload_args = ["upload", str(plan_path), "--scenario", args.scenario]
            for i, v in enumerate(scenario.vehicles):
                upload_args += ["--link", f"{v.id}=udpout:127.0.0.1:{base + i}"]
            rc = gcs_main(upload_args)
        finally:
            sitl.terminate()
            try:
                sitl.wait(timeout=10)
            except subprocess.TimeoutExpired:
                sitl.kill()
    if rc != 0:
        print(f"error: upload failed; see {out / 'sitl.log'}", file=sys.stderr)
        return rc

    _step(f"5. the fleet: comap-gcs serve (the pre-plan on gcs/plan), mock autopilots, a comap-companion per "
          f"vehicle fetching it over Zenoh (signed, mutual TLS), {args.speed_factor:g}x")
    rc = _fly_fleet(scenario, plan_path, args, out)

    _step("6. the same scenario in the in-process fleet simulator: run report and plots")
    rc_sim = sim_main(["run", args.scenario, "--seed", str(seed), "--report", str(out / "report.json"),
                       "--plot", str(out / "sim")])
    rc = rc or rc_sim
    print(f"\ndemo finished in {time.monotonic() - t_start:.0f} s; outputs in {out}/")
    return rc


def _fly_fleet(scenario: Scenario, plan_path: Path, args: argparse.Namespace, out: Path) -> int:
    plan = read_plan(plan_path)
    result = launch_fleet(args.scenario, plan_path, out / "fleet", speed_factor=args.speed_factor,
                          timeout_s=args.flight_timeout, plan_over_zenoh=True, tls=True,
                          companion_args=["--allow-relaunch"],  # mock autopilots: a landed one may go again,
                          approve_relaunch=True)  # ... once the ground station (the launcher) approves
    gcs = result.get("gcs") or {}
    logs = {vid: (result["vehicles"].get(vid) or {}).get("log") for vid in plan.vehicles}
    plan_id = str(gcs.get("plan_id"))
    fetched = [vid for vid, log in logs.items() if log and _fetched_plan(Path(log), plan_id)]
    print(f"  ground station: comap-gcs serve exit {gcs.get('exit_code')}, answered "
          f"{gcs.get('queries_answered')} queries for pre-plan {plan_id} on gcs/plan; companions that "
          f"fetched it: {' '.join(fetched) or 'none'} (log {gcs.get('log')})")
    areas, region = areas_from_metadata(plan)
    fig = plan_figure(plan, areas, region)
    ax = fig.axes[0]
    ok = not result.get("timed_out", False) and gcs.get("exit_code") == 0 and fetched == list(plan.vehicles)
    measured: set[str] = set()
    for vid in plan.vehicles:
        rows = result.get("tracks", {}).get(vid) or []
        tr = [(r[1], r[2]) for r in rows if r[9] > 0.5]  # airborne samples
        if tr:
            xs, ys = zip(*tr, strict=True)
            ax.plot(xs, ys, "-", color="black", lw=0.7, alpha=0.8)
        summary = (result["vehicles"].get(vid) or {}).get("summary") or {}
        measured.update(str(t) for t in summary.get("completed") or [])
        code = (result["vehicles"].get(vid) or {}).get("exit_code")
        ok = ok and code == 0
        keys = ("completed", "tasks", "steps", "messages_published")
        facts = ", ".join(f"{k} {summary[k]}" for k in keys if k in summary)
        done_at = [float(e["t"]) for e in summary.get("events", []) if e.get("kind") == "finished"]
        if done_at:
            pre = plan.vehicles[vid].flight_time_s
            facts += f"; plan flown by t={done_at[-1]:.0f} s (pre-plan {pre:.0f} s)"
        print(f"  {vid}: companion exit {code}; {facts}")
    for tid, seen in sorted(result.get("first_seen", {}).items()):
        if not seen:  # no vehicle passed within its sensing range: a mission outcome, not an error
            print(f"  key target {tid}: never seen (no vehicle came within sensing range of it)")
            continue
        t, vid = seen[0]
        print(f"  key target {tid}: first seen by {vid} at t={float(t):.0f} s")
    every = sorted(result.get("first_seen", {}))
    missed = [t for t in every if t not in measured]
    print(f"  key targets measured: {len(measured & set(every))} of {len(every)}"
          + (f" (not measured: {' '.join(missed)})" if missed else ""))
    ax.set_title(ax.get_title() + "  (black: flown with the companions)")
    savefig_atomic(fig, out / "flight.png", dpi=120)
    print(f"  tracks drawn on {out / 'flight.png'}; logs in {out / 'fleet'}/")
    return 0 if ok else 1


def _fetched_plan(log: Path, plan_id: str) -> bool:
    """The companion's log says it got pre-plan ``plan_id`` from ``gcs/plan`` (started without --plan)."""
    try:
        text = log.read_text(errors="replace")
    except OSError:
        return False
    return f"comap-companion: pre-plan {plan_id} from " in text


if __name__ == "__main__":
    sys.exit(main())
