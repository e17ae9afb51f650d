"""Size and range limits of the operator's inputs (scenario and plan files), named once.

Every loader refuses what lies beyond these with a fault naming the field path (exit 2 at a CLI),
before any work grows with it: a file is read only up to its byte limit, its nesting, node count,
integer digits and string lengths are checked while it is scanned (before it is built into Python
values), and the scenario's counts and physical ranges before a line is laid. docs/scenario.md and
docs/plan.md list them; the figures are generous for real fleets (PX4 airframes, survey cameras)
and small enough that the worst scenario they admit is planned in bounded time (docs/security.md).

Pure: constants and small checks, no I/O.
"""

from __future__ import annotations

# -- files (scenario YAML, airframe profiles, plan JSON) ---------------------------------------
MAX_SCENARIO_BYTES = 4 << 20  #: a scenario or airframe file (paper-4x12 is 5 KB)
MAX_PLAN_BYTES = 32 << 20  #: a plan file (a 4-vehicle plan with sampled paths is ~1 MB)
MAX_NESTING_DEPTH = 32  #: mappings / lists inside each other (a scenario needs 5, a plan 6)
MAX_SCENARIO_NODES = 100_000  #: scalars + mappings + lists in a scenario file (aliases count each use)
MAX_PLAN_NODES = 2_000_000  #: values in a plan file (JSON)
MAX_INT_DIGITS = 30  #: digits of one integer literal (Python refuses > 4300; a seed needs <= 20)
MAX_STRING_CHARS = 4096  #: one string (an id, a tag, a path: PATH_MAX)

# -- a simulated run ---------------------------------------------------------------------------
MAX_SIM_SAMPLES = 50_000_000  #: steps x vehicles one run records (~2 GB; 32 vehicles, 48 h at 0.5 s: 22 M)

# -- scenario counts ---------------------------------------------------------------------------
MAX_VEHICLES = 32
MAX_AREAS = 100
MAX_KEY_TARGETS = 1000
MAX_OBSTACLES = 1000
MAX_POLYGON_VERTICES = 256
MAX_HOLES = 64  # holes of one area or no-fly zone
MAX_NO_FLY_ZONES = 1000
MAX_SENSOR_TAGS = 32  #: tags in one sensors list
MAX_LINES_PER_AREA = 500  #: coverage lines one vehicle would lay over one area (checked before laying)
MAX_TOTAL_LINES = 20_000  #: the same summed over every (vehicle, area) pair: bounds the cost model's work

# -- scenario physical ranges (file units: m, s, m/s, deg/s) -----------------------------------
MAX_REGION_M = 100_000.0  #: region width and height
MIN_SPEED_M_S = 0.5
MAX_SPEED_M_S = 150.0  #: fixed-wing survey UAVs cruise at 15-40 m/s
MIN_TURN_RATE_DEG_S = 0.5
MAX_TURN_RADIUS_M = 3000.0  #: speed / max_turn_rate
MIN_PITCH_RATE_DEG_S = 0.1
MAX_RANGE_M = 100_000.0  #: sensing_range and comm_range
MAX_SAFETY_RADIUS_M = 5000.0
MIN_SWATH_M = 1.0
MAX_SWATH_M = 10_000.0
MAX_ENDURANCE_S = 172_800.0  #: 48 h
MAX_ALTITUDE_M = 10_000.0  #: area altitude, start z, obstacle centre z and height
MAX_OVERLAP = 0.9  #: side overlap; spacing = swath x (1 - overlap), so at most 10 lines per swath
MAX_SURVEY_RADIUS_M = 10_000.0
MAX_SURVEY_TIME_S = 3600.0  #: one key target's orbit (V x t metres of sampled path)
MAX_OBSTACLE_RADIUS_M = 50_000.0
MIN_ORIGIN_ALT_M = -500.0
MAX_ORIGIN_ALT_M = 10_000.0

# -- plan files --------------------------------------------------------------------------------
MAX_PLAN_VEHICLES = MAX_VEHICLES
MAX_PLAN_LINES = 200_000  #: lines of one vehicle
MAX_PLAN_POINTS = 500_000  #: sampled path points of one vehicle (the byte limit bounds the whole file)
MAX_PLAN_COORD_M = 1e7  #: |x|, |y|, |z| of any plan point (the local frame spans a region, not a planet)
MAX_PLAN_LENGTH_M = 1e9  #: any length_m / distance_m
MAX_PLAN_TIME_S = 1e8  #: any flight_time_s, makespan_s, lower_bound_s
MAX_PLAN_SPEED_M_S = 1000.0


def too_many(count: int, limit: int, what: str) -> str | None:
    """The fault message when ``count`` exceeds ``limit`` (``None`` when it does not)."""
    return None if count <= limit else f"has {count} {what}, more than the limit of {limit}"
