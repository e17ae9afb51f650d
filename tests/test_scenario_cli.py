"""``comap-gcs validate``: every fault with its path and exit 2, or a summary and exit 0; no traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from gcs.cli import main

DATA = Path(__file__).parent / "data"
REPO = Path(__file__).resolve().parents[1]

TEN_FAULTS = [
    ("vehicles[0].speed", "must be > 0, got -3"),
    ("vehicles[1].sped", "unknown key"),
    ("vehicles[1].pitch_limits", "min < 0 < max"),
    ("vehicles[2].airframe", "unknown airframe 'fixed-wing-z'"),
    ("vehicles[3].start", "outside the region"),
    ("areas[0].holes[0]", "is not strictly inside the polygon"),
    ("areas[1].overlap", "in [0, 0.9]"),
    ("areas[2].sensors", "no vehicle can map it"),
    ("key_targets[0].position", "outside the region"),
    ("obstacles[0].radius", "finite"),
]


def _check_ten(stderr: str) -> None:
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 10, stderr
    assert all(ln.startswith("error: ") for ln in lines)
    for path, text in TEN_FAULTS:
        assert any(ln.startswith(f"error: {path}: ") and text in ln for ln in lines), (path, stderr)
    assert "Traceback" not in stderr


def test_ten_faults_all_reported_in_process(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(DATA / "ten_faults.yaml")]) == 2
    out = capsys.readouterr()
    _check_ten(out.err)
    assert out.out == ""


def test_ten_faults_all_reported_as_a_subprocess() -> None:
    script = REPO / ".venv" / "bin" / "comap-gcs"
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "gcs.cli"]
    proc = subprocess.run([*cmd, "validate", str(DATA / "ten_faults.yaml")], capture_output=True, text=True,
                          timeout=60, cwd=REPO)
    assert proc.returncode == 2
    _check_ten(proc.stderr)


def test_valid_builtin_prints_a_one_screen_summary(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", "builtin:paper-4x12"]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert len(lines) <= 40 and max(len(ln) for ln in lines) <= 140
    assert lines[0].startswith("paper-4x12: valid scenario")
    assert "4000 x 3000 m" in out and "vehicles: 4" in out and "areas: 12" in out
    assert "key targets: 6" in out and "obstacles: 4 (2 spheres, 2 cylinders)" in out
    u1 = next(ln for ln in lines if ln.split()[:1] == ["U1"])
    assert "fixed-wing-a" in u1 and "fixed_wing" in u1 and " 95 " in u1 and "lidar,rgb" in u1 and "5400" in u1
    a5 = next(ln for ln in lines if ln.split()[:1] == ["A5"])
    assert a5.rstrip().endswith("U1  (only)")


def test_summary_of_a_file(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(DATA / "scenario_md_example.yaml")]) == 0
    assert "paper-4x12-k6: valid scenario" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("content", "expect"),
    [
        (None, "no such file"),
        (b"- just\n- a list\n", "must be a YAML mapping"),
        (b"name: [unclosed\n", "YAML syntax error at line"),
        (b"\x89PNG\r\n\x1a\n\x00\x00\xff", "not a text file"),
        (b"", "got empty"),
        (b"42\n", "must be a YAML mapping"),
    ],
)
def test_bad_input_is_a_message_and_exit_2_never_a_traceback(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes | None, expect: str
) -> None:
    path = tmp_path / "s.yaml"
    if content is not None:
        path.write_bytes(content)
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and expect in err and "Traceback" not in err


def test_airframes_option_points_at_another_profile_directory(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["validate", "--airframes", str(tmp_path), "paper-4x12"]) == 0  # built-ins fall back
    capsys.readouterr()
    assert main(["validate", "--airframes", str(tmp_path), str(DATA / "scenario_md_example.yaml")]) == 2
    assert "unknown airframe 'fixed-wing-a'" in capsys.readouterr().err


# ---- shared launch sites ---------------------------------------------------------------------------

SHARED = DATA / "shared_launch.yaml"


def test_a_shared_launch_site_is_accepted_with_a_warning_saying_how_the_fleet_takes_off(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(SHARED)]) == 0
    out = capsys.readouterr()
    assert out.out.startswith("shared-launch-4x12: valid scenario")
    warnings = [ln for ln in out.err.splitlines() if ln.strip()]
    assert len(warnings) == 1
    assert warnings[0].startswith("warning: vehicles U1, U2, U3, U4 share a launch site")
    assert "starts 8-55 m apart" in warnings[0]
    # the order (fastest first) and each one's time at its start pose
    assert warnings[0].index("U1 at +0 s") < warnings[0].index("U3 at +") < warnings[0].index("U2 at +") \
        < warnings[0].index("U4 at +")


def test_a_shared_start_inside_an_obstacles_keep_out_is_refused_by_the_cli(tmp_path: Path) -> None:
    tower = "\n  - {id: O9, center: [330, 280, 50], radius: 20, height: 150}"
    text = SHARED.read_text().replace("obstacles:", "obstacles:" + tower, 1)
    bad = tmp_path / "keep_out.yaml"
    bad.write_text(text)
    script = REPO / ".venv" / "bin" / "comap-gcs"
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "gcs.cli"]
    proc = subprocess.run([*cmd, "validate", str(bad)], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 2 and proc.stdout == ""
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert lines and all(ln.startswith("error: vehicles[") for ln in lines), proc.stderr
    assert any(ln.startswith("error: vehicles[3].start: is ")
               and "from obstacle O9, inside the safety radius 25 m" in ln for ln in lines), proc.stderr
    assert "Traceback" not in proc.stderr and "share a launch site" not in proc.stderr
