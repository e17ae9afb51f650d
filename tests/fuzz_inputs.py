"""Seeded fuzzing of comap's hostile-input edges: scenario YAML, plan JSON, MAVLink datagrams and mesh
messages.

Four fuzzers, one seed each (the same seed gives the same inputs):

- **scenarios**: a valid scenario is parsed, mutated (type swaps, huge / tiny / NaN / inf numbers,
  physically absurd values of every numeric field, integers of thousands of digits, deep nesting,
  NUL bytes, long strings, missing and extra keys, huge lists, many areas or vehicles, byte-level
  damage, special paths such as ``/dev/zero``, a FIFO or a directory) and handed to ``comap-gcs
  validate``; when it still validates, to ``comap-gcs plan`` (and, for some, ``comap-sim run``);
- **geo**: the GeoJSON and KML fixtures of ``tests/data/geo`` are mutated (the same tree and byte
  mutations, KML elements swapped for hostile ones) and handed to ``comap-gcs scenario new``; what it
  writes must validate;
- **plans**: a valid plan file is mutated the same way (plus a ``scenario_source`` pointing at
  special files, huge ``path`` lists) and handed to ``comap-gcs show``, ``export`` and ``upload``;
- **mavlink**: datagrams sent over UDP on 127.0.0.1 to a running mock autopilot: random bytes,
  truncated and concatenated frames, valid frames with random payload bytes, and frames built field
  by field with hostile values (NaN, inf, denormals, out-of-range parameters) for every
  COMMAND_LONG / COMMAND_INT id the mock handles, PARAM_SET / PARAM_REQUEST_*, the mission protocol
  (counts without items, items out of sequence, stale downloads) and offboard setpoints;
- **semantic** (``--semantic``): scenarios of :data:`SEMANTIC_CLASSES` (ids in other scripts or
  repeated, zero and negative values, an obstacle over an area, positions off the map, aliases inside
  fields, explicit YAML tags) through the scenario pipeline;
- **profiles** (``--profiles``): mutated parameter profiles through ``comap-sim run --profile``;
- **extreme datagrams** (``--extreme-datagrams``): MAVLink messages with every field at an extreme of
  its type, at the mock after the datagrams;
- **link** (``--link-messages``): extreme-field telemetry through the companion's MAVLink link into
  its agent (own states finite and on the map, the agent steps);
- **messages**: valid mesh messages of every type, their MessagePack frames damaged byte by byte or
  with one item replaced (NaN, infinities, 1e308, 64-bit extremes, empty, 100 000-character and
  bidi strings, wrong types, arrays too short or too long, nesting up to 100 000 deep, another type's
  tag, other versions), each through ``common.messages.Decoder``, a secured ``MemoryBus`` endpoint
  (signed by the member the message claims to be from) and a companion's agent in process.

Invariants: a CLI exits 0 or 2 (``upload``: 1 too, a vehicle that did not answer) with a message and
never a traceback, within ``--timeout`` seconds and a memory limit; the mock keeps sending heartbeats
and answering a parameter read during and after the datagrams, returns to an idle mission protocol
(a new ground station's download is served) and exits on SIGTERM; a message is decoded or refused with
a typed error (naming its type once the frame and tag are readable), never raises in the decoder, the
bus or the agent, the bus's counts balance and the agent still steps after them.

``python tests/fuzz_inputs.py --scenarios 400 --plans 200 --datagrams 40000 --messages 20000``
(``make fuzz``) runs
every CLI as a subprocess; ``tests/test_fuzz.py`` runs a small subset in-process. Exit code 0 when
no invariant broke, 1 otherwise; ``--json FILE`` writes the tallies.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import io
import json
import math
import os
import random
import resource
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

os.environ.setdefault("MAVLINK20", "1")

REPO = Path(__file__).resolve().parents[1]
DEFAULT_TIMEOUT_S = 20.0
MEMORY_LIMIT_BYTES = 3 << 30  # a subprocess that tries to take more dies with MemoryError: a crash

BASE_SCENARIO = """\
version: 1
name: fuzz-base
seed: 3
origin: {lat: 22.53, lon: 113.93, alt: 0.0}
region: {width: 2400, height: 1600}
vehicles:
  - id: U1
    airframe: fixed-wing-a
    start: [150, 150, 100, 45]
  - id: U2
    kind: multirotor
    start: [2250, 150, 80, 135]
    speed: 12
    max_turn_rate: 30
    max_pitch_rate: 20
    pitch_limits: [-30, 30]
    sensing_range: 200
    comm_range: 1000
    safety_radius: 30
    swath_width: 60
    sensors: [rgb, thermal]
    endurance: 3600
areas:
  - id: A1
    polygon: [[300, 400], [800, 400], [800, 800], [300, 800]]
    altitude: 120
    sensors: [rgb]
    overlap: 0.2
  - id: A2
    polygon: [[1400, 400], [1900, 450], [1850, 900], [1450, 850]]
    altitude: 100
    sensors: [rgb]
  - id: A3
    polygon: [[900, 1000], [1300, 1000], [1100, 1400]]
    altitude: 110
    sensors: [thermal]
key_targets:
  - id: D1
    position: [1100, 700, 0]
    sensors: [rgb]
    survey_radius: 100
    survey_time: 30
obstacles:
  - id: O1
    center: [1150, 300, 100]
    radius: 60
  - id: O2
    center: [600, 1200, 0]
    radius: 50
    height: 200
