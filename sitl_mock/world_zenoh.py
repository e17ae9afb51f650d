"""The mock's world on the mesh: a thread that publishes what each vehicle's sensor sees, over Zenoh.

Every ``period_s`` of simulated time it reads the true states of a :class:`~sitl_mock.server.MockFleet`'s
vehicles (under ``fleet.lock``), senses with :class:`sitl_mock.world.World` (the in-process simulator's
rule) and publishes the readings on ``comap/v1/<fleet>/vehicle/<id>/detections`` (sender ``world``;
nothing is published for a vehicle that senses nothing). It also keeps the truth log of first sightings
(``first_seen``: key target id -> ``[(sim time, vehicle)]``), like ``FleetSim.first_seen``.

``comap-sitl --world-zenoh tcp/127.0.0.1:7447 [--world-zenoh-connect EP ...] [--world-fleet NAME]``
starts it next to the mock autopilots (:func:`add_world_arguments` / :func:`start_world`); the world
listens on the first endpoint and connects to the others (peers do not relay with gossip off, so in a
full mesh the companions connect to it or it connects to them). The world is the sensor source of every
vehicle it senses for: ``--world-keys DIR`` gives it each vehicle's ``sensor:<id>`` identity, and it signs
each vehicle's detections with that vehicle's one (docs/security.md); ``--world-insecure`` publishes them
unsigned (warned about).
"""

from __future__ import annotations

import argparse
import sys
import threading
import traceback
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING

from common import keys
from common.types import Scenario, Vec3
from mesh.security import INSECURE_WARNING, KeyFileError, load_channel, sensor_id
from mesh.zenoh_bus import ZenohBus, ZenohConfig
from sitl_mock.world import WORLD_ID, World, detection_messages

if TYPE_CHECKING:
    from sitl_mock.server import MockFleet

__all__ = ["WorldPublisher", "add_world_arguments", "start_world"]


class WorldPublisher:
    """Publish each vehicle's detections of a running :class:`MockFleet` (see the module docstring)."""

    def __init__(
        self, mock: MockFleet, scenario: Scenario, bus: ZenohBus, *, fleet: str, period_s: float = 0.5,
        world_id: str = WORLD_ID, min_wall_period_s: float = 0.01,
    ) -> None:
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s}")
        self.mock = mock
        self.bus = bus
        self.fleet = fleet
        self.period_s = float(period_s)
        self.world_id = world_id
        self.min_wall_period_s = float(min_wall_period_s)
        self.world = World(scenario, [ap.vehicle_id for ap in mock.autopilots])
        self.first_seen: dict[str, list[tuple[float, str]]] = {kt.id: [] for kt in scenario.key_targets}
        self.obstacle_seen: dict[str, list[tuple[float, str]]] = {ob.id: [] for ob in scenario.obstacles}
        self.stats: Counter[str] = Counter()
        self.last_error = ""
        self._seq = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def sense_once(self) -> int:
        """One cycle: read the truth, sense, publish. Returns the number of messages published."""
        with self.mock.lock:
            t = float(self.mock.sim_time_s)
            pos: dict[str, Vec3] = {ap.vehicle_id: ap.sim.position_m for ap in self.mock.autopilots}
            up = {ap.vehicle_id: bool(ap.sim.airborne) for ap in self.mock.autopilots}
        sensed = self.world.sense(pos, up)
        n = 0
        for vid, s in sensed.items():
            if s.empty:
                continue
            for kt in s.key_targets:
                seen = self.first_seen.setdefault(kt.id, [])
                if all(v != vid for _, v in seen):
                    seen.append((t, vid))
            for ob in s.obstacles:
                oseen = self.obstacle_seen.setdefault(ob.id, [])
                if all(v != vid for _, v in oseen):
                    oseen.append((t, vid))
            for key, msg in detection_messages(s, self.fleet, t, self._seq, self.world_id):
                self.bus.publish(key, msg)
                self._seq += 1
                n += 1
        self.stats["cycles"] += 1
        self.stats["published"] += n
        return n

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self.sense_once()
            except Exception:  # noqa: BLE001 - the world must keep running; counted
                self.stats["errors"] += 1
                self.last_error = traceback.format_exc()
            wall = max(self.period_s / self.mock.speed_factor, self.min_wall_period_s)
            self._stop.wait(wall)

    def start(self) -> WorldPublisher:
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="comap-world", daemon=True)
            self._thread.start()
        return self

    def stop(self, close_bus: bool = True) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if close_bus:
            self.bus.close()

    def __enter__(self) -> WorldPublisher:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def add_world_arguments(p: argparse.ArgumentParser) -> None:
    """The ``comap-sitl`` options of the world publisher."""
    p.add_argument("--world-zenoh", default=None, metavar="ENDPOINT",
                   help="publish what each vehicle senses over Zenoh, listening on ENDPOINT (tcp/HOST:PORT)")
    p.add_argument("--world-zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                   help="the world's Zenoh session also connects to ENDPOINT (repeatable)")
    p.add_argument("--world-fleet", default="demo", metavar="NAME",
                   help="fleet name of the keys (comap/v1/NAME/...); default demo")
    p.add_argument("--world-keys", type=Path, default=None, metavar="DIR",
                   help="`comap-gcs keys init` directory: the world signs as each vehicle's sensor source")
    p.add_argument("--world-insecure", action="store_true",
                   help="publish the detections unsigned (an unauthenticated mesh; warns loudly)")
    p.add_argument("--world-period", type=float, default=0.5, metavar="S",
                   help="sensing period, simulated seconds (default 0.5)")


def start_world(args: argparse.Namespace, mock: MockFleet, scenario: Scenario) -> WorldPublisher | None:
    """Start the world publisher if ``--world-zenoh`` was given (None otherwise). Raises ``ValueError`` on
    a bad endpoint or fleet name (the CLI maps it to exit code 2)."""
    if not getattr(args, "world_zenoh", None):
        return None
    keys.check_chunk(args.world_fleet, "fleet")
    cfg = ZenohConfig(listen=(args.world_zenoh,), connect=tuple(args.world_zenoh_connect))
    if args.world_insecure == (args.world_keys is not None):
        raise KeyFileError("the world's detections are signed: give --world-keys DIR (or --world-insecure)")
    channel = None
    if args.world_keys is not None:
        channel = load_channel(fleet=args.world_fleet, keys_dir=args.world_keys,
                               names=[sensor_id(ap.vehicle_id) for ap in mock.autopilots])
    else:
        print(f"comap-sitl: {INSECURE_WARNING}", file=sys.stderr)
    bus = ZenohBus(WORLD_ID, fleet=args.world_fleet, config=cfg, subscriptions=(), announce=False,
                   watch_liveliness=False, security=channel)
    try:
        return WorldPublisher(mock, scenario, bus, fleet=args.world_fleet, period_s=args.world_period).start()
    except Exception:
        bus.close()
        raise
