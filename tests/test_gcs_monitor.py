"""``comap-gcs monitor`` and ``comap-gcs fleet status|land``: the ground station's view of the fleet from
the vehicles' states on the mesh, with its alarms, over the in-memory mesh of the simulator and over a
real Zenoh session; and the land command reaching the vehicle it names."""

from __future__ import annotations

import json
import re
import threading
import time
from collections.abc import Iterator

import pytest
from rich.console import Console
from waiting import until

from common import keys
from common.messages import Command, VehicleState
from common.scenario import parse_scenario_yaml
from experiments.runs import preplan
from gcs.cli import main
from gcs.monitor import FleetView, render, status_json, status_line
from mesh.zenoh_bus import ZenohBus, ZenohConfig, free_tcp_port
from sitl_mock.fleetsim import FleetSim

F = "mon"
TWO = """
version: 1
name: two
seed: 4
region: {width: 2400, height: 1400}
vehicles:
  - {id: U1, airframe: fixed-wing-a, start: [300, 200, 120, 0]}
  - {id: U2, airframe: fixed-wing-a, start: [300, 400, 120, 0]}
areas:
  - {id: A1, polygon: [[500, 100], [1500, 100], [1500, 600], [500, 600]], altitude: 120, sensors: [rgb]}
  - {id: A2, polygon: [[500, 700], [1500, 700], [1500, 1200], [500, 1200]], altitude: 120, sensors: [rgb]}
"""


def _state(vid: str, t_s: float, **kw: object) -> VehicleState:
    base: dict[str, object] = dict(mode="AUTO.MISSION", armed=True, airborne=True, battery_frac=0.8,
                                   task="A1", progress_frac=0.25, peers=("U2",))
    base.update(kw)
    return VehicleState(vid, 1, t_s, t_s, (100.0, 200.0, 120.0), (20.0, 0.0, 0.0), 0.0, 0.0,
                        **base)  # type: ignore[arg-type]


def _text(table: object) -> str:
    console = Console(width=200, record=True, force_terminal=False)
    console.print(table)
    return console.export_text()


# ------------------------------------------------------------------------------------------ the view


def test_alarms_say_what_the_operator_must_look_at() -> None:
    view = FleetView(["U1", "U2", "U3", "U4"], stale_s=5.0, low_battery_frac=0.2)
    view.feed(_state("U1", 10.0), now_s=100.0)
    view.feed(_state("U2", 10.0, battery_frac=0.15), now_s=100.0)
    view.feed(_state("U3", 10.0, paused=True, mode="AUTO.RTL"), now_s=100.0)
    view.feed(_state("U5", 10.0, awaiting_approval=True, airborne=False), now_s=100.0)
    view.liveliness("U1", True)
    rows = {r.id: r for r in view.rows(now_s=101.0)}
    assert rows["U1"].alarms == ()
    assert rows["U2"].alarms == ("low battery",)
    assert rows["U3"].alarms == ("paused by operator",)
    assert rows["U5"].alarms == ("awaiting approval",)  # landed, waiting for comap-gcs fleet relaunch
    assert rows["U4"].alarms == ("stale state",)  # expected (the scenario), never heard
    view.liveliness("U1", False)  # the mesh lost it
    later = {r.id: r for r in view.rows(now_s=107.0)}
    assert later["U1"].alarms == ("lost link", "stale state")
    assert later["U1"].age_s == pytest.approx(7.0)


def test_a_state_on_another_vehicles_key_or_not_a_state_is_ignored() -> None:
    view = FleetView()
    view.feed(_state("U1", 1.0), 1.0, key_vehicle="U2")
    view.feed(Command("gcs", 1, 1.0, "hold", None), 1.0)
    assert view.rows(1.0) == [] and view.ignored == 2
    view.feed(_state("U1", 5.0), 2.0, key_vehicle="U1")
    view.feed(_state("U1", 4.0, task="A9"), 3.0)  # older by the vehicle's own time: kept out
    (row,) = view.rows(3.0)
    assert row.state is not None and row.state.t_s == 5.0 and row.state.task == "A1"


