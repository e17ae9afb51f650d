"""A live fleet through a bad network: four comap-companion processes, real Zenoh, the mock autopilots in
process, at 10x, with a seeded fault proxy dropping 20 % of every MAVLink datagram between each
companion and its autopilot (and sending 5 % twice), holding 20 % of the Zenoh TCP chunks between
companions for a retransmission, and a 120 s partition U1,U2 / U3,U4 while the key targets are being
found. The autopilot links are signed, so every duplicate is a replay to refuse. The companions may
take a landed vehicle up again for a task it wins (``--allow-relaunch``, the launcher approving every
relaunch as the ground station, as ``make demo`` runs them): an upload slowed by the loss can outlast the
old mission, and the vehicle holding a new orbit then lands before flying it. 10x, not 20x: on a loaded
2-core machine four companions stepping 20 times a wall second fell behind their vehicles.

The fleet completes: every companion exits 0 with its mission done, every key target is measured by
exactly one vehicle and no task is completed by two (0 conflicts). (Areas are not checked line by line
here: a partition longer than the member-loss timeout makes each side take over the other's areas, and
the hand-back can leave a line unflown or fly one twice; docs/companion.md.) The faults really
happened: about a fifth of the datagrams were dropped, duplicates were refused as replays at both ends,
the four cross-group links were reset, and each side saw the other's vehicles lost and back."""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from live_fleet import LIVE_TIMEOUT_S, launch, write_plan

from deploy import launch_fleet as fleet_launcher

pytestmark = [pytest.mark.integration, pytest.mark.system, pytest.mark.timeout(LIVE_TIMEOUT_S)]
ROOT = Path(__file__).resolve().parents[1]
PARTITION = (60.0, 180.0)  # mission seconds (since the first take-off)
GROUPS = ({"U1", "U2"}, {"U3", "U4"})

SCENARIO = """
version: 1
name: live-faults
seed: 3
region: {width: 2200, height: 1600}
vehicles:
  - {id: U1, airframe: fixed-wing-a, start: [100, 200, 100, 0]}
  - {id: U2, airframe: fixed-wing-a, start: [100, 600, 100, 0]}
  - {id: U3, airframe: fixed-wing-a, start: [100, 1000, 100, 0]}
  - {id: U4, airframe: fixed-wing-a, start: [100, 1400, 100, 0]}
areas:
  - {id: A1, polygon: [[1500, 100], [1800, 100], [1800, 300], [1500, 300]], altitude: 100, sensors: [rgb]}
  - {id: A2, polygon: [[1500, 500], [1800, 500], [1800, 700], [1500, 700]], altitude: 100, sensors: [rgb]}
  - {id: A3, polygon: [[1500, 900], [1800, 900], [1800, 1100], [1500, 1100]], altitude: 100, sensors: [rgb]}
  - {id: A4, polygon: [[1500, 1300], [1800, 1300], [1800, 1500], [1500, 1500]], altitude: 100, sensors: [rgb]}
key_targets:
  - {id: K1, position: [700, 200, 0], sensors: [rgb], survey_radius: 100, survey_time: 20}
  - {id: K2, position: [1300, 1000, 0], sensors: [rgb], survey_radius: 100, survey_time: 20}
  - {id: K3, position: [1650, 1400, 0], sensors: [rgb], survey_radius: 100, survey_time: 20}
"""
TARGETS = ("K1", "K2", "K3")


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = tmp_path_factory.mktemp("faults")
    sc, plan, path, plan_path = write_plan(d, SCENARIO)
    return launch(sc, plan, path, plan_path, d / "out", speed_factor=10.0,
                  loss=0.2, duplicate=0.05, partitions=[f"{PARTITION[0]:g}:{PARTITION[1]:g}:U1,U2/U3,U4"],
                  fault_seed=1, mavlink_signing=True, companion_args=("--allow-relaunch",),
                  approve_relaunch=True)


def _events(res: dict[str, Any], kind: str) -> list[dict[str, Any]]:
    return [e for v in res["vehicles"].values() for e in (v["summary"] or {}).get("events", [])
            if e["kind"] == kind]


