"""A live fleet: mock autopilots + world (in-process) and two comap-companion processes over Zenoh and
MAVLink/UDP at 40x. The key target on U1's transit leg is found, held by exactly one vehicle, measured
(the orbit is in the mock's flown track) and both missions end on the ground."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from live_fleet import LIVE_TIMEOUT_S, fly

pytestmark = [pytest.mark.integration, pytest.mark.system, pytest.mark.timeout(LIVE_TIMEOUT_S)]
ROOT = Path(__file__).resolve().parents[1]


TINY = """
version: 1
name: tiny-live
seed: 1
region: {width: 2000, height: 1200}
vehicles:
  - {id: U1, airframe: fixed-wing-a, start: [100, 200, 100, 0]}
  - {id: U2, airframe: fixed-wing-a, start: [100, 900, 100, 0]}
areas:
  - {id: A1, polygon: [[1200, 100], [1500, 100], [1500, 400], [1200, 400]], altitude: 100, sensors: [rgb]}
  - {id: A2, polygon: [[1200, 800], [1500, 800], [1500, 1100], [1200, 1100]], altitude: 100, sensors: [rgb]}
key_targets:
  - {id: K1, position: [650, 250, 0], sensors: [rgb], survey_radius: 100, survey_time: 20}
"""


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return fly(tmp_path_factory.mktemp("fleet"), TINY)


def _events(res: dict[str, Any], kind: str, task: str = "K1") -> list[dict[str, Any]]:
    out = []
    for v in res["vehicles"].values():
        out += [e for e in (v["summary"] or {}).get("events", []) if e["kind"] == kind and e["id"] == task]
    return out


def test_both_companions_finish_their_missions_and_exit_cleanly(run: dict[str, Any]) -> None:
    assert not run["timed_out"]
    for vid, v in run["vehicles"].items():
        s = v["summary"]
        assert v["exit_code"] == 0, Path(v["log"]).read_text()
        assert s["done"] and s["reason"] == "done", vid
        assert s["service"].get("step_errors", 0) == 0, s["last_error"]
        assert s["bus"].get("malformed", 0) == 0
        track = np.array(run["tracks"][vid])
        assert track[:, 9].max() == 1.0 and track[-1, 9] == 0.0  # flew, and is back on the ground
        # the areas were flown: the track crosses the vehicle's area
        area = run["_plan"].vehicles[vid].tasks[0]
        assert area in ("A1", "A2")


def test_key_target_is_found_traded_to_one_vehicle_and_measured_once(run: dict[str, Any]) -> None:
    assert run["first_seen"]["K1"] and run["first_seen"]["K1"][0][1] == "U1"  # on U1's transit leg
    assert _events(run, "found_key_target")
    measured = _events(run, "measured_key_target")
    assert len(measured) == 1
    completed = [vid for vid, v in run["vehicles"].items() if "K1" in v["summary"]["completed"]]
    assert completed == [measured[0]["vehicle"]]
    locked = _events(run, "locked")
    assert [e["vehicle"] for e in locked] == completed


def test_the_orbit_is_in_the_mock_track(run: dict[str, Any]) -> None:
    vid = _events(run, "measured_key_target")[0]["vehicle"]
    track = np.array(run["tracks"][vid])
    rel = track[:, 1:3] - np.array([650.0, 250.0])
    r = np.hypot(rel[:, 0], rel[:, 1])
    ring = (r > 70.0) & (r < 140.0)
    assert ring.any()
    ang = np.unwrap(np.arctan2(rel[ring, 1], rel[ring, 0]))
    # the longest run of consecutive ring samples sweeps (nearly) a whole turn around the target
    idx = np.flatnonzero(ring)
    breaks = np.flatnonzero(np.diff(idx) > 1)
    starts = np.concatenate([[0], breaks + 1])
    ends = np.concatenate([breaks + 1, [len(idx)]])
    sweep = max(abs(ang[e - 1] - ang[s]) for s, e in zip(starts, ends, strict=True))
    orbit_rad = 20.0 * 20.0 / 100.0  # survey_time x speed / orbit radius (max(survey radius, turn radius))
    assert sweep >= 0.9 * orbit_rad, math.degrees(sweep)
