"""The losing-a-member matrix: every vehicle failed (``--fail``) or its companion restarted
(``--restart``) at fractions of its pre-planned flight, each run judged against the
scenario's clean run.

::

    python -m experiments.fail_matrix --scenarios 10 --seed 1 --fractions 0.25,0.333,0.5 --out m.json

A case is a scenario, a vehicle, a fault time ``T`` (a fraction of the vehicle's pre-planned flight
time) and a mode: ``fail`` (``--fail U@T``: the vehicle and its companion are lost) or ``restart``
(``--restart U@T+60``: the companion is stopped at ``T``, its vehicle flying on along its last path,
and started again 60 s later from its state journal). :func:`judge_case` checks, per run:

- ``coverage``: every area a survivor can map at least the clean run's coverage of it less
  ``COVERAGE_TOLERANCE``;
- ``unmeasured``: every found key target measured, or unmeasurable with a reason the soak's check
  (``experiments.soak.key_target_reason_fault``) confirms, the failed vehicle not counted as able
  (``vehicle_lost`` holds only if no survivor carries one of its sensors);
- ``conflicts``: the report's conflicts (a key target measured by two, an area mapped twice) are 0;
- ``mapped_twice``: no area whose vehicles' swaths overlap by ``mapped_by_fraction`` or more;
- ``refly``: on restart, the restarted vehicle maps again at most ``REFLY_TOLERANCE`` of an area it had
  already mapped before it was stopped (:func:`refly_share`: the side-lap of a line flown after the stop
  beside one flown before it is not a re-fly).

Pure computation on top of the in-process simulator; the CLI writes JSON and prints a table.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from common.adversarial import adversarial_scenario
from common.coverage import coverage_grid, default_resolution_m, paint_swath
from common.errors import ComapError
from common.generate import random_scenario
from common.plan import Plan
from common.scenario import builtin_scenario
from common.types import Scenario
from experiments.runs import preplan, simulate
from experiments.sim_safety import factory_for
from experiments.soak import key_target_reason_fault
from sitl_mock.faults import Fail, Faults, Restart
from sitl_mock.report import ReportParams, _Measure, build_report

COVERAGE_TOLERANCE = 0.05
"""An area of a faulted run may fall this far below the clean run's coverage of it: where a taker goes
on from lines another vehicle left, the two swaths' flat ends leave a seam (the lost-member tests hold
every area to 0.95)."""
REFLY_TOLERANCE = 0.05
"""A restarted vehicle may map again this share of an area it had mapped before it was stopped (the
overlap of a turn back onto the line it was on)."""
REFLY_CORE = 0.9
""":func:`refly_share` takes each swath as this share of the strip between neighbouring lines (room for
the few metres a vehicle strays from its line)."""
RESTART_AFTER_S = 60.0
FRACTIONS = (0.25, 1.0 / 3.0, 0.5)
FAMILIES = ("mixed", "radio_islands", "target_one_far_airframe", "obstacle_across_lines",
            "targets_beyond_endurance")


@dataclass
class Case:
    scenario: str
    vehicle: str
    at_s: float
    mode: str  # "fail" | "restart"
    ok: bool = True
    faults: list[str] = field(default_factory=list)
    makespan_s: float = 0.0
    conflicts: int = 0
    mapped_twice: int = 0
    unmeasured: int = 0
    coverage_short: int = 0
    refly: float = 0.0
    wall_s: float = 0.0


def matrix_scenarios(n: int, seed: int = 0, builtin: bool = True) -> list[Scenario]:
    """The built-in scenario (``builtin``) and ``n`` generated ones: alternately ``random_scenario``
    (4 vehicles, 8 areas) and a family of ``common.adversarial`` (``FAMILIES``), seeded by ``seed``."""
    out: list[Scenario] = [builtin_scenario("paper-4x12")] if builtin else []
    k = 0
    while len(out) < n + (1 if builtin else 0):
        if k % 2 == 0:
            rng = np.random.default_rng(1000 * seed + k)
            out.append(random_scenario(rng, name=f"random-s{seed}-{k}", n_vehicles=4, n_areas=8,
                                       n_key_targets=4, seed=1000 * seed + k))
        else:
            fam = FAMILIES[(k // 2) % len(FAMILIES)]
            with contextlib.suppress(ComapError):  # a family draw the validator refuses: the next one
                out.append(adversarial_scenario(fam, k // 2, seed))
        k += 1
    return out


def fault_times(plan: Plan, vehicle: str, fractions: Iterable[float]) -> list[float]:
    """The fault times: ``fractions`` of ``vehicle``'s pre-planned flight time, whole seconds."""
    vp = plan.vehicles.get(vehicle)
    flight = 0.0 if vp is None else float(vp.flight_time_s)
    return [float(round(f * flight)) for f in fractions if flight > 0.0]


