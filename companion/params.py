"""Parameter profiles: the agent's, the correction's and the optimiser's knobs, one YAML file per
airframe kind (docs/profiles.md).

The package ships one profile per airframe kind (``companion/profiles/<kind>.yaml``:
``fixed_wing``, ``multirotor``); a vehicle flies the profile of its kind unless ``--profile NAME|FILE``
picks another for every vehicle. A profile file::

    profile: 1                 # the format's version
    kind: fixed_wing           # what it was written for (informative)
    agent:                     # AgentParams, less the run's own choices (see RUN_FIELDS)
      endurance_margin_s: 60.0
      auction: {gossip_period_s: 1.0, ...}   # the nested groups by name: auction, rings, relayout, orbit
      ...
    correction:                # CorrectionParams (companion.correction), less rhc
      margin_m: 6.0
      ...
    rhc:                       # RhcParams (companion.rhc)
      horizon_steps: 3
      ...

A key left out keeps its default; an unknown key, a value of the wrong type or one the parameters
refuse is a :class:`ProfileError` naming the file and the key (exit 2 at the command line).
"""

from __future__ import annotations

import dataclasses
import math
import os
import typing
from collections.abc import Mapping
from dataclasses import dataclass, fields, is_dataclass, replace
from importlib import resources
from pathlib import Path
from types import UnionType
from typing import Any

from common.errors import ComapError
from common.inputs import read_bounded
from common.scenario import load_yaml_checked
from common.types import Vehicle
from companion.agent import AgentParams
from companion.correction import CorrectionParams
from companion.rhc import RhcParams

__all__ = ["DERIVED", "KINDS", "RANGES", "REMOVED", "RUN_FIELDS", "UNIT_RANGES", "Profile", "ProfileError",
           "agent_params_for", "dump_profile", "load_profile", "profile_for_kind", "shipped_profile_path",
           "value_range"]

FORMAT = 1
KINDS = ("fixed_wing", "multirotor")
"""Airframe kinds with a shipped profile (``Vehicle.kind``)."""
RUN_FIELDS = {"agent": ("valuation", "correction", "correction_params"),
              "correction": ("rhc", "neighbour_safety_radius_m")}
"""Fields a profile does not hold: the run's own choices (``--valuation``, ``--no-correction``), the
sections of their own (``correction``, ``rhc``) and what the scenario decides (neighbours' ``R^s``)."""
DERIVED = {"agent.orbit": ("margin_m", "tight_turn_margin_m", "tight_turn_radii", "tight_turn_window_m")}
"""Fields a profile does not hold because the agent derives them: a safe orbit keeps the correction's
own margins (``correction.<the same name>``), so the correction leaves the orbit alone."""
REMOVED = {
    "agent.orbit_min_frac": "an orbit left early was an error; max_orbit_reflies flies it again",
    "agent.auction.price_tolerance_s": "a constant of the market now, auction.PRICE_TOLERANCE_S = 1e-6 s",
    "agent.auction.grant_retries": "a constant of the market now, auction.GRANT_RETRIES = 3",
    "agent.auction.send_rejects": "a direct Claim that loses is always answered with a Reject now",
    "agent.locate_behind_m": "a constant of the agent now, agent_params.LOCATE_BEHIND_M = 50 m",
    "agent.relocate_heading_deg": "a constant of the agent now, RELOCATE_HEADING_DEG = 60",
    "rhc.min_altitude_m": "an altitude floor for the optimiser's rollouts, off in every profile",
}
"""Keys a profile once held that are no longer parameters, each with what it was and what replaced it
(docs/profiles.md "Removed keys"). A profile that still sets one is refused, naming the key, so that a
value someone chose is not silently dropped: delete the key from the file."""
_MAX_BYTES = 1 << 20
RANGES: dict[str, tuple[float, float]] = {
    # sampling resolutions: finer than these, one step lays points without bound
    "agent.plan_sample_s": (0.1, 3600.0), "agent.plan_fine_s": (0.05, 600.0),
    "agent.step_m": (0.5, 1000.0), "agent.relayout.angle_step_deg": (1.0, 90.0),
    "agent.relayout.sample_step_m": (1.0, 1000.0), "correction.sample_step_m": (0.5, 1000.0),
    "correction.rejoin_step_m": (1.0, 1000.0), "correction.maneuver_cut_step_m": (1.0, 1000.0),
    "rhc.dt_s": (0.1, 60.0),
    # candidates a step searches or lays
    "agent.n_entry": (1, 360), "agent.orbit.n_radii": (1, 100), "agent.orbit.n_offsets": (1, 100),
    "agent.orbit.n_bearings": (1, 360), "correction.max_candidates": (1, 1000),
    "correction.max_horizon_steps": (1, 50), "rhc.horizon_steps": (1, 50), "rhc.exhaustive_max_steps": (0, 6),
    "rhc.n_turn": (1, 61), "rhc.n_pitch": (1, 31), "rhc.substeps": (1, 100), "rhc.beam_width": (1, 100_000),
    # factors of a turn radius or a distance a grid is laid over
    "correction.turn_radius_factor": (0.1, 10.0), "correction.tight_turn_radii": (0.1, 10.0),
    "correction.react_turn_radii": (0.0, 10.0), "agent.rings.laps": (0.0, 100.0),
}
"""Ranges of the profile keys whose value sizes a step's work or memory (a sampling step, a count of
candidates, a factor of a radius): a value outside is refused, naming the key and its range. Every other
number is bounded by its unit (:data:`UNIT_RANGES`), an integer by ``(0, COUNT_MAX)``, a number with no
unit by ``(0, PLAIN_MAX)``: beyond them a value means nothing physical and may make one step allocate
without bound (a 1e-12 m sampling step lays 1e15 points)."""
UNIT_RANGES: dict[str, tuple[float, float]] = {
    "_m_s": (0.0, 1000.0), "_s": (0.0, 172_800.0), "_m": (0.0, 100_000.0), "_deg": (0.0, 360.0)}
