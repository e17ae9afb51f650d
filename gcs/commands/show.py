"""``comap-gcs show plan.json [--plot out.png]``: a plan file's table per vehicle, and its map and Gantt
chart (areas, lines coloured by kind: red navigation, green mapping, yellow maneuver)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from common.fileio import refuse_clobber
from common.planfile import read_plan
from gcs.commands.plan import stdout_console
from gcs.preplan.report import plan_table, summary_line

EPILOG = """examples:
  comap-gcs show plan.json
  comap-gcs show plan.json --plot plan.png
"""


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "show",
        help="print a plan file per vehicle; --plot draws its map and Gantt chart",
        description="Print a plan file (as written by `comap-gcs plan -o`) and optionally plot it.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("plan", type=Path, metavar="PLAN", help="plan file (JSON)")
    p.add_argument("--plot", type=Path, default=None, metavar="PNG", help="draw the map and Gantt chart")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.plot is not None:
        refuse_clobber(args.plot, [args.plan], "--plot")
    plan = read_plan(args.plan)
    out = stdout_console()
    out.print(plan_table(plan))
    out.print(summary_line(plan))
    if args.plot is not None:
        # deferred: matplotlib (~0.5 s), only with --plot
        from gcs.draw import areas_from_metadata, save_plan_figure

        areas, region = areas_from_metadata(plan)
        save_plan_figure(plan, args.plot, areas, region)
        out.print(f"plot written to {args.plot}")
    return 0