def refly_share(polygon_m: Any, before: Sequence[Any], after: Sequence[Any], swath_width_m: float,
                overlap: float, mask: Sequence[Any] | None = None) -> float:
    """The share of the polygon mapped both along the tracks ``before`` and along ``after``, each swath
    taken as the strip it alone is meant to map: ``REFLY_CORE`` of the line spacing
    (``(1 - overlap)`` swaths). Lines of one area side by side, one flown before and its neighbour
    after, overlap by the area's side-lap by design and share none of their strips; a line flown again
    shares its whole strip (counted as ``1 / REFLY_CORE`` of it, its share of the area)."""
    core_m = REFLY_CORE * max(1.0 - float(overlap), 0.05) * float(swath_width_m)
    res = default_resolution_m(polygon_m, swath_width_m)
    b, a = coverage_grid(polygon_m, res, mask=mask), coverage_grid(polygon_m, res, mask=mask)
    if not b.mappable.any() or not before or not after:
        return 0.0
    paint_swath(b, list(before), core_m)
    paint_swath(a, list(after), core_m)
    both = int((b.covered & a.covered & b.mappable).sum())
    return min(1.0, both / (REFLY_CORE * int(b.mappable.sum())))


def _refly(res: Any, vehicle: str, at_s: float, params: ReportParams) -> float:
    """The largest share of an area ``vehicle`` mapped both before ``at_s`` and after it
    (:func:`refly_share`)."""
    ids = list(res.log.vehicle_ids)
    i = ids.index(vehicle)
    row = int(round(at_s / res.params.dt_s))
    before, after = _Measure(res), _Measure(res)
    before.flying[row + 1:, i] = False
    after.flying[:row + 1, i] = False
    v = res.scenario.vehicles[i]
    worst = 0.0
    for area in res.scenario.areas:
        if not area.mappable_by(v):
            continue
        tb = before.tracks(area, i, before.sensor_on(area, i, params, mapping_only=True))
        ta = after.tracks(area, i, after.sensor_on(area, i, params, mapping_only=True))
        worst = max(worst, refly_share(area.polygon_m, tb, ta, v.swath_width_m, area.overlap,
                                       mask=before.mask(area)))
    return worst


def judge_case(report: Mapping[str, Any], clean: Mapping[str, Any], scenario: Scenario, failed: str
               ) -> tuple[list[str], dict[str, int]]:
    """What of the checks in the module's docstring (all but ``refly``) ``report`` fails, as
    messages, and counts of each."""
    faults: list[str] = []
    short = 0
    survivors_v = [v for v in scenario.vehicles if v.id != failed]
    areas = {a.id: a for a in scenario.areas}
    for aid, a in report["areas"].items():
        if aid in areas and not any(areas[aid].mappable_by(v) for v in survivors_v):
            continue  # only the failed vehicle could map it
        want = float(clean["areas"].get(aid, {}).get("coverage", 0.0)) - COVERAGE_TOLERANCE
        if float(a["coverage"]) < want:
            short += 1
            faults.append(f"coverage {aid} {a['coverage']:.3f} < clean {want + COVERAGE_TOLERANCE:.3f}"
                          f" - {COVERAGE_TOLERANCE}")
    twice = [aid for aid, a in report["areas"].items() if float(a.get("overlap", 0.0)) >= 0.2]
    faults += [f"mapped twice {aid} by {report['areas'][aid]['mapped_by']}" for aid in twice]
    survivors = {k: v for k, v in report["vehicles"].items() if k != failed}
    judged = {**report, "vehicles": survivors}
    tasks = (report.get("ledger") or {}).get("tasks", {})
    targets = {kt.id: kt for kt in scenario.key_targets}
    unmeasured = 0
    for kid, kt in sorted(report["key_targets"].items()):
        if kt.get("found_by") is None or kt.get("measured_by") is not None:
            continue
        entry = tasks.get(kid, {})
        reason = entry.get("reason") if entry.get("state") == "unmeasurable" else None
        fault = "no reason" if not reason else (
            key_target_reason_fault(judged, scenario, targets[kid], str(reason)) if kid in targets else None)
        able = [v.id for v in survivors_v if kid in targets and v.sensors & targets[kid].sensors]
        if reason == "vehicle_lost" and able:
            fault = f"{able[0]} survived and carries its sensor"
        elif reason == "vehicle_lost" and not able:
            fault = None
        if fault is not None:
            unmeasured += 1
            faults.append(f"unmeasured {kid} ({reason}): {fault}")
    if report["conflicts"]:
        faults.append(f"{report['conflicts']} conflict(s)")
    return faults, {"coverage_short": short, "mapped_twice": len(twice), "unmeasured": unmeasured,
                    "conflicts": int(report["conflicts"])}