"""

# ------------------------------------------------------------------------------------------------
# tree mutation (scenario and plan alike)

HOSTILE_NUMBERS: tuple[Any, ...] = (
    0, -1, -0.0, 1e-300, 5e-324, -1e-300, 1e-40, 1e300, -1e300, 1.7976931348623157e308, 2**63, -(2**63),
    10**30, 1e6, 1e9, 0.9999, 1.0, 360.0, 1e-9, float("nan"), float("inf"), float("-inf"),
)
# physically absurd values a sign check lets through, for the numeric fields
EXTREME_FIELD_VALUES: tuple[Any, ...] = (1e-300, 5e-324, 1e-9, 1e-3, 0.9999, 0.99, 1e6, 1e9, 1e12, 1e300)


def _paths(node: Any, prefix: tuple[Any, ...] = ()) -> Iterator[tuple[Any, ...]]:
    """Every path into a tree of dicts and lists (bounded: long lists are sampled at a few indices)."""
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        idx = range(len(node)) if len(node) <= 8 else [0, 1, len(node) // 2, len(node) - 1]
        for i in idx:
            yield from _paths(node[i], (*prefix, i))


def _get(tree: Any, path: Sequence[Any]) -> Any:
    for k in path:
        tree = tree[k]
    return tree


def _set(tree: Any, path: Sequence[Any], value: Any) -> Any:
    if not path:
        return value
    _get(tree, path[:-1])[path[-1]] = value
    return tree


@dataclass
class Mutant:
    """One mutated input: its class, the text to write (or a special path) and what was done."""

    cls: str
    text: bytes | None
    special_path: str | None = None
    note: str = ""


class Placeholders:
    """Raw text substituted after serialising (numbers and nests a dumper cannot or should not write)."""

    def __init__(self) -> None:
        self.raw: dict[str, str] = {}

    def add(self, raw: str) -> str:
        token = f"__FUZZ_RAW_{len(self.raw)}__"
        self.raw[token] = raw
        return token

    def apply(self, text: str, quote: str) -> str:
        for token, raw in self.raw.items():
            text = text.replace(f"{quote}{token}{quote}", raw).replace(token, raw)
        return text


class TreeMutator:
    """Mutations of a parsed YAML / JSON document, each named by its class."""

    CLASSES = (
        "type_swap", "hostile_number", "field_extreme", "huge_int", "deep_nesting", "nul_byte",
        "long_string", "missing_key", "extra_key", "huge_list", "null_value", "many_items",
    )

    def __init__(self, rng: random.Random) -> None:
        self.rng = rng

    def _numeric_paths(self, tree: Any) -> list[tuple[Any, ...]]:
        return [p for p in _paths(tree) if isinstance(_get(tree, p), int | float)
                and not isinstance(_get(tree, p), bool)]

    def mutate(self, tree: Any, cls: str, ph: Placeholders) -> tuple[Any, str]:
        rng = self.rng
        paths = list(_paths(tree))[1:]
        path = rng.choice(paths)
        where = ".".join(str(k) for k in path)
        if cls == "type_swap":
            value = rng.choice(["text", 7, 2.5, True, None, [], {}, [1, 2], {"a": 1}, "", "1e3", "0x10"])
            return _set(tree, path, value), f"{where} <- {value!r}"
        if cls == "hostile_number":
            nums = self._numeric_paths(tree) or paths
            path = rng.choice(nums)
            value = rng.choice(HOSTILE_NUMBERS)
            return _set(tree, path, value), f"{'.'.join(map(str, path))} <- {value!r}"
        if cls == "field_extreme":
            nums = self._numeric_paths(tree) or paths
            path = rng.choice(nums)
            value = rng.choice(EXTREME_FIELD_VALUES)
            return _set(tree, path, value), f"{'.'.join(map(str, path))} <- {value!r}"
        if cls == "huge_int":
            nums = self._numeric_paths(tree) or paths
            path = rng.choice(nums)
            digits = rng.choice([400, 4301, 5000, 100_000])
            return _set(tree, path, ph.add(rng.choice(["", "-"]) + "9" * digits)), f"{digits}-digit int"
        if cls == "deep_nesting":
            depth = rng.choice([100, 1000, 20_000, 200_000])
            style = rng.choice(["list", "map"])
            raw = "[" * depth + "1" + "]" * depth if style == "list" else '{"a":' * depth + "1" + "}" * depth
            return _set(tree, path, ph.add(raw)), f"{where} nested {depth} deep ({style})"
        if cls == "nul_byte":
            strs = [p for p in paths if isinstance(_get(tree, p), str)] or paths
            path = rng.choice(strs)
            old = _get(tree, path)
            old = old if isinstance(old, str) else "x"
            cut = rng.randrange(len(old) + 1)
            return _set(tree, path, old[:cut] + "\x00" + old[cut:]), f"NUL in {'.'.join(map(str, path))}"
        if cls == "long_string":
            n = rng.choice([10_000, 1_000_000, 8_000_000])
            return _set(tree, path, "A" * n), f"{where} <- {n}-char string"
        if cls == "missing_key":
            maps = [p for p in paths if isinstance(_get(tree, p[:-1]), dict)]
            path = rng.choice(maps)
            del _get(tree, path[:-1])[path[-1]]
            return tree, f"deleted {'.'.join(map(str, path))}"
        if cls == "extra_key":
            maps = [p for p in [(), *paths] if isinstance(_get(tree, p), dict)]
            path = rng.choice(maps)
            _get(tree, path)[rng.choice(["extra", "x" * 300, "id", "\x00", "version"])] = rng.choice(
                [1, "v", None, [1]])
            return tree, f"extra key under {'.'.join(map(str, path)) or 'top'}"
        if cls == "huge_list":
            lists = [p for p in [(), *paths] if isinstance(_get(tree, p), list) and _get(tree, p)]
            if not lists:
                return _set(tree, path, [0] * 100_000), f"{where} <- list of 100000"
            path = rng.choice(lists)
            lst = _get(tree, path)
            n = rng.choice([1000, 10_000, 200_000])
            lst.extend(copy.deepcopy(lst[-1]) for _ in range(n))
            return tree, f"{'.'.join(map(str, path))} x{n}"
        if cls == "null_value":
            return _set(tree, path, None), f"{where} <- null"
        raise ValueError(cls)


# ------------------------------------------------------------------------------------------------
# scenario mutants


SPECIAL_SCENARIO_PATHS = ("/dev/zero", "/dev/null", "/dev/urandom", "/", "/proc/self/mem", "<fifo>",
                          "<huge>", "<missing>", "<dir>", "<symlink-loop>", "builtin:../../etc/passwd",
                          "builtin:", "nul\x00byte.yaml", "<unreadable>")


def _many_areas(data: dict[str, Any], n: int) -> None:
    """``n`` small valid square areas in a grid over the region (the cost model grows as n^2)."""
    w, h = float(data["region"]["width"]), float(data["region"]["height"])
    side = max(int(math.sqrt(n)) + 1, 1)
    cell_w, cell_h = w / side, h / side
    areas = []
    for i in range(n):
        cx, cy = (i % side + 0.5) * cell_w, (i // side + 0.5) * cell_h
        r = 0.3 * min(cell_w, cell_h)
        areas.append({"id": f"AA{i}", "polygon": [[cx - r, cy - r], [cx + r, cy - r], [cx + r, cy + r],
                                                  [cx - r, cy + r]], "altitude": 100, "sensors": ["rgb"]})
    data["areas"] = areas
    data["key_targets"] = []
    data["obstacles"] = []


def _many_vehicles(data: dict[str, Any], n: int) -> None:
    w, h = float(data["region"]["width"]), float(data["region"]["height"])
    base = copy.deepcopy(data["vehicles"][1])
    side = int(math.sqrt(n)) + 1
    vs = []
    for i in range(n):
        v = copy.deepcopy(base)
        v["id"] = f"V{i}"
        v["start"] = [(i % side + 0.5) * w / side, (i // side + 0.5) * h / side, 80, 0]
        v["safety_radius"] = 1
        vs.append(v)
    data["vehicles"] = vs
    data["obstacles"] = []


def scenario_mutant(rng: random.Random, base_text: str) -> Mutant:
    """One mutated scenario (text), or a special path in its place."""
    roll = rng.random()
    if roll < 0.07:
        return Mutant("special_path", None, special_path=rng.choice(SPECIAL_SCENARIO_PATHS))
    if roll < 0.17:
        return _bytes_mutant(rng, base_text.encode(), "yaml")
    data = yaml.safe_load(base_text)
    ph = Placeholders()
    if roll < 0.24:
        what = rng.choice(["areas", "vehicles", "key_targets", "obstacles", "vertices"])
        n = rng.choice([50, 200, 400, 2000])
        if what == "areas":
            _many_areas(data, n)
        elif what == "vehicles":
            _many_vehicles(data, min(n, 400))
        elif what == "vertices":
            k = n * 10
            data["areas"][0]["polygon"] = [[1200 + 300 * math.cos(2 * math.pi * j / k),
                                            800 + 300 * math.sin(2 * math.pi * j / k)] for j in range(k)]
        else:
            item = data[what][0]
            data[what] = [{**copy.deepcopy(item), "id": f"{what[0].upper()}X{i}"} for i in range(n * 5)]
        cls, note = "many_items", f"{n} {what}"
    elif roll < 0.36:
        # the named fuzzer findings: physically absurd values of a few fields
        cls = "field_extreme"
        field_paths = [("vehicles", 1, "swath_width"), ("areas", 0, "overlap"), ("vehicles", 1, "speed"),
                       ("vehicles", 0, "speed"), ("vehicles", 1, "endurance"), ("region", "width"),
                       ("vehicles", 1, "max_turn_rate"), ("vehicles", 1, "sensing_range"),
                       ("key_targets", 0, "survey_time"), ("key_targets", 0, "survey_radius"),
                       ("areas", 1, "altitude"), ("obstacles", 0, "radius"), ("vehicles", 1, "comm_range"),
                       ("vehicles", 1, "max_pitch_rate"), ("origin", "alt"), ("vehicles", 0, "swath_width")]
        path = rng.choice(field_paths)
        value = rng.choice([*EXTREME_FIELD_VALUES, 0.9999999])
        _set(data, path, value)
        note = f"{'.'.join(map(str, path))} <- {value!r}"
    else:
        cls = rng.choice(TreeMutator.CLASSES[:-1])
        data, note = TreeMutator(rng).mutate(data, cls, ph)
    text = yaml.safe_dump(data, sort_keys=False, allow_unicode=False, width=10_000)
    return Mutant(cls, ph.apply(text, "'").encode(), note=note)


SEMANTIC_CLASSES = ("unicode_id", "duplicate_id", "zero_or_negative", "obstacle_over_area", "outside_map",
                    "alias_in_field", "yaml_tag")
"""What a file an operator (or a converter) wrote may hold that is well formed YAML of the right shape but
means nothing or something absurd: ids in other scripts or repeated, ranges, speeds and endurances of
zero or below, an obstacle over a whole area or the whole region, a key target, start or vertex off the
map, anchors and aliases inside real fields, explicit YAML tags."""

UNICODE_IDS = ("U\u0301", "\u0414\u04101", "\U0001f3af", "A\u200b1", "\u202eU1", "U\ufeff1", "\u00e91",
               "\uff35\uff11",
               "U\u00001", "I\u0307", "\u2160", "x" * 300, "-U1", ".A1", "U 1", "U/1", "U*1", "U1\n")


def semantic_mutant(rng: random.Random, base_text: str) -> Mutant:
    """One scenario of :data:`SEMANTIC_CLASSES`: parsed, changed where it means something, written back."""
    cls = rng.choice(SEMANTIC_CLASSES)
    data = yaml.safe_load(base_text)
    groups = ("vehicles", "areas", "key_targets", "obstacles")
    if cls == "unicode_id":
        g = rng.choice(groups)
        i = rng.randrange(len(data[g]))
        new = rng.choice(UNICODE_IDS)
        data[g][i]["id"] = new
        if rng.random() < 0.5 and g == "vehicles":  # the same id in a sensor tag or an area's sensors
            data["areas"][0]["sensors"] = [new]
        note = f"{g}[{i}].id <- {new!r}"
    elif cls == "duplicate_id":
        g1, g2 = rng.choice(groups), rng.choice(groups)
        a, b = data[g1][0], data[g2][-1]
        twin = rng.choice([a["id"], a["id"].lower(), a["id"] + " ", "\ufeff" + a["id"]])
        b["id"] = twin
        note = f"{g2}[-1].id <- {twin!r} (as {g1}[0])"
    elif cls == "zero_or_negative":
        where = rng.choice([("vehicles", 1, "speed"), ("vehicles", 1, "endurance"),
                            ("vehicles", 1, "sensing_range"),
                            ("vehicles", 1, "comm_range"), ("vehicles", 1, "safety_radius"),
                            ("vehicles", 1, "swath_width"), ("vehicles", 1, "max_turn_rate"),
                            ("vehicles", 1, "max_pitch_rate"), ("key_targets", 0, "survey_radius"),
                            ("key_targets", 0, "survey_time"), ("obstacles", 0, "radius"),
                            ("obstacles", 1, "height"), ("areas", 0, "altitude"), ("areas", 0, "overlap"),
                            ("region", "width"), ("region", "height"), ("seed",), ("version",)])
        value = rng.choice([0, -0.0, -1, -1e-9, -1e300, 0.0])
        _set(data, where, value)
        note = f"{'.'.join(map(str, where))} <- {value!r}"
    elif cls == "obstacle_over_area":
        w, h = float(data["region"]["width"]), float(data["region"]["height"])
        area = rng.choice(data["areas"])
        xs = [p[0] for p in area["polygon"]]
        ys = [p[1] for p in area["polygon"]]
        cx, cy = (min(xs) + max(xs)) / 2, (min(ys) + max(ys)) / 2
        span = max(max(xs) - min(xs), max(ys) - min(ys))
        r = rng.choice([0.75 * span, math.hypot(w, h), 10.0 * math.hypot(w, h)])
        ob = {"id": "OBIG", "center": [cx, cy, 0], "radius": r, "height": rng.choice([50, 500, 5000])}
        data["obstacles"].append(ob)
        if rng.random() < 0.5:  # every key target inside it too
            for k in data["key_targets"]:
                k["position"] = [cx, cy, 0]
        note = f"obstacle r={r:.0f} m over {area['id']}"
    elif cls == "outside_map":
        w, h = float(data["region"]["width"]), float(data["region"]["height"])
        far = rng.choice([[w + 1, h / 2], [-1, 0], [w * 10, h * 10], [1e12, -1e12], [w / 2, h + 0.001]])
        what = rng.choice(["target", "start", "vertex", "obstacle"])
        if what == "target":
            data["key_targets"][0]["position"] = [*far, 0]
        elif what == "start":
            data["vehicles"][0]["start"] = [*far, 100, 0]
        elif what == "vertex":
            data["areas"][0]["polygon"][1] = far
        else:
            data["obstacles"][0]["center"] = [*far, 100]
        note = f"{what} at {far}"
    else:
        text = yaml.safe_dump(data, sort_keys=False, width=10_000)
        if cls == "alias_in_field":
            depth = rng.choice([3, 6, 9])
            lines = ["x0: &x0 [[300, 400], [800, 400], [800, 800], [300, 800]]"]
            lines += [f"x{i}: &x{i} [*x{i - 1}, *x{i - 1}, *x{i - 1}, *x{i - 1}, *x{i - 1}, *x{i - 1}]"
                      for i in range(1, depth)]
            target = rng.choice(["polygon", "sensors", "start"])
            head = "\n".join(lines) + "\n"
            # the bomb inside a real field: the alias replaces one area's polygon (or a list beside it)
            text = head + text.replace(f"  {target}: ", f"  {target}: *x{depth - 1}\n  {target}_was: ", 1)
            note = f"{target} <- alias {depth} deep"
        else:  # yaml_tag
            tag, value = rng.choice([("!!binary", "aGVsbG8="), ("!!timestamp", "2001-12-14"),
                                     ("!!set", "{a, b}"),
                                     ("!!omap", "[a: 1]"), ("!!python/tuple", "[1, 2]"), ("!!float", ".nan"),
                                     ("!!int", "0x7fffffff"), ("!!str", "12"), ("!custom", "1"),
                                     ("!!merge", "<<")])
            key = rng.choice(["speed", "endurance", "id", "sensors", "altitude", "radius"])
            text = text.replace(f"  {key}: ", f"  {key}: {tag} {value}\n  {key}_was: ", 1)
            note = f"{key} <- {tag} {value}"
        return Mutant(cls, text.encode(), note=note)
    text = yaml.safe_dump(data, sort_keys=False, allow_unicode=rng.random() < 0.5, width=10_000)
    return Mutant(cls, text.encode("utf-8", "surrogatepass"), note=note)


def _bytes_mutant(rng: random.Random, raw: bytes, kind: str) -> Mutant:
    how = rng.choice(["truncate", "flip", "nul", "bad_utf8", "bom", "empty", "anchors", "tag", "garbage"])
    b = bytearray(raw)
    if how == "truncate":
        b = b[: rng.randrange(len(b))]
    elif how == "flip":
        for _ in range(rng.randint(1, 20)):
            i = rng.randrange(len(b))
            b[i] = rng.randrange(256)
    elif how == "nul":
        i = rng.randrange(len(b))
        b[i:i] = b"\x00" * rng.randint(1, 4)
    elif how == "bad_utf8":
        i = rng.randrange(len(b))
        b[i:i] = b"\xff\xfe\xc3"
    elif how == "bom":
        b = bytearray(b"\xef\xbb\xbf" + bytes(b))
    elif how == "empty":
        b = bytearray()
    elif how == "anchors":
        if kind == "yaml":
            lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
            lines += [f"a{i}: &a{i} [*a{i - 1},*a{i - 1},*a{i - 1},*a{i - 1},*a{i - 1},*a{i - 1}]"
                      for i in range(1, 12)]
            b = bytearray(("\n".join(lines) + "\n").encode() + raw)
        else:
            b = bytearray(b'{"a":' + b"[" * 50 + b"]" * 50 + b"," + bytes(raw[1:]))
    elif how == "tag":
        b = bytearray(b"!!python/object/apply:os.system ['true']\n" if kind == "yaml" else b"\x00" + raw)
    else:
        b = bytearray(rng.randbytes(rng.randint(1, 5000)))
    return Mutant(f"bytes_{how}", bytes(b), note=how)


# ------------------------------------------------------------------------------------------------
# plan mutants


SPECIAL_SOURCES = ("/dev/zero", "/dev/urandom", "/dev/null", "/", "/proc/self/mem", "<fifo>", "<huge>",
                   "<missing>", "/etc/shadow", "nul\x00byte.yaml", "builtin:nope", "<self>", "<dir>",
                   "x" * 5000)


def plan_mutant(rng: random.Random, base: dict[str, Any]) -> Mutant:
    roll = rng.random()
    if roll < 0.04:
        return Mutant("special_path", None, special_path=rng.choice(SPECIAL_SCENARIO_PATHS))
    raw = json.dumps(base, indent=1).encode()
    if roll < 0.14:
        return _bytes_mutant(rng, raw, "json")
    data = copy.deepcopy(base)
    ph = Placeholders()
    if roll < 0.28:
        src = rng.choice(SPECIAL_SOURCES)
        data.setdefault("metadata", {})["scenario_source"] = src
        cls, note = "scenario_source", repr(src[:40])
    elif roll < 0.36:
        v = rng.choice(list(data["vehicles"]))
        lines = data["vehicles"][v]["lines"]
        line = rng.choice([ln for ln in lines if ln.get("path")] or lines)
        n = rng.choice([10_000, 300_000])
        p0 = line["start"]
        line["path"] = [p0] * n + [line["end"]]
        cls, note = "huge_list", f"{v} path x{n}"
    else:
        cls = rng.choice(TreeMutator.CLASSES[:-1])
        data, note = TreeMutator(rng).mutate(data, cls, ph)
    text = json.dumps(data, indent=None, allow_nan=True)
    return Mutant(cls, ph.apply(text, '"').encode(), note=note)


# ------------------------------------------------------------------------------------------------
# running the CLIs


@dataclass
class Result:
    fuzzer: str
    cls: str
    command: str
    rc: int | None
    seconds: float
    verdict: str  # "ok" | "refused" | "crash" | "hang"
    detail: str = ""


@dataclass
class Tally:
    results: list[Result] = field(default_factory=list)

    def add(self, r: Result) -> None:
        self.results.append(r)

    def bad(self) -> list[Result]:
        return [r for r in self.results if r.verdict in ("crash", "hang")]

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for fz in sorted({r.fuzzer for r in self.results}):
            rs = [r for r in self.results if r.fuzzer == fz]
            out[fz] = {
                "runs": len(rs),
                "verdicts": dict(Counter(r.verdict for r in rs)),
                "crashes_by_class": dict(Counter(r.cls for r in rs if r.verdict == "crash")),
                "hangs_by_class": dict(Counter(r.cls for r in rs if r.verdict == "hang")),
                "max_seconds": round(max((r.seconds for r in rs), default=0.0), 2),
            }
        return out


def _limit_memory() -> None:  # pragma: no cover - runs in the child
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT_BYTES, MEMORY_LIMIT_BYTES))


def judge(rc: int | None, stderr: str, allowed: Sequence[int]) -> tuple[str, str]:
    """The verdict of one run from its exit code and stderr."""
    last = stderr.strip().splitlines()[-1:] if stderr.strip() else [""]
    if rc is None:
        return "hang", last[0][:200]
    if "Traceback (most recent call last)" in stderr:
        tail = [ln for ln in stderr.strip().splitlines() if ln and not ln.startswith(" ")]
        return "crash", (tail[-1] if tail else "traceback")[:200]
    if rc not in allowed:
        return "crash", f"exit {rc}: {last[0][:160]}"
    if rc != 0 and not stderr.strip():
        return "crash", f"exit {rc} without a message"
    return ("ok" if rc == 0 else "refused"), last[0][:200]


class Runner:
    """Runs one CLI invocation: as a subprocess (bounded in time and memory) or in this process."""

    def __init__(self, *, in_process: bool, timeout_s: float = DEFAULT_TIMEOUT_S) -> None:
        self.in_process = in_process
        self.timeout_s = timeout_s

    def run(self, prog: str, argv: list[str]) -> tuple[int | None, str, float]:
        t0 = time.monotonic()
        if self.in_process or any("\x00" in a for a in argv):  # no NUL can pass through argv
            rc, err = _run_in_process(prog, argv)
            return rc, err, time.monotonic() - t0
        module = {"comap-gcs": "gcs.cli", "comap-sim": "experiments.sim_cli"}[prog]
        # its own session, so that a hang is ended with every process it started (a pool's workers)
        proc = subprocess.Popen(
            [sys.executable, "-m", module, *argv], cwd=REPO, stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE, preexec_fn=_limit_memory, stdin=subprocess.DEVNULL,
            env={**os.environ, "COLUMNS": "120"},
            start_new_session=True,
        )
        try:
            _, err_b = proc.communicate(timeout=self.timeout_s)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            _, err_b = proc.communicate()
            return None, err_b.decode("utf-8", "replace"), time.monotonic() - t0
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)  # anything it left behind
        return proc.returncode, err_b.decode("utf-8", "replace"), time.monotonic() - t0


def _run_in_process(prog: str, argv: list[str]) -> tuple[int, str]:
    if prog == "comap-gcs":
        from gcs.cli import main
    else:
        from experiments.sim_cli import main as sim_main

        main = sim_main
    err, out = io.StringIO(), io.StringIO()
    import traceback

    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            rc = main(argv)
        except SystemExit as exc:  # argparse
            rc = exc.code if isinstance(exc.code, int) else 2
        except BaseException:  # noqa: BLE001 - the fuzzer's point: anything escaping is a crash
            traceback.print_exc(file=err)
            rc = 1
    return int(rc), err.getvalue()


def _special(path: str, work: Path, self_path: Path | None = None) -> str:
    """A special path made real inside ``work`` (FIFO, huge sparse file, ...)."""
    if path == "<fifo>":
        p = work / "fifo.yaml"
        if not p.exists():
            os.mkfifo(p)
        return str(p)
    if path == "<huge>":
        p = work / "huge.yaml"
        if not p.exists():
            with p.open("wb") as fh:
                fh.write(b"name: x\n")
                fh.truncate(200 << 20)  # 200 MB, sparse
        return str(p)
    if path == "<missing>":
        return str(work / "does-not-exist.yaml")
    if path == "<dir>":
        return str(work)
    if path == "<symlink-loop>":
        p = work / "loop.yaml"
        if not p.is_symlink():
            os.symlink(p, p)
        return str(p)
    if path == "<unreadable>":
        p = work / "unreadable.yaml"
        p.write_text("name: x\n")
        p.chmod(0)
        return str(p)
    if path == "<self>" and self_path is not None:
        return str(self_path)
    return path


def fuzz_scenarios(n: int, seed: int, runner: Runner, work: Path, tally: Tally, *, sim_every: int = 8,
                   log: Callable[[str], None] = print,
                   mutant: Callable[[random.Random, str], Mutant] | None = None,
                   fuzzer: str = "scenario") -> None:
    """``n`` mutated scenarios (``mutant``: default :func:`scenario_mutant`) through ``validate``, then
    ``plan`` and every ``sim_every``-th ``comap-sim run``; results tallied under ``fuzzer``."""
    make = mutant or scenario_mutant
    for i in range(n):
        if i and i % 50 == 0:
            so_far = dict(Counter(r.verdict for r in tally.results))
            log(f"{i} {fuzzer} inputs done, verdicts so far {so_far}")
        rng = random.Random(seed * 1_000_003 + i)  # input i is the same whatever the code did with i - 1
        m = make(rng, BASE_SCENARIO)
        if m.special_path is not None:
            path = _special(m.special_path, work)
        else:
            p = work / f"{fuzzer[0]}{i}.yaml"
            assert m.text is not None
            p.write_bytes(m.text)
            path = str(p)
        rc, err, dt = runner.run("comap-gcs", ["validate", path])
        verdict, detail = judge(rc, err, (0, 2))
        tally.add(Result(fuzzer, m.cls, "validate", rc, dt, verdict, f"{m.note}: {detail}"))
        if verdict in ("crash", "hang"):
            log(f"{fuzzer} {i} [{m.cls}] {m.note}: validate {verdict}: {detail}")
        if rc != 0:
            continue
        out = work / f"{fuzzer[0]}{i}.plan.json"
        argv = ["plan", path, "-o", str(out), "--generations", "15", "--time-limit", "5", "--quiet"]
        if rng.random() < 0.3:
            argv += ["--export-costs", str(work / f"s{i}.costs.json")]
        rc, err, dt = runner.run("comap-gcs", argv)
        verdict, detail = judge(rc, err, (0, 2))
        tally.add(Result(fuzzer, m.cls, "plan", rc, dt, verdict, f"{m.note}: {detail}"))
        if verdict in ("crash", "hang"):
            log(f"{fuzzer} {i} [{m.cls}] {m.note}: plan {verdict}: {detail}")
        if sim_every and i % sim_every == 0:
            argv = ["run", path, "--time-cap", "300", "--preplan-generations", "5",
                    "--report", str(work / f"s{i}.report.json")]
            rc, err, dt = runner.run("comap-sim", argv)
            verdict, detail = judge(rc, err, (0, 2))
            tally.add(Result(fuzzer, m.cls, "sim run", rc, dt, verdict, f"{m.note}: {detail}"))
            if verdict in ("crash", "hang"):
                log(f"{fuzzer} {i} [{m.cls}] {m.note}: sim run {verdict}: {detail}")


GEO_DIR = REPO / "tests" / "data" / "geo"


def geo_mutant(rng: random.Random) -> tuple[Mutant, str]:
    """One mutated GIS file (GeoJSON or KML) and its suffix, or a special path in its place."""
    roll = rng.random()
    if roll < 0.05:
        return Mutant("special_path", None, special_path=rng.choice(SPECIAL_SCENARIO_PATHS)), ".geojson"
    if roll < 0.35:  # KML: byte damage, or an element / attribute swapped for a hostile one
        raw = (GEO_DIR / "beauce.kml").read_text()
        if roll < 0.2:
            return _bytes_mutant(rng, raw.encode(), "xml"), ".kml"
        bad_xy = rng.choice(["nan,nan ", "1e999,0 ", "a,b ", "1,2,3,4 "])
        edits = [("<coordinates>", "<coordinates>" + bad_xy),
                 ("<value>120</value>", rng.choice(["<value>-1e9</value>", "<value>nan</value>",
                                                    "<value/>"])),
                 ("</outerBoundaryIs>", "</outerBoundaryIs><innerBoundaryIs><LinearRing><coordinates>"
                                        "0,0 1,1</coordinates></LinearRing></innerBoundaryIs>"),
                 ("<Folder>", "<Folder>" * rng.choice([50, 2000])),
                 ("<name>Fields</name>", "<name>" + "x" * rng.choice([10, 100_000]) + "</name>"),
                 ('<kml xmlns="http://www.opengis.net/kml/2.2"', "<kml"),
                 ("<Polygon>", "<Point><coordinates>0,0</coordinates></Point><Polygon>")]
        old, new = rng.choice(edits)
        return Mutant("kml_edit", raw.replace(old, new, rng.choice([1, 100])).encode(), note=new[:40]), ".kml"
    base = json.loads((GEO_DIR / "flevoland.geojson").read_text())
    if roll < 0.45:
        return _bytes_mutant(rng, json.dumps(base).encode(), "json"), ".geojson"
    ph = Placeholders()
    cls = rng.choice(TreeMutator.CLASSES[:-1])
    data, note = TreeMutator(rng).mutate(base, cls, ph)
    text = json.dumps(data, allow_nan=True)
    return Mutant(cls, ph.apply(text, '"').encode(), note=note), ".geojson"


def fuzz_geo(n: int, seed: int, runner: Runner, work: Path, tally: Tally, *,
             log: Callable[[str], None] = print) -> None:
    """Hostile GeoJSON / KML handed to ``comap-gcs scenario new``; what it writes to ``validate``."""
    for i in range(n):
        if i and i % 50 == 0:
            log(f"{i} GIS files done, verdicts so far {dict(Counter(r.verdict for r in tally.results))}")
        rng = random.Random(seed * 1_000_003 + i)
        m, suffix = geo_mutant(rng)
        if m.special_path is not None:
            path = _special(m.special_path, work)
        else:
            p = work / f"g{i}{suffix}"
            assert m.text is not None
            p.write_bytes(m.text)
            path = str(p)
        out = work / f"g{i}.yaml"
        argv = ["scenario", "new", "--areas", path, "--fleet", str(GEO_DIR / "fleet.yaml"), "-o", str(out),
                "--altitude", "100", "--sensors", "rgb", "--height", "30"]
        rc, err, dt = runner.run("comap-gcs", argv)
        verdict, detail = judge(rc, err, (0, 2))
        tally.add(Result("geo", m.cls, "scenario new", rc, dt, verdict, f"{m.note}: {detail}"))
        if verdict in ("crash", "hang"):
            log(f"geo {i} [{m.cls}] {m.note}: scenario new {verdict}: {detail}")
        if rc == 0:
            rc, err, dt = runner.run("comap-gcs", ["validate", str(out)])
            verdict, detail = judge(rc, err, (0,))
            tally.add(Result("geo", m.cls, "validate", rc, dt, verdict, f"{m.note}: {detail}"))


def base_plan(work: Path, runner: Runner) -> tuple[Path, dict[str, Any]]:
    """The valid plan the plan fuzzer mutates (planned from the base scenario, its source recorded)."""
    scen = work / "base.yaml"
    scen.write_text(BASE_SCENARIO)
    out = work / "base.plan.json"
    rc, err, _ = Runner(in_process=True).run(
        "comap-gcs", ["plan", str(scen), "-o", str(out), "--generations", "20", "--time-limit", "600",
                      "--quiet"])
    if rc != 0:
        raise RuntimeError(f"the base plan failed: {err}")
    return scen, json.loads(out.read_text())


def fuzz_plans(n: int, seed: int, runner: Runner, work: Path, tally: Tally, *,
               log: Callable[[str], None] = print) -> None:
    _, base = base_plan(work, runner)
    for i in range(n):
        if i and i % 50 == 0:
            log(f"{i} plans done, verdicts so far {dict(Counter(r.verdict for r in tally.results))}")
        rng = random.Random(seed * 1_000_003 + i)
        m = plan_mutant(rng, base)
        p = work / f"p{i}.json"
        if m.special_path is not None:
            path = _special(m.special_path, work)
        else:
            assert m.text is not None
            text = m.text
            if b"<fifo>" in text or b"<huge>" in text or b"<missing>" in text or b"<self>" in text \
                    or b"<dir>" in text:
                for token in ("<fifo>", "<huge>", "<missing>", "<self>", "<dir>"):
                    text = text.replace(token.encode(), _special(token, work, p).encode())
            p.write_bytes(text)
            path = str(p)
        cmd = rng.choice(["show", "export", "export", "upload"])
        if cmd == "show":
            argv = ["show", path]
            allowed: tuple[int, ...] = (0, 2)
        elif cmd == "export":
            argv = ["export", path, "--format", rng.choice(["qgc", "wpl"]), "-o", str(work / f"p{i}.out")]
            allowed = (0, 2)
        else:
            argv = ["upload", path, "--link", "U1=udpout:127.0.0.1:9", "--timeout", "0.3", "--tries", "1",
                    "--retry-timeout", "0.1", "--retries", "0"]
            allowed = (0, 1, 2)
        rc, err, dt = runner.run("comap-gcs", argv)
        verdict, detail = judge(rc, err, allowed)
        tally.add(Result("plan", m.cls, cmd, rc, dt, verdict, f"{m.note}: {detail}"))
        if verdict in ("crash", "hang"):
            log(f"plan {i} [{m.cls}] {m.note}: {cmd} {verdict}: {detail}")


# ------------------------------------------------------------------------------------------------
# parameter profiles (--profile FILE)

PROFILE_CLASSES = ("field_extreme", "type_swap", "huge_int", "deep_nesting", "duplicate_key", "alias_bomb",
                   "unknown_key", "removed_key", "bytes", "null_value")
PROFILE_EXTREMES: tuple[Any, ...] = (1e-12, 1e-6, 0.0, -0.0, -1.0, 1e6, 1e12, 1e300, float("nan"),
                                     float("inf"))
PROFILE_INT_EXTREMES: tuple[Any, ...] = (0, -1, 10**6, 10**9, 2**63)


def profile_mutant(rng: random.Random, base_text: str) -> Mutant:
    """One hostile parameter profile (a mutation of a shipped one) of :data:`PROFILE_CLASSES`."""
    cls = rng.choice(PROFILE_CLASSES)
    if cls == "bytes":
        return _bytes_mutant(rng, base_text.encode(), "yaml")
    data = yaml.safe_load(base_text)
    nums = [q for q in _paths(data) if isinstance(_get(data, q), int | float)
            and not isinstance(_get(data, q), bool) and q != ("profile",)]
    ph = Placeholders()
    if cls == "field_extreme":
        path = rng.choice(nums)
        value = rng.choice(PROFILE_INT_EXTREMES if isinstance(_get(data, path), int) else PROFILE_EXTREMES)
        _set(data, path, value)
        note = f"{'.'.join(map(str, path))} <- {value!r}"
    elif cls in ("type_swap", "huge_int", "deep_nesting", "null_value"):
        data, note = TreeMutator(rng).mutate(data, cls, ph)
    elif cls in ("unknown_key", "removed_key"):
        section = rng.choice(["agent", "correction", "rhc"])
        key = rng.choice(["x" * rng.choice([1, 300]), "\u202eagent", "orbit_min_frac", "price_tolerance_s"]) \
            if cls == "unknown_key" else rng.choice(["orbit_min_frac", "locate_behind_m", "min_altitude_m"])
        data[section][key] = rng.choice([1, 1.5, "x", None, [1]])
        note = f"{section}.{key}"
    else:
        text = yaml.safe_dump(data, sort_keys=False, width=10_000)
        if cls == "duplicate_key":
            path = rng.choice(nums)
            key = str(path[-1])
            text = text.replace(f"  {key}: ", f"  {key}: 1\n  {key}: ", 1)
            note = f"{key} twice"
        else:  # alias_bomb, inside a real section
            lines = ['b0: &b0 ["x","x","x","x","x","x","x","x","x"]']
            lines += [f"b{i}: &b{i} [*b{i - 1},*b{i - 1},*b{i - 1},*b{i - 1},*b{i - 1},*b{i - 1}]"
                      for i in range(1, 10)]
            text = text.replace("agent:\n", "agent:\n  detour_turn_in: *b9\n", 1)
            text = "\n".join(lines) + "\n" + text
            note = "alias bomb in agent"
        return Mutant(cls, text.encode(), note=note)
    text = yaml.safe_dump(data, sort_keys=False, width=10_000)
    return Mutant(cls, ph.apply(text, "'").encode(), note=note)


def fuzz_profiles(n: int, seed: int, runner: Runner, work: Path, tally: Tally, *, time_cap_s: float = 200.0,
                  log: Callable[[str], None] = print) -> None:
    """``n`` hostile profiles, each flown by ``comap-sim run builtin:paper-4x12 --plan P --profile F``
    (one pre-plan for all, ``time_cap_s`` of flight: the profile's values reach the agent's first
    steps, sensing, bids and corrections)."""
    from companion.params import shipped_profile_path

    plan = work / "profile-base.plan.json"
    if not plan.exists():
        rc, err, _ = Runner(in_process=True).run(
            "comap-gcs", ["plan", "builtin:paper-4x12", "-o", str(plan), "--generations", "5", "--quiet"])
        if rc != 0:
            raise RuntimeError(f"the base plan failed: {err}")
    bases = {k: shipped_profile_path(k).read_text() for k in ("fixed_wing", "multirotor")}
    for i in range(n):
        if i and i % 50 == 0:
            so_far = dict(Counter(r.verdict for r in tally.results if r.fuzzer == "profile"))
            log(f"{i} profiles done, verdicts so far {so_far}")
        rng = random.Random(seed * 1_000_003 + i)
        m = profile_mutant(rng, bases[rng.choice(sorted(bases))])
        path = work / f"prof{i}.yaml"
        assert m.text is not None
        path.write_bytes(m.text)
        argv = ["run", "builtin:paper-4x12", "--plan", str(plan), "--time-cap", f"{time_cap_s:g}",
                "--profile", str(path), "--report", str(work / f"prof{i}.report.json")]
        rc, err, dt = runner.run("comap-sim", argv)
        verdict, detail = judge(rc, err, (0, 2))
        tally.add(Result("profile", m.cls, "sim run", rc, dt, verdict, f"{m.note}: {detail}"))
        if verdict in ("crash", "hang"):
            log(f"profile {i} [{m.cls}] {m.note}: sim run {verdict}: {detail}")


# ------------------------------------------------------------------------------------------------
# MAVLink datagrams


F32_HOSTILE = (float("nan"), float("inf"), float("-inf"), 1e-40, -1e-40, 1.4e-45, 3.4e38, -3.4e38, 0.0, -0.0,
               -1.0, 1.0, 1e9, -1e9, 21196.0, 65535.0, 1e-7, 0.5, 2.0, 4.0, 6.0)


class DatagramFactory:
    """Hostile datagrams for a mock autopilot of system id ``target``."""

    CLASSES = ("random_bytes", "random_payload", "truncated", "concatenated", "command_long", "command_int",
               "param_set", "param_request", "mission_abuse", "setpoint", "message_interval", "heartbeat")

    def __init__(self, rng: random.Random, target: int = 1) -> None:
        from pymavlink.dialects.v20 import common as mavlink

        from sitl_mock import autopilot as ap
        from sitl_mock.params import SPECS

        self.rng = rng
        self.target = target
        self.mavlink = mavlink
        self.commands = sorted({v for k, v in vars(ap).items()
                                if k.startswith("CMD_") and isinstance(v, int)})
        self.param_names = [s.name for s in SPECS]
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.msg_ids = sorted(mavlink.mavlink_map)

    def f32(self) -> float:
        rng = self.rng
        if rng.random() < 0.6:
            return rng.choice(F32_HOSTILE)
        return struct.unpack("<f", rng.randbytes(4))[0]

    def _encode(self, msg: Any) -> bytes:
        rng = self.rng
        self.mav.srcSystem = rng.choice([255, 254, 1, 0, rng.randrange(249)])  # 249, 250: the probes
        self.mav.srcComponent = rng.choice([190, 0, 1, 191, rng.randrange(256)])
        return bytes(msg.pack(self.mav))

    def _tgt(self) -> int:
        return self.rng.choice([self.target, self.target, 0, self.rng.randrange(256)])

    def frame_with_payload(self, msgid: int, payload: bytes) -> bytes:
        from pymavlink.generator.mavcrc import x25crc

        cls = self.mavlink.mavlink_map[msgid]
        header = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, self.rng.randrange(256),
                             self.rng.randrange(249), self.rng.randrange(256), msgid & 0xFFFF, msgid >> 16)
        crc = x25crc(header[1:] + payload)
        crc.accumulate(struct.pack("B", cls.crc_extra))
        return header + payload + struct.pack("<H", crc.crc)

    def make(self, cls: str) -> bytes:  # noqa: C901 - one branch per class
        rng, m = self.rng, self.mavlink
        if cls == "random_bytes":
            b = rng.randbytes(rng.randint(0, 300))
            return (b"\xfd" + b) if rng.random() < 0.5 else b
        if cls == "random_payload":
            msgid = rng.choice([76, 75, 23, 20, 21, 39, 73, 44, 40, 51, 43, 45, 41, 47, 84, 86, 0,
                                rng.choice(self.msg_ids)])
            full_len = m.mavlink_map[msgid].unpacker.size
            n = rng.choice([full_len, full_len, rng.randint(0, full_len), rng.randint(0, 255)])
            n = max(0, min(n, 255))
            return self.frame_with_payload(msgid, rng.randbytes(n))
        if cls == "truncated":
            full = self.make(rng.choice(["command_long", "param_set", "mission_abuse"]))
            return full[: rng.randrange(len(full))]
        if cls == "concatenated":
            return b"".join(self.make(rng.choice(["command_long", "random_payload", "truncated",
                                                   "mission_abuse"])) for _ in range(rng.randint(2, 6)))
        if cls == "command_long":
            cmd = rng.choice(self.commands) if rng.random() < 0.85 else rng.randrange(65536)
            ps = [self.f32() for _ in range(7)]
            if rng.random() < 0.3:
                ps[0] = rng.choice([1e-40, -1e-40, 1.4e-45, 0.0, -5.0, 1e-30])  # CAM_TRIGG_DIST and friends
            return self._encode(m.MAVLink_command_long_message(self._tgt(), rng.choice([1, 0, 5]), cmd,
                                                               rng.randrange(256), *ps))
        if cls == "command_int":
            cmd = rng.choice(self.commands) if rng.random() < 0.85 else rng.randrange(65536)
            x = rng.choice([0, 2**31 - 1, -(2**31), 225300000, 1139300000, rng.randrange(-(2**31), 2**31)])
            y = rng.choice([0, 2**31 - 1, -(2**31), 1139300000, rng.randrange(-(2**31), 2**31)])
            return self._encode(m.MAVLink_command_int_message(
                self._tgt(), rng.choice([1, 0]), rng.randrange(256), cmd, rng.randrange(2), rng.randrange(2),
                self.f32(), self.f32(), self.f32(), self.f32(), x, y, self.f32()))
        if cls == "param_set":
            name = rng.choice(self.param_names) if rng.random() < 0.85 else rng.choice(
                ["", "X" * 16, "BAD\x00", "MAV_SYS_ID\x00junk", "nope"])
            return self._encode(m.MAVLink_param_set_message(
                self._tgt(), 1, name.encode()[:16], self.f32(),
                rng.choice([6, 9, 0, 1, 2, 3, 4, 5, 7, 8, 10, 255])))
        if cls == "param_request":
            if rng.random() < 0.1:
                return self._encode(m.MAVLink_param_request_list_message(self._tgt(), 1))
            return self._encode(m.MAVLink_param_request_read_message(
                self._tgt(), 1, rng.choice(self.param_names).encode(),
                rng.choice([-1, 0, 5, 33, 34, 32767, -32768])))
        if cls == "mission_abuse":
            which = rng.randrange(8)
            mt = rng.choice([0, 0, 1, 2, 255, rng.randrange(256)])
            t = self._tgt()
            if which == 0:
                return self._encode(m.MAVLink_mission_count_message(
                    t, 1, rng.choice([0, 1, 3, 9999, 10000, 10001, 65535]), mt))
            if which == 1:
                return self._encode(m.MAVLink_mission_item_int_message(
                    t, 1, rng.choice([0, 1, 2, 65535]), rng.choice([0, 3, 6, 2, 99]),
                    rng.choice([16, 22, 21, 20, 206, 178, 5000, 5100, 0, 65535]), rng.randrange(3),
                    rng.randrange(2), self.f32(), self.f32(), self.f32(), self.f32(),
                    rng.choice([225300000, 0, 2**31 - 1, -(2**31)]), rng.choice([1139300000, 0, -(2**31)]),
                    self.f32(), mt))
            if which == 2:
                return self._encode(m.MAVLink_mission_request_list_message(t, 1, mt))
            if which == 3:
                return self._encode(m.MAVLink_mission_request_int_message(
                    t, 1, rng.choice([0, 1, 65535]), mt))
            if which == 4:
                return self._encode(m.MAVLink_mission_ack_message(t, 1, rng.randrange(256), mt))
            if which == 5:
                return self._encode(m.MAVLink_mission_clear_all_message(t, 1, mt))
            if which == 6:
                return self._encode(m.MAVLink_mission_set_current_message(t, 1, rng.choice([0, 1, 65535])))
            return self._encode(m.MAVLink_mission_item_message(
                t, 1, rng.choice([0, 1]), rng.choice([0, 3, 6]), rng.choice([16, 22]), 0, 1, self.f32(),
                self.f32(), self.f32(), self.f32(), self.f32(), self.f32(), self.f32(), mt))
        if cls == "setpoint":
            if rng.random() < 0.5:
                return self._encode(m.MAVLink_set_position_target_local_ned_message(
                    rng.randrange(2**32), self._tgt(), 1, rng.choice([1, 7, 8, 9, 0, 99]),
                    rng.randrange(65536),
                    *(self.f32() for _ in range(11))))
            return self._encode(m.MAVLink_set_position_target_global_int_message(
                rng.randrange(2**32), self._tgt(), 1, rng.choice([0, 3, 5, 6, 10, 11]), rng.randrange(65536),
                rng.randrange(-(2**31), 2**31), rng.randrange(-(2**31), 2**31),
                *(self.f32() for _ in range(9))))
        if cls == "message_interval":
            return self._encode(m.MAVLink_command_long_message(
                self._tgt(), 1, 511, 0, rng.choice([0.0, 33.0, 30.0, 24.0, 148.0, float("nan"), 1e9]),
                rng.choice([1e-40, 1.0, 0.0, -1.0, float("nan"), 1e-9, 3.4e38]), 0, 0, 0, 0, 0))
        if cls == "heartbeat":
            return self._encode(m.MAVLink_heartbeat_message(
                rng.choice([6, 18, 1, 2, rng.randrange(256)]), rng.randrange(256), rng.randrange(256),
                rng.randrange(2**32), rng.randrange(256), 3))
        raise ValueError(cls)

    def datagram(self) -> tuple[str, bytes]:
        cls = self.rng.choice(self.CLASSES)
        return cls, self.make(cls)

    INT_EXTREMES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535),
                    "int16_t": (-32768, 32767), "uint32_t": (0, 2**32 - 1), "int32_t": (-(2**31), 2**31 - 1),
                    "uint64_t": (0, 2**64 - 1), "int64_t": (-(2**63), 2**63 - 1)}
    FLOAT_EXTREMES = (float("nan"), float("inf"), float("-inf"), 3.4028235e38, -3.4028235e38, 1.4e-45, -0.0)

    def extreme_fields(self) -> tuple[str, bytes]:
        """A message the mock handles (now and then any of the dialect) with every field at an extreme
        of its type, all at once: the same end of every integer (0 / min or max), one non-finite or
        extreme float for all floats (or each its own), char arrays all 0xFF or empty (class
        ``extreme_fields``; not drawn by :meth:`datagram`)."""
        rng, m = self.rng, self.mavlink
        handled = [76, 75, 23, 20, 21, 39, 73, 44, 40, 51, 43, 45, 41, 47, 84, 86, 0, 111, 2, 4, 66, 69, 82]
        msgid = rng.choice(handled) if rng.random() < 0.8 else rng.choice(self.msg_ids)
        cls = m.mavlink_map[msgid]
        end = rng.choice(["low", "high", "mixed"])
        one_float = rng.choice(self.FLOAT_EXTREMES)
        args: list[Any] = []
        for ft, n in zip(cls.fieldtypes, cls.array_lengths, strict=True):
            def one(ft: str = ft) -> Any:
                if ft in ("float", "double"):
                    return one_float if end != "mixed" else rng.choice(self.FLOAT_EXTREMES)
                lo, hi = self.INT_EXTREMES.get(ft, (0, 255))
                return lo if end == "low" else hi if end == "high" else rng.choice((lo, hi))
            if ft == "char":
                args.append(b"" if end == "low" else b"\xff" * max(n, 1))
            elif n:
                args.append([one() for _ in range(n)])
            else:
                args.append(one())
        try:
            return "extreme_fields", self._encode(cls(*args))
        except (struct.error, TypeError, ValueError, OverflowError):
            return "extreme_fields", self.frame_with_payload(msgid, b"\xff" * cls.unpacker.size)


class _Listener:
    """Reads what the mock sends back to the fuzzer's socket: heartbeats, PARAM_VALUE, MISSION_COUNT."""

    def __init__(self, sock: socket.socket, target: int) -> None:
        from pymavlink.dialects.v20 import common as mavlink

        self.sock = sock
        self.target = target
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.last_heartbeat = -math.inf
        self.seen: Counter[str] = Counter()
        self.param_values: list[float] = []
        self.mission_counts: list[tuple[int, int]] = []  # (target_system, count)
        self.mission_acks: list[tuple[int, int]] = []  # (target_system, type)
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        self.sock.settimeout(0.05)
        while not self._stop.is_set():
            try:
                data = self.sock.recv(65535)
            except (TimeoutError, BlockingIOError):
                continue
            except OSError:
                return
            self.parser.buf = bytearray()
            self.parser.buf_index = 0
            try:
                msgs = self.parser.parse_buffer(data) or []
            except Exception:  # noqa: BLE001 - what the mock sends is not under test here
                continue
            for msg in msgs:
                name = msg.get_type()
                if msg.get_srcSystem() != self.target:
                    continue
                self.seen[name] += 1
                now = time.monotonic()
                if name == "HEARTBEAT":
                    self.last_heartbeat = now
                elif name == "PARAM_VALUE":
                    self.param_values.append(now)
                elif name == "MISSION_COUNT":
                    self.mission_counts.append((msg.target_system, msg.count))
                elif name == "MISSION_ACK":
                    self.mission_acks.append((msg.target_system, msg.type))

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(timeout=2.0)


