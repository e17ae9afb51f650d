"""A landed vehicle goes again only with the ground station's approval (``AgentParams.
relaunch_needs_approval``, the live companion's; a gcs/command ``relaunch``): it waits on the ground
for it, saying so on the mesh, and a task won meanwhile goes back to the market after
``approval_wait_s``; without ``allow_relaunch`` no approval sends it out."""

from __future__ import annotations

import math
import time

from test_agent import World
from test_agent_market import THERMAL_D1, relaunch_world

from common.agent_io import FollowPath
from common.messages import Command as GcsCommand
from common.messages import VehicleState
from companion.agent import Agent, AgentParams

WAIT_S = 200.0


def approval_world(**kw: object) -> tuple[World, Agent, Agent]:
    world, a1, a2 = relaunch_world("marginal", [THERMAL_D1])
    a2.params = AgentParams(valuation="marginal", relaunch_needs_approval=True, approval_wait_s=WAIT_S,
                            **kw)  # type: ignore[arg-type]
    return world, a1, a2


def approve(world: World, vehicle: str | None = "U2") -> None:
    world.inbox["U2"].append(GcsCommand("gcs", 1, world.t, "relaunch", vehicle))


def relaunched(world: World) -> list[str]:
    return [e.id for e in world.events if e.kind == "relaunched"]


def takeoffs(world: World, vid: str) -> int:
    return sum(1 for c in world.commands[vid] if isinstance(c, FollowPath) and c.revision > 0)


def test_without_approval_it_stays_on_the_ground_and_the_task_goes_back_after_the_bound() -> None:
    world, a1, a2 = approval_world()
    world.run(900.0, until="relaunch_awaiting_approval")
    (wait,) = [e for e in world.events if e.kind == "relaunch_awaiting_approval"]
    assert wait.vehicle == "U2" and wait.data["tasks"] == ["D1"]
    assert a2.awaiting_approval and a2.auction.holder("D1") == "U2"
    states = [m for m in world.sent["U2"] if isinstance(m, VehicleState)]
    assert states[-1].awaiting_approval is True  # the monitor shows it
    world.run(wait.t_s + WAIT_S - 5.0)
    assert world.followers["U2"].landed and relaunched(world) == [] and takeoffs(world, "U2") == 0
    assert a2.auction.holder("D1") == "U2"  # still its, within the bound
    world.run(wait.t_s + WAIT_S + 30.0)
    released = [e for e in world.events if e.kind == "released" and e.id == "D1"]
    assert [(e.vehicle, e.data["reason"]) for e in released] == [("U2", "not_approved")]
    assert "D1" in a2.released and math.isinf(a2.auction.price("D1"))  # back on the market, not its
    assert not a2.awaiting_approval
    assert [e.kind for e in world.events].count("relaunch_awaiting_approval") == 1  # said once
    assert relaunched(world) == [] and world.followers["U2"].landed and takeoffs(world, "U2") == 0


def test_with_approval_it_takes_off_and_measures_the_target() -> None:
    world, a1, a2 = approval_world()
    world.run(900.0, until="relaunch_awaiting_approval")
    world.run(world.t + 50.0)
    assert relaunched(world) == []
    approve(world, None)  # for every vehicle: the flying U1 is not U2's business
    world.run(world.t + 5.0, until="relaunched")
    kinds = [e.kind for e in world.events if e.vehicle == "U2"]
    assert kinds.index("relaunch_awaiting_approval") < kinds.index("relaunch_approved") \
        < kinds.index("relaunched")
    assert takeoffs(world, "U2") == 1 and not a2.awaiting_approval
    world.run(world.t + 900.0, until="measured_key_target")
    assert "D1" in a2.completed


def test_one_approval_is_one_relaunch_and_a_repeat_is_the_same_approval() -> None:
    world, a1, a2 = approval_world()
    world.run(900.0, until="relaunch_awaiting_approval")
    approve(world)
    approve(world)  # the ground station sends each command a few times
    world.run(world.t + 5.0, until="relaunched")
    assert [e.kind for e in world.events].count("relaunch_approved") == 1
    assert not a2._approved  # consumed by the relaunch: the next one needs a new approval


def test_an_approval_while_on_the_mission_is_ignored() -> None:
    world, a1, a2 = approval_world()
    world.inbox["U1"].append(GcsCommand("gcs", 1, 0.0, "relaunch", "U1"))
    world.step()
    (ignored,) = [e for e in world.events if e.kind == "relaunch_approval_ignored"]
    assert ignored.vehicle == "U1" and ignored.data["reason"] == "on_mission"
    assert not a1._approved


