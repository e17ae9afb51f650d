"""Reading an operator's file without trusting it: bounded reads and a scan before anything is built.

``read_bounded(path, max_bytes)`` reads a *regular* file of at most ``max_bytes`` (a device such as
``/dev/zero``, a FIFO, a directory or a symlink loop is refused without blocking, a larger file
without reading it all). ``scan_yaml(text)`` walks YAML's event stream (PyYAML's parser is a state
machine, not recursive) and ``load_json(text)`` parses JSON after an iterative depth check, both
refusing, with the field path, what :mod:`common.limits` bounds: nesting depth, node count, integer
literals of too many digits (Python itself refuses to convert more than 4300), over-long strings and
NUL characters. So no hostile file reaches a recursive walk, a quadratic conversion or an unbounded
allocation.

Reading a named file is this module's only I/O (as in :mod:`common.scenario`).
"""

from __future__ import annotations

import json
import os
import re
import stat
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from common.errors import Fault
from common.limits import (
    MAX_INT_DIGITS,
    MAX_NESTING_DEPTH,
    MAX_PLAN_NODES,
    MAX_SCENARIO_NODES,
    MAX_STRING_CHARS,
)

__all__ = ["BigInt", "load_json", "read_bounded", "scan_yaml"]


def read_bounded(path: str | os.PathLike[str], max_bytes: int, what: str = "file"
                 ) -> tuple[bytes | None, str]:
    """``(content, "")``, or ``(None, reason)`` for a path that is not a regular file of at most
    ``max_bytes`` bytes (the reason names the path)."""
    name = os.fspath(path)
    if "\x00" in name:
        return None, f"{name!r}: a path cannot contain a NUL byte"
    try:
        st = os.stat(name)
        if stat.S_ISDIR(st.st_mode):
            return None, f"{name}: is a directory, not a {what}"
        if not stat.S_ISREG(st.st_mode):
            return None, f"{name}: is not a regular file (a device, FIFO or socket), not a {what}"
        if st.st_size > max_bytes:
            return None, f"{name}: is {st.st_size} bytes, more than the {what} limit of {max_bytes}"
        fd = os.open(name, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_NOCTTY", 0))
        try:
            if not stat.S_ISREG(os.fstat(fd).st_mode):  # swapped since the stat
                return None, f"{name}: is not a regular file, not a {what}"
            chunks: list[bytes] = []
            size = 0
            while size <= max_bytes:
                chunk = os.read(fd, min(1 << 20, max_bytes + 1 - size))
                if not chunk:
                    break
                chunks.append(chunk)
                size += len(chunk)
        finally:
            os.close(fd)
    except FileNotFoundError:
        return None, f"{name}: no such file"
    except PermissionError:
        return None, f"{name}: permission denied"
    except OSError as exc:
        return None, f"{name}: cannot read: {exc.strerror or exc}"
    if size > max_bytes:
        return None, f"{name}: is more than the {what} limit of {max_bytes} bytes"
    return b"".join(chunks), ""


# ----------------------------------------------------------------------------------------------
# YAML


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else str(key)


@dataclass
class _Frame:
    path: str
    is_map: bool
    index: int = 0  # next list index, or 0/1: expecting a key / a value in a mapping
    key: str = ""


_INT_TAG = "tag:yaml.org,2002:int"
_FAST_LOADER: Any = getattr(yaml, "CSafeLoader", yaml.SafeLoader)  # libyaml's parser when built with it


def scan_yaml(text: str) -> list[Fault]:
    """Limit faults of a YAML text (empty when within every limit). Syntax errors are not reported
    here (the loader reports them with their line); the scan stops at the first one. libyaml's
    parser scans when PyYAML has it; where it stops on an error of its own (its nesting limit is
    1000), PyYAML's pure-Python parser scans again, so a fault is always found before the loader."""
    try:
        return _scan(text, _FAST_LOADER)
    except yaml.YAMLError:
        try:
            return _scan(text, yaml.SafeLoader)
        except yaml.YAMLError:
            return []  # a syntax error: the loader reports it with its position


def _scan(text: str, loader_class: Any) -> list[Fault]:
    faults: list[Fault] = []
    loader = loader_class(text)
    stack: list[_Frame] = []
    nodes = 0

    def here() -> str:
        """The path of the node the next event starts."""
        if not stack:
            return ""
        top = stack[-1]
        if top.is_map:
            return _join(top.path, top.key) if top.index == 1 else top.path
        return _join(top.path, top.index)

    def advance(value: str | None = None) -> None:
        if not stack:
            return
        top = stack[-1]
        if top.is_map:
            if top.index == 0:
                top.key = value if value is not None else "?"
                top.index = 1
            else:
                top.index = 0
        else:
            top.index += 1

    def fault(path: str, message: str, event: Any) -> None:
        line = getattr(getattr(event, "start_mark", None), "line", None)
        faults.append(Fault(path, message + (f" (line {line + 1})" if line is not None else "")))

    try:
        while loader.check_event():
            ev = loader.get_event()
            if isinstance(ev, yaml.MappingStartEvent | yaml.SequenceStartEvent):
                nodes += 1
                path = here()
                if len(stack) >= MAX_NESTING_DEPTH:
                    fault(path, f"nested deeper than the limit of {MAX_NESTING_DEPTH} levels", ev)
                    return faults
                stack.append(_Frame(path, isinstance(ev, yaml.MappingStartEvent)))
            elif isinstance(ev, yaml.MappingEndEvent | yaml.SequenceEndEvent):
                if stack:
                    stack.pop()
                advance()
            elif isinstance(ev, yaml.ScalarEvent | yaml.AliasEvent):
                nodes += 1
                if isinstance(ev, yaml.ScalarEvent):
                    value = ev.value
                    path = here()
                    key_position = bool(stack) and stack[-1].is_map and stack[-1].index == 0
                    where = _join(path, value[:40]) if key_position else path
                    if "\x00" in value:
                        fault(where, "contains a NUL character", ev)
                    if (ev.implicit[0] and len(value) > MAX_INT_DIGITS
                            and loader.resolve(yaml.ScalarNode, value, (True, False)) == _INT_TAG):
                        fault(where, f"is an integer of {len(value)} characters, more than the limit of "
                                     f"{MAX_INT_DIGITS} digits", ev)
                    elif len(value) > MAX_STRING_CHARS:
                        fault(where, f"is {len(value)} characters long, more than the limit of "
                                     f"{MAX_STRING_CHARS}", ev)
                    advance(value[:200])
                else:
                    advance()
                if len(faults) >= 20:
                    return faults
            if nodes > MAX_SCENARIO_NODES:
                fault("", f"has more than {MAX_SCENARIO_NODES} values, the limit of one file", ev)
                return faults
    finally:
        loader.dispose()
    return faults


# ----------------------------------------------------------------------------------------------
# JSON


class BigInt(str):
    """An integer literal of more than MAX_INT_DIGITS digits, kept as its text (not a number)."""

    def __repr__(self) -> str:
        return f"<integer of {len(self)} digits>"


_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.DOTALL)
_OPEN, _CLOSE = np.array([ord("["), ord("{")], dtype=np.uint8), np.array([ord("]"), ord("}")], dtype=np.uint8)


