"""A live fleet (mock autopilots + world in-process, two comap-companion processes over Zenoh and
MAVLink/UDP at 20x) where the plan changes in flight and a landed vehicle is sent out again.

U1 (rgb) maps a far area; on its transit leg it finds K2 (rgb: only U1 can measure it) and inserts it
in flight (a re-plan uploaded while flying a long mission); at the far end of its area it finds K1
(thermal: only U2 can measure it). U2 (thermal) has a short mission and has landed by then: it must
stay available, win K1, take off again once the ground station approves (the launcher approves
every relaunch its companions wait for), measure it and land. Caught: a landed, done companion exiting
while a peer still flies (the peer then held K1 for ever and the fleet never finished); a relaunch
uploaded to a vehicle on the ground that never took off; after a re-plan the mission resumed at the
wrong item (turn-backs, mapping lines skipped, a new mission's RTL item flown).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from live_fleet import LIVE_TIMEOUT_S, fly
from scipy.spatial import cKDTree

pytestmark = [pytest.mark.integration, pytest.mark.system, pytest.mark.timeout(LIVE_TIMEOUT_S)]
ROOT = Path(__file__).resolve().parents[1]

SCENARIO = """
version: 1
name: live-relaunch
seed: 1
region: {width: 4500, height: 1400}
vehicles:
  - {id: U1, airframe: fixed-wing-a, sensors: [rgb], start: [100, 300, 100, 0]}
  - {id: U2, airframe: fixed-wing-a, sensors: [thermal], start: [100, 1100, 100, 0]}
areas:
  - {id: A1, polygon: [[3500, 100], [4000, 100], [4000, 500], [3500, 500]], altitude: 100, sensors: [rgb]}
  - {id: A2, polygon: [[300, 1050], [400, 1050], [400, 1150], [300, 1150]], altitude: 100,
     sensors: [thermal]}
key_targets:
  - {id: K1, position: [4280, 300, 0], sensors: [thermal], survey_radius: 100, survey_time: 20}
  - {id: K2, position: [1200, 300, 0], sensors: [rgb], survey_radius: 100, survey_time: 20}
