"""``comap-gcs serve PLAN --scenario S [--fleet F] [--zenoh-listen EP] [--zenoh-connect EP] [--for S]``.

The ground station's side of the pre-plan over Zenoh: a queryable on ``comap/v1/<fleet>/gcs/plan``
(:func:`common.keys.gcs_plan`) answering every query with the plan file as one
:class:`common.messages.PrePlan`. A companion started without ``--plan`` asks it at start-up
(``comap-companion``'s ``_fetch_plan``); Zenoh keeps no history for late subscribers, so a queryable
is how a late joiner gets it (INTEROP.md).

- The plan is read and checked once (a plan file, every vehicle of it in the scenario, within the
  message size limit), sent compact as it is in the file (metadata included); its ``plan_id`` is the
  scenario's name and the first 12 hex digits of the SHA-256 of that text, so two serves of the same
  file name the same plan.
- Zenoh: the options of ``comap-companion`` (``--zenoh-listen`` / ``--zenoh-connect`` / ``--zenoh-mode``
  / ``--zenoh-config``, multicast scouting off unless ``--multicast-scouting``); with no endpoint and
  no config file it listens on ``tcp/127.0.0.1:7447``. Peers do not relay with gossip off: every
  companion connects to this endpoint (or all meet through a router).
- Runs until Ctrl-C / SIGTERM, or ``--for S`` wall seconds; prints what it serves, a line per query
  answered, and the count at exit. Exit codes: 0 stopped, 2 bad input (plan, scenario, fleet name,
  Zenoh endpoint or config, a port that cannot be listened on, missing credentials).
- Security (docs/security.md): every reply is signed with the ground station's identity, ``--keys DIR``
  (or ``--identity FILE --trust FILE``); ``--insecure`` serves it unsigned, with a warning.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import signal
import sys
import threading
import time
from pathlib import Path
from types import FrameType
from typing import Any

from common import keys
from common.cli_options import add_deprecated_alias
from common.errors import PlanError
from common.messages import MAX_MESSAGE_BYTES, PrePlan, encode
from common.plan import Plan
from common.planfile import read_plan_data, scenario_of
from common.types import Scenario
from mesh.security import add_security_arguments, security_from_args
from mesh.zenoh_bus import ZenohBus, ZenohConfigError, add_zenoh_arguments, zenoh_config_from_args

# Light imports only (no gcs.preplan / scipy): the server is up ~1 s sooner, and companions started with
# it find it listening at their first connect instead of at Zenoh's next connect retry.

DEFAULT_LISTEN = "tcp/127.0.0.1:7447"
SENDER = "gcs"


EPILOG = """examples:
  comap-gcs serve plan.json --scenario builtin:paper-4x12 --zenoh-listen tcp/0.0.0.0:7447 --keys keys
  comap-gcs serve plan.json --fleet survey2 --zenoh-listen tcp/127.0.0.1:7447 --keys keys --duration 600
