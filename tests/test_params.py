"""Parameter profiles (companion.params): the shipped ones, refusing bad ones, --profile."""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import replace
from fnmatch import fnmatch
from pathlib import Path
from typing import Any

import pytest
import yaml

from common.lines import Line
from common.orbits import OrbitParams
from common.plan import Plan, VehiclePlan
from common.types import Area, Obstacle, Region, Scenario, Vehicle
from companion import params as cp
from companion.agent import AgentParams
from companion.correction import CorrectionParams
from companion.params import (
    KINDS,
    Profile,
    ProfileError,
    agent_params_for,
    dump_profile,
    load_profile,
    parse_profile,
    profile_for_kind,
    shipped_profile_path,
    value_range,
)
from experiments.sim_safety import factory_for
from sitl_mock.fleetsim import FleetSim, SimParams
from sitl_mock.report import build_report

ROOT = Path(__file__).resolve().parents[1]
D = math.radians


def vehicle(kind: str = "fixed_wing", vid: str = "U1") -> Vehicle:
    return Vehicle(id=vid, start_m=(0.0, 0.0, 120.0), start_heading_rad=0.0, speed_m_s=20.0,
                   max_turn_rate_rad_s=D(12), max_pitch_rate_rad_s=D(8), pitch_min_rad=D(-15),
                   pitch_max_rad=D(20), sensing_range_m=300.0, comm_range_m=3000.0, safety_radius_m=60.0,
                   swath_width_m=100.0, sensors=frozenset({"rgb"}), endurance_s=5400.0, kind=kind)


# a multirotor flies about half as fast as a fixed wing: the correction's reach along a line and the
# mapping line an optimiser re-join may skip are the same seconds of its flight (docs/safety.md)
MULTIROTOR = {"maneuver_cut_max_m": 150.0, "skip_slack_m": 20.0, "skip_growth_m_s": 2.5}


@pytest.mark.parametrize("kind", KINDS)
def test_the_shipped_profiles_hold_the_parameters_the_runs_fly(kind: str) -> None:
    prof = load_profile(kind)
    own = MULTIROTOR if kind == "multirotor" else {}
    assert prof.agent == replace(AgentParams(), correction_params=replace(CorrectionParams(), **own))
    assert load_profile(str(shipped_profile_path(kind))).agent == prof.agent  # by name or by file
    # the simulator's agents (run, soak, safety) fly exactly these, with the run's own choices
    sc = Scenario("one", Region(2000.0, 2000.0), (vehicle(kind),), (), (), ())
    fac = factory_for(sc, correction=False)
    home = (Line("navigation", None, (0.0, 0.0, 120.0), (500.0, 0.0, 120.0), 0.0, 0.0),)
    built = fac(vehicle(kind), VehiclePlan("U1", home, 20.0), "marginal", "sim").params
    assert built == AgentParams(valuation="marginal", correction=False,
                                correction_params=CorrectionParams(neighbour_safety_radius_m=60.0, **own))


def test_a_multirotor_profile_reaches_as_many_seconds_along_a_line_as_a_fixed_wing_one() -> None:
    fixed, multi = (load_profile(k).agent.correction_params for k in ("fixed_wing", "multirotor"))
    for key in MULTIROTOR:
        assert getattr(multi, key) == getattr(fixed, key) / 2, key  # ~10-12 m/s against ~18-20 m/s


def test_the_shipped_profiles_are_package_data_and_name_every_key() -> None:
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    for kind in KINDS:
        rel = f"profiles/{kind}.yaml"
        assert any(fnmatch(rel, g) for g in data["companion"]), rel  # in a fresh install too
        doc = yaml.safe_load(shipped_profile_path(kind).read_text())
        full = dump_profile(load_profile(kind).agent, kind)
        assert doc == yaml.safe_load(yaml.safe_dump(full))  # every key, in full


def test_a_profile_round_trips_and_a_key_left_out_keeps_its_default() -> None:
    changed = replace(AgentParams(), endurance_margin_s=90.0, correction_params=replace(
        CorrectionParams(), margin_m=9.0, detour_turn_in=(1.0, 2.0)),
        orbit=replace(OrbitParams(), margin_m=9.0))
    assert parse_profile(dump_profile(changed, "fixed_wing")) == changed
    wider = parse_profile({"correction": {"margin_m": 9.0}})
    assert wider.correction_params.margin_m == 9.0
    assert wider.orbit.margin_m == 9.0  # a safe orbit keeps the correction's own margin
    assert parse_profile({}) == AgentParams()