def run_case(scenario: Scenario, plan: Plan, faults: Faults,
             **overrides: Any) -> tuple[dict[str, Any], Any]:
    """One run, the agents' parameters their profiles' with ``overrides`` (e.g. ``relay_plans=True``)."""
    res = simulate(scenario, plan=plan, agent_factory=factory_for(scenario, True, **overrides), faults=faults)
    return build_report(res), res


def scenario_cases(scenario: Scenario, fractions: Sequence[float], modes: Sequence[str],
                   vehicles: Sequence[str] | None = None,
                   progress: Any = None, **overrides: Any) -> tuple[dict[str, Any], list[Case]]:
    """The clean report and every case of ``scenario`` (agent parameters ``overrides`` over the
    profiles, in every run)."""
    plan, _ = preplan(scenario)
    clean, _ = run_case(scenario, plan, Faults(), **overrides)
    cases: list[Case] = []
    for v in scenario.vehicles:
        if vehicles is not None and v.id not in vehicles:
            continue
        for t in fault_times(plan, v.id, fractions):
            for mode in modes:
                f = Faults((Fail(v.id, t),)) if mode == "fail" else Faults(
                    (), (Restart(v.id, t, RESTART_AFTER_S),))
                t0 = time.perf_counter()
                rep, res = run_case(scenario, plan, f, **overrides)
                msgs, counts = judge_case(rep, clean, scenario, v.id if mode == "fail" else "")
                c = Case(scenario.name, v.id, t, mode, makespan_s=float(rep["makespan_s"]),
                         conflicts=counts["conflicts"], mapped_twice=counts["mapped_twice"],
                         unmeasured=counts["unmeasured"], coverage_short=counts["coverage_short"])
                if mode == "restart":
                    c.refly = round(_refly(res, v.id, t, ReportParams()), 4)
                    if c.refly > REFLY_TOLERANCE:
                        msgs.append(f"refly {c.refly:.3f} of an area it had mapped")
                c.faults, c.ok = msgs, not msgs
                c.wall_s = round(time.perf_counter() - t0, 1)
                cases.append(c)
                if progress is not None:
                    progress(c)
    return clean, cases


def summary(cases: Sequence[Case]) -> dict[str, Any]:
    return {
        "runs": len(cases), "clean": sum(c.ok for c in cases),
        "conflicts": sum(c.conflicts for c in cases), "mapped_twice": sum(c.mapped_twice for c in cases),
        "unmeasured": sum(c.unmeasured for c in cases),
        "coverage_short": sum(c.coverage_short for c in cases),
        "refly_runs": sum(c.refly > REFLY_TOLERANCE for c in cases),
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.fail_matrix", description=__doc__.split("\n")[0])
    ap.add_argument("--scenarios", type=int, default=10, help="generated scenarios (besides the built-in)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--no-builtin", action="store_true")
    ap.add_argument("--fractions", default="0.25,0.333,0.5")
    ap.add_argument("--modes", default="fail,restart")
    ap.add_argument("--vehicles", default=None, help="comma-separated ids (default: every vehicle)")
    ap.add_argument("--out", default=None, help="write the cases as JSON")
    ap.add_argument("--relay-plans", action="store_true",
                    help="the agents relay plan copies of silent peers (relay_plans, off by default)")
    a = ap.parse_args(argv)
    try:
        fractions = [float(x) for x in a.fractions.split(",")]
    except ValueError:
        print("--fractions: expected comma-separated numbers", file=sys.stderr)
        return 2
    modes = a.modes.split(",")
    if any(m not in ("fail", "restart") for m in modes) or not all(0.0 < f < 1.0 for f in fractions):
        print("--modes: fail and/or restart; --fractions: each in (0, 1)", file=sys.stderr)
        return 2
    vehicles = None if a.vehicles is None else a.vehicles.split(",")
    cases: list[Case] = []

    def show(c: Case) -> None:
        print(f"{c.scenario:32s} {c.vehicle:4s} {c.at_s:6.0f} {c.mode:7s} {'ok' if c.ok else 'FAIL':4s} "
              f"{c.makespan_s:6.0f} {'; '.join(c.faults)}", flush=True)

    for sc in matrix_scenarios(a.scenarios, a.seed, builtin=not a.no_builtin):
        _, cs = scenario_cases(sc, fractions, modes, vehicles, progress=show,
                               **({"relay_plans": True} if a.relay_plans else {}))
        cases += cs
    s = summary(cases)
    print(json.dumps(s))
    if a.out:
        with open(a.out, "w", encoding="utf-8") as fh:
            json.dump({"summary": s, "cases": [asdict(c) for c in cases]}, fh, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