@dataclass
class MavReport:
    datagrams: int = 0
    by_class: Counter[str] = field(default_factory=Counter)
    checks: int = 0
    failures: list[str] = field(default_factory=list)
    seconds: float = 0.0
    mock_stats: dict[str, float] = field(default_factory=dict)
    sigterm_exit_s: float | None = None


def _alive(sock: socket.socket, listener: _Listener, addr: tuple[str, int], target: int, what: str,
           report: MavReport, wait_s: float = 10.0) -> None:
    """Heartbeats still flowing and a PARAM_REQUEST_READ answered within ``wait_s`` (it returns at the
    answer: the bound only decides that the mock is stuck)."""
    from pymavlink.dialects.v20 import common as mavlink

    report.checks += 1
    mav = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)
    t0 = time.monotonic()
    n0 = len(listener.param_values)
    probe = bytes(mavlink.MAVLink_param_request_read_message(target, 1, b"MAV_SYS_ID", -1).pack(mav))
    answered = False
    while time.monotonic() - t0 < wait_s:
        sock.sendto(probe, addr)
        time.sleep(0.2)
        if len(listener.param_values) > n0 and time.monotonic() - listener.last_heartbeat < 2.5:
            answered = True
            break
    if not answered:
        hb = time.monotonic() - listener.last_heartbeat
        report.failures.append(f"{what}: no answer to PARAM_REQUEST_READ / heartbeat {hb:.1f} s ago")


