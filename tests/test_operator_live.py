"""The operator in command, end to end: a ``comap-companion`` process flies a mock autopilot; the operator
switches the autopilot to Hold; the companion stops commanding it (it stays in Hold) and says so in its
events; ``comap-gcs fleet resume`` over Zenoh hands it back and the companion resumes the mission."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from common.plan import plan_to_json
from common.scenario import parse_scenario_yaml
from experiments.runs import preplan
from gcs.cli import main as gcs_main
from mesh.zenoh_bus import free_tcp_port
from sitl_mock.server import MockFleet, free_udp_port
from sitl_mock.vehicle import Mode

pytestmark = pytest.mark.integration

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


def _wait(cond: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.1)
    return cond()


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

        assert _wait(flying_mission, 40.0), "the companion did not start the mission"
        time.sleep(1.0)
        with mock.lock:
            ap.sim.set_mode(Mode.HOLD)  # the operator's Hold
        assert _wait(lambda: any(e["kind"] == "operator_override" for e in _events(events)), 15.0)
        override = next(e for e in _events(events) if e["kind"] == "operator_override")
        assert override["mode"] == "AUTO.LOITER"
        time.sleep(3.0)  # 30 s of the vehicle's time: the companion leaves it in Hold
        assert mode() == Mode.HOLD
        assert gcs_main(["fleet", "resume", "--vehicle", "U1", "--fleet", F, "--zenoh-connect", comp_ep,
                         "--timeout", "20", "--insecure"]) == 0
        assert _wait(lambda: any(e["kind"] == "operator_resume" for e in _events(events)), 15.0)
        assert _wait(lambda: mode() == Mode.MISSION, 15.0), "the companion did not resume the mission"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        mock.stop()
