"""``comap-gcs``: the operator's command line. Thin: parse, call, map errors to exit codes.

Each subcommand lives in its own module under ``gcs/commands/`` exposing
``register(subparsers)``, which adds its parser and sets ``func`` to a callable returning an exit
code. Exit codes: 0 ok, 2 invalid input (scenario, plan, arguments), 1 anything else that failed.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from common.cli_options import run_command
from common.version import add_version_argument

COMMANDS = ("validate", "scenario", "plan", "show", "export", "upload", "serve", "keys", "fleet", "monitor")


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Every subcommand's parser, or only ``only``'s (its module alone is imported: ``serve`` and
    ``validate`` start without the GA's imports)."""
    parser = argparse.ArgumentParser(prog="comap-gcs", description="comap ground station")
    add_version_argument(parser)
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS if only not in COMMANDS else (only,):
        try:
            module = importlib.import_module(f"gcs.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"gcs.commands.{name}":
                continue  # subcommand not built yet
            raise
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv[0] if argv else None)  # `comap-gcs CMD ...`: CMD's module only; else all
    return run_command(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