def _fly(sock: socket.socket, addr: tuple[str, int], target: int) -> None:
    """Arm and take off (the camera trigger, offboard and mission paths only run airborne)."""
    from pymavlink.dialects.v20 import common as mavlink

    mav = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)
    nan = float("nan")
    for cmd, ps in ((400, (1.0, 21196.0, 0, 0, 0, 0, 0)), (22, (nan, 0, 0, nan, nan, nan, 60.0))):
        sock.sendto(bytes(mavlink.MAVLink_command_long_message(target, 1, cmd, 0, *ps).pack(mav)), addr)


def _idle(sock: socket.socket, listener: _Listener, addr: tuple[str, int], target: int, report: MavReport,
          wait_s: float) -> None:
    """After ``wait_s`` without fuzz, a new ground station's mission download is served (not DENIED)."""
    from pymavlink.dialects.v20 import common as mavlink

    report.checks += 1
    time.sleep(wait_s)
    mav = mavlink.MAVLink(None, srcSystem=249, srcComponent=190)
    n0 = len(listener.mission_counts)
    frame = bytes(mavlink.MAVLink_mission_request_list_message(target, 1, 0).pack(mav))
    t0 = time.monotonic()
    while time.monotonic() - t0 < 2.0:
        sock.sendto(frame, addr)
        time.sleep(0.2)
        if any(t == 249 for t, _ in listener.mission_counts[n0:]):
            ack = bytes(mavlink.MAVLink_mission_ack_message(target, 1, 0, 0).pack(mav))
            sock.sendto(ack, addr)
            return
    denied = [a for a in listener.mission_acks if a[0] == 249]
    report.failures.append(f"mission protocol not idle {wait_s:g} s after the fuzz (acks to the new GCS: "
                           f"{denied[-3:]})")