@pytest.mark.parametrize(("text", "message"), [
    ("correction:\n  margin_mm: 3\n", "correction.margin_mm: unknown key of CorrectionParams"),
    ("rhc:\n  horizon_steps: 2.5\n", "rhc.horizon_steps: must be an integer, got 2.5"),
    ("correction:\n  detour: 1\n", "correction.detour: must be true or false, got 1"),
    ("agent:\n  auction:\n    claim_ttl_s: soon\n",
     "agent.auction.claim_ttl_s: must be a number, got 'soon'"),
    ("correction:\n  detour_turn_in: 1.0\n", "correction.detour_turn_in: must be a list"),
    ("agent:\n  valuation: marginal\n", "agent.valuation: set by the run, not a profile"),
    ("agent:\n  orbit:\n    margin_m: 3\n", "agent.orbit.margin_m: derived from correction.margin_m"),
    ("correction:\n  max_horizon_steps: 1\n", "correction: max_horizon_steps must be >= rhc.horizon_steps"),
    ("rhcs: {}\n", "rhcs: unknown section"),
    ("- 1\n", "a profile is a mapping"),
    ("rhc: [1\n", "YAML syntax error"),
    # read as a scenario is: scanned before it is built, duplicate keys refused
    ("agent:\n  n_entry: " + "9" * 5000 + "\n", "agent.n_entry: is an integer of 5000 characters"),
    ("agent:\n  x: " + "[" * 5000 + "]" * 5000 + "\n", "nested deeper than the limit"),
    ("agent:\n  n_entry: 24\n  n_entry: 25\n", "agent.n_entry: duplicate key"),
])
def test_a_bad_profile_is_refused_naming_the_file_and_the_key(tmp_path: Path, text: str,
                                                              message: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ProfileError) as err:
        load_profile(str(path))
    assert str(path) in str(err.value) and message in str(err.value)
    with pytest.raises(ProfileError, match="no such file"):
        load_profile(str(tmp_path / "missing.yaml"))
    with pytest.raises(ProfileError, match="shipped: fixed_wing, multirotor"):
        load_profile("glider")


@pytest.mark.parametrize("key", sorted(cp.REMOVED))
def test_a_profile_that_sets_a_removed_key_is_refused_naming_it(tmp_path: Path, key: str) -> None:
    """A key that is no longer a parameter is refused with its name and what became of it, not read
    as unknown and not silently dropped: a value someone chose must not vanish without a word."""
    section, *inner, name = key.split(".")
    text = f"{section}:\n" + "".join(f"{'  ' * (i + 1)}{k}:\n" for i, k in enumerate(inner))
    text += f"{'  ' * (len(inner) + 1)}{name}: 1\n"
    path = tmp_path / "old.yaml"
    path.write_text(text)
    with pytest.raises(ProfileError) as err:
        load_profile(str(path))
    assert f"{path}: {key}: removed (" in str(err.value) and "delete the key" in str(err.value)
    assert cp.REMOVED[key] in str(err.value)
    shipped = {k for kind in KINDS for k in _keys(yaml.safe_load(shipped_profile_path(kind).read_text()))}
    assert key not in shipped  # the shipped profiles hold only what the parameters read


def _keys(doc: dict[str, object], path: str = "") -> set[str]:
    out: set[str] = set()
    for k, v in doc.items():
        where = f"{path}.{k}" if path else k
        out |= _keys(v, where) if isinstance(v, dict) else {where}
    return out


def test_the_command_lines_refuse_a_bad_profile_with_exit_2(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]) -> None:
    from companion.cli import main as companion_main
    from experiments.sim_cli import main as sim_main

    bad = tmp_path / "p.yaml"
    bad.write_text("correction:\n  margin_m: -1.0\n")
    for argv in (["run", "paper-4x12", "--profile", str(bad)],
                 ["soak", "--scenarios", "1", "--profile", str(bad)],
                 ["safety", "--scenarios", "1", "--profile", str(bad)]):
        assert sim_main(argv) == 2
        err = capsys.readouterr().err
        assert f"error: {bad}: correction.margin_m: must be in [0, 100000], got -1.0" in err, argv
    assert companion_main(["--scenario", "builtin:paper-4x12", "--vehicle", "U1", "--profile", str(bad)]) == 2
    assert f"{bad}: correction.margin_m: must be in [0, 100000]" in capsys.readouterr().err


