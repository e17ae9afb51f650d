"""``--json`` of ``comap-gcs validate``, ``plan`` and ``upload``: one JSON document on stdout in the shape
docs/scenario.md, docs/plan.md and docs/mavlink.md describe (versioned; extended, never broken)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from test_export import _small_plan

from common.scenario import builtin_scenario
from gcs.cli import main
from sitl_mock.server import MockAutopilot, free_udp_port


def test_validate_json_of_a_valid_and_an_invalid_scenario(tmp_path: Path,
                                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", "builtin:paper-4x12", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    sc = builtin_scenario("paper-4x12")
    assert doc["version"] == 1 and doc["valid"] is True and doc["scenario"] == "paper-4x12"
    assert [v["id"] for v in doc["vehicles"]] == [v.id for v in sc.vehicles]
    assert [a["id"] for a in doc["areas"]] == [a.id for a in sc.areas]
    assert doc["key_targets"] == len(sc.key_targets) and doc["obstacles"] == len(sc.obstacles)
    assert all(a["mappable_by"] for a in doc["areas"]) and doc["warnings"] == []
    bad = tmp_path / "bad.yaml"
    bad.write_text("version: 1\nname: b\nregion: {width: -5, height: 10}\nvehicles: []\nareas: []\n")
    assert main(["validate", str(bad), "--json"]) == 2
    doc = json.loads(capsys.readouterr().out)
    assert doc["valid"] is False and doc["source"] == str(bad)
    assert any(e["path"].startswith("region") for e in doc["errors"]), doc["errors"]


def test_plan_json_summarises_the_plan_it_writes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "plan.json"
    assert main(["plan", "builtin:paper-4x12", "--generations", "3",
                 "--time-limit", "600", "-o", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    written = json.loads(out.read_text())
    assert doc["version"] == 1 and doc["output"] == str(out) and doc["plot"] is None
    assert doc["makespan_s"] == pytest.approx(written["makespan_s"], abs=1e-3)
    assert doc["search"]["generations"] == 3 and doc["search"]["stop_reason"] == "generations"
    assert {v["id"]: v["tasks"] for v in doc["vehicles"]} == {
        vid: list(dict.fromkeys(ln["task"] for ln in vp["lines"] if ln["kind"] == "mapping"))
        for vid, vp in written["vehicles"].items()}
    assert max(v["flight_time_s"] for v in doc["vehicles"]) == pytest.approx(doc["makespan_s"], abs=1e-2)


@pytest.mark.integration
def test_upload_json_reports_each_vehicle(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plan = tmp_path / "plan.json"
    plan.write_text(json.dumps(_small_plan()))
    sc = builtin_scenario("paper-4x12")
    port = free_udp_port()
    with MockAutopilot(sc.vehicle("U1"), system_id=1, origin=sc.origin, connect=f"udpout:127.0.0.1:{port}"):
        code = main(["upload", str(plan), "--link", f"U1=udpin:127.0.0.1:{port}", "--json"])
    doc = json.loads(capsys.readouterr().out)
    assert code == 0
    assert doc["version"] == 1 and doc["ok"] is True and doc["start"] is False
    (u1,) = doc["vehicles"]
    assert u1["vehicle"] == "U1" and u1["system_id"] == 1 and u1["verified"] is True and u1["ok"] is True
    assert u1["items"] > 3 and u1["upload"] == "ok" and u1["started"] is None
