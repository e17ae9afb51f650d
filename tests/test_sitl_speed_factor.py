"""``--speed-factor`` end to end: ``comap-sitl --speed-factor 20`` (a separate process, the whole
fleet of paper-4x12) and ``comap-gcs upload --speed-factor 20 --start`` agree, at the speed ``make demo``
flies (``deploy.demo --speed-factor``, default 20)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from common.plan import plan_to_json
from common.scenario import builtin_scenario
from gcs.cli import main as gcs_main
from gcs.preplan import plan_scenario
from sitl_mock import cli as sitl_cli
from sitl_mock.server import free_udp_block

SPEED = 20.0


def test_comap_sitl_takes_speed_factor_and_keeps_speed_as_an_alias() -> None:
    parser = sitl_cli._parser()
    base = ["--scenario", "builtin:paper-4x12", "--all"]
    assert parser.parse_args([*base, "--speed-factor", "40"]).speed == 40.0
    assert parser.parse_args([*base, "--speed", "20"]).speed == 20.0


@pytest.mark.integration
def test_upload_with_speed_factor_against_a_mock_at_the_same_speed(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = builtin_scenario()
    plan, _ = plan_scenario(scenario, seed=7, time_limit_s=None, max_generations=5)
    plan_path = tmp_path / "plan.json"
    plan_path.write_text(json.dumps(plan_to_json(plan)))
    base = free_udp_block(len(scenario.vehicles))
    sitl = subprocess.Popen(
        [sys.executable, "-m", "sitl_mock.cli", "--scenario", "builtin:paper-4x12", "--all",
         "--listen", "udpin:127.0.0.1", "--base-port", str(base), "--speed-factor", str(SPEED)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        argv = ["upload", str(plan_path), "--start", "--yes", "--speed-factor", str(SPEED),
                "--timeout", "120"]  # the comap-sitl process starting on a loaded machine
        for i, v in enumerate(scenario.vehicles):
            argv += ["--link", f"{v.id}=udpout:127.0.0.1:{base + i}"]
        rc = gcs_main(argv)
    finally:
        sitl.terminate()
        sitl.wait(timeout=10)
    out = capsys.readouterr().out
    assert rc == 0, out
    rows = [line.split() for line in out.splitlines()[1:] if line.strip()]
    assert {r[0] for r in rows} == {v.id for v in scenario.vehicles}
    header = out.splitlines()[0].split()
    for r in rows:
        row = dict(zip(header, r, strict=False))
        assert row["verified"] == "yes" and row["started"] == "yes", out
