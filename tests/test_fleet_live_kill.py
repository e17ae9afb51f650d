"""Losing a member live: four ``comap-companion`` processes over real Zenoh and MAVLink/UDP (mock
autopilots and world in-process, at 10x), and U4's companion killed with SIGKILL a third into the
mission, while it maps its area A4 (which holds K3).

Killed for good: the autopilot flies on alone, the others hear nothing from U4's companion, find it lost
and take its tasks over: what it had not mapped of A4 is flown by the survivors, every key target is
measured by exactly one vehicle, and every surviving companion finishes and exits 0.

Killed and started again 30 fleet seconds later with the same command line: it goes on from its state
journal (``--state-dir``), where its vehicle is now, without a start sequence; it does not fly again
over ground it mapped before the kill (no pre-plan from the start), the fleet finishes with every key
target measured once and every companion, the restarted one too, exits 0 with its mission done."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import shapely
from live_fleet import LIVE_TIMEOUT_S, launch, swath, write_plan
from scipy.spatial import cKDTree

pytestmark = [pytest.mark.integration, pytest.mark.system, pytest.mark.timeout(LIVE_TIMEOUT_S)]
SPEED = 10.0
VICTIM = "U4"

SCENARIO = """
version: 1
name: live-kill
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
  - {id: A4, polygon: [[1500, 1300], [2100, 1300], [2100, 1550], [1500, 1550]], altitude: 100, sensors: [rgb]}
key_targets:
  - {id: K1, position: [700, 200, 0], sensors: [rgb], survey_radius: 100, survey_time: 20}
  - {id: K2, position: [1300, 1000, 0], sensors: [rgb], survey_radius: 100, survey_time: 20}
  - {id: K3, position: [1950, 1450, 0], sensors: [rgb], survey_radius: 100, survey_time: 20}
"""
TARGETS = ("K1", "K2", "K3")


def _fly(d: Path, restart_after_s: float | None) -> dict[str, Any]:
    sc, plan, path, plan_path = write_plan(d, SCENARIO)
    # the kill comes a third into U4's flight, counted from its take-off (the mock's track), not from the
    # fleet's scheduled one: a companion late on a loaded machine is still killed while it maps A4
    kill_s = plan.vehicles[VICTIM].flight_time_s / 3.0  # a third into its flight, however late it left
    res = launch(sc, plan, path, plan_path, d / "out", speed_factor=SPEED, kills=[(VICTIM, kill_s)],
                 kill_after_takeoff=True, restart_after_s=restart_after_s)
    res["_events"] = {vid: _read_events(d / "out" / f"{vid}.events.jsonl") for vid in res["vehicles"]}
    return res


def _read_events(path: Path) -> list[dict[str, Any]]:
    """Every event a companion logged, across a kill (the file is appended to, line by line)."""
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:  # the last line, cut by the SIGKILL
            continue
    return out


@pytest.fixture(scope="module")
def killed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return _fly(tmp_path_factory.mktemp("killed"), None)


@pytest.fixture(scope="module")
def restarted(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    return _fly(tmp_path_factory.mktemp("restarted"), 30.0)


def _kinds(res: dict[str, Any], kind: str, vids: Any = None) -> list[dict[str, Any]]:
    return [e for vid, evs in res["_events"].items() if vids is None or vid in vids
            for e in evs if e["kind"] == kind]


def _kill_t(res: dict[str, Any]) -> float:
    """The kill's fleet time: the launcher's kill clock is the in-process mock's, as the tracks' and the
    events' times."""
    return float(res["kills"][VICTIM]["at_s"])