def fuzz_mavlink(n: int, seed: int, *, subprocess_mock: bool, work: Path, check_every: int = 2000,
                 rate_hz: float = 4000.0, idle_wait_s: float = 7.0, log: Callable[[str], None] = print,
                 extreme: int = 0) -> MavReport:
    """``n`` hostile datagrams to a mock autopilot (a ``comap-sitl`` process, or a thread here), then
    ``extreme`` of class ``extreme_fields`` (their own seeded draw: the first ``n`` stay the same)."""
    rng = random.Random(seed)
    report = MavReport()
    factory = DatagramFactory(rng, target=1)
    extreme_factory = DatagramFactory(random.Random(seed + 7), target=1)
    scen = work / "mav.yaml"
    scen.write_text(BASE_SCENARIO)
    proc: subprocess.Popen[bytes] | None = None
    fleet: Any = None
    if subprocess_mock:
        from sitl_mock.server import free_udp_port

        port = free_udp_port()
        proc = subprocess.Popen(
            [sys.executable, "-m", "sitl_mock.cli", "--scenario", str(scen), "--vehicle", "U1", "--listen",
             f"udpin:127.0.0.1:{port}", "--speed-factor", "5"], cwd=REPO, stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE, preexec_fn=_limit_memory)
        addr = ("127.0.0.1", port)
    else:
        from common.scenario import load_scenario
        from sitl_mock.server import MockAutopilot

        vehicle = load_scenario(scen).vehicle("U1")
        fleet = MockAutopilot(vehicle, listen="udpin:127.0.0.1:0", speed_factor=5.0).start()
        addr = ("127.0.0.1", fleet.addresses()[0][2])
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", 0))
    listener = _Listener(sock, target=1)
    t0 = time.monotonic()
    try:
        # a comap-sitl process starting on a loaded machine: seen to take over 10 s, after which the
        # vehicle was never armed and the first checks failed though the mock then answered every one
        _alive(sock, listener, addr, 1, "before the fuzz", report, wait_s=60.0)
        _fly(sock, addr, 1)
        gap = 1.0 / rate_hz
        next_t = time.monotonic()
        for i in range(n + extreme):
            cls, data = factory.datagram() if i < n else extreme_factory.extreme_fields()
            report.by_class[cls] += 1
            with contextlib.suppress(OSError):
                sock.sendto(data[:65507], addr)
            report.datagrams += 1
            next_t += gap
            delay = next_t - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            if (i + 1) % check_every == 0:
                _alive(sock, listener, addr, 1, f"after {i + 1} datagrams", report)
                _fly(sock, addr, 1)
                next_t = time.monotonic()
                if proc is not None and proc.poll() is not None:
                    report.failures.append(f"comap-sitl exited ({proc.returncode}) after {i + 1} datagrams")
                    break
        _alive(sock, listener, addr, 1, "after the fuzz", report)
        _idle(sock, listener, addr, 1, report, idle_wait_s)
    finally:
        report.seconds = time.monotonic() - t0
        if proc is not None:
            t1 = time.monotonic()
            proc.send_signal(signal.SIGTERM)
            try:
                _, err = proc.communicate(timeout=5.0)
                report.sigterm_exit_s = time.monotonic() - t1
                if proc.returncode != 0:
                    report.failures.append(f"comap-sitl exit {proc.returncode} on SIGTERM: "
                                           f"{err.decode(errors='replace')[-300:]}")
                elif b"Traceback" in err:
                    report.failures.append("comap-sitl printed a traceback")
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.communicate()
                report.failures.append("comap-sitl ignored SIGTERM for 5 s")
        if fleet is not None:
            report.mock_stats = dict(fleet.stats)
            fleet.stop()
            if fleet.stats["errors"]:
                report.failures.append(f"{int(fleet.stats['errors'])} internal errors in the mock; last: "
                                       f"{fleet.last_error.strip().splitlines()[-1:]}")
        listener.stop()
        sock.close()
    for f in report.failures:
        log(f"mavlink: {f}")
    return report


