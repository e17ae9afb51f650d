"""Plan pictures with matplotlib (no pyplot, no global state): the shared drawing helpers, plan maps
and Gantt charts.

Colours follow the paper's Fig. 5: navigation lines red, mapping lines green, maneuver lines
yellow (gold, to read on white). Every helper draws onto a given ``Axes`` and returns it, so a caller
composes its own figure::

    fig = new_figure(1, 1)
    ax = fig.axes[0]
    plot_area(ax, area)
    plot_lines(ax, plan_lines)
    fig.savefig("plan.png")

:func:`plan_figure` / :func:`save_plan_figure` draw a plan (map and Gantt chart, ``comap-gcs plan
--plot``, ``comap-gcs show --plot``); ``experiments.plots`` draws simulated runs with the same helpers
and colours. ``python -m gcs.draw --demo docs/img/coverage.png`` draws the coverage picture of
docs/geometry.md.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Polygon as PolygonPatch

from common.coverage import AreaLayout, coverage_fraction, layout_area
from common.dubins import dubins2d
from common.fileio import savefig_atomic
from common.lines import Line
from common.plan import Plan, VehiclePlan
from common.scenario import builtin_scenario
from common.types import Area, Vehicle

KIND_COLOURS: dict[str, str] = {
    "navigation": "red", "mapping": "green", "maneuver": "gold", "close_in": "tab:blue",
}
"""Line kinds (Fig. 5) and the flight-time accounting's ``close_in`` (key-target detours)."""
KIND_WIDTHS: dict[str, float] = {"navigation": 1.4, "mapping": 1.8, "maneuver": 1.4}


def new_figure(rows: int = 1, cols: int = 1, *, size_in: tuple[float, float] | None = None) -> Figure:
    """A figure with a ``rows x cols`` grid of axes (``fig.axes`` in reading order), Agg canvas."""
    fig = Figure(figsize=size_in or (6.0 * cols, 5.0 * rows), layout="constrained")
    fig.subplots(rows, cols, squeeze=False)
    return fig


def plot_area(
    ax: Axes, area: Area, *, label: bool = True, colour: str = "tab:blue", alpha: float = 0.12
) -> Axes:
    """The area's polygon, filled lightly, outlined, with its id at the centroid."""
    xy = np.asarray(area.polygon_m, dtype=float)
    ax.add_patch(PolygonPatch(xy, closed=True, facecolor=colour, alpha=alpha, edgecolor="none", zorder=1))
    ax.add_patch(PolygonPatch(xy, closed=True, fill=False, edgecolor=colour, linewidth=1.0, zorder=2))
    if label:
        cx, cy = xy.mean(axis=0)
        ax.annotate(area.id, (cx, cy), ha="center", va="center", fontsize=9, color=colour, zorder=6)
    ax.update_datalim(xy)
    ax.autoscale_view()
    return ax


def plot_swaths(ax: Axes, lines: Iterable[Line], swath_width_m: float, *, colour: str = "green",
                alpha: float = 0.10) -> Axes:
    """The swath rectangle (``swath_width_m`` across) under every mapping line."""
    hw = 0.5 * swath_width_m
    for ln in lines:
        if ln.kind != "mapping":
            continue
        a, b = np.asarray(ln.start_m[:2], dtype=float), np.asarray(ln.end_m[:2], dtype=float)
        d = b - a
        norm = float(np.hypot(*d))
        if norm <= 0.0:
            continue
        n = np.array([-d[1], d[0]]) / norm * hw
        ax.add_patch(PolygonPatch(np.array([a + n, b + n, b - n, a - n]), closed=True, facecolor=colour,
                                  alpha=alpha, edgecolor="none", zorder=1.5))
    return ax