"""


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    # 20x, not 40x: a re-plan's upload that a loaded machine stretches to seconds of wall time must not
    # outlast the rest of the old mission (seen at 40x: an 18 s upload, the old mission ended, U1 landed)
    return fly(tmp_path_factory.mktemp("relaunch"), SCENARIO, speed_factor=20.0,
               companion_args=["--allow-relaunch"],
               approve_relaunch=True)  # the launcher approves as the ground station


def _events(res: dict[str, Any], kind: str) -> list[dict[str, Any]]:
    return [e for v in res["vehicles"].values() for e in (v["summary"] or {}).get("events", [])
            if e["kind"] == kind]


def _flights(track: np.ndarray) -> list[tuple[float, float]]:
    """(take-off, landing) times of the airborne stretches of a track."""
    air = track[:, 9] > 0.5
    edges = np.flatnonzero(np.diff(air.astype(int))) + 1
    bounds = np.concatenate([[0], edges, [len(air)]])
    return [(float(track[a, 0]), float(track[b - 1, 0])) for a, b in zip(bounds[:-1], bounds[1:], strict=True)
            if air[a]]


def test_the_fleet_finishes_every_companion_exits_done_and_lands_at_home(run: dict[str, Any]) -> None:
    assert not run["timed_out"]
    sc = run["_scenario"]
    for vid, v in run["vehicles"].items():
        s = v["summary"]
        assert v["exit_code"] == 0, Path(v["log"]).read_text()[-3000:]
        assert s["done"] and s["reason"] == "done", (vid, s["reason"], s["point_tasks"])
        assert s["service"].get("step_errors", 0) == 0, s["last_error"]
        assert set(s["point_tasks"]) <= set(s["completed"])  # nothing left in the plan unmeasured
        track = np.array(run["tracks"][vid])
        assert track[-1, 9] == 0.0
        home = sc.vehicle(vid).home_m
        # a fixed-wing lands off its RTL loiter round home (about a turn radius out)
        assert np.hypot(track[-1, 1] - home[0], track[-1, 2] - home[1]) <= 2.0 * sc.vehicle(vid).turn_radius_m


def test_every_sensed_target_is_measured_by_exactly_one_vehicle(run: dict[str, Any]) -> None:
    assert set(run["first_seen"]) == {"K1", "K2"}
    measured = _events(run, "measured_key_target")
    assert sorted(e["id"] for e in measured) == ["K1", "K2"]
    by = {e["id"]: e["vehicle"] for e in measured}
    assert by == {"K1": "U2", "K2": "U1"}  # the only vehicle with the sensor
    for tid, vid in by.items():
        holders = [w for w, v in run["vehicles"].items() if tid in v["summary"]["completed"]]
        assert holders == [vid]


def test_the_landed_vehicle_is_sent_out_again_and_takes_off(run: dict[str, Any]) -> None:
    k1_seen = min(float(t) for t, _ in run["first_seen"]["K1"])
    flights = _flights(np.array(run["tracks"]["U2"]))
    assert flights[0][1] < k1_seen, "U2 had not landed when K1 was found: the scenario lost its point"
    assert len(flights) == 2, flights
    assert [e["vehicle"] for e in _events(run, "relaunched")] == ["U2"]
    assert run["vehicles"]["U2"]["summary"]["link"].get("launches") == 1
    assert run["relaunch_approvals"].get("U2", 0) >= 1  # it waited for the ground station, which approved
    assert flights[1][0] > k1_seen


def test_the_flown_tracks_follow_the_plans(run: dict[str, Any]) -> None:
    """Every mapping line of the pre-plan is flown (the track within 25 m along 95 % of it), and each
    flight takes about the time of the plan its companion finished (the pre-plan plus inserted orbits
    plus what a correction round the other vehicle added): no turn-backs or loops."""
    added: dict[str, float] = {}
    for e in _events(run, "inserted"):
        added[e["vehicle"]] = added.get(e["vehicle"], 0.0) + float(e["added_s"])
    for vid, vp in run["_plan"].vehicles.items():
        track = np.array(run["tracks"][vid])
        air = track[track[:, 9] > 0.5]
        tree = cKDTree(air[:, 1:3])
        for ln in vp.lines:
            if ln.kind != "mapping":
                continue
            pts = np.linspace(ln.start_m, ln.end_m, max(2, int(ln.length_m / 5.0)))[:, :2]
            d, _ = tree.query(pts)
            assert np.mean(d <= 25.0) >= 0.95, (vid, ln.start_m, ln.end_m, float(np.max(d)))
        finished = [e for e in _events(run, "finished") if e["vehicle"] == vid]
        flights = _flights(track)
        assert len(finished) == len(flights), (vid, finished, flights)
        for (a, b), e in zip(flights, finished, strict=True):
            # take-off climb and RTL landing are not in the plan (about 70 s per flight), nor are the
            # seconds a companion running late at 20x on a loaded machine loses; a mission flown twice or
            # a turn-back costs far more
            assert b - a <= float(e["plan_time_s"]) + 150.0, (vid, b - a, e)
        # the plans finished are the pre-plan and the inserted orbits, plus a loop at most for a correction
        planned_s = sum(float(e["plan_time_s"]) for e in finished)
        assert planned_s <= vp.flight_time_s + added.get(vid, 0.0) + 120.0, (vid, planned_s, finished)


def test_each_companion_knows_where_its_vehicle_is(run: dict[str, Any]) -> None:
    """When a vehicle finishes its plan its companion has followed it to the end (a companion that lost
    track of its vehicle, e.g. after a corrected path was taken up further along, would take a flown
    orbit for unflown and send the vehicle out again)."""
    for e in _events(run, "finished"):
        assert float(e["remaining_m"]) <= 50.0, e