# ------------------------------------------------------------------------------------------------


# ------------------------------------------------------------------------------------------------
# telemetry at the companion's autopilot link

LINK_MESSAGES = ("HEARTBEAT", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "ATTITUDE", "EXTENDED_SYS_STATE",
                 "SYS_STATUS", "BATTERY_STATUS", "MISSION_CURRENT", "MISSION_ITEM_REACHED", "HOME_POSITION",
                 "GPS_RAW_INT", "SYSTEM_TIME", "MISSION_REQUEST_INT", "MISSION_ACK", "COMMAND_ACK",
                 "MISSION_COUNT", "MISSION_ITEM_INT", "TIMESYNC", "PARAM_VALUE", "STATUSTEXT")


class _ScriptedLink:
    """A MAVLink link whose receive() returns what the fuzzer queued (and which swallows sends)."""

    def __init__(self) -> None:
        self.queue: list[Any] = []

    def receive(self, timeout_s: float = 0.0) -> list[Any]:
        out, self.queue = self.queue, []
        return out

    def send(self, msg: Any) -> None:
        pass

    def close(self) -> None:
        pass


def fuzz_link(n: int, seed: int, tally: Tally, *, log: Callable[[str], None] = print) -> dict[str, Any]:
    """``n`` telemetry messages from the autopilot's own system id, each of :data:`LINK_MESSAGES` with
    every field at an extreme of its type (class ``extreme_telemetry``), a good position now and then,
    through the companion's :class:`~companion.autopilot_link.MavlinkAutopilotLink` (poll, own state)
    into a real agent's step. Invariants: nothing raises; every own state the link gives is finite and
    within the region's reach (a latitude of 214 deg is no position); the agent steps on it."""
    from pymavlink.dialects.v20 import common as mavlink

    from common.agent_io import Observations
    from common.mavproto import Msg
    from common.scenario import builtin_scenario
    from companion.agent import Agent
    from companion.autopilot_link import MavlinkAutopilotLink
    from experiments.runs import preplan
    from sitl_mock.fleetsim import tell_fleet

    rng = random.Random(seed)
    sc = builtin_scenario()
    u1 = sc.vehicle("U1")
    plan, _ = preplan(sc, generations=2)
    agent = Agent(u1, plan.vehicles["U1"], fleet="fuzz")
    tell_fleet([agent], sc.vehicles, plan, sc.areas)
    scripted = _ScriptedLink()
    link = MavlinkAutopilotLink(scripted, u1, sc.origin, target_system=1)  # type: ignore[arg-type]
    by_name = {c.msgname: c for c in mavlink.mavlink_map.values()}
    ints = DatagramFactory.INT_EXTREMES
    floats = DatagramFactory.FLOAT_EXTREMES
    reach_m = 10.0 * max(sc.region.width_m, sc.region.height_m)
    lat_e7, lon_e7 = int(sc.origin.lat_deg * 1e7), int(sc.origin.lon_deg * 1e7)
    good = Msg("GLOBAL_POSITION_INT", {"lat": lat_e7, "lon": lon_e7, "alt": 100_000, "relative_alt": 100_000,
                                       "vx": 0, "vy": 0, "vz": 0, "hdg": 0, "time_boot_ms": 0}, 1, 1)
    verdicts: Counter[str] = Counter()
    t = 0.0
    for _ in range(n):
        name = rng.choice(LINK_MESSAGES)
        cls = by_name[name]
        fields: dict[str, Any] = {}
        for fn, ft, k in zip(cls.fieldnames, cls.fieldtypes, cls.array_lengths, strict=True):
            def one(ft: str = ft) -> Any:
                return rng.choice(floats) if ft in ("float", "double") else rng.choice(ints.get(ft, (0, 255)))
            fields[fn] = ("\xff" * k if rng.random() < 0.5 else "") if ft == "char" else \
                [one() for _ in range(k)] if k else one()
        scripted.queue.append(Msg(name, fields, 1, 1))
        if rng.random() < 0.3:
            scripted.queue.append(good)
        verdict, detail = "ok", ""
        try:
            link.poll(0.0)
            own = link.own_state(t)
            if own is not None:
                values = [*own.position_m, own.heading_rad, own.pitch_rad, own.speed_m_s, own.battery_frac]
                if not all(math.isfinite(v) for v in values):
                    verdict, detail = "crash", f"{name}: a non-finite own state {values}"
                elif max(abs(own.position_m[0]), abs(own.position_m[1])) > reach_m:
                    verdict, detail = "crash", f"{name}: an own state {own.position_m} off the map"
                else:
                    agent.step(t, Observations(own), [])
        except Exception as exc:  # noqa: BLE001 - the finding
            verdict, detail = "crash", f"{name}: {type(exc).__name__}: {exc}"
        t += 1.0
        verdicts[verdict] += 1
        tally.add(Result("link", "extreme_telemetry", "link, agent", None, 0.0, verdict, detail[:300]))
        if verdict == "crash" and verdicts["crash"] <= 20:
            log(f"link [{name}]: {detail[:300]}")
    return {"messages": n, "verdicts": dict(verdicts), "dropped": link.tracker.ignored,
            "link_stats": dict(link.stats)}


