"""``make bench``: run every ``bench/bench_*.py`` module and write ``docs/BENCHMARKS.md``.

Each module exposes ``rows() -> list[Row]``; a row is one measured number with its unit and a note
saying what was measured. Numbers come from this command on this machine only.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import platform
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Row:
    section: str
    name: str
    value: float
    unit: str
    note: str = ""


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {platform.system()}"


def _sections(text: str) -> dict[str, list[str]]:
    """The ``## `` sections of a markdown file, by title, each as its lines (trailing blanks dropped)."""
    out: dict[str, list[str]] = {}
    title: str | None = None
    for line in text.splitlines():
        if line.startswith("## "):
            title = line[3:].strip()
            out[title] = [line]
        elif title is not None:
            out[title].append(line)
    for body in out.values():
        while body and not body[-1].strip():
            body.pop()
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="bench")
    parser.add_argument("--out", type=Path, default=Path("docs/BENCHMARKS.md"))
    parser.add_argument("--only", default="", help="run only modules whose name contains this")
    args = parser.parse_args(argv)
    here = Path(__file__).parent
    rows: list[Row] = []
    for info in sorted(pkgutil.iter_modules([str(here)]), key=lambda m: m.name):
        if not info.name.startswith("bench_") or args.only not in info.name:
            continue
        t0 = time.perf_counter()
        module = importlib.import_module(f"bench.{info.name}")
        rows.extend(module.rows())
        print(f"{info.name}: {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    machine, day = _machine(), time.strftime("%Y-%m-%d")
    fresh: dict[str, list[str]] = {}
    for row in rows:
        if row.section not in fresh:
            fresh[row.section] = [f"## {row.section}", "", f"Measured {day} on {machine}.", "",
                                  "| measure | value | unit | note |", "|---|---:|---|---|"]
        fresh[row.section].append(f"| {row.name} | {row.value:.6g} | {row.unit} | {row.note} |")
    old_text = args.out.read_text() if args.out.exists() else ""
    kept = _sections(old_text)
    stamp = re.search(r"^Machine: (.*)\. Date: (\d{4}-\d{2}-\d{2})\.$", old_text, re.M)
    if stamp:  # a file from before per-section stamps: its one machine line goes to each kept section
        for body in kept.values():
            if not re.search(r"\d{4}-\d{2}-\d{2}", " ".join(body[:6])):  # unless it says when itself
                body[1:1] = ["", f"Measured {stamp.group(2)} on {stamp.group(1)}."]
    order = list(kept) + [t for t in fresh if t not in kept]
    lines = [
        "# Benchmarks",
        "",
        "Produced by `make bench` (`python -m bench.run --out docs/BENCHMARKS.md`); rewrite it by",
        "running that command (`--only NAME` re-measures the modules whose name contains NAME). Single",
        "process, one core unless a row says otherwise. Sections no bench module writes (e.g. a long",
        "run's results) are kept as they are.",
    ]
    for title in order:
        lines += [""] + (fresh[title] if title in fresh else kept[title])
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text("\n".join(lines) + "\n")
    print(f"wrote {args.out} ({len(rows)} rows)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
