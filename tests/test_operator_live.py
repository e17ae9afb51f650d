"""The operator in command, end to end: a ``comap-companion`` process flies a mock autopilot; the operator
switches the autopilot to Hold; the companion stops commanding it (it stays in Hold) and says so in its
events; ``comap-gcs fleet resume`` over Zenoh hands it back and the companion resumes the mission.

And fleet-wide (two companions, real Zenoh, mock autopilots at 20x, relaunch allowed): the operator's
``comap-gcs fleet rtl --vehicle U2`` once U2 holds a key target is obeyed for the rest of the flight
(never AUTO.MISSION again, no mission item flown, landed once, no relaunch) and U1 measures the target."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from live_fleet import LIVE_TIMEOUT_S, fly
from waiting import until

from common.plan import plan_to_json
from common.scenario import parse_scenario_yaml
from experiments.runs import preplan
from gcs.cli import main as gcs_main
from mesh.zenoh_bus import free_tcp_port
from sitl_mock.server import MockFleet, free_udp_port
from sitl_mock.vehicle import Mode

pytestmark = [pytest.mark.integration, pytest.mark.timeout(LIVE_TIMEOUT_S)]

F = "op"
LONG = """
version: 1
name: long
seed: 3
region: {width: 3000, height: 1400}
vehicles:
  - {id: U1, airframe: fixed-wing-a, start: [350, 250, 120, 45]}
areas:
  - {id: A1, polygon: [[600, 400], [2600, 400], [2600, 1000], [600, 1000]], altitude: 120, sensors: [rgb]}
"""


def _events(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def test_an_operator_hold_pauses_the_companion_until_the_ground_station_resumes_it(tmp_path: Path) -> None:
    (tmp_path / "long.yaml").write_text(LONG)
    sc = parse_scenario_yaml(LONG)
    plan, _ = preplan(sc, generations=5)
    (tmp_path / "plan.json").write_text(json.dumps(plan_to_json(plan)))
    port = free_udp_port()
    comp_ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    events = tmp_path / "events.jsonl"
    mock = MockFleet.from_scenario(sc, ["U1"], listen=f"udpin:127.0.0.1:{port}", speed_factor=10.0)
    mock.start()
    proc = None
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "companion.cli", "--scenario", str(tmp_path / "long.yaml"),
             "--vehicle", "U1", "--plan", str(tmp_path / "plan.json"),
             "--mavlink", f"udpout:127.0.0.1:{port}",
             "--zenoh-listen", comp_ep, "--fleet", F, "--speed-factor", "10", "--start", "--no-exit",
             "--events", str(events), "--status-period", "0", "--insecure"],
            stderr=subprocess.PIPE, text=True)
        ap = mock.autopilot("U1")

        def mode() -> Mode:
            with mock.lock:
                return ap.sim.mode  # type: ignore[no-any-return]

        def flying_mission() -> bool:
            with mock.lock:
                return bool(ap.sim.airborne and ap.sim.mission_started and ap.sim.mode == Mode.MISSION)

        assert until(flying_mission, 60.0, every_s=0.1), "the companion did not start the mission"
        time.sleep(1.0)
        with mock.lock:
            ap.sim.set_mode(Mode.HOLD)  # the operator's Hold
        assert until(lambda: any(e["kind"] == "operator_override" for e in _events(events)), every_s=0.1)
        override = next(e for e in _events(events) if e["kind"] == "operator_override")
        assert override["mode"] == "AUTO.LOITER"
        time.sleep(3.0)  # 30 s of the vehicle's time: the companion leaves it in Hold
        assert mode() == Mode.HOLD
        assert gcs_main(["fleet", "resume", "--vehicle", "U1", "--fleet", F, "--zenoh-connect", comp_ep,
                         "--timeout", "20", "--insecure"]) == 0
        assert until(lambda: any(e["kind"] == "operator_resume" for e in _events(events)), every_s=0.1)
        assert until(lambda: mode() == Mode.MISSION, every_s=0.1), "the companion did not resume the mission"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        mock.stop()


# --------------------------------------------------------------------- the operator's RTL, fleet-wide

RTL_SCENARIO = """
version: 1
name: operator-rtl
seed: 2
region: {width: 3000, height: 1600}
vehicles:
  - {id: U1, airframe: fixed-wing-a, start: [100, 300, 100, 0]}
  - {id: U2, airframe: fixed-wing-a, start: [100, 1300, 100, 0]}
areas:
  - {id: A1, polygon: [[1800, 100], [2300, 100], [2300, 500], [1800, 500]], altitude: 100, sensors: [rgb]}
  - {id: A2, polygon: [[1800, 1100], [2300, 1100], [2300, 1500], [1800, 1500]], altitude: 100, sensors: [rgb]}
key_targets:
  - {id: K1, position: [900, 1300, 0], sensors: [rgb], survey_radius: 100, survey_time: 120}