# ------------------------------------------------------------------------------------------------
# mesh messages

HOSTILE_ITEMS: tuple[Any, ...] = (
    math.nan, math.inf, -math.inf, 1e308, -1e308, 5e-324, 0.0, -0.0, 2**63 - 1, -(2**63), 2**64 - 1, -1, 0,
    "", "\x00", "x" * 100_000, "\u202e\ufeff", "U1", "comap/v1/../..", None, True, False, b"\xff\xfe",
    [], [None], {}, {"a": 1}, [1.0, 2.0], [1.0, 2.0, 3.0, 4.0], [math.nan] * 3, list(range(50_000)),
)


def base_messages(rng: random.Random, now_s: float = 0.0) -> list[Any]:
    """One valid message of every type, with seeded values (prices infinite now and then), stamped
    about ``now_s`` (up to a minute ahead: clocks of the fleet differ), so that a receiver takes the
    states as fresh for a while."""
    from common.messages import (
        Ack,
        Claim,
        ClaimRecord,
        Command,
        Grant,
        MarketState,
        ObstacleReport,
        PlanLeg,
        PlanSummary,
        PrePlan,
        Reject,
        Release,
        TaskAnnouncement,
        TaskInfo,
        TaskRecord,
        VehicleState,
    )

    def xyz() -> tuple[float, float, float]:  # near the builtin scenario's vehicles now and then
        return (rng.uniform(-3000, 3000), rng.uniform(-3000, 3000), rng.uniform(0, 300))

    def velocity() -> tuple[float, float, float]:
        return (rng.uniform(-40, 40), rng.uniform(-40, 40), rng.uniform(-5, 5))

    def price() -> float:
        return rng.choice([math.inf, -math.inf, rng.uniform(0, 5000)])

    sender, other, t = rng.choice(["U2", "U3"]), "U4", now_s + rng.uniform(-2.0, 60.0)
    info = TaskInfo(f"K{rng.randrange(9)}", xyz(), frozenset(rng.sample(["rgb", "ir", "lidar"], 2)),
                    rng.uniform(10, 200), rng.uniform(0, 120), sender, t, rng.uniform(0, 3), 0.0,
                    rng.random() < 0.5)
    rec = TaskRecord(info.task_id, sender, rng.randrange(4), rng.randrange(9), rng.choice([sender, None]),
                     price(), rng.choice(["open", "locked", "done", "abandoned"]))
    claim = ClaimRecord(info.task_id, sender, rec.epoch, other, price(), t)
    legs = tuple(PlanLeg(xyz(), t + 10.0 * i, rng.choice(["navigation", "mapping", "maneuver"]),
                         rng.choice([None, "A1", info.task_id])) for i in range(rng.randrange(1, 12)))
    seq = rng.randrange(1 << 40)
    return [
        VehicleState(sender, seq, t, t, xyz(), velocity(), rng.uniform(-3, 3), rng.uniform(-0.3, 0.3),
                     rng.choice([None, 60.0]), rng.choice([None, True, False])),
        PlanSummary(sender, seq, t, rng.randrange(50), ("A1", info.task_id), legs, rng.uniform(0, 4000), t),
        TaskAnnouncement(sender, seq, t, info),
        ObstacleReport(sender, seq, t, "O1", xyz(), rng.uniform(1, 80), rng.choice([None, 120.0]), t),
        MarketState(sender, seq, t, (rec,) * rng.randrange(1, 4), (claim,), (info,)),
        Claim(other, seq, t, sender, claim),
        Grant(sender, seq, t, other, rec),
        Release(sender, seq, t, rec, other),
        Reject(sender, seq, t, other, rec, "outbid"),
        Ack(other, seq, t, sender, info.task_id, sender, rec.epoch),
        PrePlan("gcs", seq, t, "p1", '{"version": 1}'),
        Command("gcs", seq, t, rng.choice(["start", "hold", "resume", "return"]), rng.choice([None, "U1"])),
    ]


def _list_paths(node: Any, prefix: tuple[int, ...] = ()) -> Iterator[tuple[int, ...]]:
    if isinstance(node, list):
        for i, v in enumerate(node):
            yield (*prefix, i)
            yield from _list_paths(v, (*prefix, i))


def _item(tree: Any, path: Sequence[int]) -> Any:
    for i in path:
        tree = tree[i]
    return tree


