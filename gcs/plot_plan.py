"""Plots of a plan: the map (areas, lines coloured by kind) and a Gantt chart per vehicle.

Colours follow the paper's Fig. 5: navigation red, mapping green, maneuver yellow.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from common.plan import Plan, VehiclePlan  # noqa: E402
from gcs.draw import KIND_COLOURS as LINE_COLOURS  # noqa: E402
from gcs.draw import kind_legend, plot_lines  # noqa: E402

KIND_COLOURS: dict[str, str] = {**LINE_COLOURS, "close_in": "tab:blue"}
Polygon2D = Sequence[Sequence[float]]


def plot_areas(ax: Axes, areas: Mapping[str, Polygon2D]) -> None:
    for aid, poly in areas.items():
        ax.add_patch(Polygon(list(map(tuple, poly)), closed=True, facecolor="#dddddd", edgecolor="#777777",
                             linewidth=0.8, zorder=1))
        xs = [p[0] for p in poly]
        ys = [p[1] for p in poly]
        ax.text(sum(xs) / len(xs), sum(ys) / len(ys), aid, ha="center", va="center", fontsize=8,
                color="#444444", zorder=5)


def plot_plan_map(ax: Axes, plan: Plan, areas: Mapping[str, Polygon2D] | None = None,
                  region: tuple[float, float] | None = None) -> None:
    """Areas (if given), every vehicle's lines coloured by kind, start poses marked."""
    if areas:
        plot_areas(ax, areas)
    for vid, vp in plan.vehicles.items():
        plot_lines(ax, vp.lines, arrows=False)
        s = vp.lines[0].start_m
        ax.plot([s[0]], [s[1]], marker="^", color="black", markersize=6, zorder=6)
        ax.annotate(vid, (s[0], s[1]), textcoords="offset points", xytext=(4, -10), fontsize=8, zorder=6)
    if region:
        ax.set_xlim(0.0, region[0])
        ax.set_ylim(0.0, region[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    kind_legend(ax)


def _blocks(vp: VehiclePlan) -> list[tuple[float, float, str, str | None]]:
    """Consecutive lines of one kind and task merged: (start s, duration s, kind, task)."""
    out: list[tuple[float, float, str, str | None]] = []
    t = 0.0
    for i, ln in enumerate(vp.lines):
        kind = vp.accounting_kind(i)
        dt = ln.length_m / vp.speed_m_s
        task = ln.task if kind != "navigation" else None
        if out and out[-1][2] == kind and out[-1][3] == task:
            s, d, k, tk = out[-1]
            out[-1] = (s, d + dt, k, tk)
        else:
            out.append((t, dt, kind, task))
        t += dt
    return out


def plot_gantt(ax: Axes, plan: Plan) -> None:
    """One bar per vehicle: its navigation / mapping / maneuver time along the mission."""
    ids = list(plan.vehicles)
    for row, vid in enumerate(ids):
        vp = plan.vehicles[vid]
        for start, dur, kind, _ in _blocks(vp):
            ax.broken_barh([(start, dur)], (row - 0.35, 0.7), facecolors=KIND_COLOURS[kind], linewidth=0)
        # area labels over each area's span (its mapping and maneuver lines)
        t = 0.0
        spans: dict[str, list[float]] = {}
        for ln in vp.lines:
            dt = ln.length_m / vp.speed_m_s
            if ln.kind != "navigation" and ln.task is not None:
                sp = spans.setdefault(ln.task, [t, t])
                sp[1] = t + dt
            t += dt
        for task, (a, b) in spans.items():
            ax.text(0.5 * (a + b), row, task, ha="center", va="center", fontsize=7, color="black")
    ax.axvline(plan.makespan_s, color="black", linestyle="--", linewidth=0.8)
    ax.axvline(plan.lower_bound_s, color="grey", linestyle=":", linewidth=0.8)
    ax.set_yticks(range(len(ids)))
    ax.set_yticklabels(ids)
    ax.invert_yaxis()
    ax.set_xlabel("mission time (s)")
    ax.set_title(
        f"makespan {plan.makespan_s:.0f} s (dashed), lower bound {plan.lower_bound_s:.0f} s (dotted)",
        fontsize=9,
    )


def plan_figure(plan: Plan, areas: Mapping[str, Polygon2D] | None = None,
                region: tuple[float, float] | None = None) -> Figure:
    fig = plt.figure(figsize=(11, 9))
    gs = fig.add_gridspec(2, 1, height_ratios=[3, 1])
    plot_plan_map(fig.add_subplot(gs[0]), plan, areas, region)
    plot_gantt(fig.add_subplot(gs[1]), plan)
    fig.suptitle(f"{plan.scenario}: pre-plan (seed {plan.seed})")
    fig.tight_layout()
    return fig


def areas_from_metadata(plan: Plan) -> tuple[dict[str, Polygon2D] | None, tuple[float, float] | None]:
    """The area polygons and region size a plan file carries in its metadata (``comap-gcs plan`` puts
    them there), or ``None``."""
    meta: Mapping[str, Any] = plan.metadata
    areas = meta.get("areas")
    region = meta.get("region")
    reg = None
    if isinstance(region, list | tuple) and len(region) == 2:
        reg = (float(region[0]), float(region[1]))
    return (dict(areas) if isinstance(areas, Mapping) else None), reg


def save_plan_figure(plan: Plan, path: Path, areas: Mapping[str, Polygon2D] | None = None,
                     region: tuple[float, float] | None = None) -> None:
    from gcs.fileio import savefig_atomic

    fig = plan_figure(plan, areas, region)
    try:
        savefig_atomic(fig, path, dpi=120)
    finally:
        plt.close(fig)