def _flown_again_m(res: dict[str, Any], vid: str, area_id: str, t_kill: float, t_restart: float) -> tuple[
        float, float]:
    """``(metres flown over area_id before the kill, metres of it flown again after the restart)``: a
    stretch flown again runs along one flown before, in the same direction (within 15 degrees) and within
    a quarter swath of it, as a mapping line flown a second time does; crossing the area to somewhere
    else, or flying home along a line the other way, is not flying it again."""
    sc = res["_scenario"]
    poly = shapely.Polygon(next(a for a in sc.areas if a.id == area_id).polygon_m)
    track = np.array(res["tracks"][vid])
    track = track[track[:, 9] > 0.5]

    def pieces(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # segment midpoints and unit directions
        mid = 0.5 * (rows[1:, 1:3] + rows[:-1, 1:3])
        step = np.diff(rows[:, 1:3], axis=0)
        n = np.hypot(step[:, 0], step[:, 1])
        ok = (n > 1e-6) & shapely.contains_xy(poly, mid[:, 0], mid[:, 1])
        return mid[ok], step[ok] / n[ok, None]

    mid0, dir0 = pieces(track[track[:, 0] <= t_kill])
    mid1, dir1 = pieces(track[track[:, 0] >= t_restart])
    seg = float(np.median(np.hypot(*np.diff(track[:, 1:3], axis=0).T)))
    if len(mid0) == 0 or len(mid1) == 0:
        return len(mid0) * seg, 0.0
    d, k = cKDTree(mid0).query(mid1)
    along = np.sum(dir1 * dir0[k], axis=1) > np.cos(np.radians(15.0))
    again = (d < 0.25 * sc.vehicle(vid).swath_width_m) & along
    return len(mid0) * seg, float(np.count_nonzero(again)) * seg


def _common(res: dict[str, Any], survivors_only: bool) -> None:
    assert not res["timed_out"]
    assert res["kills"][VICTIM]["at_s"] is not None
    for vid, v in res["vehicles"].items():
        if survivors_only and vid == VICTIM:
            continue
        s = v["summary"]
        assert v["exit_code"] == 0, Path(v["log"]).read_text()[-3000:]
        assert s["done"] and s["reason"] == "done", (vid, s["reason"])
        assert s["service"].get("step_errors", 0) == 0, s["last_error"]
    # every key target measured, each by exactly one vehicle (the killed one's events up to its kill count)
    measured = Counter(e["id"] for e in _kinds(res, "measured_key_target"))
    assert measured == Counter(dict.fromkeys(TARGETS, 1)), measured
    mapped = Counter(e["id"] for e in _kinds(res, "mapped_area"))
    assert all(n == 1 for n in mapped.values()), mapped  # no area closed by two vehicles


def test_a_killed_companions_tasks_are_done_by_the_others(killed: dict[str, Any]) -> None:
    res = killed
    _common(res, survivors_only=True)
    assert res["vehicles"][VICTIM]["exit_code"] == -9
    survivors = [vid for vid in res["vehicles"] if vid != VICTIM]
    kill_t = _kill_t(res)
    # the others found it lost and took over what it had not mapped of A4
    assert {e["vehicle"] for e in _kinds(res, "member_lost", survivors) if e["id"] == VICTIM}, "never lost"
    taken = [e for e in _kinds(res, "area_taken_over", survivors) if e["id"] == "A4"]
    assert taken and all(e["origin"] == VICTIM for e in taken), taken
    assert [e["vehicle"] for e in _kinds(res, "mapped_area") if e["id"] == "A4"] != [VICTIM]
    # the ground: A4 under U4's swath before the kill and the survivors' after it (U4's autopilot, flying
    # on alone, is not counted)
    sc = res["_scenario"]
    a4 = shapely.Polygon(next(a for a in sc.areas if a.id == "A4").polygon_m)
    before = swath(res, VICTIM, "A4", -np.inf, kill_t)
    after = shapely.union_all([swath(res, vid, "A4", kill_t, np.inf) for vid in survivors])
    assert before.area < 0.8 * a4.area  # it was killed with ground left to map
    assert shapely.union(before, after).area >= 0.95 * a4.area, (before.area, after.area, a4.area)


def test_a_restarted_companion_rejoins_without_reflying_mapped_ground(restarted: dict[str, Any]) -> None:
    res = restarted
    _common(res, survivors_only=False)
    kill = res["kills"][VICTIM]
    assert kill["restarted_at_s"] is not None
    evs = res["_events"][VICTIM]
    back = [e for e in evs if e["t"] > kill["at_s"]]
    kinds = [e["kind"] for e in back]
    assert "restored" in kinds, kinds
    # found where its vehicle had flown on to, ahead on its plan, not put back at the plan's start
    found = [e for e in back if e["kind"] == "relocated" and e.get("restored")]
    assert found and found[0]["skipped_m"] > 0, found
    log = Path(res["vehicles"][VICTIM]["log"]).read_text()
    assert "rejoining from its state journal" in log and log.count("armed, airborne, AUTO.MISSION") == 1
    # no mapped ground flown again: where U4 flew over A4 before the kill, it does not fly along that
    # path again after the restart. Re-flying its pre-plan from the start flies all of it again; crossing
    # the area to a target won later, or flying home over it, may run along a stretch of it (seen: 116 m
    # of 326 m, on the way out to a target beyond the area)
    before_m, again_m = _flown_again_m(res, VICTIM, "A4", kill["at_s"], kill["restarted_at_s"])
    assert before_m > 200.0  # it had mapped some of A4 when it was killed
    assert again_m < 0.5 * before_m, (again_m, before_m)
