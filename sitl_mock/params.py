"""The mock's parameter table: PX4 names, types and defaults, and PX4's bytewise integer encoding.

PX4 sends an ``INT32`` parameter in PARAM_VALUE's float field by copying the integer's four bytes
into it (``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE``), not by converting the number; REAL32
parameters are plain floats. :func:`encode` / :func:`decode` do that conversion.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, replace

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: float
    is_int: bool
    doc: str
    min: float = -math.inf  # a value outside [min, max] is refused (PX4 answers the unchanged value)
    max: float = math.inf


SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("MAV_SYS_ID", 1, True, "system id (set by the mock from the vehicle's order)"),
    ParamSpec("MAV_TYPE", 1, True, "MAV_TYPE of the heartbeat: 1 fixed wing, 2 quadrotor"),
    ParamSpec("SYS_AUTOSTART", 4001, True, "airframe id (informational)"),
    ParamSpec("MIS_TAKEOFF_ALT", 10.0, False, "take-off altitude above home (m) when a command gives none"),
    ParamSpec("NAV_ACC_RAD", 10.0, False, "default waypoint acceptance radius (m)"),
    ParamSpec("NAV_FW_ALT_RAD", 10.0, False, "fixed-wing altitude acceptance (m)"),
    ParamSpec("NAV_MC_ALT_RAD", 1.0, False, "multirotor altitude acceptance (m)"),
    ParamSpec("NAV_LOITER_RAD", 80.0, False, "default loiter radius (m; positive clockwise)"),
    ParamSpec("NPFG_PERIOD", 10.0, False, "fixed-wing path-following period (s); sets the switch distance"),
    ParamSpec("NPFG_DAMPING", 0.7, False, "fixed-wing path-following damping; sets the switch distance"),
    ParamSpec(
        "NPFG_SW_DST_MLT",
        0.32,
        False,
        "fixed-wing waypoint switch distance as a fraction of the track error bound "
        "(V x NPFG_PERIOD x NPFG_DAMPING)",
    ),
    ParamSpec("RTL_RETURN_ALT", 60.0, False, "altitude above home to return at (m)"),
    ParamSpec("RTL_DESCEND_ALT", 30.0, False, "altitude above home to descend to over home (m)"),
    ParamSpec("RTL_LAND_DELAY", 0.0, False, "hover/loiter over home before landing (s; -1 never land)"),
    ParamSpec("NAV_DLL_ACT", 0, True, "GCS link loss action: 0 none, 1 hold, 2 return, 3 land"),
    ParamSpec("COM_DL_LOSS_T", 10.0, False, "GCS link loss timeout (s)"),
    ParamSpec("COM_OBC_LOSS_ACT", 0, True, "companion link loss action: 0 none, 1 hold, 2 return, 3 land"),
    ParamSpec("COM_OBC_LOSS_T", 5.0, False, "companion (onboard computer) link loss timeout (s)"),
    ParamSpec("COM_OF_LOSS_T", 0.5, False, "offboard setpoint loss timeout (s); then hold"),
    ParamSpec(
        "COM_LOW_BAT_ACT",
        3,
        True,
        "battery action: 0 warn, 1 return at critical, 2 land at critical, 3 return at critical "
        "and land at emergency",
    ),
    ParamSpec("BAT_LOW_THR", 0.15, False, "low battery level (fraction)"),
    ParamSpec("BAT_CRIT_THR", 0.07, False, "critical battery level (fraction)"),
    ParamSpec("BAT_EMERGEN_THR", 0.05, False, "emergency battery level (fraction)"),
    ParamSpec("BAT1_N_CELLS", 4, True, "cells in series"),
    ParamSpec("BAT1_CAPACITY", 5000.0, False, "capacity (mAh)"),
    ParamSpec("COM_DISARM_LAND", 2.0, False, "disarm this long after landing (s; <= 0 never)"),
    ParamSpec("MPC_TKO_SPEED", 3.0, False, "multirotor take-off climb rate (m/s)"),
    ParamSpec("MPC_Z_V_AUTO_UP", 3.0, False, "multirotor vertical climb rate while hovering (m/s)"),
    ParamSpec("MPC_Z_V_AUTO_DN", 1.5, False, "multirotor descent rate above MPC_LAND_ALT2 (m/s)"),
    ParamSpec("MPC_LAND_SPEED", 0.7, False, "multirotor landing speed below MPC_LAND_ALT2 (m/s)"),
    ParamSpec("MPC_LAND_ALT2", 5.0, False, "altitude below which a multirotor lands slowly (m)"),
    ParamSpec("MPC_ACC_HOR", 3.0, False, "multirotor horizontal acceleration (m/s^2)"),
    ParamSpec("FW_AIRSPD_MIN_F", 0.6, False, "fixed-wing minimum speed as a fraction of V (mock)"),
    ParamSpec("TRIG_MODE", 0, True, "camera trigger mode (informational; triggers follow the mission)"),
)

_RANGES: dict[str, tuple[float, float]] = {
    "MAV_SYS_ID": (1, 254),
    "MAV_TYPE": (0, 43),
    "SYS_AUTOSTART": (0, 9999999),
    "MIS_TAKEOFF_ALT": (0, 10000),
    "NAV_ACC_RAD": (0.05, 1000),
    "NAV_FW_ALT_RAD": (0.05, 1000),
    "NAV_MC_ALT_RAD": (0.05, 1000),
    "NAV_LOITER_RAD": (-10000, 10000),
    "NPFG_PERIOD": (1, 100),
    "NPFG_DAMPING": (0.1, 1),
    "NPFG_SW_DST_MLT": (0, 1),
    "RTL_RETURN_ALT": (0, 10000),
    "RTL_DESCEND_ALT": (0, 10000),
    "RTL_LAND_DELAY": (-1, 3600),
    "NAV_DLL_ACT": (0, 3),
    "COM_DL_LOSS_T": (0.1, 3600),
    "COM_OBC_LOSS_ACT": (0, 3),
    "COM_OBC_LOSS_T": (0.1, 3600),
    "COM_OF_LOSS_T": (0.01, 60),
    "COM_LOW_BAT_ACT": (0, 3),
    "BAT_LOW_THR": (0, 1),
    "BAT_CRIT_THR": (0, 1),
    "BAT_EMERGEN_THR": (0, 1),
    "BAT1_N_CELLS": (1, 32),
    "BAT1_CAPACITY": (-1, 1000000),
    "COM_DISARM_LAND": (-1, 3600),
    "MPC_TKO_SPEED": (0.1, 20),
    "MPC_Z_V_AUTO_UP": (0.1, 20),
    "MPC_Z_V_AUTO_DN": (0.1, 20),
    "MPC_LAND_SPEED": (0.1, 20),
    "MPC_LAND_ALT2": (0, 1000),
    "MPC_ACC_HOR": (0.1, 30),
    "FW_AIRSPD_MIN_F": (0.05, 1),
    "TRIG_MODE": (0, 4),
}
"""The range each parameter accepts (wider than PX4's where tests or slow mocks need it)."""
SPECS = tuple(replace(s, min=_RANGES[s.name][0], max=_RANGES[s.name][1]) for s in SPECS)
SPEC_BY_NAME: dict[str, ParamSpec] = {s.name: s for s in SPECS}


def encode(value: float, is_int: bool) -> float:
    """The float carried in PARAM_VALUE/PARAM_SET for ``value`` (bytewise for integers, PX4 style)."""
    if not is_int:
        return float(value)
    as_int = int(value) & 0xFFFFFFFF
    packed = struct.pack("<I", as_int)
    return float(struct.unpack("<f", packed)[0])


def decode(wire: float, param_type: int) -> float:
    """The value a PARAM_SET carries: integers are the float's four bytes read as an int32."""
    if param_type in (1, 2, 3, 4, 5, 6):  # UINT8..INT32
        packed = struct.pack("<f", wire)
        raw = struct.unpack("<I", packed)[0]
        signed = {2: (8, True), 4: (16, True), 6: (32, True)}.get(param_type)
        bits = {1: 8, 2: 8, 3: 16, 4: 16, 5: 32, 6: 32}[param_type]
        raw &= (1 << bits) - 1
        if signed and raw >= 1 << (bits - 1):
            raw -= 1 << bits
        return float(raw)
    return float(wire)


class ParamTable:
    """Values by name, with a stable index order (PARAM_VALUE's ``param_index``)."""

    def __init__(self, overrides: dict[str, float] | None = None) -> None:
        self._values: dict[str, float] = {s.name: float(s.default) for s in SPECS}
        for k, v in (overrides or {}).items():
            self.set(k, v)

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __contains__(self, name: object) -> bool:
        return name in self._values

    def __len__(self) -> int:
        return len(self._values)

    def names(self) -> list[str]:
        return list(self._values)

    def index(self, name: str) -> int:
        return self.names().index(name)

    def name_at(self, index: int) -> str | None:
        names = self.names()
        return names[index] if 0 <= index < len(names) else None

    def is_int(self, name: str) -> bool:
        return SPEC_BY_NAME[name].is_int

    def set(self, name: str, value: float) -> None:
        """Set a known parameter: KeyError for an unknown name, ValueError (nothing changed) for NaN,
        inf, a denormal, a fraction for an integer parameter or a value outside its range."""
        spec = SPEC_BY_NAME.get(name)
        if spec is None:
            raise KeyError(name)
        if not math.isfinite(value):
            raise ValueError(f"{name}: not a finite number")
        if value != 0.0 and abs(value) < 1.1754943508222875e-38:
            raise ValueError(f"{name}: a denormal number")
        if spec.is_int and value != int(value):
            raise ValueError(f"{name}: an integer parameter, got {value!r}")
        if not spec.min <= value <= spec.max:
            raise ValueError(f"{name}: must be in [{spec.min:g}, {spec.max:g}], got {value!r}")
        self._values[name] = float(int(value)) if spec.is_int else float(value)
