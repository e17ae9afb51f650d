"""Losing a member: a vehicle lost (comap-sim --fail), a companion restarted from its state journal
(--restart), the mesh split (--partition). What a user sees in the run report: the lost vehicle's
unfinished tasks done by the others (the ledger shows the hand-over), a restarted companion going on
from where its vehicle is, no task done twice."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from common.plan import Plan
from common.scenario import builtin_scenario
from common.types import Scenario
from companion.agent import Agent
from companion.auction import Auction
from companion.fleet import Peer
from experiments import sim_cli
from experiments.runs import preplan
from experiments.sim_safety import factory_for
from sitl_mock.faults import Faults, parse_fail, parse_partition, parse_restart
from sitl_mock.fleetsim import FleetSim
from sitl_mock.report import build_report

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_fleetsim_system import _small  # noqa: E402

# ---- the options ----------------------------------------------------------------------------------


@pytest.mark.parametrize(("parse", "text", "option"), [
    (parse_fail, "U2", "--fail"), (parse_fail, "U2@soon", "--fail"), (parse_fail, "@600", "--fail"),
    (parse_fail, "U2@-5", "--fail"), (parse_fail, "U2@nan", "--fail"),
    (parse_restart, "U2@600", "--restart"), (parse_restart, "U2@600+0", "--restart"),
    (parse_partition, "300:900", "--partition"), (parse_partition, "900:300:U1/U2", "--partition"),
    (parse_partition, "300:900:U1,U2", "--partition"), (parse_partition, "300:900:U1/U1", "--partition"),
])
def test_a_bad_fault_is_refused_naming_its_option(parse: Any, text: str, option: str) -> None:
    with pytest.raises(ValueError, match=f"^{option}: "):
        parse(text)


def test_comap_sim_run_exits_2_naming_the_option(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        sim_cli.main(["run", "paper-4x12", "--restart", "U2@600"])
    assert exc.value.code == 2 and "--restart" in capsys.readouterr().err
    assert sim_cli.main(["run", "paper-4x12", "--fail", "U9@600"]) == 2
    assert "--fail: unknown vehicle 'U9'" in capsys.readouterr().err
    assert Faults.parse(partition=["300:900:U1,U2/U3,U4"]).cut(450.0).cuts("U1", "U3")  # type: ignore[union-attr]


# ---- the market ------------------------------------------------------------------------------------


def _exchange(auctions: dict[str, Auction], now: float, cut: frozenset[str] = frozenset()) -> None:
    """One tick of every auction; every message reaches every auction not in ``cut`` (nor from it)."""
    out = {vid: a.tick(now) for vid, a in auctions.items()}
    for vid, msgs in out.items():
        for msg in msgs:
            for rid, a in auctions.items():
                if rid != vid and vid not in cut and rid not in cut:
                    a.on_message(msg, now)


def test_a_lost_holders_task_goes_to_one_survivor_and_the_market_goes_on_when_it_is_back() -> None:
    from common.messages import TaskInfo

    task = TaskInfo("K1", (0.0, 0.0, 0.0), frozenset(), 50.0, 30.0, "U1", 0.0)
    bids = {"U1": 100.0, "U2": 200.0, "U3": 150.0}
    auctions = {v: Auction(v, lambda t, v=v: bids[v]) for v in bids}  # type: ignore[misc]
    auctions["U1"].on_discover(task, 0.0)

    def holders(among: tuple[str, ...] = ("U1", "U2", "U3")) -> list[str]:
        return [v for v in among if "K1" in auctions[v].held_tasks()]

    for k in range(3):
        _exchange(auctions, float(k))
    assert holders() == ["U1"]
    # U1 falls silent; U2 and U3 find it lost and both write the chain's next epoch: one holder remains,
    # the better bidder of the two (the tie of the takeovers went to U2, the market moved it to U3)
    for v in ("U2", "U3"):
        auctions[v].set_lost({"U1"})
    auctions["U1"].set_lost({"U2", "U3"})  # ... and, apart, U1 loses them
    for k in range(3, 10):
        _exchange(auctions, float(k), cut=frozenset({"U1"}))
        assert len(holders(("U2", "U3"))) <= 1
    assert holders(("U2", "U3")) == ["U3"]
    assert auctions["U2"].stats.lost_takeovers + auctions["U3"].stats.lost_takeovers == 2
    # U1 is heard again: it accepts the takeover (no two holders), then the market goes on as ever
    for v in ("U2", "U3"):
        auctions[v].set_lost(())
    for k in range(10, 15):
        _exchange(auctions, float(k))
        assert len(holders()) == 1
    assert holders() == ["U1"] and auctions["U1"].record("K1").epoch >= 3  # type: ignore[union-attr]


def test_the_state_journal_round_trips_through_json() -> None:
    sc = builtin_scenario()
    plan, _ = preplan(sc, generations=5)
    sim = FleetSim(sc, plan, agent_factory=factory_for(sc, correction=False))
    while sim.t_s < 400.0:
        sim.step()
    i = sim.ids.index("U2")
    old = sim.agents[i]
    assert isinstance(old, Agent)
    journal = json.loads(json.dumps(old.journal(sim.t_s)))
    new = Agent.from_journal(sc.vehicle("U2"), plan.vehicles["U2"], journal, fleet="sim", params=old.params)
    new.know_fleet(Peer(v, plan.vehicles.get(v.id)) for v in sc.vehicles)
    assert len(new.plan.lines) == len(old.plan.lines) and new.plan.point_tasks == old.plan.point_tasks
    assert new.progress == old.progress and new.completed == old.completed
    assert new.auction.held_tasks() == old.auction.held_tasks()
    assert new.revision == old.revision + 1 and new.flown_s == pytest.approx(old.flown_s, abs=1.0)
    with pytest.raises(ValueError, match="U1"):
        Agent.from_journal(sc.vehicle("U1"), plan.vehicles["U1"], journal)


# ---- whole runs --------------------------------------------------------------------------------------



def _run(sc: Scenario, plan: Plan, faults: Faults, seed: int | None = None) -> dict[str, Any]:
    return build_report(FleetSim(sc, plan, seed=seed, agent_factory=factory_for(sc, correction=False),
                                 faults=faults).run())


@pytest.fixture(scope="module")
def builtin() -> tuple[Scenario, Plan, dict[str, Any]]:
    sc = builtin_scenario()
    plan, _ = preplan(sc, generations=20)
    return sc, plan, _run(sc, plan, Faults())


def _check_lost(sc: Scenario, rep: dict[str, Any], victim: str, at_s: float) -> None:
    """Everything the survivors can do is done, once; the ledger shows who took what over."""
    assert rep["conflicts"] == 0
    tasks = rep["ledger"]["tasks"]
    dropped = {k: v for k, v in tasks.items() if v["state"] == "dropped"}
    assert rep["ledger"]["counts"]["dropped"] == 0, dropped
    survivors = [v for v in sc.vehicles if v.id != victim]
    for area in sc.areas:
        t = tasks[area.id]
        if any(area.mappable_by(v) for v in survivors):
            assert t["state"] == "mapped", (area.id, t)
            assert rep["areas"][area.id]["coverage"] >= 0.95, (area.id, t)
        else:
            assert (t["state"], t["reason"]) in (("mapped", None), ("abandoned", "vehicle_lost")), area.id
    for kt in sc.key_targets:
        t, entry = tasks[kt.id], rep["key_targets"][kt.id]
        able = [v for v in survivors if kt.sensors & v.sensors]
        if entry["measured_by"] is None and able:
            # only the lost vehicle ever knew of it (it found it and was lost before anyone heard)
            assert t["state"] in ("unfound", "unmeasurable"), (kt.id, t)
            assert entry.get("found_by") in (None, victim), (kt.id, t)
    handed = [o for t in tasks.values() for o in t["owners"] if o["vehicle"] != victim and o["from_s"] > at_s]
    assert handed, "the ledger shows no task taken over"


@pytest.mark.system
def test_a_vehicle_lost_a_third_in_leaves_nothing_the_others_can_do_undone(
    builtin: tuple[Scenario, Plan, dict[str, Any]],
) -> None:
    sc, plan, clean = builtin
    rep = _run(sc, plan, Faults.parse(fail=["U2@600"]))
    _check_lost(sc, rep, "U2", 600.0)
    assert rep["unmeasured_key_targets"] == 0 and rep["faults"]["fail"] == [{"vehicle": "U2", "at_s": 600.0}]
    # its area in progress was finished by another vehicle from where it stopped: mapped by two, once each
    a10 = rep["areas"]["A10"]
    # (>= 0.985: the swath's flat ends where one stopped and the other went on leave a sliver)
    assert len(a10["mapped_by"]) == 2 and a10["overlap"] < 0.2 and a10["coverage"] >= 0.985
    assert [o["vehicle"] for o in rep["ledger"]["tasks"]["A10"]["owners"]][0] == "U2"
    assert rep["ledger"]["tasks"]["A9"]["reason"] == "vehicle_lost"  # only U2 carries multispectral


@pytest.mark.system
def test_a_restarted_companion_goes_on_from_its_journal_without_reflying(
    builtin: tuple[Scenario, Plan, dict[str, Any]],
) -> None:
    sc, plan, clean = builtin
    rep = _run(sc, plan, Faults.parse(restart=["U2@600+60"]))
    assert rep["conflicts"] == 0 and rep["ledger"]["counts"] == clean["ledger"]["counts"]
    kinds = [e["kind"] for e in rep["events"] if e["vehicle"] == "U2" and e["t"] >= 660.0]
    assert "restored" in kinds and "relocated" in kinds
    # no mapped ground flown again: the same flight as without the restart, within 1 %
    flown = rep["vehicles"]["U2"]["distance_m"]
    assert flown == pytest.approx(clean["vehicles"]["U2"]["distance_m"], rel=0.01)
    assert rep["makespan_s"] <= clean["makespan_s"] * 1.01


@pytest.mark.system
def test_a_short_split_of_the_mesh_does_no_task_twice(builtin: tuple[Scenario, Plan, dict[str, Any]]) -> None:
    sc, plan, clean = builtin
    rep = _run(sc, plan, Faults.parse(partition=["300:350:U1,U2/U3,U4"]))
    assert rep["messages"]["dropped_partition"] > 0
    assert rep["conflicts"] == 0 and rep["ledger"]["counts"] == clean["ledger"]["counts"]
    assert rep["makespan_s"] <= clean["makespan_s"] * 1.01
    # a vehicle thought lost and heard again gets back the areas taken from it and not started
    taken = {e["id"] for e in rep["events"] if e["kind"] == "area_taken_over"}
    back = {e["id"] for e in rep["events"] if e["kind"] == "given_back"}
    assert taken <= back | {a for a, v in rep["areas"].items() if len(v["mapped_by"]) <= 1}


@pytest.mark.system
def test_a_split_longer_than_lost_after_s_leaves_no_task_twice_or_unowned(
    builtin: tuple[Scenario, Plan, dict[str, Any]],
) -> None:
    # 120 s apart: U1 finds U3 lost (it had not heard U3 for 50 s when the split began, so it is not
    # seen as a split) and takes its areas over; when the mesh heals they go back, or, for one U3's
    # plan says it mapped meanwhile (A4), are closed as mapped by U3
    sc, plan, clean = builtin
    rep = _run(sc, plan, Faults.parse(partition=["300:420:U1,U2/U3,U4"]))
    lost = {(e["vehicle"], e["id"]) for e in rep["events"] if e["kind"] == "member_lost"}
    assert ("U1", "U3") in lost
    # whoever holds a take-over when U3 is heard again (U1, or a vehicle that won it from U1) gives it
    # back or closes it as mapped by U3
    evs = rep["events"]
    taken = {e["id"] for e in evs if e["vehicle"] == "U1" and e["kind"] == "area_taken_over"}
    assert taken and taken <= ({e["id"] for e in evs if e["kind"] == "given_back"}
                               | {e["id"] for e in evs if e["kind"] == "mapped_area" and e.get("by") == "U3"})
    assert all(rep["areas"][a]["mapped_by"] == ["U3"] for a in taken)
    assert rep["conflicts"] == 0 and rep["unmeasured_key_targets"] == 0
    assert rep["ledger"]["counts"] == clean["ledger"]["counts"]
    assert min(a["coverage"] for a in rep["areas"].values()) >= clean["coverage_min"] - 0.005
    for tid, t in rep["ledger"]["tasks"].items():  # every task ends with one owner, none dropped
        assert t["state"] in ("mapped", "measured", "abandoned", "unmeasurable"), (tid, t)


@pytest.mark.system
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_small_random_fleets_survive_losing_or_restarting_their_longest_flyer(seed: int) -> None:
    sc, plan = _small(seed)
    victim = max(plan.vehicles, key=lambda v: plan.vehicles[v].flight_time_s)
    at = round(plan.makespan_s / 3)
    _check_lost(sc, _run(sc, plan, Faults.parse(fail=[f"{victim}@{at}"]), seed), victim, at)
    rep = _run(sc, plan, Faults.parse(restart=[f"{victim}@{at}+60"]), seed)
    assert rep["conflicts"] == 0 and rep["ledger"]["counts"]["dropped"] == 0
    assert rep["unmeasured_key_targets"] == 0
    assert min(a["coverage"] for a in rep["areas"].values()) >= 0.95
    assert np.isfinite(rep["makespan_s"])


@pytest.mark.system
def test_two_members_lost_at_once_leave_nothing_a_survivor_can_map_undone(
    builtin: tuple[Scenario, Plan, dict[str, Any]],
) -> None:
    # U2 fails at 600 s and U3, which took over what U2 left, at 700 s, out of every survivor's radio
    # reach: its last plan brings it within reach of U4 (home) before anyone flies its areas, and the
    # survivors, landed by then, are sent out again for them
    sc, plan, _ = builtin
    rep = _run(sc, plan, Faults.parse(fail=["U2@600", "U3@700"]))
    lost = {(e["vehicle"], e["id"]) for e in rep["events"] if e["kind"] == "member_lost"}
    assert {v for v, who in lost if who == "U3"} & {"U1", "U4"}, lost
    survivors = [v for v in sc.vehicles if v.id in ("U1", "U4")]
    tasks = rep["ledger"]["tasks"]
    for area in sc.areas:
        t = tasks[area.id]
        # the last owner that held it for a while (one that won it and released it in the same step,
        # unable to lay it, never flew it)
        taker = [o for o in t["owners"] if o["to_s"] is None or o["to_s"] > o["from_s"]][-1]
        if taker["vehicle"] in ("U2", "U3") and taker["from_s"] > 0.0:
            continue  # taken over by U3 and entered before it failed: not taken again (docs/agent.md)
        if any(area.mappable_by(v) for v in survivors):
            assert t["state"] == "mapped", (area.id, t)
        else:
            assert t["reason"] == "vehicle_lost", (area.id, t)
    assert {a for a, t in tasks.items() if t["state"] == "mapped"} >= {"A1", "A2", "A6"}  # U3's, left
    relaunched = {e["id"] for e in rep["events"]
                  if e["kind"] == "relaunched" and e.get("task_kind") == "area"}
    assert relaunched and rep["unmeasured_key_targets"] == 0 and rep["ledger"]["counts"]["dropped"] == 0


@pytest.mark.system
def test_a_long_split_maps_no_area_twice(builtin: tuple[Scenario, Plan, dict[str, Any]]) -> None:
    # 300 s apart (5 x lost_after_s): each side takes over the other's areas; once the mesh heals, a
    # later sign of life voids each verdict and every area not entered goes back to its own vehicle
    sc, plan, clean = builtin
    rep = _run(sc, plan, Faults.parse(partition=["300:600:U1,U2/U3,U4"]))
    assert {e["kind"] for e in rep["events"]} >= {"area_taken_over", "given_back", "member_rejoined"}
    twice = {a: v["overlap"] for a, v in rep["areas"].items() if v.get("overlap", 0.0) >= 0.05}
    assert twice == {} and rep["conflicts"] == 0 and rep["unmeasured_key_targets"] == 0
    assert rep["ledger"]["counts"] == clean["ledger"]["counts"]
    assert min(a["coverage"] for a in rep["areas"].values()) >= clean["coverage_min"] - 0.005


@pytest.fixture(scope="module")
def builtin_full() -> tuple[Scenario, Plan]:
    sc = builtin_scenario()
    plan, _ = preplan(sc)  # the plan `comap-sim run` flies (its two takers of U4's areas traded them)
    return sc, plan


@pytest.mark.system
@pytest.mark.parametrize("split", ["300:420:U1,U3/U2,U4", "300:420:U4/U1,U2,U3", "200:400:U1,U2/U3,U4"])
def test_two_takers_of_a_members_areas_settle_them_during_a_split(
    builtin_full: tuple[Scenario, Plan], split: str,
) -> None:
    # two survivors on one side both find a member of the other lost (U1 and U3 find U4; U1 and U2 find
    # U3); one takes its areas over, the other beats it on each area alone but not on all of them. Each
    # area changes hands a few times at most (they had traded every 5 s, 25 times), and every area is
    # mapped once
    sc, plan = builtin_full
    rep = build_report(FleetSim(sc, plan, agent_factory=factory_for(sc),
                                faults=Faults.parse(partition=[split])).run())
    assert any(e["kind"] == "area_taken_over" for e in rep["events"])
    won: dict[str, int] = {}
    for e in rep["events"]:
        if e["kind"] == "won" and e["id"] in rep["areas"]:
            won[e["id"]] = won.get(e["id"], 0) + 1
    assert won and max(won.values()) <= 3, won
    assert rep["conflicts"] == 0 and rep["unmeasured_key_targets"] == 0
    assert rep["ledger"]["counts"]["mapped"] == len(sc.areas) and rep["ledger"]["counts"]["dropped"] == 0
    twice = {a: v["overlap"] for a, v in rep["areas"].items() if v.get("overlap", 0.0) >= 0.05}
    assert twice == {}
