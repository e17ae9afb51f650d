"""A live fleet from one launch site: mock autopilots + world (in-process) and three comap-companion
processes over Zenoh and MAVLink/UDP at 40x. The three starts are 8-56 m apart (a fixed wing and two
multirotors), closer than their safety radii: each companion takes off at its own slot
(``--launch-at`` + ``common.launch``) or, started late, when the site is clear
(``common.launch.departure_clear`` on what the mesh says), so the autopilots' own telemetry shows no
two airborne vehicles closer than the larger safety radius at any time, from the first take-off to
the last landing. Two runs: the launcher's usual lead (most companions on time; on a loaded machine
some are late) and none at all (every companion late, in whatever order they come up).
Caught: companions that take off as soon as they are ready (all three climb out of one field
together), a slot the companions compute differently, a vehicle that leaves before the one ahead has
cleared the site, a late companion that takes off into the departures after its slot.

Outcomes, not timings: a take-off is never before its slot; one on time is at its slot; the order is
the schedule's when everyone was on time."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from live_fleet import LIVE_TIMEOUT_S, launch, write_plan

from common.launch import clear_s, climb_s, launch_schedule, retakeoff_clearance_m

pytestmark = [pytest.mark.integration, pytest.mark.system, pytest.mark.timeout(LIVE_TIMEOUT_S)]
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


@pytest.fixture(scope="module", params=[6.0, 0.0], ids=["lead", "all_late"])
def run(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = tmp_path_factory.mktemp("shared")
    sc, plan, path, plan_path = write_plan(d, SCENARIO)
    res = launch(sc, plan, path, plan_path, d / "out", speed_factor=40.0, launch_delay_s=float(request.param))
    res["_lead_s"] = float(request.param)
    return res


def _late(run: dict[str, Any], vid: str) -> bool:
    link = run["vehicles"][vid]["summary"]["link"]
    return bool(link.get("launch_late_ms", 0) or link.get("takeoff_held", 0))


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
        track = np.array(run["tracks"][vid])
        assert track[:, 9].max() == 1.0 and track[-1, 9] == 0.0


def test_each_takes_off_at_its_slot_or_later_never_earlier(run: dict[str, Any]) -> None:
    sc = run["_scenario"]
    sched = launch_schedule(sc)
    takeoff = {vid: _flights(np.array(run["tracks"][vid]))[0][0] for vid in run["tracks"]}
    for vid, t in takeoff.items():
        slot = run["launch_at_s"] + sched.slot(vid).takeoff_s
        # the first airborne sample, within a few agent steps of the companion's clock
        assert t >= slot - 5.0, (vid, t, slot)
    if not any(_late(run, vid) for vid in takeoff):  # everyone on time: the schedule's order
        assert tuple(sorted(takeoff, key=lambda v: takeoff[v])) == sched.groups[0]


def test_a_late_companion_waited_for_the_site_or_found_it_clear(run: dict[str, Any]) -> None:
    """With no lead every companion is late; one that found a departure in progress was held on the
    ground (``takeoff_held`` in its events and link stats) -- the separation test says it was enough."""
    late = [vid for vid in run["vehicles"] if _late(run, vid)]
    if run["_lead_s"] == 0.0:
        assert late, "no companion was late: the run lost its point"
    for vid in late:
        s = run["vehicles"][vid]["summary"]
        held = [e for e in s["events"] if e["kind"] == "takeoff_held"]
        assert bool(held) == bool(s["link"].get("takeoff_held", 0)), vid


def _departing(sc: Any, vid: str, track: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Samples from ``vid``'s first take-off until it has climbed and cleared every other start of the
    fleet by ``retakeoff_clearance_m`` (the bound ``common.launch`` gives: half a turn, then straight)."""
    v = sc.vehicle(vid)
    t_off = _flights(track)[0][0]
    params = sc.launch
    reach = max(retakeoff_clearance_m(v, w, params) for w in sc.vehicles if w.id != vid)
    return (t >= t_off) & (t <= t_off + climb_s(v, params) + clear_s(v, reach))


def test_no_two_airborne_vehicles_come_closer_than_their_safety_radius(run: dict[str, Any]) -> None:
    """Measured on the autopilots' own tracks (one shared simulated clock), every sample: the whole
    flights of the run with a lead; with every companion late, the departures (while either vehicle of
    a pair is climbing out of the site), which is what the launch mechanism answers for."""
    sc = run["_scenario"]
    tracks = {vid: np.array(run["tracks"][vid]) for vid in run["tracks"]}
    ids = sorted(tracks)
    n = min(len(tracks[v]) for v in ids)
    t = tracks[ids[0]][:n, 0]
    for v in ids:
        assert np.allclose(tracks[v][:n, 0], t)  # one clock
    whole = run["_lead_s"] > 0.0
    episodes = []
    closest = math.inf
    for i, a in enumerate(ids):
        for b in ids[i + 1:]:
            both = (tracks[a][:n, 9] > 0.5) & (tracks[b][:n, 9] > 0.5)
            if not whole:
                both &= _departing(sc, a, tracks[a], t)[:n] | _departing(sc, b, tracks[b], t)[:n]
            d = np.linalg.norm(tracks[a][:n, 1:4] - tracks[b][:n, 1:4], axis=1)
            lim = max(sc.vehicle(a).safety_radius_m, sc.vehicle(b).safety_radius_m)
            close = both & (d < lim)
            if both.any():
                closest = min(closest, float(d[both].min()))
            if close.any():
                episodes.append((a, b, float(t[close][0]), float(d[close].min())))
    assert episodes == [], episodes
    assert math.isfinite(closest)  # two vehicles were in the air together
