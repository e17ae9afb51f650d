"""Hostile scenario and plan files are refused with the field path (exit 2), never a traceback or a
hang; outputs are written atomically, never over an input, and a full disk keeps the old file."""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path

import pytest
import yaml

from common import fileio, limits
from common.errors import ScenarioError
from common.inputs import load_json, read_bounded, scan_yaml
from common.scenario import parse_scenario_yaml
from gcs.cli import main
from gcs.preplan.problem import CostModelTimeout, build_problem

DATA = Path(__file__).parent / "data"
BASE = (DATA / "scenario_md_example.yaml").read_text()


def _cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    rc = main(list(argv))
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err


def _with(path: tuple[object, ...], value: object) -> str:
    d = yaml.safe_load(BASE)
    node = d
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return yaml.safe_dump(d, sort_keys=False)


@pytest.mark.parametrize(("path", "value", "field", "text"), [
    (("vehicles", 0, "swath_width"), 1e-300, "vehicles[0].swath_width", "must be >= 1"),
    (("areas", 0, "overlap"), 0.9999, "areas[0].overlap", "in [0, 0.9]"),
    (("vehicles", 0, "speed"), 1e6, "vehicles[0].speed", "must be <= 150"),
    (("vehicles", 0, "endurance"), 1e300, "vehicles[0].endurance", "must be <="),
    (("region", "width"), 1e9, "region.width", "must be <="),
    (("vehicles", 0, "max_turn_rate"), 0.3, "vehicles[0].max_turn_rate", "must be >= 0.5"),
    (("key_targets", 0, "survey_time"), 1e9, "key_targets[0].survey_time", "must be <="),
])
def test_physically_absurd_values_are_refused_with_their_field(path: tuple[object, ...], value: float,
                                                                field: str, text: str) -> None:
    with pytest.raises(ScenarioError) as exc:
        parse_scenario_yaml(_with(path, value))
    assert any(f.path == field and text in f.message for f in exc.value.faults), exc.value.faults


def test_a_turn_radius_beyond_the_limit_is_refused() -> None:
    d = yaml.safe_load(BASE)
    d["vehicles"][0].update(speed=100, max_turn_rate=1)  # 5.7 km
    with pytest.raises(ScenarioError) as exc:
        parse_scenario_yaml(yaml.safe_dump(d))
    assert [f.path for f in exc.value.faults] == ["vehicles[0].max_turn_rate"]
    assert "turn radius" in exc.value.faults[0].message


def test_an_area_that_needs_too_many_lines_is_refused_before_laying_them() -> None:
    d = yaml.safe_load(BASE)
    d["vehicles"][0]["swath_width"] = 1.0
    d["areas"][0]["overlap"] = 0.9  # 0.1 m apart over a 640 m diagonal: 6400 lines
    with pytest.raises(ScenarioError) as exc:
        parse_scenario_yaml(yaml.safe_dump(d))
    fault = exc.value.faults[0]
    assert fault.path == "areas[0]" and "coverage lines" in fault.message
    assert str(limits.MAX_LINES_PER_AREA) in fault.message


def test_counts_beyond_the_limits_are_refused() -> None:
    d = yaml.safe_load(BASE)
    d["obstacles"] = [{"id": f"O{i}", "center": [2100, 1400, 100], "radius": 1}
                      for i in range(limits.MAX_OBSTACLES + 1)]
    with pytest.raises(ScenarioError) as exc:
        parse_scenario_yaml(yaml.safe_dump(d))
    assert exc.value.faults[0].path == "obstacles" and "limit" in exc.value.faults[0].message


@pytest.mark.parametrize(("text", "field", "what"), [
    ("seed: " + "9" * 5000 + "\n", "seed", "digits"),
    ("a: " + "[" * 5000 + "]" * 5000 + "\n", "a", "nested deeper"),
    ('name: "x\\0y"\n', "name", "NUL"),
    ("name: " + "x" * 10_000 + "\n", "name", "characters long"),
])
def test_the_yaml_scan_names_the_field_before_anything_is_built(text: str, field: str, what: str) -> None:
    faults = scan_yaml(text)
    assert faults and faults[0].path.startswith(field) and what in faults[0].message, faults
    with pytest.raises(ScenarioError):
        parse_scenario_yaml(text)


def test_special_files_are_refused_without_reading_them(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    fifo = tmp_path / "s.yaml"
    os.mkfifo(fifo)  # opening it for reading would block for ever
    for path, text in ((str(fifo), "not a regular file"), ("/dev/zero", "not a regular file"),
                       (str(tmp_path), "directory")):
        rc, err = _cli(capsys, "validate", path)
        assert rc == 2 and text in err
    big = tmp_path / "big.yaml"
    with big.open("wb") as fh:
        fh.truncate(limits.MAX_SCENARIO_BYTES + 1)
    assert read_bounded(big, limits.MAX_SCENARIO_BYTES)[0] is None
    rc, err = _cli(capsys, "validate", str(big))
    assert rc == 2 and "limit" in err


def _plan_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> Path:
    scen = tmp_path / "s.yaml"
    scen.write_text(BASE)
    out = tmp_path / "plan.json"
    rc, err = _cli(capsys, "plan", str(scen), "-o", str(out), "--generations", "5", "--time-limit", "600",
                   "--quiet")
    assert rc == 0, err
    return out


@pytest.mark.parametrize(("source", "text"), [("/dev/zero", "not a regular file"), ("/", "directory"),
                                               ("", "must be a path")])
def test_a_plan_whose_scenario_source_is_a_special_file_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], source: str, text: str) -> None:
    plan = _plan_file(tmp_path, capsys)
    d = json.loads(plan.read_text())
    d["metadata"]["scenario_source"] = source
    plan.write_text(json.dumps(d))
    rc, err = _cli(capsys, "export", str(plan), "--format", "qgc", "-o", str(tmp_path / "m"))
    assert rc == 2 and "metadata.scenario_source" in err and text in err


