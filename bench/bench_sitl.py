"""Mock autopilot capacity: vehicles one ``comap-sitl`` process simulates at 20x real time.

Each vehicle flies a mission (fixed-wing and multirotor alternately) and streams the default
telemetry (GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ATTITUDE at 10 Hz; heartbeat, SYS_STATUS and
the rest at 0.5-2 Hz) over UDP to a local sink. Rates follow simulated time as in PX4 lockstep
SITL, so at 20x a 10 Hz stream is 200 messages per wall second; a second configuration scales the
rates down so each vehicle sends 10 Hz of *wall* time. A fleet "keeps up" when simulated time
advances at >= 95 % of 20x with no backlog dropped. CPU is process CPU time over wall time.
"""

from __future__ import annotations

import math
import socket
import time

from bench.run import Row
from common.types import Origin, Vehicle
from sitl_mock.server import MockFleet
from sitl_mock.vehicle import NAV_WAYPOINT, Mode, NavItem, VehicleSim, step_fleet

SECTION = "Mock autopilot (comap-sitl)"
SPEED = 20.0
WINDOW_S = 2.5


def _vehicle(i: int) -> Vehicle:
    fw = i % 2 == 0
    return Vehicle(
        id=f"V{i}",
        start_m=(100.0 * i, 0.0, 100.0),
        start_heading_rad=0.0,
        speed_m_s=18.0 if fw else 10.0,
        max_turn_rate_rad_s=math.radians(12 if fw else 60),
        max_pitch_rate_rad_s=math.radians(8 if fw else 30),
        pitch_min_rad=math.radians(-15),
        pitch_max_rad=math.radians(20),
        sensing_range_m=200,
        comm_range_m=1000,
        safety_radius_m=50,
        swath_width_m=100,
        sensors=frozenset({"rgb"}),
        endurance_s=7200,
        kind="fixed_wing" if fw else "multirotor",
    )


def _mission(i: int) -> list[NavItem]:
    x0 = 100.0 * i
    pts = [(x0, 2000.0, 100.0), (x0 + 1500.0, 2000.0, 120.0), (x0 + 1500.0, 0.0, 100.0), (x0, 0.0, 100.0)]
    return [NavItem(NAV_WAYPOINT, p) for p in pts * 5]


def _run_fleet(n: int, wall_rate: bool) -> tuple[float, float, float]:
    """(achieved speed factor, CPU fraction of one core, lag resets) for ``n`` vehicles."""
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    port = sink.getsockname()[1]
    fleet = MockFleet(
        [_vehicle(i) for i in range(n)],
        origin=Origin(22.5, 113.9, 0.0),
        connect=f"udpout:127.0.0.1:{port}",
        speed_factor=SPEED,
    )
    for i, ap in enumerate(fleet.autopilots):
        if wall_rate:
            ap.rates_hz = {k: v / SPEED for k, v in ap.rates_hz.items()}
        ap.sim.set_mission(_mission(i))
        ap.sim.arm()
        ap.sim.set_mode(Mode.MISSION)
    try:
        fleet.start()
        time.sleep(0.5)  # settle
        w0, c0, s0 = time.monotonic(), time.process_time(), fleet.sim_time_s
        lag0 = fleet.stats["lag_resets"]
        while time.monotonic() - w0 < WINDOW_S:
            sink.setblocking(False)
            try:
                while True:
                    sink.recv(65535)
            except BlockingIOError:
                time.sleep(0.01)
        w1, c1, s1 = time.monotonic(), time.process_time(), fleet.sim_time_s
        lag = fleet.stats["lag_resets"] - lag0
    finally:
        fleet.stop()
        sink.close()
    return (s1 - s0) / (w1 - w0), (c1 - c0) / (w1 - w0), lag


def _capacity(wall_rate: bool, candidates: list[int]) -> tuple[int, float, float]:
    """Largest fleet in ``candidates`` that keeps up; with its CPU per vehicle."""
    best = (0, 0.0, 0.0)
    for n in candidates:
        speed, cpu, lag = _run_fleet(n, wall_rate)
        if speed >= 0.95 * SPEED and lag == 0 and cpu < 0.98:
            best = (n, cpu / n, speed)
        else:
            break
    return best


def _pure_step_rate(n: int, steps: int = 300) -> float:
    sims = [VehicleSim(_vehicle(i)) for i in range(n)]
    for i, s in enumerate(sims):
        s.set_mission(_mission(i))
        s.arm()
        s.set_mode(Mode.MISSION)
    t0 = time.perf_counter()
    for _ in range(steps):
        step_fleet(sims, 0.1, 0.0)
    return n * steps / (time.perf_counter() - t0)


def rows() -> list[Row]:
    out: list[Row] = []
    for n in (1, 100):
        rate = _pure_step_rate(n)
        out.append(
            Row(
                SECTION,
                f"vehicle steps per second, {n} vehicle(s) per fleet step",
                rate,
                "steps/s",
                "pure simulation (guidance + model (1) + mission logic), no I/O, dt 0.1 s",
            )
        )
    n, cpu_per, speed = _capacity(False, [8, 16, 24, 32, 40, 48, 64])
    out.append(
        Row(
            SECTION,
            "vehicles at 20x, telemetry 10 Hz of simulated time",
            n,
            "vehicles",
            f"one process, one thread; achieved {speed:.1f}x; 10 Hz sim = 200 Hz wall per stream",
        )
    )
    out.append(
        Row(
            SECTION,
            "CPU per vehicle at 20x, telemetry 10 Hz of simulated time",
            100 * cpu_per,
            "% of a core",
            "process CPU / wall time / vehicles, at the largest fleet that kept up",
        )
    )
    n, cpu_per, speed = _capacity(True, [64, 128, 192, 254])
    cap = " (254 is the system-id limit, not CPU)" if n == 254 else ""
    out.append(
        Row(
            SECTION,
            "vehicles at 20x, telemetry 10 Hz of wall time",
            n,
            "vehicles",
            f"rates divided by the speed factor; achieved {speed:.1f}x{cap}",
        )
    )
    out.append(
        Row(
            SECTION,
            "CPU per vehicle at 20x, telemetry 10 Hz of wall time",
            100 * cpu_per,
            "% of a core",
            "process CPU / wall time / vehicles, at the largest fleet that kept up",
        )
    )
    return out


if __name__ == "__main__":
    for r in rows():
        print(r)
