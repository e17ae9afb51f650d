"""``comap-gcs upload --start`` is the operator's decision: it asks on a terminal, refuses without
one unless ``--yes``, and sends nothing to a vehicle until it has the go."""

from __future__ import annotations

import io
import json
from pathlib import Path

import pytest
from test_upload import small_plan

from gcs.cli import main
from gcs.commands.upload import confirm_start
from sitl_mock.server import free_udp_port


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.fixture
def plan_file(tmp_path: Path) -> Path:
    p = tmp_path / "plan.json"
    p.write_text(json.dumps(small_plan()))
    return p


def test_start_without_a_terminal_or_yes_is_exit_2_and_says_pass_yes(
        plan_file: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO("y\n"))  # not a terminal, even if it says y
    code = main(["upload", str(plan_file), "--start", "--link", f"U1=udpin:127.0.0.1:{free_udp_port()}"])
    err = capsys.readouterr().err
    assert code == 2
    assert "--yes" in err and "not a terminal" in err


def test_declining_on_a_terminal_sends_nothing(
        plan_file: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr("sys.stdin", _Tty("n\n"))
    code = main(["upload", str(plan_file), "--start", "--timeout", "0.3",
                 "--link", f"U1=udpin:127.0.0.1:{free_udp_port()}",
                 "--link", f"U2=udpin:127.0.0.1:{free_udp_port()}"])
    captured = capsys.readouterr()
    assert code == 1
    assert "Start 2 vehicles? [y/N]" in captured.err and "U1, U2" in captured.err
    assert "not started" in captured.err
    assert "no heartbeat" not in captured.out  # it never waited for a vehicle: nothing was sent


@pytest.mark.parametrize(("answer", "go"), [("y\n", True), ("YES\n", True), ("\n", False), ("no\n", False),
                                            ("", False)])
def test_only_a_yes_on_the_terminal_starts(answer: str, go: bool) -> None:
    out = io.StringIO()
    assert confirm_start(["U1"], yes=False, stdin=_Tty(answer), out=out) is go
    assert "Start 1 vehicle? [y/N]" in out.getvalue()


def test_yes_starts_without_asking() -> None:
    out = io.StringIO()
    assert confirm_start(["U1", "U2"], yes=True, stdin=io.StringIO(""), out=out)
    assert out.getvalue() == ""