def test_each_vehicle_flies_the_profile_of_its_airframe_kind(monkeypatch: pytest.MonkeyPatch) -> None:
    slow = Profile("multirotor", replace(AgentParams(), endurance_margin_s=120.0))
    monkeypatch.setitem(cp._SHIPPED, "multirotor", slow)
    assert agent_params_for(vehicle("multirotor")).endurance_margin_s == 120.0
    assert agent_params_for(vehicle("fixed_wing")).endurance_margin_s == 60.0
    assert profile_for_kind("fixed_wing").agent == AgentParams()
    # --profile: one profile for every vehicle, the run's choices over it
    one = agent_params_for(vehicle("multirotor"), load_profile("fixed_wing"), valuation="marginal",
                           neighbour_safety_radius_m=30.0)
    assert one.endurance_margin_s == 60.0 and one.valuation == "marginal"
    assert one.correction_params.neighbour_safety_radius_m == 30.0


def _tower_on_a_line() -> tuple[Scenario, Plan]:
    v = replace(vehicle(), start_m=(0.0, 0.0, 120.0))
    lines = (Line("navigation", None, (0.0, 0.0, 120.0), (1000.0, 0.0, 120.0), 0.0, 0.0),
             Line("mapping", "A1", (1000.0, 0.0, 120.0), (2200.0, 0.0, 120.0), 0.0, 0.0),
             Line("navigation", None, (2200.0, 0.0, 120.0), (0.0, 0.0, 120.0), math.pi, math.pi))
    area = Area("A1", ((1000.0, -50.0), (2200.0, -50.0), (2200.0, 50.0), (1000.0, 50.0)), 120.0,
                frozenset({"rgb"}))
    tower = Obstacle("O1", (1600.0, 0.0, 0.0), 20.0, 200.0)
    sc = Scenario("tower", Region(6000.0, 4000.0), (v,), (area,), (), (tower,))
    return sc, Plan.of("tower", 0, [VehiclePlan("U1", lines, v.speed_m_s)], lower_bound_s=0.0)


def test_profile_changes_what_the_vehicles_do(tmp_path: Path) -> None:
    sc, plan = _tower_on_a_line()
    no_detour = tmp_path / "no-detour.yaml"
    no_detour.write_text("correction:\n  detour: false\n")

    def events(profile: Profile | None) -> list[str]:
        fac = factory_for(sc, True, profile)
        res = FleetSim(sc, plan, params=SimParams(time_cap_s=400.0), agent_factory=fac,
                       agent_kind=fac.agent_kind).run()
        rep = build_report(res)
        assert rep["safety_violations"] == 0
        return [e["kind"] for e in rep["events"]]

    default = events(None)
    assert "detour" in default and "correction_started" not in default  # round the tower by a detour
    optimiser = events(load_profile(str(no_detour)))
    assert "detour" not in optimiser and "correction_started" in optimiser  # by the optimiser instead


def _numbers(doc: dict[str, Any], path: str = "") -> list[tuple[str, float]]:
    out: list[tuple[str, float]] = []
    for k, v in doc.items():
        where = f"{path}.{k}" if path else k
        if isinstance(v, dict):
            out += _numbers(v, where)
        elif isinstance(v, int | float) and not isinstance(v, bool) and where != "profile":
            out.append((where, v))
    return out


@pytest.mark.parametrize("kind", KINDS)
def test_every_number_of_a_profile_is_refused_outside_its_range_naming_the_key(tmp_path: Path,
                                                                             kind: str) -> None:
    """A sampling step of 1e-12 m, a candidate count of 1e9 or a turn-radius factor of 1e12 made one
    agent step try to allocate petabytes (MemoryError, or the machine's memory); every number of the
    shipped profiles now has a range (its own, or its unit's) and a value past either end is refused
    with the key and the range, while the shipped values lie inside."""
    doc = yaml.safe_load(shipped_profile_path(kind).read_text())
    numbers = _numbers(doc)
    assert len(numbers) > 90
    for where, v in numbers:
        lo, hi = value_range(where, int if isinstance(v, int) else float)
        assert lo <= v <= hi, where
        for bad in ([hi + 1, lo - 1] if isinstance(v, int) else [hi * 1.5 + 1.0, lo - 1.0, lo * 0.5]):
            if bad == lo:  # lo 0: half of it is in range
                continue
            node: dict[str, Any] = {}
            changed = {"profile": 1, where.split(".")[0]: node}
            *parents, leaf = where.split(".")[1:]
            for k in parents:
                node = node.setdefault(k, {})
            node[leaf] = bad
            with pytest.raises(ProfileError, match=rf"{re.escape(where)}: must be in \["):
                parse_profile(changed, "p")
    path = tmp_path / "p.yaml"  # and from a file, at the command line's edge
    path.write_text("agent:\n  relayout:\n    sample_step_m: 0.000000000001\n")
    with pytest.raises(ProfileError, match=r"agent.relayout.sample_step_m: must be in \[1, 1000\]"):
        load_profile(str(path))
