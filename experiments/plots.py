"""Pictures of a simulated run: the map with flown tracks, a Gantt chart, coverage over time.

Colours follow the paper's Fig. 5 (``gcs.draw.KIND_COLOURS``): navigation red, mapping green,
maneuver yellow, close-in blue; loitering and setpoints grey.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.collections import LineCollection  # noqa: E402
from matplotlib.patches import Circle, Patch  # noqa: E402

from common.fileio import ensure_dir, savefig_atomic  # noqa: E402
from gcs.draw import KIND_COLOURS, plot_areas  # noqa: E402
from sitl_mock.fleetsim import SimResult  # noqa: E402
from sitl_mock.report import coverage_timeline  # noqa: E402
from sitl_mock.sim_flight import ACTIVITY_NAMES, CLOSE_IN, HOME, MANEUVER, MAP, ON_GROUND, WAITING  # noqa: E402

_OTHER = "#999999"
ACTIVITY_COLOURS = {
    "navigation": KIND_COLOURS["navigation"],
    "mapping": KIND_COLOURS["mapping"],
    "maneuver": KIND_COLOURS["maneuver"],
    "close_in": KIND_COLOURS["close_in"],
    "loiter": _OTHER,
    "setpoint": "tab:purple",
    "return": KIND_COLOURS["navigation"],
    "home": _OTHER,
    "waiting": _OTHER,
}
GANTT_KINDS = {MAP: "mapping", MANEUVER: "maneuver", CLOSE_IN: "close_in"}


def plot_run_map(ax: Axes, res: SimResult, report: Mapping[str, Any] | None = None) -> None:
    """Areas, obstacles, key targets (filled once measured) and every vehicle's flown track by activity."""
    sc = res.scenario
    plot_areas(ax, {a.id: a.polygon_m for a in sc.areas})
    for ob in sc.obstacles:
        ax.add_patch(
            Circle(
                ob.center_m[:2],
                ob.radius_m,
                facecolor="#f4a3a3",
                edgecolor="darkred",
                hatch="//",
                linewidth=0.8,
                zorder=3,
            )
        )
        ax.text(ob.center_m[0], ob.center_m[1], ob.id, fontsize=7, ha="center", va="center", zorder=7)
    kts = (report or {}).get("key_targets", {})
    for kt in sc.key_targets:
        measured = bool(kts.get(kt.id, {}).get("measured_by"))
        ax.plot(
            [kt.position_m[0]],
            [kt.position_m[1]],
            marker="*",
            markersize=11,
            zorder=8,
            color="tab:blue" if measured else "white",
            markeredgecolor="black",
        )
        ax.annotate(kt.id, kt.position_m[:2], textcoords="offset points", xytext=(5, 4), fontsize=7, zorder=8)
    log = res.log
    for i, vid in enumerate(log.vehicle_ids):
        xy = log.pos_m[:, i, :2]
        act = log.activity[:, i]
        keep = ~np.isin(act[1:], ON_GROUND)
        segs = np.stack([xy[:-1], xy[1:]], axis=1)[keep]
        colours = [ACTIVITY_COLOURS[ACTIVITY_NAMES[a]] for a in act[1:][keep]]
        ax.add_collection(LineCollection(list(segs), colors=colours, linewidths=1.0, zorder=4))
        s = sc.vehicles[i].start_m
        ax.plot([s[0]], [s[1]], marker="^", color="black", markersize=6, zorder=9)
        ax.annotate(vid, (s[0], s[1]), textcoords="offset points", xytext=(4, -10), fontsize=8, zorder=9)
    ax.set_xlim(0.0, sc.region.width_m)
    ax.set_ylim(0.0, sc.region.height_m)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x east (m)")
    ax.set_ylabel("y north (m)")
    handles = [
        Patch(color=ACTIVITY_COLOURS[k], label=k.replace("_", "-"))
        for k in ("navigation", "mapping", "maneuver", "close_in", "loiter", "setpoint")
    ]
    ax.legend(handles=handles, loc="upper right", fontsize=7, ncols=3)


