"""A fast subset of ``make fuzz`` (tests/fuzz_inputs.py): seeded hostile scenarios, plans, MAVLink
datagrams and mesh messages. Every CLI run in-process must end in exit 0 or 2 with a message, never a
traceback; the mock autopilot must keep answering and hold no internal error; a hostile message is
refused (or taken) by the decoder, the bus and the agent without raising."""

from __future__ import annotations

from pathlib import Path

import pytest
from fuzz_inputs import (
    Runner,
    Tally,
    fuzz_geo,
    fuzz_link,
    fuzz_mavlink,
    fuzz_messages,
    fuzz_plans,
    fuzz_profiles,
    fuzz_scenarios,
    judge,
    semantic_mutant,
)

BOUND_S = 20.0  # a hang detector, not a speed test: a healthy run takes well under a second


def _report(tally: Tally) -> str:
    return "\n".join(f"{r.fuzzer} [{r.cls}] {r.command}: {r.verdict} {r.detail}" for r in tally.bad())


def test_the_judge_calls_a_traceback_a_crash_and_a_silent_refusal_too() -> None:
    assert judge(2, "Traceback (most recent call last):\n  x\nValueError: boom\n", (0, 2))[0] == "crash"
    assert judge(2, "", (0, 2))[0] == "crash"
    assert judge(1, "error: x\n", (0, 2))[0] == "crash"
    assert judge(None, "", (0, 2))[0] == "hang"
    assert judge(2, "error: vehicles[0].speed: must be > 0\n", (0, 2))[0] == "refused"


def test_hostile_scenarios_are_refused_or_planned(tmp_path: Path) -> None:
    tally = Tally()
    fuzz_scenarios(60, 11, Runner(in_process=True), tmp_path, tally, sim_every=0, log=lambda s: None)
    assert len([r for r in tally.results if r.command == "validate"]) == 60
    assert not tally.bad(), _report(tally)
    verdicts = {r.verdict for r in tally.results}
    assert {"ok", "refused"} <= verdicts  # the mutations reach both sides of the validator
    assert max(r.seconds for r in tally.results) < BOUND_S


def test_scenarios_of_the_semantic_classes_are_refused_or_planned(tmp_path: Path) -> None:
    """Ids in other scripts or repeated, zero and negative ranges, an obstacle over an area, targets
    off the map, aliases inside fields, explicit YAML tags."""
    tally = Tally()
    fuzz_scenarios(40, 15, Runner(in_process=True), tmp_path, tally, sim_every=0, log=lambda s: None,
                   mutant=semantic_mutant, fuzzer="semantic")
    assert len([r for r in tally.results if r.command == "validate"]) == 40
    assert not tally.bad(), _report(tally)
    assert {"ok", "refused"} <= {r.verdict for r in tally.results}


def test_hostile_profiles_are_refused_or_flown(tmp_path: Path) -> None:
    tally = Tally()
    fuzz_profiles(12, 16, Runner(in_process=True), tmp_path, tally, time_cap_s=60.0, log=lambda s: None)
    assert len(tally.results) == 12
    assert not tally.bad(), _report(tally)
    assert "refused" in {r.verdict for r in tally.results}


def test_extreme_telemetry_at_the_companion_link_never_reaches_the_agent() -> None:
    """Every field of the autopilot's telemetry at an extreme of its type: the link drops what no
    vehicle reports, its own state stays finite and on the map, the agent steps on it."""
    tally = Tally()
    rep = fuzz_link(300, 17, tally, log=lambda s: None)
    assert not tally.bad(), _report(tally)
    assert rep["verdicts"] == {"ok": 300} and rep["dropped"] > 0


def test_hostile_plans_are_refused_or_shown(tmp_path: Path) -> None:
    tally = Tally()
    fuzz_plans(30, 12, Runner(in_process=True), tmp_path, tally, log=lambda s: None)
    assert len(tally.results) == 30
    assert not tally.bad(), _report(tally)
    assert max(r.seconds for r in tally.results) < BOUND_S


def test_hostile_gis_files_are_refused_or_imported(tmp_path: Path) -> None:
    tally = Tally()
    fuzz_geo(40, 14, Runner(in_process=True), tmp_path, tally, log=lambda s: None)
    assert len([r for r in tally.results if r.command == "scenario new"]) == 40
    assert not tally.bad(), _report(tally)
    assert {"ok", "refused"} <= {r.verdict for r in tally.results}  # both sides of the reader
    assert max(r.seconds for r in tally.results) < BOUND_S


@pytest.mark.integration
def test_hostile_datagrams_leave_the_mock_autopilot_answering(tmp_path: Path) -> None:
    rep = fuzz_mavlink(3000, 13, subprocess_mock=False, work=tmp_path, check_every=1000, rate_hz=6000.0,
                       idle_wait_s=5.5, log=lambda s: None, extreme=500)
    assert rep.datagrams == 3500 and rep.by_class["extreme_fields"] == 500
    assert rep.checks >= 5
    assert not rep.failures, rep.failures
    assert rep.mock_stats["messages_in"] > 1000  # the datagrams were decoded and handled, not all dropped
    assert rep.mock_stats["malformed"] > 0


def test_hostile_mesh_messages_are_refused_by_decoder_bus_and_agent_without_a_crash() -> None:
    tally = Tally()
    rep = fuzz_messages(400, 14, tally, log=lambda s: None)
    assert not tally.bad(), _report(tally)
    assert len(tally.results) == 400
    assert {"ok", "refused"} <= set(rep["verdicts"])  # the mutations reach both sides of the decoder
    assert rep["verdicts"]["refused"] > 200
    assert rep["bus_balanced"] and rep["bus"]["malformed"] > 0 and rep["bus"]["delivered"] > 0
    assert rep["agent_malformed"] >= rep["verdicts"]["refused"]  # every refused frame counted there too
    assert rep["agent_steps_after"]
