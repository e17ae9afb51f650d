"""``comap-gcs serve``: the ground station serves the pre-plan on ``gcs/plan`` over real Zenoh sessions
(127.0.0.1, peer mode, multicast scouting off). A bad plan exits 2 naming the file; a served plan is the
file's plan; a companion started without ``--plan`` fetches it from the server and flies it."""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from common.plan import plan_to_json
from common.planfile import read_plan
from common.scenario import parse_scenario_yaml
from companion.cli import _fetch_plan
from deploy import launch_fleet as fleet_launcher
from experiments.runs import preplan
from gcs.cli import main as gcs_main
from mesh.security import init_keys, load_channel
from mesh.zenoh_bus import ZenohBus, ZenohConfig, free_tcp_port
from sitl_mock.server import MockFleet, free_udp_port

F = "t"
ROOT = Path(__file__).resolve().parents[1]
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
OTHER = ONE.replace("name: one", "name: other").replace("id: U1", "id: Q7")


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    d = tmp_path_factory.mktemp("serve")
    (d / "one.yaml").write_text(ONE)
    plan, _ = preplan(parse_scenario_yaml(ONE), generations=5)
    (d / "plan.json").write_text(json.dumps(plan_to_json(plan), indent=1))
    init_keys(d / "keys", F, ["U1"])
    return d / "one.yaml", d / "plan.json"


def _keys(files: tuple[Path, Path]) -> Path:
    return files[1].parent / "keys"