def test_the_json_shape_is_stable() -> None:
    view = FleetView(["U1", "U2"])
    view.feed(_state("U1", 12.5), 10.0)
    doc = status_json("demo", view.rows(10.5), 2.0)
    assert set(doc) == {"version", "fleet", "listened_s", "vehicles"} and doc["version"] == 1
    u1, u2 = doc["vehicles"]
    assert list(u1) == ["id", "alive", "age_s", "t_s", "mode", "armed", "airborne", "battery_frac",
                        "position_m", "speed_m_s", "heading_deg", "task", "progress_frac", "peers", "paused",
                        "awaiting_approval", "alarms"]
    assert u1 == {"id": "U1", "alive": None, "age_s": 0.5, "t_s": 12.5, "mode": "AUTO.MISSION", "armed": True,
                  "airborne": True, "battery_frac": 0.8, "position_m": [100.0, 200.0, 120.0],
                  "speed_m_s": 20.0, "heading_deg": 0.0, "task": "A1", "progress_frac": 0.25, "peers": ["U2"],
                  "paused": False, "awaiting_approval": False, "alarms": []}
    assert u2["mode"] is None and u2["alarms"] == ["stale state"]
    json.dumps(doc)  # strict JSON


# ------------------------------------------------------------------------------ the in-memory mesh