def test_without_allow_relaunch_an_approval_sends_nothing_out() -> None:
    world, a1, a2 = approval_world(allow_relaunch=False)
    world.run(120.0)
    approve(world)
    world.run(900.0)
    assert relaunched(world) == [] and takeoffs(world, "U2") == 0 and world.followers["U2"].landed
    reasons = [e.data["reason"] for e in world.events if e.kind == "relaunch_approval_ignored"]
    assert reasons == ["relaunch_not_allowed"]
    assert not any(e.kind == "relaunch_awaiting_approval" for e in world.events)


def test_the_simulator_default_needs_no_approval() -> None:
    assert AgentParams().relaunch_needs_approval is False
    world, a1, a2 = relaunch_world("marginal", [THERMAL_D1])
    world.run(900.0, until="relaunched")
    assert relaunched(world) == ["D1"]
    assert not any(e.kind == "relaunch_awaiting_approval" for e in world.events)


# ------------------------------------------------------------------------------ codec, authorisation
def test_the_relaunch_command_is_the_ground_stations_and_survives_the_codec() -> None:
    from common.messages import decode, encode
    from gcs.commands.fleet import command_message

    msg = command_message("relaunch", "U2", 7, 1.0)
    assert msg.sender == "gcs" and msg.command == "relaunch" and msg.target == "U2"
    assert decode(encode(msg)) == msg
    assert decode(encode(command_message("relaunch", None, 8, 1.0))).target is None


def test_a_forged_relaunch_is_dropped_and_counted_and_only_the_ground_stations_approves(
        tmp_path: object) -> None:
    from pathlib import Path

    from common import keys
    from common.messages import encode
    from mesh.bus import MemoryBus
    from mesh.security import Credentials, identity_file_name, init_keys, load_channel, seal_envelope

    d = Path(str(tmp_path))
    init_keys(d, "sim", ["U1", "U2"])
    bus = MemoryBus(wire=True)
    u2_side = bus.endpoint("U2", security=load_channel(fleet="sim", names=["U2"], keys_dir=d))
    gcs = bus.endpoint("gcs", security=load_channel(fleet="sim", names=["gcs"], keys_dir=d))
    rogue = bus.endpoint("U1", security=load_channel(fleet="sim", names=["U1"], keys_dir=d))
    outsider = bus.endpoint("X")
    key = keys.gcs_command("sim")
    forged = GcsCommand("gcs", 1, 1.0, "relaunch", "U2")
    rogue.publish(key, forged)  # a vehicle's identity may not publish there: nothing leaves
    u1 = Credentials.load(d / identity_file_name("U1"))
    seq = int(time.time() * 1e6)  # the receiver's replay window: its clock
    outsider.publish_raw(key, seal_envelope(u1, key, seq, encode(forged)))  # U1's stolen key, by hand
    outsider.publish(key, forged)  # unsigned
    gcs.publish(key, GcsCommand("gcs", 2, 2.0, "relaunch", "U2"))
    got = u2_side.drain()
    assert got == [GcsCommand("gcs", 2, 2.0, "relaunch", "U2")]
    sec = u2_side.security
    assert sec is not None and sec.rejected["unauthorised"] == 1 and sec.rejected["unsigned"] == 1
    assert bus.stats.publish_refused == 1

    world, a1, a2 = approval_world()
    world.run(900.0, until="relaunch_awaiting_approval")
    world.inbox["U2"].extend(got)
    world.run(world.t + 5.0, until="relaunched")
    (ok,) = [e for e in world.events if e.kind == "relaunch_approved"]
    assert ok.vehicle == "U2" and ok.data["sender"] == "gcs" and relaunched(world) == ["D1"]


def test_a_relaunch_waits_on_the_ground_while_a_neighbour_is_in_its_way_out() -> None:
    """Approved, the landed U2 still stays down while a third vehicle hovers over its home (on the
    ground it cannot give way: ``companion.correction.departure_conflict``), and goes once it left."""
    world, a1, a2 = approval_world()
    world.run(900.0, until="relaunch_awaiting_approval")
    approve(world)
    hx, hy, hz = a2.vehicle.start_m

    def heard(t: float, y: float) -> VehicleState:  # U3, hovering at U2's start altitude
        return VehicleState("U3", int(t), t, t, (hx, y, hz), (0.0, 0.0, 0.0), 0.0, 0.0, safety_radius_m=60.0,
                            airborne=True)

    t0 = world.t
    while world.t < t0 + 20.0:
        world.inbox["U2"].append(heard(world.t, hy + 30.0))
        world.step()
    held = [e for e in world.events if e.kind == "relaunch_held"]
    assert [(e.vehicle, e.id) for e in held] == [("U2", "U3")]  # said once
    assert relaunched(world) == [] and takeoffs(world, "U2") == 0 and world.followers["U2"].landed
    while world.t < t0 + 40.0 and not relaunched(world):  # U3 has moved on, 3 km away
        world.inbox["U2"].append(heard(world.t, hy + 3000.0))
        world.step()
    assert relaunched(world) == ["D1"] and takeoffs(world, "U2") == 1
    assert world.t - t0 < 25.0  # at once
