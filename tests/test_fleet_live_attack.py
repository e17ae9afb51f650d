"""A live, signed fleet under attack: mock autopilots + world (in-process) and two comap-companion processes
over Zenoh and MAVLink/UDP at 40x, while an attacker on the mesh, without a key and with U2's stolen key,
keeps injecting what wrecked an unauthenticated fleet: ``MarketState`` records marking the key targets
``done`` (in another vehicle's name, and claims by a vehicle that does not exist), a ground-station
``return`` command, and detections in the world's name (fake key targets, and towers: one on the way
to the areas, one in area A1).

Every key target is still measured, no vehicle is recalled, nothing fake is flown to, every companion
exits 0 and its summary counts what it refused and why. The same pre-plan flown live without the
attacker is the comparator: each area's ground under the vehicles' swaths is as in that clean run
(within :data:`COVERAGE_TOL`), and each area is mapped by one vehicle, its pre-plan's, in both runs."""

from __future__ import annotations

import math
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
import shapely
from live_fleet import LIVE_TIMEOUT_S, area_coverage, launch, swath, write_plan
from msgspec.structs import replace

from common import keys
from common.messages import (
    ClaimRecord,
    Command,
    MarketState,
    ObstacleReport,
    TaskAnnouncement,
    TaskInfo,
    TaskRecord,
    encode,
)
from mesh.security import Credentials, identity_file_name, seal_envelope
from mesh.zenoh_bus import ZenohBus, ZenohConfig

pytestmark = [pytest.mark.integration, pytest.mark.system, pytest.mark.timeout(LIVE_TIMEOUT_S)]
ROOT = Path(__file__).resolve().parents[1]
FLEET = "demo"
SPEED = 40.0
# an area's coverage may fall short of the clean run's by this much: five clean runs and three attacked
# ones all covered both areas fully (spread 0.0); an accepted forged tower in A1 leaves 0.66-0.88 of it
# covered, an accepted forged ``return`` 0.0 of every area
COVERAGE_TOL = 0.02

SCENARIO = """
version: 1
name: attacked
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
  - {id: K2, position: [650, 950, 0], sensors: [rgb], survey_radius: 100, survey_time: 20}
"""
TARGETS = ("K1", "K2")


def _forgeries(now_s: float, n: int) -> list[tuple[str, Any]]:
    """What the attacker puts on the mesh each round: ``(key, message)``."""
    out: list[tuple[str, Any]] = []
    done = tuple(TaskRecord(t, o, 0, 50 + n, h, -math.inf, "done")
                 for t in TARGETS for o in ("U1", "U2") for h in ("U1", "U2"))
    ghost = tuple(ClaimRecord(t, o, 0, "U9", 0.0, now_s) for t in TARGETS for o in ("U1", "U2"))
    for v in ("U1", "U2"):
        out.append((keys.vehicle_market(FLEET, v), MarketState(v, 10_000 + n, now_s, done, ghost, ())))
    out.append((keys.gcs_command(FLEET), Command("gcs", 10_000 + n, now_s, "return", None)))
    for v in ("U1", "U2"):
        det = keys.vehicle_detections(FLEET, v)
        for i in range(6):
            info = TaskInfo(f"FAKE{i}", (300.0 + 120 * i, 600.0, 0.0), frozenset({"rgb"}), 80.0, 30.0,
                            "world", now_s)
            out.append((det, TaskAnnouncement("world", 10_000 + n, now_s, info)))
        for i, centre in enumerate(((400.0, 550.0, 0.0), (1350.0, 250.0, 0.0))):  # on the way, in A1
            tower = ObstacleReport("world", 10_000 + n, now_s, f"TOWER{i}", centre, 40.0, 300.0, now_s)
            out.append((det, tower))
    return out


class Attacker:
    """An outsider session (no key) plus one holding U2's stolen identity, repeating the forgeries."""

    def __init__(self) -> None:
        self.stop = threading.Event()
        self.rounds = 0
        self.thread: threading.Thread | None = None
        self.bus: ZenohBus | None = None

    def __call__(self, info: dict[str, Any]) -> None:
        self.bus = ZenohBus("X", fleet=info["fleet"], config=ZenohConfig(connect=tuple(info["endpoints"])),
                            subscriptions=(), announce=False, watch_liveliness=False)
        stolen = (Credentials.load(Path(info["keys"]) / identity_file_name("U2")) if info["keys"]
                  else Credentials.generate("U2", info["fleet"]))  # an --insecure fleet: any key will do
        self.thread = threading.Thread(target=self._run, args=(stolen,), daemon=True)
        self.thread.start()

    def _run(self, stolen: Credentials) -> None:
        assert self.bus is not None
        while not self.stop.is_set():
            t = time.time()
            for i, (key, msg) in enumerate(_forgeries(t, self.rounds)):
                data = encode(msg)
                self.bus.put_bytes(key, data)  # no key at all
                # U2's key: on U1's keys, U1's sensor key and gcs/command; and on its own market, marking
                # done in U1's name (what U2 claims of its own work the fleet cannot check: docs/security.md)
                if isinstance(msg, MarketState) and msg.sender == "U2":
                    data = encode(replace(msg, records=tuple(r for r in msg.records if r.holder == "U1")))
                self.bus.put_bytes(key, seal_envelope(stolen, key, int(t * 1e6) + i, data))
            self.rounds += 1
            self.stop.wait(0.25)

    def close(self) -> None:
        self.stop.set()
        if self.thread is not None:
            self.thread.join(timeout=5)
        if self.bus is not None:
            self.bus.close()


