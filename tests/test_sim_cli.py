"""comap-sim: run / batch / table1 writing; bad input exits 2 with a clear message, never a traceback."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from experiments.sim_cli import main
from experiments.sim_table1 import Run, write_experiments
from sitl_mock.report import REPORT_FIELDS

TINY = """
version: 1
name: tiny
seed: 2
region: {width: 1400, height: 900}
vehicles:
  - {id: U1, airframe: multirotor-a, start: [100, 100, 100, 0]}
  - {id: U2, airframe: multirotor-b, start: [200, 100, 90, 0]}
areas:
  - {id: A1, polygon: [[300, 300], [650, 300], [650, 600], [300, 600]], altitude: 100, sensors: [rgb]}
  - {id: A2, polygon: [[800, 300], [1150, 300], [1150, 600], [800, 600]], altitude: 100, sensors: [rgb]}
key_targets:
  - {id: D1, position: [725, 700, 0], sensors: [rgb], survey_radius: 60, survey_time: 30}
"""


@pytest.fixture()
def tiny(tmp_path: Path) -> Path:
    p = tmp_path / "tiny.yaml"
    p.write_text(TINY)
    return p


def test_run_writes_the_report_and_the_plots(
    tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "r.json"
    rc = main(
        [
            "run",
            str(tiny),
            "--report",
            str(out),
            "--plot",
            str(tmp_path / "plots"),
            "--preplan-generations",
            "5",
            "--valuation",
            "marginal",
            "--seed",
            "4",
        ]
    )
    assert rc == 0
    rep = json.loads(out.read_text())
    assert set(REPORT_FIELDS) <= set(rep)
    assert rep["planner"] == "marginal" and rep["seed"] == 4 and rep["scenario"] == "tiny"
    for name in ("map.png", "gantt.png", "coverage.png"):
        assert (tmp_path / "plots" / name).stat().st_size > 1000
    assert "tiny" in capsys.readouterr().out


def test_batch_runs_both_valuations_one_report_per_line(tiny: Path, tmp_path: Path) -> None:
    d = tmp_path / "scen"
    d.mkdir()
    (d / "a.yaml").write_text(TINY)
    out = tmp_path / "res.jsonl"
    rc = main(["batch", str(d), "--valuation", "both", "--output", str(out), "--preplan-generations", "5"])
    assert rc == 0
    lines = out.read_text().splitlines()
    assert [json.loads(x)["planner"] for x in lines] == ["global", "marginal"]


def _fails(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as exc:  # argparse errors
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


def _returns_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.startswith("error:")
    return err


def test_missing_scenario_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    err = _returns_2(["run", str(tmp_path / "nope.yaml")], capsys)
    assert "nope.yaml" in err


def test_invalid_scenario_lists_every_fault(capsys: pytest.CaptureFixture[str]) -> None:
    bad = Path(__file__).parent / "data" / "ten_faults.yaml"
    err = _returns_2(["run", str(bad)], capsys)
    assert len([ln for ln in err.splitlines() if ln.startswith("error:")]) >= 5


def test_batch_refuses_a_bad_file_before_running_anything(
    tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("version: 1\nname: x\n")
    out = tmp_path / "res.jsonl"
    err = _returns_2(["batch", str(tiny), str(bad), "--output", str(out)], capsys)
    assert "bad.yaml" in err and not out.exists()


def test_batch_empty_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    err = _returns_2(["batch", str(tmp_path), "--output", str(tmp_path / "r.jsonl")], capsys)
    assert "no *.yaml" in err


@pytest.mark.parametrize(
    "argv",
    [
        ["run", "paper-4x12", "--valuation", "cheapest"],
        ["run", "paper-4x12", "--loss", "1.5"],
        ["run", "paper-4x12", "--dt", "-1"],
        ["run", "paper-4x12", "--seed", "-1"],
        ["run", "paper-4x12", "--preplan-generations", "0"],
        ["batch", "x.yaml"],  # --out is required
        ["table1", "--seeds", "zero"],
        ["safety", "--first", "-1"],
    ],
)
def test_bad_options(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    _fails(argv, capsys)


def test_a_time_step_too_fine_for_the_time_cap_is_refused_before_any_work(
        capsys: pytest.CaptureFixture[str]) -> None:
    """--dt 1e-9 over a 3 h cap would record 1e13 steps: refused naming both options, exit 2 (it
    raised MemoryError)."""
    err = _returns_2(["run", "paper-4x12", "--dt", "1e-9", "--agent-period", "1"], capsys)
    assert "--dt / --time-cap" in err and "limit of" in err


def test_agent_period_below_dt_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    err = _returns_2(["run", "paper-4x12", "--dt", "1.0", "--agent-period", "0.5"], capsys)
    assert "--agent-period" in err


@pytest.mark.parametrize("value", ["-1", "nan"])
def test_a_negative_upload_time_is_refused(value: str, capsys: pytest.CaptureFixture[str]) -> None:
    err = _returns_2(["run", "paper-4x12", "--upload-s", value], capsys)
    assert "--upload-s" in err


def test_experiments_page_sets_our_numbers_beside_the_papers(tmp_path: Path) -> None:
    runs = [
        Run(k, 0, v, mean, mean + 100, 0, 0, 0, 0.999, 1, 1.0, mean + 100, "agent")
        for k, (g, m) in ((9, (2000.0, 2500.0)),)
        for v, mean in (("global", g), ("marginal", m))
    ]
    text = write_experiments(runs, tmp_path / "E.md", seeds=1).read_text()
    row = next(ln for ln in text.splitlines() if ln.startswith("| 9 |"))
    assert "2190" in row and "2890" in row and "24.2 %" in row  # the paper's
    assert "2000" in row and "2500" in row and "+20.0 %" in row  # ours


def test_safety_from_another_first_scenario_names_it_in_its_table(tmp_path: Path) -> None:
    out = tmp_path / "exp.md"
    rc = main(["safety", "--first", "49", "--scenarios", "1", "--preplan-generations", "5",
               "--output", str(out)])
    assert rc == 0
    text = out.read_text()
    assert "| safety-s49 |" in text and "| safety-s0 |" not in text
    assert (tmp_path / "img" / "safety_with_correction.png").exists()