def test_plan_json_limits_name_the_field() -> None:
    data, problems = load_json('{"seed": ' + "9" * 5000 + ', "x": [1]}', "p.json")
    assert data is None and problems[0].startswith("seed:") and "digits" in problems[0]
    data, problems = load_json("[" * 10_000 + "]" * 10_000, "p.json")
    assert data is None and "nested deeper" in problems[0]


def test_an_output_that_is_an_input_is_refused_and_left_alone(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    scen = tmp_path / "s.yaml"
    scen.write_text(BASE)
    rc, err = _cli(capsys, "plan", str(scen), "-o", str(scen), "--generations", "5", "--time-limit", "600",
                   "--quiet")
    assert rc == 2 and "is an input" in err
    assert scen.read_text() == BASE
    plan = _plan_file(tmp_path, capsys)
    before = plan.read_bytes()
    rc, err = _cli(capsys, "show", str(plan), "--plot", str(plan))
    assert rc == 2 and plan.read_bytes() == before
    link = tmp_path / "U1.plan"
    link.symlink_to(plan)  # export would write U1.plan: through the link, over the plan itself
    rc, err = _cli(capsys, "export", str(link), "--format", "qgc", "-o", str(tmp_path))
    assert rc == 2 and "is an input" in err and plan.read_bytes() == before


def test_a_full_disk_keeps_the_old_plan_and_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    plan = _plan_file(tmp_path, capsys)
    before = plan.read_bytes()
    scen = tmp_path / "s.yaml"

    def no_space(fd: int) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(fileio.os, "fsync", no_space)
    rc, err = _cli(capsys, "plan", str(scen), "-o", str(plan), "--generations", "5", "--time-limit", "600",
                   "--quiet")
    assert rc == 2 and "No space left" in err and str(plan) in err
    assert plan.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plan.json", "s.yaml"]  # no temp file left


def test_the_old_file_stays_whole_until_the_new_one_is_complete(tmp_path: Path) -> None:
    target = tmp_path / "out.json"
    target.write_text("old")
    with fileio.atomic_open(target) as fh:
        fh.write("new " * 1000)
        assert target.read_text() == "old"  # a kill here leaves the old file, not a 0-byte one
    assert target.read_text() == "new " * 1000
    with pytest.raises(RuntimeError), fileio.atomic_open(target) as fh:
        fh.write("half")
        raise RuntimeError("killed")
    assert target.read_text() == "new " * 1000
    assert [p.name for p in tmp_path.iterdir()] == ["out.json"]


def test_the_cost_model_stops_when_asked(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    scenario = parse_scenario_yaml(BASE)
    with pytest.raises(CostModelTimeout):
        build_problem(scenario, should_stop=lambda: True)
    scen = tmp_path / "s.yaml"
    scen.write_text(BASE)
    rc, err = _cli(capsys, "plan", str(scen), "--time-limit", "1e-9", "--quiet")
    assert rc == 2 and "--time-limit" in err


def test_the_lines_of_every_vehicle_and_area_together_are_bounded() -> None:
    d = yaml.safe_load(BASE)
    d["region"] = {"width": 100_000, "height": 100_000}
    xs = range(1000, 90000, 9000)
    d["areas"] = [{"id": f"A{i}", "polygon": [[x, 5000], [x + 8000, 5000], [x + 8000, 13000], [x, 13000]],
                   "altitude": 100, "sensors": ["rgb"], "overlap": 0.0} for i, x in enumerate(xs)]
    d["vehicles"][0]["swath_width"] = 30.0  # 11.3 km diagonal / 30 m: 377 lines an area, 3770 in all: fine
    parse_scenario_yaml(yaml.safe_dump(d))
    d["vehicles"] = [{**d["vehicles"][0], "id": f"U{j}", "start": [200 + 100 * j, 150, 100, 45]}
                     for j in range(6)]
    with pytest.raises(ScenarioError) as exc:  # six of them: 22 620 lines
        parse_scenario_yaml(yaml.safe_dump(d))
    assert [f.path for f in exc.value.faults] == ["areas"]
    assert str(limits.MAX_TOTAL_LINES) in exc.value.faults[0].message


def test_a_raw_nul_byte_is_a_fault_not_a_traceback(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "s.yaml"
    p.write_bytes(BASE.encode().replace(b"paper", b"pa\x00per", 1))
    rc, err = _cli(capsys, "validate", str(p))
    assert rc == 2 and "not valid YAML" in err


def test_plan_gaps_refuses_to_write_over_its_run_report(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    scen = tmp_path / "s.yaml"
    scen.write_text(BASE)
    report = tmp_path / "r.json"
    report.write_text("{}")
    rc, err = _cli(capsys, "plan", str(scen), "--gaps", str(report), "-o", str(report), "--quiet")
    assert rc == 2 and "is an input" in err and report.read_text() == "{}"
    rc, err = _cli(capsys, "plan", str(scen), "--gaps", str(report), "--gaps-scenario", str(scen), "--quiet")
    assert rc == 2 and "is an input" in err and scen.read_text() == BASE