def plot_lines(ax: Axes, lines: Iterable[Line], *, arrows: bool = True, legend: bool = False) -> Axes:
    """Every line coloured by kind (red navigation, green mapping, gold maneuver), paths as flown.

    With ``arrows``, a small arrow at the middle of each mapping line shows the flight direction.
    """
    pts_all: list[np.ndarray] = []
    for ln in lines:
        pts = ln.points()[:, :2]
        pts_all.append(pts)
        colour = KIND_COLOURS.get(ln.kind, "black")
        ax.plot(pts[:, 0], pts[:, 1], color=colour, linewidth=KIND_WIDTHS.get(ln.kind, 1.0), zorder=3,
                solid_capstyle="round")
        if arrows and ln.kind == "mapping" and len(pts) == 2:
            mid = pts.mean(axis=0)
            h = ln.start_heading_rad
            ax.annotate("", xy=(mid[0] + 0.5 * math.cos(h), mid[1] + 0.5 * math.sin(h)), xytext=tuple(mid),
                        arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 0, "mutation_scale": 10},
                        zorder=4)
    if pts_all:
        ax.update_datalim(np.concatenate(pts_all))
        ax.autoscale_view()
    if legend:
        kind_legend(ax)
    ax.set_aspect("equal", adjustable="datalim")
    return ax


def kind_legend(
    ax: Axes, kinds: Sequence[str] = ("navigation", "mapping", "maneuver"), *, loc: str = "upper right"
) -> Axes:
    """A legend of the line kinds' colours."""
    handles = [Line2D([], [], color=KIND_COLOURS[k], linewidth=KIND_WIDTHS[k], label=k) for k in kinds]
    ax.legend(handles=handles, loc=loc, fontsize=8)  # type: ignore[call-overload]
    return ax


def plot_pose(
    ax: Axes, pose: Sequence[float], *, colour: str = "black", marker: str = "o", size_m: float = 60.0,
    label: str | None = None,
) -> Axes:
    """A pose ``(x, y, [z,] heading_rad)`` as a dot with a short heading tick."""
    x, y, h = float(pose[0]), float(pose[1]), float(pose[-1])
    ax.plot([x], [y], marker=marker, color=colour, markersize=5, zorder=5)
    tip = (x + size_m * math.cos(h), y + size_m * math.sin(h))
    ax.plot([x, tip[0]], [y, tip[1]], color=colour, linewidth=1.2, zorder=5)
    if label:
        ax.annotate(label, (x, y), textcoords="offset points", xytext=(4, -10), fontsize=8, zorder=6)
    return ax


# ----------------------------------------------------------------------------------- plan pictures
Polygon2D = Sequence[Sequence[float]]


def plot_areas(ax: Axes, areas: Mapping[str, Polygon2D]) -> None:
    """Area polygons (id -> vertices) in grey with their ids: the background of plan and run maps."""
    for aid, poly in areas.items():
        ax.add_patch(PolygonPatch(list(map(tuple, poly)), closed=True, facecolor="#dddddd",
                                  edgecolor="#777777", linewidth=0.8, zorder=1))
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
    fig = Figure(figsize=(11, 9))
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
    fig = plan_figure(plan, areas, region)
    savefig_atomic(fig, path, dpi=120)


# ------------------------------------------------------------------------------------------ demo
def _navigation(start: Sequence[float], goal: Sequence[float], radius_m: float, z_m: float, task: str | None
                ) -> Line:
    """A flat 2D Dubins transit (the real plan uses 3D Dubins paths; this is for pictures)."""
    path = dubins2d((start[0], start[1], start[-1]), (goal[0], goal[1], goal[-1]), radius_m)
    poses = path.sample(max(1.0, radius_m / 8.0))
    xyz = np.column_stack([poses[:, :2], np.full(len(poses), z_m)])
    a = (float(start[0]), float(start[1]), z_m)
    b = (float(goal[0]), float(goal[1]), z_m)
    return Line("navigation", task, a, b, float(start[-1]), float(goal[-1]), path_m=xyz, length_m=path.length)