def test_the_monitor_follows_a_simulated_fleet_over_the_in_memory_mesh() -> None:
    sc = parse_scenario_yaml(TWO)
    plan, _ = preplan(sc, generations=3)
    sim = FleetSim(sc, plan)
    gcs = sim.bus.endpoint("gcs")  # the ground station: unlimited range, hears every vehicle
    view = FleetView([v.id for v in sc.vehicles])
    frames: list[dict[str, dict[str, object]]] = []
    while sim.step():
        if sim.k % 200 == 0:  # every 20 s of flight
            for msg in gcs.drain():
                view.feed(msg, sim.t_s)
            frames.append({r.id: r.as_json() for r in view.rows(sim.t_s)})
    for msg in gcs.drain():
        view.feed(msg, sim.t_s)
    frames.append({r.id: r.as_json() for r in view.rows(sim.t_s)})
    assert len(frames) >= 4
    mid = frames[len(frames) // 2]
    for vid in ("U1", "U2"):
        row = mid[vid]
        assert row["alarms"] == [], row
        assert row["task"] in plan.vehicles[vid].tasks
        assert row["airborne"] is True and 0.0 < row["battery_frac"] < 1.0  # type: ignore[operator]
        assert row["peers"] == ["U2" if vid == "U1" else "U1"]  # within radio range of each other
        progress = [f[vid]["progress_frac"] for f in frames if f[vid]["progress_frac"] is not None]
        assert progress == sorted(progress) and progress[0] < 0.5 and progress[-1] == 1.0  # type: ignore[operator]
        assert frames[-1][vid]["task"] is None and frames[-1][vid]["airborne"] is False  # finished, landed
    text = _text(render(view.rows(sim.t_s), title="comap fleet sim"))
    assert "U1" in text and "U2" in text and "comap fleet sim" in text


# ------------------------------------------------------------------------------------- over Zenoh


@pytest.fixture()
def vehicle_on_zenoh() -> Iterator[tuple[str, ZenohBus]]:
    """A vehicle on a real Zenoh mesh publishing its state at 10 Hz (what a companion does)."""
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    stop = threading.Event()
    with ZenohBus("U1", fleet=F, config=ZenohConfig(listen=(ep,))) as bus:
        def publish() -> None:
            t = 0.0
            while not stop.is_set():
                t += 0.1
                bus.publish(keys.vehicle_state(F, "U1"), _state("U1", t, battery_frac=0.1, peers=()))
                time.sleep(0.1)
        th = threading.Thread(target=publish, daemon=True)
        th.start()
        try:
            yield ep, bus
        finally:
            stop.set()
            th.join(2)


@pytest.mark.integration
def test_fleet_status_json_and_lines_over_zenoh(vehicle_on_zenoh: tuple[str, ZenohBus],
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    ep, _ = vehicle_on_zenoh
    base = ["--fleet", F, "--zenoh-connect", ep, "--timeout", "20", "--wait", "0.5", "--insecure"]
    assert main(["fleet", "status", "--json", *base]) == 0
    doc = json.loads(capsys.readouterr().out)
    (u1,) = doc["vehicles"]
    assert doc["fleet"] == F and u1["id"] == "U1" and u1["alive"] is True
    assert u1["mode"] == "AUTO.MISSION" and u1["battery_frac"] == 0.1 and u1["alarms"] == ["low battery"]
    assert main(["fleet", "status", "--vehicle", "U1", *base]) == 0
    line = capsys.readouterr().out.strip()
    assert re.match(r"U1: AUTO\.MISSION armed airborne battery 10% at \(100, 200, 120\) m task A1 25%", line)
    assert line.endswith("alarms: low battery")


@pytest.mark.integration
def test_monitor_once_prints_one_frame_over_zenoh(vehicle_on_zenoh: tuple[str, ZenohBus],
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    ep, _ = vehicle_on_zenoh
    assert main(["monitor", "--once", "--scenario", "builtin:paper-4x12", "--fleet", F, "--zenoh-connect", ep,
                 "--timeout", "20", "--wait", "0.5", "--insecure"]) == 0
    out = capsys.readouterr().out
    rows = {ln.split()[1]: ln for ln in out.splitlines() if re.match(r"^\W+U\d", ln)}
    assert set(rows) == {"U1", "U2", "U3", "U4"}  # every vehicle of the scenario, heard or not
    assert "AUTO.MISSION" in rows["U1"] and "low battery" in rows["U1"] and "10%" in rows["U1"]
    assert "stale state" in rows["U3"]


@pytest.mark.integration
def test_land_reaches_the_vehicle_it_names() -> None:
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    with ZenohBus("U3", fleet=F, config=ZenohConfig(listen=(ep,))) as vehicle:
        assert main(["fleet", "land", "--vehicle", "U3", "--fleet", F, "--zenoh-connect", ep,
                     "--timeout", "20", "--insecure"]) == 0
        got: list[object] = []
        until(lambda: bool(got), poke=lambda: got.extend(m for _, m in vehicle.drain_keyed()
                                                          if isinstance(m, Command)), every_s=0.05)
    assert got and all(isinstance(m, Command) and m.command == "land" and m.target == "U3" for m in got)


def test_nothing_heard_is_exit_1_and_bad_input_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    listen = ["--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}", "--insecure"]
    assert main(["fleet", "status", "--vehicle", "U9", "--fleet", F, "--timeout", "0.3", *listen]) == 1
    assert "no state from vehicle U9" in capsys.readouterr().err
    assert main(["monitor", "--once", "--fleet", F, "--timeout", "0.3", *listen]) == 1
    capsys.readouterr()
    assert main(["monitor", "--json", "--insecure"]) == 2
    assert "--json needs --once" in capsys.readouterr().err
    assert main(["monitor", "--once", "--low-battery", "2", "--insecure"]) == 2
    assert "--low-battery" in capsys.readouterr().err
    assert main(["monitor", "--once", "--vehicle", "U*", "--insecure"]) == 2
    assert main(["monitor", "--once", "--scenario", "nope.yaml", "--insecure"]) == 2


def test_a_status_line_without_a_state_says_so() -> None:
    (row,) = FleetView(["U7"]).rows(0.0)
    assert status_line(row) == "U7: no state heard  alarms: stale state"


@pytest.mark.integration
def test_the_live_monitor_redraws_until_its_duration(vehicle_on_zenoh: tuple[str, ZenohBus],
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    ep, _ = vehicle_on_zenoh
    assert main(["monitor", "--duration", "3", "--refresh", "0.2", "--fleet", F, "--zenoh-connect", ep,
                 "--insecure"]) == 0
    out = capsys.readouterr().out
    assert "comap fleet mon" in out and "U1" in out and "AUTO.MISSION" in out  # heard within 3 s
