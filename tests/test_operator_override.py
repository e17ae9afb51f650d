"""The operator in command: a flight mode the companion did not set pauses it (no more paths, uploads,
setpoints or mode changes), its key targets go back to the market when the vehicle is recalled, and
only a ground-station ``resume`` hands the vehicle back. Relaunch of a landed vehicle is opt-in."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from test_agent import D1, Follower, World, east_vehicle
from test_agent_market import THERMAL_D1, Relauncher, relaunch_world

from common.agent_io import FollowPath, Hold, ReturnHome, Setpoint
from common.lines import Line
from common.mavproto import MavCmd, MissionState, Msg, px4_mode
from common.messages import Command as GcsCommand
from common.messages import VehicleState, decode, encode
from common.plan import build_vehicle_plan
from common.scenario import resolve_scenario
from companion.agent import Agent, AgentParams
from companion.autopilot_link import MavlinkAutopilotLink
from companion.service import CompanionService, ServiceConfig

SC = resolve_scenario("builtin:paper-4x12")
U1 = SC.vehicles[0]


class FakeUdp:
    """An autopilot link that hands the companion scripted telemetry and keeps what it sends."""

    system_id = 1

    def __init__(self) -> None:
        self.inbox: list[Msg] = []
        self.sent: list[Msg] = []

    def receive(self, wait_s: float) -> list[Msg]:
        out, self.inbox = self.inbox, []
        return out

    def send(self, msg: Msg) -> None:
        self.sent.append(msg)

    def close(self) -> None:
        pass

    def names(self) -> list[str]:
        return [m.name for m in self.sent if m.name != "HEARTBEAT"]

    def mode_commands(self) -> list[tuple[float, float]]:
        return [(float(m["param2"]), float(m["param3"])) for m in self.sent
                if m.name == "COMMAND_LONG" and int(m["command"]) == MavCmd.DO_SET_MODE]


def heartbeat(mode: str) -> Msg:
    main, sub = px4_mode(mode)
    custom = (main << 16) | (sub << 24)
    return Msg("HEARTBEAT", {"type": 1, "autopilot": 12, "base_mode": 129, "custom_mode": custom,
                             "system_status": 4, "mavlink_version": 3}, src_system=1, src_component=1)


def in_air(airborne: bool = True) -> Msg:
    return Msg("EXTENDED_SYS_STATE", {"vtol_state": 0, "landed_state": 2 if airborne else 1},
               src_system=1, src_component=1)


def mission_current(state: MissionState) -> Msg:
    return Msg("MISSION_CURRENT", {"seq": 3, "total": 5, "mission_state": int(state)}, src_system=1,
               src_component=1)


def position() -> Msg:
    lat, lon, alt = SC.origin.lat_deg, SC.origin.lon_deg, SC.origin.alt_m
    return Msg("GLOBAL_POSITION_INT", {"time_boot_ms": 0, "lat": round(lat * 1e7), "lon": round(lon * 1e7),
                                       "alt": round((alt + 120.0) * 1e3), "relative_alt": 120_000,
                                       "vx": 0, "vy": 0, "vz": 0, "hdg": 0}, src_system=1, src_component=1)


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        self.t += 0.005  # every read moves on: the link's exchange budget runs out
        return self.t


def flying_link(grace_s: float = 2.5) -> tuple[MavlinkAutopilotLink, FakeUdp, Clock]:
    udp = FakeUdp()
    link = MavlinkAutopilotLink(udp, U1, SC.origin, target_system=1, override_grace_s=grace_s)  # type: ignore[arg-type]
    clock = Clock()
    link._wall = clock  # type: ignore[method-assign]
    see(link, udp, clock, heartbeat("AUTO.MISSION"), in_air(), position())
    return link, udp, clock


def see(link: MavlinkAutopilotLink, udp: FakeUdp, clock: Clock, *msgs: Msg, dt_s: float = 0.1) -> None:
    clock.t += dt_s
    udp.inbox.extend(msgs)
    link.poll(0.0)


def line() -> Line:
    return Line("navigation", None, (0.0, 0.0, 120.0), (400.0, 0.0, 120.0), 0.0, 0.0, None, 0.0)


def test_a_mode_the_companion_commanded_and_then_saw_is_not_an_override() -> None:
    link, udp, clock = flying_link()
    link.apply([Hold("obstacles leave no gap")])
    see(link, udp, clock)
    assert link.telemetry.flight_mode == "AUTO.MISSION"
    assert udp.mode_commands() == [(4.0, 3.0)]  # AUTO.LOITER asked for
    for _ in range(5):
        see(link, udp, clock, heartbeat("AUTO.LOITER"), dt_s=1.0)
    link.apply([ReturnHome()])
    for mode in ("AUTO.RTL", "AUTO.RTL", "AUTO.LAND", "AUTO.LAND", "AUTO.LAND"):  # RTL lands by itself
        see(link, udp, clock, heartbeat(mode), dt_s=1.0)
    assert not link.paused and link.pop_override() is None


def test_the_autopilot_returning_at_the_end_of_its_mission_is_not_an_override() -> None:
    link, udp, clock = flying_link()
    see(link, udp, clock, heartbeat("AUTO.RTL"))  # the heartbeat comes before MISSION_CURRENT says so
    see(link, udp, clock, mission_current(MissionState.COMPLETE), heartbeat("AUTO.RTL"), dt_s=1.0)
    for _ in range(5):
        see(link, udp, clock, heartbeat("AUTO.RTL"), dt_s=1.0)
    assert not link.paused


def test_an_operator_rtl_pauses_the_link_and_nothing_more_is_sent() -> None:
    link, udp, clock = flying_link()
    see(link, udp, clock, heartbeat("AUTO.RTL"), dt_s=1.0)
    assert not link.paused  # judged after the grace: not a glimpse of a mode
    for _ in range(3):
        see(link, udp, clock, heartbeat("AUTO.RTL"), dt_s=1.0)
    assert link.paused
    assert link.pop_override() == "AUTO.RTL" and link.pop_override() is None  # told once
    before = len(udp.names())
    link.apply([FollowPath((line(),), 3), Setpoint((10.0, 10.0, 120.0)), Hold(), ReturnHome()])
    for _ in range(20):
        see(link, udp, clock, heartbeat("AUTO.RTL"), dt_s=0.5)
    assert udp.names()[before:] == []  # no upload, no setpoint, no mode change
    assert link.stats["paused_dropped"] == 4
    link.resume()
    link.apply([FollowPath((line(),), 4)])
    see(link, udp, clock, heartbeat("AUTO.RTL"))
    assert "MISSION_COUNT" in udp.names()[before:]  # the path goes up again


def test_a_brief_mode_change_that_the_mission_explains_is_forgiven_but_a_hold_is_not() -> None:
    link, udp, clock = flying_link()
    see(link, udp, clock, heartbeat("AUTO.LOITER"))
    see(link, udp, clock, heartbeat("AUTO.MISSION"), dt_s=1.0)  # back to the mission: nothing happened
    for _ in range(4):
        see(link, udp, clock, heartbeat("AUTO.MISSION"), dt_s=1.0)
    assert not link.paused
    for _ in range(4):
        see(link, udp, clock, heartbeat("POSCTL"), dt_s=1.0)  # the pilot takes the sticks
    assert link.paused and link.pop_override() == "POSCTL"


def test_mode_changes_on_the_ground_are_not_overrides() -> None:
    link, udp, clock = flying_link()
    for mode in ("AUTO.LOITER", "AUTO.TAKEOFF", "MANUAL"):
        for _ in range(4):
            see(link, udp, clock, heartbeat(mode), in_air(False), dt_s=1.0)
    assert not link.paused


# ------------------------------------------------------------------ the agent


def _first_state(outbox: Sequence[Any]) -> VehicleState | None:
    return next((m for m in outbox if isinstance(m, VehicleState)), None)


def test_operator_rtl_releases_held_targets_to_another_vehicle_and_resume_hands_back() -> None:
    world, a1, a2 = relaunch_world("marginal", [THERMAL_D1])
    world.followers = {a.id: Relauncher(a.vehicle) for a in world.agents}
    while not a2.auction.held_tasks() and world.t < 900.0:
        world.step()
    assert a2.auction.held_tasks() == ["D1"]
    a2.pop_events()
    a2.operator_override(world.t, "AUTO.RTL")
    assert a2.paused == "AUTO.RTL"
    assert [(e["kind"], e["id"], e["data"]) for e in _events(a2, "operator_override", "released")] == [
        ("operator_override", "U2", {"mode": "AUTO.RTL"}), ("released", "D1", {"reason": "recalled"})]
    assert a2.auction.price("D1") == math.inf and not a2.valuation(a2.auction.task("D1")).able  # type: ignore[arg-type]
    cmds, out = a2.step(world.t + 1.0, world.observe(a2), [])
    assert cmds == []
    st = _first_state(out)
    assert st is not None and st.paused is True
    assert decode(encode(st)) == st  # the paused flag travels
    # resume: the agent commands again and says it is no longer paused
    a2.step(world.t + 2.0, world.observe(a2), [GcsCommand("gcs", 1, world.t, "resume", "U1")])
    assert a2.paused == "AUTO.RTL"  # a resume for another vehicle
    a2.step(world.t + 2.5, world.observe(a2), [GcsCommand("gcs", 2, world.t, "resume", None)])
    assert a2.paused == "AUTO.RTL"  # nor a fleet-wide one: the operator hands back one vehicle at a time
    cmds, _ = a2.step(world.t + 3.0, world.observe(a2), [GcsCommand("gcs", 3, world.t, "resume", "U2")])
    assert a2.paused is None
    assert "operator_resume" in [e.kind for e in a2.pop_events()]


def _events(agent: Agent, *kinds: str) -> list[dict[str, Any]]:
    return [{"kind": e.kind, "id": e.id, "data": e.data} for e in agent.pop_events() if e.kind in kinds]


def test_a_paused_vehicle_flies_nothing_and_its_targets_go_to_an_able_vehicle() -> None:
    # U1 and U2 can both measure the (rgb) key target; U1 is recalled by the operator once it holds it
    v1, p1 = east_vehicle("U1")
    v2, p2 = east_vehicle("U2", start=(0.0, -300.0, 100.0))
    a1, a2 = Agent(v1, p1), Agent(v2, p2)
    world = World([a1, a2], key_targets=[D1])
    world.followers = {a.id: Follower(a.vehicle) for a in world.agents}
    while not (a1.auction.held_tasks() or a2.auction.held_tasks()) and world.t < 1500.0:
        world.step()
    holder = a1 if a1.auction.held_tasks() else a2
    assert holder.auction.held_tasks() == [D1.id]
    other = a2 if holder is a1 else a1
    holder.operator_override(world.t, "AUTO.LAND")
    sent: list[Any] = []
    orig = world.followers[holder.id].command
    world.followers[holder.id].command = lambda cmds: (sent.extend(cmds), orig(cmds))  # type: ignore[method-assign]
    world.run(world.t + 1500.0)
    assert sent == []  # no path, setpoint, hold or return while the operator is in command
    assert other.completed == frozenset({D1.id}) and holder.completed == frozenset()


def test_without_allow_relaunch_a_landed_vehicle_does_not_bid_and_releases_what_it_holds() -> None:
    world, a1, a2 = relaunch_world("marginal", [THERMAL_D1])
    a2.params = AgentParams(valuation="marginal", allow_relaunch=False)
    world.run(900.0)
    kinds = world.kinds("U2", "D1")
    assert "relaunched" not in kinds and "inserted" not in kinds
    assert world.followers["U2"].landed
    assert not a2.valuation(a2.auction.task("D1")).able  # type: ignore[arg-type]


# ------------------------------------------------------------------ the service glue


class _Bus:
    def __init__(self, items: list[tuple[str, Any]] | None = None) -> None:
        self.items = items or []
        self.published: list[tuple[str, Any]] = []

    def publish(self, key: str, msg: Any) -> None:
        self.published.append((key, msg))

    def drain_keyed(self) -> list[tuple[str, Any]]:
        out, self.items = self.items, []
        return out


def test_the_service_tells_the_agent_and_a_resume_unpauses_the_link() -> None:
    link, udp, clock = flying_link(grace_s=0.0)
    agent = Agent(U1, _u1_plan())
    bus = _Bus()
    svc = CompanionService(agent, link, bus, ServiceConfig(vehicle_id="U1"))
    svc.cycle(10.0)
    see(link, udp, clock, heartbeat("AUTO.LOITER"), dt_s=1.0)
    see(link, udp, clock, heartbeat("AUTO.LOITER"), dt_s=1.0)
    assert link.paused
    svc.cycle(11.0)
    assert agent.paused == "AUTO.LOITER"
    assert [e["mode"] for e in svc.events if e["kind"] == "operator_override"] == ["AUTO.LOITER"]
    bus.items = [("comap/v1/demo/gcs/command", GcsCommand("gcs", 1, 12.0, "resume", "U1"))]
    svc.cycle(12.0)
    assert agent.paused is None and not link.paused


def _u1_plan() -> Any:
    return build_vehicle_plan(U1, [])


def test_after_a_resume_the_agent_lays_its_plan_again_from_where_the_vehicle_is() -> None:
    v1, p1 = east_vehicle("U1")
    a1 = Agent(v1, p1)
    world = World([a1])
    world.followers = {a1.id: Follower(a1.vehicle)}
    world.run(30.0)
    a1.operator_override(world.t, "AUTO.LOITER")
    rev = a1.revision
    cmds, _ = a1.step(world.t + 1.0, world.observe(a1), [])
    assert cmds == [] and a1.auction.held_tasks() == []
    cmds, _ = a1.step(world.t + 2.0, world.observe(a1), [GcsCommand("gcs", 1, world.t, "resume", "U1")])
    paths = [c for c in cmds if isinstance(c, FollowPath)]
    assert a1.paused is None and len(paths) == 1 and paths[0].revision == rev + 1