def _demo_inputs() -> tuple[Area, list[tuple[Vehicle, Sequence[float]]]]:
    """Area A2 of the built-in scenario with its fixed-wing U1 and multirotor U2 (or stand-ins)."""
    try:
        sc = builtin_scenario()
        area = sc.area("A2")
        fw = next(v for v in sc.vehicles if v.kind == "fixed_wing")
        mr = next(v for v in sc.vehicles if v.kind == "multirotor")
    except Exception:  # the scenario module is optional for a picture
        polygon = ((1300.0, 480.0), (1750.0, 420.0), (1850.0, 700.0), (1600.0, 900.0), (1320.0, 820.0))
        area = Area("A2", polygon, 120.0, frozenset({"rgb"}), 0.2)

        def make(vid: str, kind: str, speed: float, rate_deg: float, swath: float) -> Vehicle:
            return Vehicle(vid, (1000.0, 200.0, 120.0), math.radians(30.0), speed, math.radians(rate_deg),
                           0.14, -0.26, 0.35, 250.0, 1200.0, 60.0, swath, frozenset({"rgb"}), 5400.0,
                           None, kind)

        fw, mr = make("U1", "fixed_wing", 20.0, 12.0, 100.0), make("U2", "multirotor", 12.0, 30.0, 60.0)
    start = (area.polygon_m[0][0] - 350.0, area.polygon_m[0][1] - 250.0, area.altitude_m, math.radians(35.0))
    return area, [(fw, start), (mr, start)]


def draw_layout(ax: Axes, area: Area, vehicle: Vehicle, layout: AreaLayout, start: Sequence[float]) -> Axes:
    """One area's lines for one vehicle, with navigation in from ``start`` and back out to it."""
    r = vehicle.turn_radius_m
    z = area.altitude_m
    nav_in = _navigation(start, layout.entry_pose, r, z, area.id)
    home = (start[0], start[1], start[2], start[-1] + math.pi)
    nav_out = _navigation(layout.exit_pose, home, r, z, None)
    plot_area(ax, area)
    plot_swaths(ax, layout.lines, vehicle.swath_width_m)
    plot_lines(ax, [nav_in, *layout.lines, nav_out])
    plot_pose(ax, start, label="start")
    cov = coverage_fraction(area.polygon_m, layout.mapping_segments_xy(), vehicle.swath_width_m)
    kind = vehicle.kind.replace("_", "-")
    ax.set_title(
        f"{area.id}, {kind} {vehicle.id}: r = {r:.0f} m, swath {vehicle.swath_width_m:.0f} m, "
        f"spacing {layout.spacing_m:.0f} m\n{len(layout.mapping_lines)} lines at "
        f"{math.degrees(layout.sweep_angle_rad):.1f} deg, {layout.pattern} route, "
        f"{layout.length_m / 1000:.2f} km in area, coverage {100 * cov:.1f} %",
        fontsize=9,
    )
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    ax.grid(True, linewidth=0.3, alpha=0.5)
    return ax


def demo(out: Path) -> Path:
    """The coverage picture: one area laid for a fixed-wing and for a multirotor."""
    area, pairs = _demo_inputs()
    fig = new_figure(1, len(pairs), size_in=(6.2 * len(pairs), 5.6))
    for ax, (vehicle, start) in zip(fig.axes, pairs, strict=True):
        draw_layout(ax, area, vehicle, layout_area(area, vehicle), start)
    kind_legend(fig.axes[0], loc="lower right")
    out.parent.mkdir(parents=True, exist_ok=True)
    savefig_atomic(fig, out, dpi=130)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m gcs.draw", description="comap plan pictures")
    parser.add_argument("--demo", type=Path, metavar="PNG", help="draw the coverage demo picture to PNG")
    args = parser.parse_args(argv)
    if args.demo is None:
        parser.print_usage(sys.stderr)
        return 2
    print(demo(args.demo))
    return 0


if __name__ == "__main__":
    sys.exit(main())