"""



class Operator:
    """At the ground station while the fleet flies: once U2 has won K1 (its events), it sends
    ``comap-gcs fleet rtl --vehicle U2`` over the signed mesh, and watches U2's states on the mesh
    (what ``comap-gcs monitor`` shows) for the rest of the flight."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.rtl_code: int | None = None
        # U2's states on the mesh: t_s, mode, airborne, paused
        self.states: list[tuple[float, str | None, bool | None, bool | None]] = []
        self.stop = threading.Event()
        self.thread: threading.Thread | None = None

    def __call__(self, info: dict[str, Any]) -> None:
        self.thread = threading.Thread(target=self._run, args=(info,), daemon=True)
        self.thread.start()

    def _run(self, info: dict[str, Any]) -> None:
        from common import keys
        from common.messages import VehicleState
        from mesh.security import GCS_ID, load_channel
        from mesh.zenoh_bus import ZenohBus, ZenohConfig

        mesh = [a for ep in info["endpoints"] for a in ("--zenoh-connect", ep)]
        events = self.out / "U2.events.jsonl"
        channel = load_channel(fleet=info["fleet"], keys_dir=info["keys"], names=[GCS_ID])
        with ZenohBus("gcs", fleet=info["fleet"], config=ZenohConfig(connect=tuple(info["endpoints"])),
                      subscriptions=[keys.vehicle_state(info["fleet"], "U2")], announce=False,
                      security=channel) as bus:
            while not self.stop.is_set():
                for _, msg in bus.drain_keyed():
                    if isinstance(msg, VehicleState):
                        self.states.append((msg.t_s, msg.mode, msg.airborne, msg.paused))
                if self.rtl_code is None and any(e["kind"] == "won" and e.get("id") == "K1"
                                                 for e in _events(events)):
                    self.rtl_code = gcs_main(["fleet", "rtl", "--vehicle", "U2", "--fleet", info["fleet"],
                                              *mesh, "--keys", str(info["keys"]), "--timeout", "20"])
                time.sleep(0.05)


@pytest.fixture(scope="module")
def rtl_run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = tmp_path_factory.mktemp("operator_rtl")
    operator = Operator(d / "out")
    try:
        res = fly(d, RTL_SCENARIO, generations=5, speed_factor=20.0, fleet="oprtl", attacker=operator,
                  companion_args=["--allow-relaunch"])
    finally:
        operator.stop.set()
        if operator.thread is not None:
            operator.thread.join(10)
    res["_operator"] = operator
    return res


def _summary_events(res: dict[str, Any], vid: str, kind: str) -> list[dict[str, Any]]:
    return [e for e in (res["vehicles"][vid]["summary"] or {}).get("events", []) if e["kind"] == kind]


@pytest.mark.system
def test_the_operators_rtl_is_obeyed_and_the_vehicles_task_goes_to_another(rtl_run: dict[str, Any]) -> None:
    res, op = rtl_run, rtl_run["_operator"]
    assert not res["timed_out"], res
    assert op.rtl_code == 0, "comap-gcs fleet rtl --vehicle U2 failed"
    assert {vid: v["exit_code"] for vid, v in res["vehicles"].items()} == {"U1": 0, "U2": 0}
    (cmd,) = [e for e in _summary_events(res, "U2", "gcs_command") if e["id"] == "return"][:1]
    t_rtl = float(cmd["t"])
    # U2 had won K1, gave it back when recalled; U1 won it and measured it; U2 never measured anything
    assert any(e["id"] == "K1" for e in _summary_events(res, "U2", "won"))
    released = _summary_events(res, "U2", "released")
    assert any(e["id"] == "K1" and e.get("reason") == "recalled" for e in released), released
    assert [e["id"] for e in _summary_events(res, "U1", "measured_key_target")] == ["K1"]
    assert _summary_events(res, "U2", "measured_key_target") == []
    # obeyed for the rest of the flight: once U2 reports the return (a minute of its time at most after
    # the command; a loaded machine delays the report by wall time, not by the vehicle's), it is never
    # in AUTO.MISSION again (the mesh's view of it) and flies no mission item (the mock's own record)
    t_obeyed = next((t for t, m, _, _ in op.states if t >= t_rtl and m == "AUTO.RTL"), None)
    assert t_obeyed is not None and t_obeyed - t_rtl < 60.0, ("U2 did not report AUTO.RTL", t_rtl, t_obeyed)
    after = [s for s in op.states if s[0] > t_obeyed]
    assert len(after) > 20, "the ground station heard too little of U2 after the RTL"
    modes = {m for _, m, _, _ in after}
    assert modes <= {"AUTO.RTL", "AUTO.LAND", "AUTO.LOITER"}, (t_rtl, t_obeyed, [
        (round(t, 1), m) for t, m, _, _ in op.states if t_rtl - 3.0 <= t <= t_obeyed + 30.0])
    track = np.array(res["tracks"]["U2"])
    later = track[track[:, 0] > t_obeyed]
    assert len(np.unique(later[:, 10])) == 1, "U2's mission advanced after the RTL"
    # landed once at home and never took off again: the companions may relaunch (--allow-relaunch), but
    # the ground station recalled this one
    air = later[:, 9] > 0.5
    assert air[0] and not air[-1]
    assert np.count_nonzero(np.diff(air.astype(int)) > 0) == 0, "U2 took off again after landing"
    home = np.array(parse_scenario_yaml(RTL_SCENARIO).vehicle("U2").start_m[:2])
    assert float(np.hypot(*(later[-1, 1:3] - home))) < 150.0