COUNT_MAX = 10_000
PLAIN_MAX = 100.0


def value_range(where: str, kind: type) -> tuple[float, float]:
    """The range a profile value at key path ``where`` (``agent.relayout.angle_step_deg``) must lie in."""
    if where in RANGES:
        return RANGES[where]
    if kind is int:
        return (0, COUNT_MAX)
    name = where.rsplit(".", 1)[-1]
    return next((r for unit, r in UNIT_RANGES.items() if name.endswith(unit)), (0.0, PLAIN_MAX))


class ProfileError(ComapError):
    """A profile could not be read or is invalid; the message names the file and the key."""


@dataclass(frozen=True)
class Profile:
    """A loaded profile: its name (a shipped kind or the file's path) and the agent's parameters (the
    correction's and optimiser's inside them)."""

    name: str
    agent: AgentParams


def shipped_profile_path(kind: str) -> Path:
    """The shipped profile of airframe kind ``kind`` (a file of the installed package)."""
    return Path(str(resources.files("companion") / "profiles" / f"{kind}.yaml"))


def profile_for_kind(kind: str) -> Profile:
    """The shipped profile of ``kind`` (:data:`KINDS`), cached."""
    if kind not in KINDS:
        raise ProfileError(f"no shipped profile for airframe kind {kind!r}; kinds: {', '.join(KINDS)}")
    hit = _SHIPPED.get(kind)
    if hit is None:
        hit = _SHIPPED[kind] = load_profile(str(shipped_profile_path(kind)))
        hit = _SHIPPED[kind] = Profile(kind, hit.agent)
    return hit


_SHIPPED: dict[str, Profile] = {}


def load_profile(name_or_path: str | os.PathLike[str]) -> Profile:
    """A shipped profile by kind name (``fixed_wing``), or a profile file."""
    name = os.fspath(name_or_path)
    if name in KINDS:
        return profile_for_kind(name)
    data, reason = read_bounded(name, _MAX_BYTES, "profile")
    if data is None:
        hint = "" if os.sep in name or name.endswith((".yaml", ".yml")) else f" (shipped: {', '.join(KINDS)})"
        raise ProfileError(f"profile {reason}{hint}")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise ProfileError(f"{name}: not a YAML profile: not UTF-8 text") from None
    # scanned before it is built, as a scenario is: nesting, size, integer digits, duplicate keys
    doc, faults = load_yaml_checked(text, name)
    if faults:
        first = faults[0]
        where = f"{name}: " if name not in first.message else ""
        raise ProfileError(f"{where}{first}") from None
    return Profile(name, parse_profile(doc, name))


def parse_profile(doc: object, source: str = "profile") -> AgentParams:
    """The agent's parameters of a profile document (see the module docstring)."""
    if not isinstance(doc, Mapping):
        raise ProfileError(f"{source}: a profile is a mapping with sections agent, correction, rhc")
    unknown = sorted(set(map(str, doc)) - {"profile", "kind", "agent", "correction", "rhc"})
    if unknown:
        raise ProfileError(f"{source}: {unknown[0]}: unknown section (sections: profile, kind, agent, "
                           "correction, rhc)")
    if doc.get("profile", FORMAT) != FORMAT:
        raise ProfileError(f"{source}: profile: format {doc.get('profile')!r} is not {FORMAT}")
    if "kind" in doc and not isinstance(doc["kind"], str):
        raise ProfileError(f"{source}: kind: must be a string")
    rhc = _build(RhcParams, doc.get("rhc"), "rhc", source, ())
    corr = _build(CorrectionParams, doc.get("correction"), "correction", source, RUN_FIELDS["correction"],
                  rhc=rhc)
    agent = _build(AgentParams, doc.get("agent"), "agent", source, RUN_FIELDS["agent"],
                   correction_params=corr)
    derived = {k: getattr(corr, k) for k in DERIVED["agent.orbit"]}
    return replace(agent, orbit=replace(agent.orbit, **derived))


