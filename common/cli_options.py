"""One spelling per option across the comap commands, and the old spellings kept as deprecated aliases.

Every concept has one option name in ``comap-gcs``, ``comap-companion``, ``comap-sitl`` and ``comap-sim``
(``--speed-factor``, ``--tlog``, ``--duration``, ``-o/--output``; ``--json`` is always a flag, a JSON-lines
file is ``--jsonl FILE``); an older spelling
still works, hidden from ``--help``, and warns on stderr once used::

    p.add_argument("--speed-factor", dest="speed", type=float, default=1.0)
    add_deprecated_alias(p, "--speed", "--speed-factor")

``SYNONYMS`` lists the spellings that name one concept; tests/test_cli_conventions.py walks every
parser and fails if two of them are visible anywhere.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

# the one spelling first, then what it replaces (never visible in --help)
SYNONYMS: tuple[tuple[str, ...], ...] = (
    ("--speed-factor", "--speed"),
    ("--tlog", "--tlog-dir"),
    ("--duration", "--for"),
    ("--output", "--out"),
)


class _DeprecatedAlias(argparse.Action):
    """Does what ``target`` does, after a warning naming the option to use instead."""

    def __init__(self, option_strings: Sequence[str], dest: str, *, target: argparse.Action, new: str,
                 **_: Any) -> None:
        super().__init__(option_strings, dest=target.dest, nargs=target.nargs, const=target.const,
                         default=argparse.SUPPRESS, type=target.type,  # type: ignore[arg-type]
                         choices=target.choices,
                         required=False, help=argparse.SUPPRESS, metavar=target.metavar)
        self.target = target
        self.new = new

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        print(f"{parser.prog}: warning: {option_string} is deprecated, use {self.new}", file=sys.stderr)
        self.target(parser, namespace, values, self.new)
        self.target.required = False  # given, under its old name (argparse checks required actions after)


def add_deprecated_alias(parser: argparse.ArgumentParser, old: str, new: str) -> None:
    """``old`` does what the already added option ``new`` does, hidden from ``--help``, with a warning."""
    target = next((a for a in parser._actions if new in a.option_strings), None)
    if target is None:
        raise ValueError(f"{parser.prog} has no option {new}")
    parser.add_argument(old, action=_DeprecatedAlias, target=target, new=new)


def run_command(args: argparse.Namespace) -> int:
    """Run a parsed sub-command (``args.func(args)``) at a CLI's edge: an operator's mistake
    (:func:`common.errors.describe_failure`) prints its ``error: ...`` lines on stderr and returns its
    exit code (2, or 130 on Ctrl-C); anything else is a bug and raises."""
    from common.errors import describe_failure

    try:
        return int(args.func(args))
    except (Exception, KeyboardInterrupt) as exc:
        failure = describe_failure(exc)
        if failure is None:
            raise
        code, lines = failure
        for line in lines:
            print(line, file=sys.stderr)
        return code