def gantt_blocks(res: SimResult) -> dict[str, list[tuple[float, float, str, str | None]]]:
    """Per vehicle, ``(start_s, duration_s, kind, task)`` blocks of navigation / mapping / maneuver /
    close-in up to landing (what the report's time accounting counts)."""
    log = res.log
    dt = res.params.dt_s
    names = log.task_names
    out: dict[str, list[tuple[float, float, str, str | None]]] = {}
    for i, vid in enumerate(log.vehicle_ids):
        blocks: list[tuple[float, float, str, str | None]] = []
        act = log.activity[:, i]
        for k in range(1, len(act)):
            a = int(act[k])
            if a == HOME:
                break
            if a == WAITING:  # on the ground before its launch slot: no block
                continue
            kind = GANTT_KINDS.get(a, "navigation")
            code = int(log.task[k, i])
            task = names[code] if code >= 0 and kind != "navigation" else None
            t0 = float(log.t_s[k - 1])
            if blocks and blocks[-1][2] == kind and blocks[-1][3] == task:
                s, d, kd, tk = blocks[-1]
                blocks[-1] = (s, d + dt, kd, tk)
            else:
                blocks.append((t0, dt, kind, task))
        out[vid] = blocks
    return out


def plot_run_gantt(ax: Axes, res: SimResult, title: str | None = None) -> None:
    """One bar per vehicle: navigation / mapping / maneuver / close-in along its flown mission."""
    blocks = gantt_blocks(res)
    ids = list(blocks)
    end = 0.0
    for row, vid in enumerate(ids):
        spans: dict[str, list[float]] = {}
        for start, dur, kind, task in blocks[vid]:
            ax.broken_barh([(start, dur)], (row - 0.35, 0.7), facecolors=KIND_COLOURS[kind], linewidth=0)
            end = max(end, start + dur)
            if task is not None:
                sp = spans.setdefault(task, [start, start + dur])
                sp[1] = start + dur
        for task, (a, b) in spans.items():
            ax.text(0.5 * (a + b), row, task, ha="center", va="center", fontsize=6, color="black")
    ax.axvline(end, color="black", linestyle="--", linewidth=0.8)
    ax.set_yticks(range(len(ids)))
    ax.set_yticklabels(ids)
    ax.invert_yaxis()
    ax.set_xlabel("mission time (s)")
    handles = [
        Patch(color=KIND_COLOURS[k], label=k.replace("_", "-"))
        for k in ("navigation", "mapping", "maneuver", "close_in")
    ]
    ax.legend(handles=handles, loc="lower right", fontsize=7, ncols=4)
    ax.set_title(title or f"{res.scenario.name} ({res.valuation}): makespan {end:.0f} s", fontsize=9)


def plot_coverage(
    ax: Axes, times_s: Sequence[float], coverage: Sequence[float], label: str | None = None
) -> None:
    ax.plot(list(times_s), [100.0 * c for c in coverage], marker=".", label=label)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("area covered (%)")
    ax.set_ylim(0, 102)
    ax.grid(True, linewidth=0.3)


def save_run_plots(
    res: SimResult, report: Mapping[str, Any] | None, out_dir: str | Path, coverage_points: int = 16
) -> list[Path]:
    """``map.png``, ``gantt.png`` and ``coverage.png`` in ``out_dir``; returns their paths."""
    out = ensure_dir(out_dir)
    paths = []
    fig, ax = plt.subplots(figsize=(10, 7.8))
    plot_run_map(ax, res, report)
    ax.set_title(f"{res.scenario.name}: flown tracks ({res.valuation}, seed {res.seed})", fontsize=10)
    fig.tight_layout()
    paths.append(out / "map.png")
    savefig_atomic(fig, paths[-1], dpi=110)
    plt.close(fig)
    fig, ax = plt.subplots(figsize=(10, 0.6 * len(res.log.vehicle_ids) + 1.4))
    plot_run_gantt(ax, res)
    fig.tight_layout()
    paths.append(out / "gantt.png")
    savefig_atomic(fig, paths[-1], dpi=110)
    plt.close(fig)
    times, cov = coverage_timeline(res, coverage_points)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    plot_coverage(ax, times, cov)
    ax.set_title(f"{res.scenario.name}: coverage over time", fontsize=10)
    fig.tight_layout()
    paths.append(out / "coverage.png")
    savefig_atomic(fig, paths[-1], dpi=110)
    plt.close(fig)
    return paths