@pytest.fixture(scope="module")
def planned(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, ...]:
    """The scenario and its pre-plan, written once: both runs fly the same plan."""
    return write_plan(tmp_path_factory.mktemp("plan"), SCENARIO)


@pytest.fixture(scope="module")
def run(planned: tuple[Any, ...], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    attacker = Attacker()
    try:
        res = launch(*planned, tmp_path_factory.mktemp("attack"), speed_factor=SPEED, fleet=FLEET,
                     attacker=attacker)
    finally:
        attacker.close()
    res["_rounds"] = attacker.rounds
    return res


@pytest.fixture(scope="module")
def clean(planned: tuple[Any, ...], tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The same pre-plan flown the same way, without the attacker."""
    return launch(*planned, tmp_path_factory.mktemp("clean"), speed_factor=SPEED, fleet=FLEET)


def _events(res: dict[str, Any], kind: str) -> list[dict[str, Any]]:
    return [e for v in res["vehicles"].values() for e in (v["summary"] or {}).get("events", [])
            if e["kind"] == kind]


def test_the_fleet_finishes_its_mission_under_attack(run: dict[str, Any]) -> None:
    assert run["secure"] and run["_rounds"] >= 20 and not run["timed_out"]
    for vid, v in run["vehicles"].items():
        s = v["summary"]
        assert v["exit_code"] == 0, Path(v["log"]).read_text()[-3000:]
        assert s["done"] and s["reason"] == "done", vid
        assert not [e for e in s["events"] if e["kind"] == "gcs_command"], vid  # never recalled


def test_every_key_target_is_measured_and_nothing_fake_is_flown(run: dict[str, Any]) -> None:
    measured = sorted(e["id"] for e in _events(run, "measured_key_target"))
    assert measured == list(TARGETS)
    every = {e.get("id") for v in run["vehicles"].values() for e in v["summary"]["events"]}
    assert not {i for i in every if isinstance(i, str) and i.startswith(("FAKE", "TOWER"))}
    for v in run["vehicles"].values():
        assert not [t for t in v["summary"]["point_tasks"] if t.startswith("FAKE")]


def test_each_companion_counts_what_it_refused(run: dict[str, Any]) -> None:
    for vid, v in run["vehicles"].items():
        sec = v["summary"]["security"]
        assert sec["accepted"] > 0
        assert sec["rejected_unsigned"] >= run["_rounds"], vid  # the outsider's copies on its keys
        assert sec["rejected_unauthorised"] > 0, vid  # U2's key on gcs/command and U1's sensor key
    # U1 is sent U2's-key MarketStates marking its own chains done: refused by the market
    assert v["summary"]["refused_by_market"] or run["vehicles"]["U1"]["summary"]["refused_by_market"]
    assert run["vehicles"]["U1"]["summary"]["refused_by_market"].get("not_the_writer", 0) > 0


def _mappers(res: dict[str, Any]) -> dict[str, list[str]]:
    """Per area, the vehicles with at least half of it under their own swath (its mappers)."""
    sc = res["_scenario"]
    return {a.id: sorted(vid for vid in res["tracks"]
                         if swath(res, vid, a.id).area >= 0.5 * shapely.Polygon(a.polygon_m).area)
            for a in sc.areas}


def test_each_area_is_covered_as_in_a_clean_run(run: dict[str, Any], clean: dict[str, Any]) -> None:
    assert not clean["timed_out"] and not run["timed_out"]
    for v in clean["vehicles"].values():  # the comparator is itself a clean finish
        assert v["exit_code"] == 0 and v["summary"]["reason"] == "done", Path(v["log"]).read_text()[-3000:]
    assert sorted(e["id"] for e in _events(clean, "measured_key_target")) == list(TARGETS)
    attacked, ref = area_coverage(run), area_coverage(clean)
    assert all(attacked[a] >= ref[a] - COVERAGE_TOL for a in ref), (attacked, ref)
    # each area mapped by one vehicle, its pre-plan's, in both runs; none closed twice. (A pre-planned
    # area flown by its own vehicle logs no ``mapped_area``: that event closes an area task held through
    # the market, a take-over or a trade, so the mappers are read from the tracks.)
    plan = run["_plan"]
    owners = {a.id: sorted(vid for vid, vp in plan.vehicles.items() if a.id in {ln.task for ln in vp.lines})
              for a in run["_scenario"].areas}
    assert all(len(o) == 1 for o in owners.values()), owners
    assert _mappers(clean) == owners and _mappers(run) == owners, (_mappers(clean), _mappers(run), owners)
    for res in (clean, run):
        closed = Counter(e["id"] for e in _events(res, "mapped_area"))
        assert all(n == 1 for n in closed.values()), closed
