"""``comap-gcs fleet start|hold|resume|rtl [--vehicle ID]``: the ground station's command reaches the
companions over Zenoh as a ``gcs/command`` for that vehicle (or for every vehicle), and bad input is
exit 2 naming the field."""

from __future__ import annotations

import json

import pytest
from waiting import until

from common import keys
from common.messages import Command
from gcs.cli import main
from mesh.zenoh_bus import ZenohBus, ZenohConfig, free_tcp_port

F = "fleetcmd"


@pytest.mark.integration
@pytest.mark.parametrize(("action", "kind"),
                         [("resume", "resume"), ("rtl", "return"), ("relaunch", "relaunch")])
def test_the_command_reaches_the_vehicle_it_names(action: str, kind: str) -> None:
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    with ZenohBus("U1", fleet=F, config=ZenohConfig(listen=(ep,))) as vehicle:
        assert main(["fleet", action, "--vehicle", "U1", "--fleet", F, "--zenoh-connect", ep,
                     "--timeout", "20", "--insecure"]) == 0
        got: list[tuple[str, object]] = []
        until(lambda: bool(got), poke=lambda: got.extend((k, m) for k, m in vehicle.drain_keyed()
                                                          if isinstance(m, Command)), every_s=0.05)
    assert got, "no gcs/command arrived"
    key, msg = got[0]
    assert key == keys.gcs_command(F)
    assert isinstance(msg, Command) and msg.command == kind and msg.target == "U1" and msg.sender == "gcs"


@pytest.mark.integration
def test_without_a_vehicle_the_command_is_for_every_vehicle() -> None:
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    with ZenohBus("U2", fleet=F, config=ZenohConfig(listen=(ep,))) as vehicle:
        assert main(["fleet", "start", "--fleet", F, "--zenoh-connect", ep, "--timeout", "20",
                     "--insecure"]) == 0
        got: list[object] = []
        until(lambda: bool(got), poke=lambda: got.extend(m for _, m in vehicle.drain_keyed()
                                                          if isinstance(m, Command)), every_s=0.05)
    assert got, "no gcs/command arrived"
    assert all(isinstance(m, Command) and m.command == "start" and m.target is None for m in got)


@pytest.mark.integration
def test_json_says_what_was_sent(capsys: pytest.CaptureFixture[str]) -> None:
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    with ZenohBus("U2", fleet=F, config=ZenohConfig(listen=(ep,))):
        assert main(["fleet", "relaunch", "--vehicle", "U2", "--json", "--fleet", F, "--zenoh-connect", ep,
                     "--timeout", "20", "--repeat", "2", "--insecure"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc == {"fleet": F, "action": "relaunch", "command": "relaunch", "target": "U2",
                   "key": keys.gcs_command(F), "repeat": 2, "sent": True, "error": None}
    code = main(["fleet", "relaunch", "--vehicle", "U9", "--json", "--fleet", F, "--zenoh-listen",
                 f"tcp/127.0.0.1:{free_tcp_port()}", "--timeout", "0.5", "--insecure"])
    out = capsys.readouterr()
    assert code == 1 and json.loads(out.out)["sent"] is False and "U9 is not on the mesh" in out.err


@pytest.mark.integration
def test_a_vehicle_not_on_the_mesh_gets_nothing_and_it_says_so(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["fleet", "hold", "--vehicle", "U9", "--fleet", F, "--zenoh-listen",
                 f"tcp/127.0.0.1:{free_tcp_port()}", "--timeout", "0.5", "--insecure"])
    assert code == 1 and "U9 is not on the mesh" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["fleet", "hold", "--vehicle", "U*"],
                                  ["fleet", "hold", "--vehicle", "U1/x"],
                                  ["fleet", "hold", "--vehicle", "U1", "--fleet", "a/b"]])
def test_a_bad_name_is_exit_2(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*argv, "--insecure"]) == 2
    assert "cannot be a Zenoh key chunk" in capsys.readouterr().err


def test_without_keys_or_insecure_it_refuses(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["fleet", "resume", "--vehicle", "U1"]) == 2
    assert "--keys" in capsys.readouterr().err
