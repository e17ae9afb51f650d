"""A live fleet from one launch site: mock autopilots + world (in-process) and three comap-companion
processes over Zenoh and MAVLink/UDP at 40x. The three starts are 8-56 m apart (a fixed wing and two
multirotors), closer than their safety radii: each companion takes off at its own slot
(``--launch-at`` + ``common.launch``), so the autopilots' own telemetry shows no two airborne vehicles
closer than the larger safety radius at any time, from the first take-off to the last landing.
Caught: companions that take off as soon as they are ready (all three climb out of one field
together), a slot the companions compute differently, a vehicle that leaves before the one ahead has
cleared the site."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from live_fleet import fly

from common.launch import launch_schedule

pytestmark = [pytest.mark.integration, pytest.mark.system]
SPEED_FACTOR = 40.0
ROOT = Path(__file__).resolve().parents[1]

SCENARIO = """
version: 1
name: live-shared-launch
seed: 3
region: {width: 1800, height: 1400}
vehicles:
  - {id: U1, airframe: multirotor-b, start: [200, 200, 80, 45]}
  - {id: U2, airframe: fixed-wing-a, start: [208, 200, 80, 45]}
  - {id: U3, airframe: multirotor-a, start: [240, 240, 80, 45]}
areas:
  - {id: A1, polygon: [[1300, 150], [1550, 150], [1550, 400], [1300, 400]], altitude: 80, sensors: [rgb]}
  - {id: A2, polygon: [[200, 800], [400, 800], [400, 1000], [200, 1000]], altitude: 80, sensors: [rgb]}
  - {id: A3, polygon: [[700, 700], [850, 700], [850, 850], [700, 850]], altitude: 80, sensors: [rgb]}
"""


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    # 12 s of wall time before the first slot: three companion processes start and upload on a loaded machine
    return fly(tmp_path_factory.mktemp("shared"), SCENARIO, speed_factor=SPEED_FACTOR, launch_delay_s=12.0)


def _flights(track: np.ndarray) -> list[tuple[float, float]]:
    air = track[:, 9] > 0.5
    edges = np.flatnonzero(np.diff(air.astype(int))) + 1
    bounds = np.concatenate([[0], edges, [len(air)]])
    return [(float(track[a, 0]), float(track[b - 1, 0])) for a, b in zip(bounds[:-1], bounds[1:], strict=True)
            if air[a]]


def test_the_starts_share_one_launch_site() -> None:
    sc = load_scenario_text(SCENARIO)
    gaps = [math.hypot(a.start_m[0] - b.start_m[0], a.start_m[1] - b.start_m[1])
            for i, a in enumerate(sc.vehicles) for b in sc.vehicles[i + 1:]]
    assert min(gaps) >= 8.0 and max(gaps) <= 57.0
    assert launch_schedule(sc).groups == (("U2", "U3", "U1"),)  # fastest first


def load_scenario_text(text: str) -> Any:
    from common.scenario import parse_scenario_yaml

    return parse_scenario_yaml(text)


def test_every_companion_flies_its_mission_and_lands(run: dict[str, Any]) -> None:
    assert not run["timed_out"]
    assert run["launch_at_s"] is not None
    for vid, v in run["vehicles"].items():
        s = v["summary"]
        assert v["exit_code"] == 0, Path(v["log"]).read_text()[-3000:]
        assert s["done"] and s["reason"] == "done", (vid, s["reason"])
        assert s["service"].get("step_errors", 0) == 0, s["last_error"]
        assert s["link"].get("launch_late_ms", 0) == 0, (vid, "took off after its slot")
        track = np.array(run["tracks"][vid])
        assert track[:, 9].max() == 1.0 and track[-1, 9] == 0.0


def test_they_take_off_in_slot_order_each_at_its_slot(run: dict[str, Any]) -> None:
    sc = run["_scenario"]
    sched = launch_schedule(sc)
    takeoff = {vid: _flights(np.array(run["tracks"][vid]))[0][0] for vid in run["tracks"]}
    order = sorted(takeoff, key=lambda v: takeoff[v])
    assert tuple(order) == sched.groups[0]
    for vid, t in takeoff.items():
        # the first airborne sample: at the slot, never before it (a few agent steps of the companion's
        # clock), and after it by no more than the arm and take-off round trips: half a second of wall
        # time on a loaded machine, 20 s of fleet time at 40x (the slots are 78 s apart)
        late_s = t - (run["launch_at_s"] + sched.slot(vid).takeoff_s)
        assert -5.0 <= late_s <= 0.5 * SPEED_FACTOR, (vid, late_s)


def test_no_two_airborne_vehicles_come_closer_than_their_safety_radius(run: dict[str, Any]) -> None:
    """Measured on the autopilots' own tracks (one shared simulated clock), every sample."""
    sc = run["_scenario"]
    tracks = {vid: np.array(run["tracks"][vid]) for vid in run["tracks"]}
    ids = sorted(tracks)
    n = min(len(tracks[v]) for v in ids)
    t = tracks[ids[0]][:n, 0]
    for v in ids:
        assert np.allclose(tracks[v][:n, 0], t)  # one clock
    episodes = []
    closest = math.inf
    for i, a in enumerate(ids):
        for b in ids[i + 1:]:
            both = (tracks[a][:n, 9] > 0.5) & (tracks[b][:n, 9] > 0.5)
            d = np.linalg.norm(tracks[a][:n, 1:4] - tracks[b][:n, 1:4], axis=1)
            lim = max(sc.vehicle(a).safety_radius_m, sc.vehicle(b).safety_radius_m)
            close = both & (d < lim)
            if both.any():
                closest = min(closest, float(d[both].min()))
            if close.any():
                episodes.append((a, b, float(t[close][0]), float(d[close].min())))
    assert episodes == [], episodes
    assert math.isfinite(closest)  # two vehicles were in the air together
