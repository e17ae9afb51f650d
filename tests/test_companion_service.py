"""The companion service: sensor readings vs mesh messages, CLI errors (exit 2), and the CLI fetching the
pre-plan from a gcs/plan queryable, starting the vehicle and stopping cleanly on SIGTERM."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from waiting import until

from common import keys
from common.messages import (
    Command,
    ObstacleReport,
    PrePlan,
    TaskAnnouncement,
    TaskInfo,
    VehicleState,
    encode,
)
from common.plan import plan_to_json
from common.scenario import parse_scenario_yaml
from companion.cli import main
from companion.service import split_inbox
from experiments.runs import preplan
from mesh.zenoh_bus import ZenohBus, ZenohConfig, free_tcp_port
from sitl_mock.server import MockFleet, free_udp_port

F = "t"
ONE = """
version: 1
name: one
seed: 2
region: {width: 2000, height: 1400}
vehicles:
  - {id: U1, airframe: fixed-wing-a, start: [350, 250, 120, 45]}
areas:
  - {id: A1, polygon: [[600, 500], [1000, 500], [1000, 800], [600, 800]], altitude: 120, sensors: [rgb]}
"""


def _info(tid: str, by: str) -> TaskInfo:
    return TaskInfo(tid, (10.0, 20.0, 0.0), frozenset({"rgb"}), 50.0, 10.0, by, 1.0)


def test_readings_on_own_detections_key_become_observations_and_the_rest_goes_to_the_inbox() -> None:
    mine = keys.vehicle_detections(F, "U1")
    theirs = keys.vehicle_detections(F, "U2")
    reading = TaskAnnouncement("world", 1, 1.0, _info("K1", "U1"))
    obstacle = ObstacleReport("world", 2, 1.0, "O1", (5.0, 5.0, 0.0), 20.0, 80.0, 1.0)
    neighbour_found = TaskAnnouncement("U2", 7, 1.0, _info("K2", "U2"))  # U2 found it: market
    other_reading = TaskAnnouncement("world", 3, 1.0, _info("K3", "U2"))  # U2's sensor, not ours
    state = VehicleState("U2", 8, 1.0, 1.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0)
    cmd = Command("gcs", 1, 1.0, "hold", None)
    items = [(mine, reading), (mine, obstacle), (theirs, neighbour_found), (theirs, other_reading),
             (keys.vehicle_state(F, "U2"), state), (keys.gcs_command(F), cmd), ("not/a/comap/key", state)]
    from collections import Counter

    c: Counter[str] = Counter()
    inbox, kts, obs = split_inbox(items, "U1", c)
    assert [k.id for k in kts] == ["K1"] and [o.id for o in obs] == ["O1"]
    assert inbox == [neighbour_found, state, cmd]
    assert c["others_readings"] == 1 and c["foreign_keys"] == 1 and c["readings"] == 2


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, str]:
    d = tmp_path_factory.mktemp("svc")
    (d / "one.yaml").write_text(ONE)
    sc = parse_scenario_yaml(ONE)
    plan, _ = preplan(sc, generations=5)
    text = json.dumps(plan_to_json(plan))
    (d / "plan.json").write_text(text)
    return d / "one.yaml", d / "plan.json", text


@pytest.mark.parametrize("extra, message", [
    (["--vehicle", "U9"], "U9"),
    (["--plan", "/nonexistent/plan.json"], "plan"),
    (["--mavlink", "tcp:127.0.0.1"], "missing the port (tcp:HOST:PORT)"),
    (["--mavlink", "ftp:127.0.0.1:5760"], "unknown link type 'ftp'"),
    (["--mavlink", "/dev/ttyACM0,fast"], "baud rate 'fast' is not a number"),
    (["--zenoh-listen", "127.0.0.1:7447"], "tcp/HOST:PORT"),
    (["--fleet", "a/b"], "fleet"),
    (["--speed-factor", "0"], "speed-factor"),
    (["--telemetry-rate", "ATTITUDE"], "--telemetry-rate 'ATTITUDE': expected MSG=HZ"),
    (["--telemetry-rate", "ATTITUD=4"], "MSG one of"),
    (["--telemetry-rate", "ATTITUDE=fast"], "'fast' is not a number of Hz"),
    (["--telemetry-rate", "ATTITUDE=-1"], ">= 0 Hz"),
    (["--replan-lead", "-1"], "--replan-lead must be >= 0"),
])
def test_bad_arguments_exit_2_with_a_message(
    files: tuple[Path, Path, str], extra: list[str], message: str, capsys: pytest.CaptureFixture[str],
) -> None:
    scenario, plan, _ = files
    args = ["--scenario", str(scenario), "--vehicle", "U1", "--plan", str(plan), *extra]
    assert main(args) == 2
    assert message in capsys.readouterr().err


def test_a_vehicle_of_a_shared_launch_site_needs_the_site_s_launch_time(
        capsys: pytest.CaptureFixture[str]) -> None:
    """Without one common fleet time the companions of a site cannot take off at their slots."""
    shared = str(Path(__file__).parent / "data" / "shared_launch.yaml")
    assert main(["--scenario", shared, "--vehicle", "U3", "--start"]) == 2
    err = capsys.readouterr().err
    assert "--launch-at is required with --start: U3 shares a launch site with U1, U2, U4" in err
    assert main(["--scenario", shared, "--vehicle", "U3", "--start", "--launch-at", "nan"]) == 2
    assert "--launch-at must be a finite fleet time" in capsys.readouterr().err


def test_a_plan_file_that_is_not_a_plan_exits_2(files: tuple[Path, Path, str], tmp_path: Path) -> None:
    scenario, _, _ = files
    bad = tmp_path / "bad.json"
    bad.write_text('{"version": 99}')
    assert main(["--scenario", str(scenario), "--vehicle", "U1", "--plan", str(bad)]) == 2


@pytest.mark.integration
def test_cli_fetches_the_preplan_starts_the_vehicle_and_stops_on_sigterm(
    files: tuple[Path, Path, str], tmp_path: Path,
) -> None:
    scenario_path, _, plan_text = files
    sc = parse_scenario_yaml(ONE)
    port = free_udp_port()
    gcs_ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    summary = tmp_path / "summary.json"
    mock = MockFleet.from_scenario(sc, ["U1"], listen=f"udpin:127.0.0.1:{port}", speed_factor=20.0)
    mock.start()
    pre = PrePlan("gcs", 1, 0.0, "p1", plan_text)
    proc = None
    try:
        with ZenohBus("gcs", fleet=F, config=ZenohConfig(listen=(gcs_ep,)), announce=False) as gcs:
            gcs.serve(keys.gcs_plan(F), lambda: encode(pre))
            proc = subprocess.Popen(
                [sys.executable, "-m", "companion.cli", "--scenario", str(scenario_path), "--vehicle", "U1",
                 "--mavlink", f"udpout:127.0.0.1:{port}", "--zenoh-connect", gcs_ep, "--fleet", F,
                 "--speed-factor", "20", "--start", "--no-exit", "--summary", str(summary),
                 "--status-period", "0", "--insecure"],
                stderr=subprocess.PIPE, text=True)
            deadline = time.monotonic() + 40
            airborne = False
            while time.monotonic() < deadline and proc.poll() is None:
                with mock.lock:
                    sim = mock.autopilot("U1").sim
                    airborne = sim.airborne and sim.mission_started
                if airborne and "U1" in gcs.alive():
                    break
                time.sleep(0.1)
            assert airborne, proc.stderr.read() if proc.poll() is not None and proc.stderr else "not airborne"
            stepped: set[float] = set()  # the agent's times in U1's states: one per step, on the mesh
            assert until(lambda: len(stepped) >= 8, every_s=0.05, poke=lambda: stepped.update(
                m.t_s for m in gcs.drain() if isinstance(m, VehicleState) and m.sender == "U1"))
            proc.send_signal(signal.SIGTERM)
            _, err = proc.communicate(timeout=20)
            assert proc.returncode == 0, err
            assert "fetching the pre-plan" in err
            # the companion closed its session: its liveliness token is gone
            assert until(lambda: "U1" not in gcs.alive())
        s = json.loads(summary.read_text())
        assert s["reason"] == "stopped" and s["service"]["steps"] > 5
        assert s["service"].get("step_errors", 0) == 0
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        mock.stop()