def _build(cls: type[Any], section: object, path: str, source: str, excluded: tuple[str, ...],
           **given: Any) -> Any:
    if section is None:
        section = {}
    if not isinstance(section, Mapping):
        raise ProfileError(f"{source}: {path}: must be a mapping of parameter names to values")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in fields(cls)}
    kwargs = dict(given)
    for key, value in section.items():
        where = f"{path}.{key}"
        if where in REMOVED:
            raise ProfileError(f"{source}: {where}: removed ({REMOVED[where]}); delete the key")
        if key in excluded or key not in names:
            why = ("set by the run, not a profile" if key in RUN_FIELDS.get(path, ())
                   else f"derived from correction.{key}, not a profile key" if key in excluded
                   else f"unknown key of {cls.__name__}")
            raise ProfileError(f"{source}: {where}: {why}")
        kind = hints[key]
        if isinstance(kind, type) and is_dataclass(kind):
            kwargs[key] = _build(kind, value, where, source, DERIVED.get(where, ()))
        else:
            kwargs[key] = _value(kind, value, where, source)
    try:
        return cls(**kwargs)
    except (ValueError, TypeError) as exc:
        raise ProfileError(f"{source}: {path}: {exc}") from None


def _value(kind: Any, value: object, where: str, source: str) -> object:
    """``value`` checked against the field's type (bool, int, float, str, ``X | None``, tuples)."""
    args = typing.get_args(kind)
    if isinstance(kind, UnionType) or typing.get_origin(kind) is typing.Union:
        if value is None and type(None) in args:
            return None
        kind = next(a for a in args if a is not type(None))
        args = typing.get_args(kind)
    if typing.get_origin(kind) is tuple:
        if not isinstance(value, list | tuple):
            raise ProfileError(f"{source}: {where}: must be a list, got {value!r}")
        return tuple(_value(args[0], v, f"{where}[{i}]", source) for i, v in enumerate(value))
    ok = (isinstance(value, bool) if kind is bool
          else isinstance(value, int) and not isinstance(value, bool) if kind is int
          else isinstance(value, int | float) and not isinstance(value, bool) and not math.isnan(value)
          if kind is float
          else isinstance(value, str) if kind is str else False)
    if not ok:
        name = getattr(kind, "__name__", str(kind))
        raise ProfileError(f"{source}: {where}: must be {_ARTICLE.get(name, 'a ' + name)}, got {value!r}")
    if kind in (int, float):
        lo, hi = value_range(where, kind)
        if not lo <= value <= hi:  # type: ignore[operator]
            raise ProfileError(f"{source}: {where}: must be in [{lo:g}, {hi:g}], got {value!r}")
    return float(value) if kind is float else value  # type: ignore[arg-type]


_ARTICLE = {"int": "an integer", "float": "a number", "bool": "true or false", "str": "a string"}


def dump_profile(params: AgentParams, kind: str) -> dict[str, Any]:
    """The profile document of ``params`` (every key; the inverse of :func:`parse_profile`)."""
    def plain(obj: Any, excluded: tuple[str, ...], path: str) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for f in fields(obj):
            if f.name in excluded:
                continue
            v = getattr(obj, f.name)
            where = f"{path}.{f.name}"
            out[f.name] = (plain(v, DERIVED.get(where, ()), where) if dataclasses.is_dataclass(v)
                           else list(v) if isinstance(v, tuple) else v)
        return out

    return {"profile": FORMAT, "kind": kind, "agent": plain(params, RUN_FIELDS["agent"], "agent"),
            "correction": plain(params.correction_params, RUN_FIELDS["correction"], "correction"),
            "rhc": plain(params.correction_params.rhc, (), "rhc")}


def agent_params_for(vehicle: Vehicle, profile: Profile | None = None, **run: Any) -> AgentParams:
    """The agent's parameters for ``vehicle``: ``profile`` (default the shipped one of its kind) with
    the run's own choices ``run`` (``valuation``, ``correction``, ``neighbour_safety_radius_m`` and
    any other field the command sets) over it."""
    base = (profile or profile_for_kind(vehicle.kind)).agent
    corr_keys = {f.name for f in fields(CorrectionParams)}
    corr_run = {k: run.pop(k) for k in list(run) if k in corr_keys}
    if corr_run:
        run["correction_params"] = replace(base.correction_params, **corr_run)
    return replace(base, **run)