def _shape(text: str) -> tuple[int, int, int]:
    """``(depth, offset, values)``: the deepest bracket nesting of a JSON text, where it first goes
    past MAX_NESTING_DEPTH (-1 if never) and an upper bound of its number of values (strings blanked
    first). Vectorised: no recursion, no Python loop per byte."""
    blank = _STRING.sub('""', text)
    b = np.frombuffer(blank.encode("utf-8", "replace"), dtype=np.uint8)
    if not len(b):
        return 0, -1, 0
    opens, closes = np.isin(b, _OPEN), np.isin(b, _CLOSE)
    depth = np.cumsum(opens.astype(np.int32) - closes.astype(np.int32))
    over = np.flatnonzero(depth > MAX_NESTING_DEPTH)
    values = int(np.count_nonzero(b == ord(","))) + int(np.count_nonzero(opens)) + 1
    return int(depth.max()), int(over[0]) if len(over) else -1, values


def _faults_in(data: Any, source: str) -> list[str]:
    """Field paths of what :func:`load_json` refuses (walked only once a text check found some)."""
    problems: list[str] = []
    todo: list[tuple[str, Any]] = [("", data)]
    while todo and len(problems) < 20:
        path, v = todo.pop()
        if isinstance(v, BigInt):
            problems.append(f"{path or 'plan'}: is an integer of {len(v)} characters, more than the limit "
                            f"of {MAX_INT_DIGITS} digits")
        elif isinstance(v, str):
            if len(v) > MAX_STRING_CHARS:
                problems.append(f"{path or 'plan'}: is {len(v)} characters long, more than the limit of "
                                f"{MAX_STRING_CHARS}")
            elif "\x00" in v:
                problems.append(f"{path or 'plan'}: contains a NUL character")
        elif isinstance(v, dict):
            for k, x in v.items():
                if len(k) > MAX_STRING_CHARS or "\x00" in k:
                    problems.append(f"{_join(path, k[:40])}: is not a usable key (too long, or a NUL "
                                    "character)")
                    continue
                todo.append((_join(path, k), x))
        elif isinstance(v, list):
            todo.extend((_join(path, i), x) for i, x in enumerate(v))
    return problems


def load_json(text: str, source: str) -> tuple[Any, list[str]]:
    """``(data, [])`` or ``(None, messages)``: JSON parsed within the limits; every message names
    ``source`` or the field path (``vehicles.U1.lines[2].start[0]: ...``)."""
    depth, at, values = _shape(text)
    if depth > MAX_NESTING_DEPTH:
        line = text.count("\n", 0, at) + 1
        return None, [f"{source}: nested deeper than the limit of {MAX_NESTING_DEPTH} levels (line {line})"]
    if values > MAX_PLAN_NODES:
        return None, [f"{source}: has more than {MAX_PLAN_NODES} values, the limit of one file"]
    big: list[str] = []

    def parse_int(literal: str) -> int | BigInt:
        if len(literal.lstrip("-")) > MAX_INT_DIGITS:
            big.append(literal)
            return BigInt(literal)
        return int(literal)

    try:
        data = json.loads(text, parse_int=parse_int)
    except json.JSONDecodeError as exc:
        return None, [f"{source}: not JSON ({exc.msg}, line {exc.lineno})"]
    except (ValueError, RecursionError) as exc:  # pragma: no cover - the checks above come first
        return None, [f"{source}: not JSON ({exc})"]
    longest = max(map(len, _STRING.findall(text)), default=2) - 2  # escaped: never shorter than the string
    if big or longest > MAX_STRING_CHARS or "\\u0000" in text:
        problems = _faults_in(data, source)
        if problems:
            return None, problems
    return data, []