def _serve(plan: Path, scenario: Path, endpoint: str, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "gcs.cli", "serve", str(plan), "--scenario", str(scenario), "--fleet", F,
         "--zenoh-listen", endpoint, "--keys", str(plan.parent / "keys"), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _served_id(proc: subprocess.Popen[str]) -> str:
    """Read the server's stdout up to its 'serving pre-plan ID' line; the plan id."""
    assert proc.stdout is not None
    line = proc.stdout.readline()  # the first line it prints, once the queryable is declared
    m = re.match(r"serving pre-plan (\S+) on comap/v1/t/gcs/plan", line)
    assert m, line + (proc.stderr.read() if proc.stderr and proc.poll() is not None else "")
    return m.group(1)


@pytest.fixture
def server(files: tuple[Path, Path]) -> Iterator[tuple[subprocess.Popen[str], str, str]]:
    scenario, plan = files
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    proc = _serve(plan, scenario, ep)
    try:
        yield proc, ep, _served_id(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.wait()


@pytest.mark.parametrize("content, message", [
    ("{not json", "not JSON"),
    ('{"version": 99}', "version"),
    ("", "not JSON"),
])
def test_a_bad_plan_file_exits_2_naming_it(
    files: tuple[Path, Path], tmp_path: Path, content: str, message: str, capsys: pytest.CaptureFixture[str],
) -> None:
    scenario, _ = files
    bad = tmp_path / "bad-plan.json"
    bad.write_text(content)
    assert gcs_main(["serve", str(bad), "--scenario", str(scenario), "--zenoh-listen",
                     f"tcp/127.0.0.1:{free_tcp_port()}"]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and message in err


def test_a_plan_with_nan_in_it_exits_2_naming_it(
    files: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    scenario, plan = files
    data = json.loads(plan.read_text())
    data["metadata"]["note"] = float("nan")  # a plan reader takes it; no JSON reader on the mesh would
    bad = tmp_path / "nan-plan.json"
    bad.write_text(json.dumps(data))
    assert gcs_main(["serve", str(bad), "--scenario", str(scenario)]) == 2
    assert str(bad) in capsys.readouterr().err


def test_the_serve_command_with_a_missing_plan_exits_2_naming_it(files: tuple[Path, Path]) -> None:
    scenario, _ = files
    proc = subprocess.run([sys.executable, "-m", "gcs.cli", "serve", "/nonexistent/p.json", "--scenario",
                           str(scenario)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "/nonexistent/p.json" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("extra, message", [
    (["--zenoh-listen", "127.0.0.1:7447"], "tcp/HOST:PORT"),
    (["--fleet", "a/b"], "fleet"),
    (["--zenoh-config", "/nonexistent.json5"], "does not exist"),
    (["--duration", "0"], "--duration"),
])
def test_bad_options_exit_2_with_a_message(
    files: tuple[Path, Path], extra: list[str], message: str, capsys: pytest.CaptureFixture[str],
) -> None:
    scenario, plan = files
    assert gcs_main(["serve", str(plan), "--scenario", str(scenario), *extra]) == 2
    assert message in capsys.readouterr().err


def test_a_plan_for_other_vehicles_than_the_scenarios_exits_2(
    files: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    _, plan = files
    other = tmp_path / "other.yaml"
    other.write_text(OTHER)
    assert gcs_main(["serve", str(plan), "--scenario", str(other)]) == 2
    assert "U1" in capsys.readouterr().err


@pytest.mark.integration
def test_serve_for_a_while_then_exit_0(files: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    scenario, plan = files
    assert gcs_main(["serve", str(plan), "--scenario", str(scenario), "--fleet", F, "--zenoh-listen",
                     f"tcp/127.0.0.1:{free_tcp_port()}", "--duration", "0.3", "--insecure"]) == 0
    cap = capsys.readouterr()
    out = cap.out
    assert "serving pre-plan one-" in out and "U1" in out and "stopped after answering 0 queries" in out
    assert "WARNING: --insecure" in cap.err


def test_serve_without_credentials_exits_2(files: tuple[Path, Path],
                                           capsys: pytest.CaptureFixture[str]) -> None:
    scenario, plan = files
    assert gcs_main(["serve", str(plan), "--scenario", str(scenario), "--fleet", F, "--zenoh-listen",
                     f"tcp/127.0.0.1:{free_tcp_port()}", "--duration", "0.3"]) == 2
    assert "--keys DIR" in capsys.readouterr().err


@pytest.mark.integration
def test_the_served_plan_is_the_plan_file_and_sigterm_exits_0(
    files: tuple[Path, Path], server: tuple[subprocess.Popen[str], str, str],
) -> None:
    _, plan_path = files
    proc, ep, _ = server
    channel = load_channel(fleet=F, names=["U1"], keys_dir=_keys(files))
    with ZenohBus("U1", fleet=F, config=ZenohConfig(connect=(ep,)), announce=False, security=channel) as bus:
        plan = _fetch_plan(bus, F, "U1", 15.0)
    assert channel.accepted == 1  # the reply was signed by the ground station
    assert plan_to_json(plan) == plan_to_json(read_plan(plan_path))
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert "answered a query for the pre-plan (1 in all)" in out
    assert "stopped after answering 1 query" in out


@pytest.mark.integration
def test_a_companion_without_plan_fetches_it_from_comap_gcs_serve_and_flies_it(
    files: tuple[Path, Path], server: tuple[subprocess.Popen[str], str, str], tmp_path: Path,
) -> None:
    scenario_path, _ = files
    gcs, ep, plan_id = server
    sc = parse_scenario_yaml(ONE)
    port = free_udp_port()
    summary = tmp_path / "summary.json"
    mock = MockFleet.from_scenario(sc, ["U1"], listen=f"udpin:127.0.0.1:{port}", speed_factor=20.0)
    mock.start()
    proc = None
    try:
        proc = subprocess.Popen(
            [sys.executable, "-m", "companion.cli", "--scenario", str(scenario_path), "--vehicle", "U1",
             "--mavlink", f"udpout:127.0.0.1:{port}", "--zenoh-connect", ep, "--fleet", F,
             "--speed-factor", "20", "--start", "--no-exit", "--summary", str(summary),
             "--status-period", "0", "--keys", str(_keys(files))],
            stderr=subprocess.PIPE, text=True)
        deadline = time.monotonic() + 40
        in_area = False
        while time.monotonic() < deadline and proc.poll() is None:
            with mock.lock:
                sim = mock.autopilot("U1").sim
                # flying a mission whose waypoints reach area A1 (600..1000 x 500..800): the plan's lines
                in_area = sim.airborne and sim.mission_started and any(
                    it.position_m is not None and 590 <= it.position_m[0] <= 1010
                    and 490 <= it.position_m[1] <= 810 for it in sim.mission)
            if in_area:
                break
            time.sleep(0.1)
        assert in_area, proc.stderr.read() if proc.poll() is not None and proc.stderr else "not flying A1"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
        assert proc.returncode == 0, err
        assert f"pre-plan {plan_id} from gcs: 1 vehicles" in err
        s = json.loads(summary.read_text())
        assert s["reason"] == "stopped" and s["service"].get("step_errors", 0) == 0
        gcs.send_signal(signal.SIGTERM)
        out, _ = gcs.communicate(timeout=20)
        assert gcs.returncode == 0 and "stopped after answering 1 query" in out
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait()
        mock.stop()


@pytest.mark.integration
@pytest.mark.system
def test_launch_fleet_plan_over_zenoh_the_companion_flies_the_served_plan(
    files: tuple[Path, Path], tmp_path: Path,
) -> None:
    scenario, plan = files
    res = fleet_launcher.launch_fleet(str(scenario), plan, tmp_path / "out", speed_factor=40.0,
                                      timeout_s=240.0, quiet=True, plan_over_zenoh=True)
    g = res["gcs"]
    assert g["exit_code"] == 0 and g["queries_answered"] == 1, Path(g["log"]).read_text()
    v = res["vehicles"]["U1"]
    log = Path(v["log"]).read_text()
    assert v["exit_code"] == 0, log
    assert "fetching the pre-plan" in log and f"pre-plan {g['plan_id']} from gcs" in log
    assert v["summary"]["done"] and v["summary"]["reason"] == "done"
    track = res["tracks"]["U1"]
    # it mapped the served plan's area A1 (600..1000 x 500..800) and landed
    assert any(row[9] > 0.5 and 600 <= row[1] <= 1000 and 500 <= row[2] <= 800 for row in track)
    assert track[-1][9] == 0.0