def test_every_companion_finishes_its_mission_and_exits_cleanly(run: dict[str, Any]) -> None:
    assert not run["timed_out"]
    for vid, v in run["vehicles"].items():
        s = v["summary"]
        assert v["exit_code"] == 0, Path(v["log"]).read_text()[-3000:]
        assert s["done"] and s["reason"] == "done", (vid, s["reason"])
        assert s["service"].get("step_errors", 0) == 0, s["last_error"]
        track = np.array(run["tracks"][vid])
        assert track[:, 9].max() == 1.0  # it flew


def test_every_key_target_is_measured_by_exactly_one_vehicle(run: dict[str, Any]) -> None:
    measured = Counter(e["id"] for e in _events(run, "measured_key_target"))
    assert measured == Counter(dict.fromkeys(TARGETS, 1)), measured
    holders = {t: [vid for vid, v in run["vehicles"].items() if t in v["summary"]["completed"]]
               for t in TARGETS}
    assert all(len(h) == 1 for h in holders.values()), holders
    done = Counter(t for v in run["vehicles"].values() for t in v["summary"]["completed"])
    assert all(n == 1 for n in done.values()), done  # 0 conflicts: no area or target completed by two


def test_the_faults_happened(run: dict[str, Any]) -> None:
    f = run["faults"]
    routes = f["routes"]
    for vid in ("U1", "U2", "U3", "U4"):
        r = routes[f"mavlink-{vid}"]
        assert r["packets"] > 2000 and 0.17 < r["dropped"] / r["packets"] < 0.23, (vid, r)
        assert r["duplicated"] > 0.03 * r["packets"], (vid, r)
        mav = run["vehicles"][vid]["summary"]["mavlink"]
        assert mav["signing_replay"] > 0 and mav["signing_accepted"] > 1000, (vid, mav)
    assert run["mock"]["signing_replay"] > 0 and run["mock"]["signing_bad_signature"] == 0
    for name, r in routes.items():
        if not name.startswith("mesh-"):
            continue
        a, b = name.split("-")[1:]
        across = not any({a, b} <= g for g in GROUPS)
        assert r["delayed"] > 50, (name, r)  # chunks held for a retransmission
        assert (r["resets"] >= 1) == across, (name, r)  # only the links across the partition went down
    # each side saw the other side's vehicles lost during the partition (fleet time: the mock's clock, the
    # mission's start its first take-off) and back after it
    t0 = min(float(np.array(rows)[np.array(rows)[:, 9] > 0.5][0, 0]) for rows in run["tracks"].values())
    start, end = t0 + PARTITION[0], t0 + PARTITION[1]
    for g, other in (GROUPS, GROUPS[::-1]):
        seen = []
        for vid in g:
            evs = run["vehicles"][vid]["summary"]["events"]
            lost = {e["id"] for e in evs if e["kind"] == "peer_lost" and start <= e["t"] <= end}
            back = {e["id"] for e in evs if e["kind"] == "peer_alive" and e["t"] >= end}
            seen.append(other <= lost and other <= back)
        assert any(seen), (g, other)


def test_the_launcher_refuses_bad_fault_options_before_starting_anything(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    write_plan(tmp_path, SCENARIO, generations=1)
    base = ["--scenario", str(tmp_path / "s.yaml"), "--plan", str(tmp_path / "plan.json"),
            "--out", str(tmp_path / "out")]
    launcher = fleet_launcher
    for extra, words in ((["--partition", "60:180:U1/U9"], ("--partition", "U9")),
                         (["--partition", "180:60"], ("--partition", "START < END")),
                         (["--loss", "1.5"], ("loss", "[0, 1)")),
                         (["--max-mission-time", "0"], ("--max-mission-time", "> 0"))):
        assert launcher.main(base + extra) == 2
        err = capsys.readouterr().err
        assert all(w in err for w in words) and "Traceback" not in err, err
        assert not (tmp_path / "out" / "U1.log").exists()  # no companion was started
