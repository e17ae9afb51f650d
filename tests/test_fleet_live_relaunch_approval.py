"""A live fleet (mock autopilots + world in-process, two comap-companion processes over Zenoh and
MAVLink/UDP at 40x, both ``--allow-relaunch``) where the landed U2 wins K1 (only its thermal camera can
measure it) and must wait on the ground for the ground station: it says so on the mesh
(``relaunch_awaiting_approval``), stays down while nobody approves, and takes off only after a real
``comap-gcs fleet relaunch --vehicle U2`` process approves. Caught: a companion that relaunches on its
own flag alone, one that never goes after the approval, an approval the mesh does not carry.

The operator (a thread) waits on conditions, never on fixed sleeps: the event in U2's events file,
then a stretch of the fleet's simulated clock with U2 still awaiting, then the command."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from live_fleet import LIVE_TIMEOUT_S, launch, write_plan
from test_fleet_live_relaunch import SCENARIO, _events, _flights

pytestmark = [pytest.mark.integration, pytest.mark.system, pytest.mark.timeout(LIVE_TIMEOUT_S)]
ROOT = Path(__file__).resolve().parents[1]
HOLD_S = 200.0  # fleet seconds U2 is left waiting before the ground station approves
WALL_LIMIT_S = 150.0  # generous: a loaded 2-core machine


def _kinds(path: Path, kind: str) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            e = json.loads(line)
        except ValueError:
            continue  # a line being written
        if e.get("kind") == kind:
            out.append(e)
    return out


def _wait(cond: Any, limit_s: float = WALL_LIMIT_S) -> bool:
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.1)
    return False


def _operator(info: dict[str, Any], seen: dict[str, Any]) -> None:
    events = Path(info["out"]) / "U2.events.jsonl"
    now = info["fleet_now"]
    if not _wait(lambda: bool(_kinds(events, "relaunch_awaiting_approval"))):
        seen["error"] = "U2 never said it awaits approval"
        return
    seen["noticed_s"] = now()
    if not _wait(lambda: now() >= seen["noticed_s"] + HOLD_S):
        seen["error"] = "the fleet clock stopped"
        return
    seen["approved_after_s"] = now()
    cmd = [sys.executable, "-m", "gcs.cli", "fleet", "relaunch", "--vehicle", "U2", "--json",
           "--fleet", info["fleet"], "--keys", str(info["keys"]), "--timeout", "60",
           *sum((["--zenoh-connect", ep] for ep in info["endpoints"]), [])]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=ROOT)
    seen["rc"], seen["out"], seen["err"] = res.returncode, res.stdout, res.stderr


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    d = tmp_path_factory.mktemp("approval")
    sc, plan, path, plan_path = write_plan(d, SCENARIO)
    seen: dict[str, Any] = {}
    threads: list[threading.Thread] = []

    def hook(info: dict[str, Any]) -> None:
        t = threading.Thread(target=_operator, args=(info, seen), daemon=True)
        t.start()
        threads.append(t)

    # a bound far beyond the operator's wait: the task must not go back to the market meanwhile
    res = launch(sc, plan, path, plan_path, d / "out", speed_factor=40.0, attacker=hook,
                 companion_args=["--allow-relaunch", "--approval-wait", "20000"])
    for t in threads:
        t.join(timeout=5.0)
    res["_op"] = seen
    return res


def test_the_ground_station_command_was_sent(run: dict[str, Any]) -> None:
    op = run["_op"]
    assert "error" not in op, op
    assert op["rc"] == 0, op["err"]
    doc = json.loads(op["out"])
    assert doc["sent"] is True and doc["command"] == "relaunch" and doc["target"] == "U2"


def test_the_landed_vehicle_waits_for_the_approval_and_then_goes(run: dict[str, Any]) -> None:
    op = run["_op"]
    flights = _flights(np.array(run["tracks"]["U2"]))
    assert len(flights) == 2, flights
    landed_s, retakeoff_s = flights[0][1], flights[1][0]
    assert landed_s < op["noticed_s"]  # it had landed when it said it waited
    # down for the whole HOLD_S stretch of the fleet clock with nobody approving, up after the approval
    assert retakeoff_s > op["approved_after_s"] >= op["noticed_s"] + HOLD_S
    kinds = [e["kind"] for e in run["vehicles"]["U2"]["summary"]["events"]
             if e["kind"] in ("relaunch_awaiting_approval", "relaunch_approved", "relaunched")]
    assert kinds == ["relaunch_awaiting_approval", "relaunch_approved", "relaunched"]
    (ok,) = _events(run, "relaunch_approved")
    assert ok["sender"] == "gcs" and ok["tasks"] == ["K1"]
    assert run["vehicles"]["U2"]["summary"]["link"].get("launches") == 1
    assert not _events(run, "released")  # nothing went back to the market meanwhile


def test_the_fleet_finishes_with_k1_measured_by_u2(run: dict[str, Any]) -> None:
    assert not run["timed_out"]
    for vid, v in run["vehicles"].items():
        s = v["summary"]
        assert v["exit_code"] == 0, Path(v["log"]).read_text()[-3000:]
        assert s["done"] and s["reason"] == "done", (vid, s["reason"])
        assert s["service"].get("step_errors", 0) == 0, s["last_error"]
    by = {e["id"]: e["vehicle"] for e in _events(run, "measured_key_target")}
    assert by == {"K1": "U2", "K2": "U1"}