"""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "serve", help="serve the pre-plan to the fleet on gcs/plan over Zenoh (companions without --plan)",
        description="Answer queries on comap/v1/FLEET/gcs/plan with the plan file, until Ctrl-C / SIGTERM.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("plan", type=Path, metavar="PLAN", help="plan file (JSON, from `comap-gcs plan -o`)")
    p.add_argument("--scenario", default=None,
                   help="scenario of the plan (default: the one it names), with every vehicle of the plan")
    p.add_argument("--airframes", metavar="DIR", action="append", type=Path, default=None,
                   help="directory of airframe profiles (repeatable)")
    p.add_argument("--fleet", default="demo", help="fleet name: keys under comap/v1/FLEET/ (default demo)")
    add_zenoh_arguments(p)
    add_security_arguments(p)
    p.add_argument("--duration", dest="duration", type=float, default=None, metavar="S",
                   help="stop after S wall seconds (default: run until Ctrl-C / SIGTERM)")
    add_deprecated_alias(p, "--for", "--duration")
    p.set_defaults(func=run)


def read_served_plan(path: Path) -> tuple[Plan, str]:
    """The plan file's :class:`Plan` and its JSON text, compact; :class:`PlanError` naming the file for
    anything that is not a plan (as ``comap-gcs show``'s reader) or cannot be sent as JSON (NaN)."""
    plan, data = read_plan_data(path)
    try:
        text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    except ValueError as exc:  # NaN / Infinity, which JSON readers elsewhere refuse
        raise PlanError(f"{path}: cannot be sent as JSON ({exc})") from exc
    return plan, text


def scenario_for(plan: Plan, arg: str | None, airframe_dirs: list[Path] | None) -> Scenario:
    """``--scenario`` (else the one the plan names); :class:`PlanError` if it lacks a vehicle of the plan."""
    return scenario_of(plan, arg, airframe_dirs)


def preplan_message(plan: Plan, text: str, sent_s: float) -> PrePlan:
    """The :class:`PrePlan` of a plan and its compact text; ``plan_id`` from the text's SHA-256."""
    digest = hashlib.sha256(text.encode("utf-8")).hexdigest()[:12]
    return PrePlan(SENDER, 1, sent_s, f"{plan.scenario}-{digest}", text)


def _say(line: str) -> None:
    print(line, flush=True)


def run(args: argparse.Namespace) -> int:
    plan, text = read_served_plan(args.plan)  # PlanError / OSError -> cli: exit 2 naming the file
    scenario = scenario_for(plan, args.scenario, args.airframes)
    try:
        keys.check_chunk(args.fleet, "fleet")
        zcfg = zenoh_config_from_args(args, default_listen=(DEFAULT_LISTEN,))
        if args.duration is not None and not args.duration > 0:
            raise ValueError(f"--duration must be > 0, got {args.duration:g}")
        channel = security_from_args(args, args.fleet, [SENDER], warn=lambda s: print(s, file=sys.stderr))
    except ValueError as exc:  # KeyNameError, ZenohConfigError, KeyFileError
        print(f"error: {exc}", file=sys.stderr)
        return 2
    msg = preplan_message(plan, text, time.time())
    payload = encode(msg)
    if len(payload) > MAX_MESSAGE_BYTES:
        raise PlanError(f"{args.plan}: the pre-plan message is {len(payload)} bytes, over the "
                        f"{MAX_MESSAGE_BYTES}-byte message limit")
    key = keys.gcs_plan(args.fleet)
    try:
        bus = ZenohBus(SENDER, fleet=args.fleet, config=zcfg, subscriptions=(), announce=False,
                       watch_liveliness=False, security=channel)
    except ZenohConfigError as exc:
        print(f"error: zenoh: {exc}", file=sys.stderr)
        return 2

    stop = threading.Event()
    restore: dict[signal.Signals, Any] = {}
    if threading.current_thread() is threading.main_thread():

        def _stop(signum: int, frame: FrameType | None) -> None:
            stop.set()

        for sig in (signal.SIGTERM, signal.SIGINT):
            restore[sig] = signal.signal(sig, _stop)
    answered = 0
    try:
        bus.serve(key, lambda: payload)
        ids = " ".join(plan.vehicles)
        _say(f"serving pre-plan {msg.plan_id} on {key}: scenario {scenario.name}, {len(plan.vehicles)} "
             f"vehicles ({ids}), makespan {plan.makespan_s:.0f} s, {len(payload)} bytes")
        eps = [f"listening on {', '.join(zcfg.listen)}" if zcfg.listen else "",
               f"connecting to {', '.join(zcfg.connect)}" if zcfg.connect else "",
               f"config {zcfg.config_file}" if zcfg.config_file else ""]
        until = f"for {args.duration:g} s" if args.duration is not None else "until Ctrl-C / SIGTERM"
        _say(f"zenoh {zcfg.mode}: {'; '.join(e for e in eps if e)}; {until}")
        deadline = None if args.duration is None else time.monotonic() + args.duration
        while not stop.is_set():
            wait = 0.2 if deadline is None else min(0.2, deadline - time.monotonic())
            if wait <= 0:
                break
            stop.wait(wait)
            now = bus.stats["queries_answered"]
            if now != answered:
                new, answered = now - answered, now
                what = "a query" if new == 1 else f"{new} queries"
                _say(f"answered {what} for the pre-plan ({now} in all)")
    finally:
        bus.close()
        for sig, handler in restore.items():
            signal.signal(sig, handler)
    answered = bus.stats["queries_answered"]
    errors = bus.stats["query_errors"]
    _say(f"stopped after answering {answered} {'query' if answered == 1 else 'queries'}"
         + (f" ({errors} failed)" if errors else ""))
    return 0