def message_mutant(rng: random.Random, msg: Any) -> tuple[str, bytes]:
    """A hostile variant of ``msg``'s wire bytes: damaged bytes, or the frame with one item changed."""
    import msgspec

    from common.messages import encode

    raw = encode(msg)
    how = rng.choice(["bytes", "item", "item", "item", "magnitude", "magnitude", "delete", "extend", "deep",
                      "version", "tag", "swap"])
    if how == "bytes":
        m = _bytes_mutant(rng, raw, "msgpack")
        return m.cls, m.text or b""
    frame = msgspec.msgpack.decode(raw)
    paths = list(_list_paths(frame[1], (1,)))
    if how == "magnitude":  # a number finite but absurd for what it measures (a speed of -1e308)
        paths = [p for p in paths if type(_item(frame, p)) is float] or paths
    path = rng.choice(paths)
    parent: Any = frame
    for i in path[:-1]:
        parent = parent[i]
    if how == "item":
        parent[path[-1]] = rng.choice(HOSTILE_ITEMS)
    elif how == "magnitude":
        parent[path[-1]] = rng.choice([1e308, -1e308, 1e300, -1e200, 1e20, -1e12, 5e-324])
    elif how == "delete":
        del parent[path[-1]]
    elif how == "extend":
        target = parent[path[-1]] if isinstance(parent[path[-1]], list) else parent
        target.extend(rng.choice(HOSTILE_ITEMS) for _ in range(rng.randint(1, 4)))
    elif how == "deep":  # nested arrays, spliced in as bytes (too deep for any encoder)
        parent[path[-1]] = "\x00deep\x00"
        nested = b"\x91" * rng.choice([40, 1000, 100_000]) + b"\x90"
        marker = msgspec.msgpack.encode("\x00deep\x00")
        return "msg_deep", msgspec.msgpack.encode(frame).replace(marker, nested)
    elif how == "version":
        frame[0] = rng.choice([0, 1, 3, -1, 2**63 - 1, "2", None, 2.0])
    elif how == "tag":
        frame[1][0] = rng.choice([0, 13, 99, -1, "vehicle_state", None, 1.0, rng.randrange(1, 13)])
    else:  # another type's tag on this body
        frame[1][0] = rng.randrange(1, 13)
    try:
        return f"msg_{how}", msgspec.msgpack.encode(frame)
    except (OverflowError, TypeError, ValueError):
        return f"msg_{how}", raw[: len(raw) // 2]


def fuzz_messages(n: int, seed: int, tally: Tally, *, log: Callable[[str], None] = print) -> dict[str, Any]:
    """``n`` hostile mesh messages, each through the three places bytes from the radio reach:
    ``common.messages.Decoder``, a secured ``MemoryBus`` endpoint (sealed by the fleet member the
    message claims to come from, as a ``ZenohBus`` receives it) and a companion's agent (whose inbox
    takes bytes too). Invariants: nothing raises; a refusal of a frame whose version and tag are
    readable names the message type; every copy on the bus is delivered, counted malformed or
    refused; the agent still steps afterwards."""
    from common import keys
    from common.agent_io import Observations, OwnState
    from common.messages import MESSAGE_TAGS, Command, Decoder, PrePlan
    from common.scenario import builtin_scenario
    from companion.agent import Agent
    from experiments.runs import preplan
    from mesh.bus import MemoryBus
    from mesh.security import init_keys, load_channel
    from sitl_mock.fleetsim import tell_fleet

    rng = random.Random(seed)
    sc = builtin_scenario()
    plan, _ = preplan(sc, generations=2)
    u1 = sc.vehicle("U1")
    agent = Agent(u1, plan.vehicles["U1"], fleet="fuzz")
    tell_fleet([agent], sc.vehicles, plan, sc.areas)
    names = {tag: name for name, tag in MESSAGE_TAGS.items()}
    verdicts: Counter[str] = Counter()

    def own(t: float) -> Observations:
        return Observations(OwnState(t, u1.start_m, u1.start_heading_rad, 0.0, u1.speed_m_s))

    with tempfile.TemporaryDirectory(prefix="comap-fuzz-keys-") as keydir:
        init_keys(keydir, "fuzz", [v.id for v in sc.vehicles])
        bus = MemoryBus(wire=True)
        endpoints = {
            name: bus.endpoint(name, security=load_channel(fleet="fuzz", names=[name], keys_dir=keydir))
            for name in [v.id for v in sc.vehicles] + ["gcs"]}
        rx = endpoints["U1"]
        agent.step(0.0, own(0.0), [])
        pool: list[Any] = []
        for i in range(n):
            if i % 12 == 0:
                pool = base_messages(rng, 1.0 + i)
            msg = pool[i % len(pool)]
            cls, data = message_mutant(rng, msg)
            t0 = time.monotonic()
            verdict, detail, stage = "ok", "", "decode"
            try:
                dec = Decoder()
                if dec.decode(data) is None:
                    verdict, detail = "refused", dec.last_error or ""
                    tag = _readable_tag(data)
                    if "InternalError" in dec.dropped:
                        verdict = "crash"
                    elif tag in names and not dec.dropped.get("UnsupportedVersion") \
                            and not detail.startswith(names[tag]):
                        verdict, detail = "crash", f"the refusal does not name {names[tag]}: {detail}"
                stage = "bus"
                signer = endpoints["gcs" if isinstance(msg, PrePlan | Command) else msg.sender]
                signer.publish_raw(keys.key_for("fuzz", msg), data)
                delivered = rx.drain()
                for ep in endpoints.values():  # the others too, each as it arrives (a replay window is
                    ep.drain()  # 120 s of the receiver's clock: a copy opened later is refused)
                stage = "agent"
                agent.step(1.0 + i, own(1.0 + i), [data, *delivered])
            except Exception as exc:  # noqa: BLE001 - the finding
                verdict, detail = "crash", f"{stage}: {type(exc).__name__}: {exc}"
            verdicts[verdict] += 1
            tally.add(Result("messages", cls, "decode, bus, agent", None, time.monotonic() - t0, verdict,
                             detail[:300]))
            if verdict == "crash":
                log(f"messages [{cls}]: {detail[:300]}")
        for ep in endpoints.values():
            ep.drain()
        st = bus.stats
        balanced = st.sent == (st.delivered + st.dropped_out_of_range + st.dropped_loss + st.malformed
                               + st.rejected)
        if not balanced:
            tally.add(Result("messages", "bus_counts", "bus", None, 0.0, "crash", f"unbalanced: {st}"))
        try:
            agent.step(n + 2.0, own(n + 2.0), [])
            steps_after = True
        except Exception as exc:  # noqa: BLE001
            steps_after = False
            tally.add(Result("messages", "agent_after", "agent", None, 0.0, "crash", repr(exc)[:300]))
    return {"messages": n, "verdicts": dict(verdicts), "bus": st.as_dict(), "bus_balanced": balanced,
            "agent_malformed": agent.stats.malformed.total(), "agent_messages_in": agent.stats.messages_in,
            "agent_steps_after": steps_after}


def _readable_tag(data: bytes) -> int | None:
    """The tag of a frame whose version and tag can be read (None: they cannot)."""
    import msgspec

    try:
        frame = msgspec.msgpack.decode(data)
    except Exception:  # noqa: BLE001
        return None
    if isinstance(frame, list) and len(frame) == 2 and frame[0] == 2 and type(frame[0]) is int \
            and isinstance(frame[1], list) and frame[1] and type(frame[1][0]) is int:
        return int(frame[1][0])
    return None


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        description="Seeded fuzzing of comap's scenario, plan, MAVLink and mesh message inputs.")
    p.add_argument("--scenarios", type=int, default=400)
    p.add_argument("--plans", type=int, default=200)
    p.add_argument("--datagrams", type=int, default=40_000)
    p.add_argument("--geo", type=int, default=100, help="hostile GeoJSON / KML files for scenario new")
    p.add_argument("--messages", type=int, default=20_000)
    p.add_argument("--semantic", type=int, default=200,
                   help="scenarios of the semantic classes (ids, zero ranges, off-map, aliases, tags)")
    p.add_argument("--profiles", type=int, default=100, help="hostile parameter profiles for comap-sim run")
    p.add_argument("--link-messages", type=int, default=5000,
                   help="extreme-field telemetry at the companion's autopilot link, into its agent")
    p.add_argument("--extreme-datagrams", type=int, default=10_000,
                   help="MAVLink messages with every field at an extreme, after --datagrams")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, help="bound of one CLI run (s)")
    p.add_argument("--in-process", action="store_true", help="call the CLIs' main() here (no time bound)")
    p.add_argument("--json", type=Path, default=None, help="write the tallies here")
    args = p.parse_args(argv)
    runner = Runner(in_process=args.in_process, timeout_s=args.timeout)
    tally = Tally()
    t0 = time.monotonic()
    summary: dict[str, Any] = {"seed": args.seed}
    with tempfile.TemporaryDirectory(prefix="comap-fuzz-") as tmp:
        work = Path(tmp)
        try:
            if args.scenarios:
                t = time.monotonic()
                fuzz_scenarios(args.scenarios, args.seed, runner, work, tally)
                summary["scenario_seconds"] = round(time.monotonic() - t, 1)
            if args.semantic:
                t = time.monotonic()
                fuzz_scenarios(args.semantic, args.seed + 5, runner, work, tally, mutant=semantic_mutant,
                               fuzzer="semantic")
                summary["semantic_seconds"] = round(time.monotonic() - t, 1)
            if args.plans:
                t = time.monotonic()
                fuzz_plans(args.plans, args.seed + 1, runner, work, tally)
                summary["plan_seconds"] = round(time.monotonic() - t, 1)
            if args.profiles:
                t = time.monotonic()
                fuzz_profiles(args.profiles, args.seed + 6, runner, work, tally)
                summary["profile_seconds"] = round(time.monotonic() - t, 1)
            if args.geo:
                t = time.monotonic()
                fuzz_geo(args.geo, args.seed + 3, runner, work, tally)
                summary["geo_seconds"] = round(time.monotonic() - t, 1)
            if args.messages:
                t = time.monotonic()
                summary["message_paths"] = fuzz_messages(args.messages, args.seed + 4, tally)
                summary["message_seconds"] = round(time.monotonic() - t, 1)
            if args.link_messages:
                t = time.monotonic()
                summary["link"] = fuzz_link(args.link_messages, args.seed + 8, tally)
                summary["link_seconds"] = round(time.monotonic() - t, 1)
            if args.datagrams or args.extreme_datagrams:
                rep = fuzz_mavlink(args.datagrams, args.seed + 2, subprocess_mock=not args.in_process,
                                   work=work, extreme=args.extreme_datagrams)
                summary["mavlink"] = {"datagrams": rep.datagrams, "by_class": dict(rep.by_class),
                                      "checks": rep.checks, "failures": rep.failures,
                                      "seconds": round(rep.seconds, 1), "sigterm_exit_s": rep.sigterm_exit_s}
        finally:
            with contextlib.suppress(OSError):
                (work / "unreadable.yaml").chmod(0o600)
    summary.update(tally.summary())
    summary["seconds"] = round(time.monotonic() - t0, 1)
    text = json.dumps(summary, indent=1)
    print(text)
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text + "\n")
    bad = len(tally.bad()) + len(summary.get("mavlink", {}).get("failures", []))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
