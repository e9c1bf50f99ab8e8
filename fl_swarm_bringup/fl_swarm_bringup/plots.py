"""Pictures of a run for people who would rather look than read (matplotlib, Agg backend).

Every function takes plain arrays or records and writes one PNG; nothing here knows about ROS.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # the backend is chosen above, before pyplot loads
import numpy as np
import numpy.typing as npt
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from fl_swarm_agent.run_log import EpisodeRecord, TransferRecord
from fl_swarm_sim.layouts import Layout

OUTCOME_COLOURS = {"goal": "tab:green", "collision": "tab:red", "timeout": "tab:grey"}


def rewards_by_robot(records: Sequence[EpisodeRecord]) -> dict[int, npt.NDArray[np.float64]]:
    """Episode rewards per robot, in episode order."""
    by_robot: dict[int, list[tuple[int, float]]] = defaultdict(list)
    for record in records:
        by_robot[record.robot_id].append((record.episode, record.reward))
    return {
        robot: np.array([reward for _, reward in sorted(rows)])
        for robot, rows in sorted(by_robot.items())
    }


def average_over_agents(rewards: Mapping[int, npt.NDArray[np.float64]]) -> npt.NDArray[np.float64]:
    """The paper's r_avg: episode k's reward averaged over the agents that finished episode k."""
    if not rewards:
        return np.zeros(0)
    common = min(len(r) for r in rewards.values())
    stacked = np.stack([r[:common] for r in rewards.values()])
    return np.asarray(stacked.mean(axis=0), dtype=np.float64)


def rolling_mean(values: npt.NDArray[np.float64], window: int) -> npt.NDArray[np.float64]:
    """Trailing mean over up to ``window`` values (shorter at the start)."""
    cumulative = np.cumsum(np.insert(values, 0, 0.0))
    counts = np.minimum(np.arange(1, len(values) + 1), window)
    return (cumulative[1:] - cumulative[np.arange(1, len(values) + 1) - counts]) / counts


def plot_reward_curve(records: Sequence[EpisodeRecord], path: Path, title: str = "") -> Path:
    """Average reward over agents per episode (bold), its rolling mean, each robot faintly."""
    rewards = rewards_by_robot(records)
    average = average_over_agents(rewards)
    figure, axes = plt.subplots(figsize=(8, 4.5))
    for robot, curve in rewards.items():
        axes.plot(curve, alpha=0.25, linewidth=0.8, label=f"robot {robot}")
    axes.plot(average, color="black", linewidth=1.2, label="average over agents")
    if len(average) >= 3:
        window = max(3, len(average) // 10)
        smooth = rolling_mean(average, window)
        axes.plot(smooth, color="tab:blue", linewidth=2.2, label=f"rolling mean ({window})")
    axes.set(xlabel="episode", ylabel="episode reward", title=title or "Average reward")
    axes.grid(alpha=0.3)
    axes.legend(loc="lower right", fontsize="small")
    return _save(figure, path)


def plot_robot_rewards(records: Sequence[EpisodeRecord], path: Path) -> Path:
    """One panel per robot: its reward per episode, each point coloured by the outcome."""
    robots = sorted({r.robot_id for r in records})
    columns = min(2, max(1, len(robots)))
    rows = max(1, (len(robots) + columns - 1) // columns)
    figure, axes_grid = plt.subplots(
        rows, columns, figsize=(6 * columns, 3.2 * rows), squeeze=False, sharex=True
    )
    for index, robot in enumerate(robots):
        axes = axes_grid[index // columns][index % columns]
        mine = sorted((r for r in records if r.robot_id == robot), key=lambda r: r.episode)
        axes.plot([r.episode for r in mine], [r.reward for r in mine], color="black", lw=0.7)
        for outcome, colour in OUTCOME_COLOURS.items():
            points = [(r.episode, r.reward) for r in mine if r.outcome == outcome]
            if points:
                xs, ys = zip(*points, strict=True)
                axes.scatter(xs, ys, s=10, color=colour, label=outcome, zorder=3)
        axes.set(title=f"robot {robot}", xlabel="episode", ylabel="reward")
        axes.grid(alpha=0.3)
        axes.legend(fontsize="x-small", loc="lower right")
    for index in range(len(robots), rows * columns):
        axes_grid[index // columns][index % columns].set_visible(False)
    return _save(figure, path)


def plot_bytes(transfers: Sequence[TransferRecord], path: Path, budget_bytes: float = 0) -> Path:
    """Cumulative federated bytes over wall time, per robot and direction, with the budget."""
    figure, axes = plt.subplots(figsize=(8, 4.5))
    series: dict[tuple[int, str], list[tuple[float, int]]] = defaultdict(list)
    for t in sorted(transfers, key=lambda t: t.wall_time_s):
        series[(t.robot_id, t.direction)].append((t.wall_time_s, t.bytes))
    total = sorted((t.wall_time_s, t.bytes) for t in transfers)
    for (robot, direction), points in sorted(series.items()):
        times, sizes = zip(*points, strict=True)
        style = "-" if direction == "up" else "--"
        axes.step(times, np.cumsum(sizes) / 1e6, style, where="post", label=f"{robot} {direction}")
    if total:
        times, sizes = zip(*total, strict=True)
        axes.step(times, np.cumsum(sizes) / 1e6, color="black", lw=2, where="post", label="total")
    if budget_bytes > 0:
        axes.axhline(budget_bytes / 1e6, color="tab:red", linestyle=":", label="budget")
    axes.set(xlabel="wall time [s]", ylabel="cumulative MB", title="Communication")
    axes.grid(alpha=0.3)
    axes.legend(fontsize="x-small", ncol=2)
    return _save(figure, path)


def plot_outcomes(records: Sequence[EpisodeRecord], path: Path, window: int = 10) -> Path:
    """Share of goal / collision / timeout endings over a rolling window of episodes."""
    ordered = sorted(records, key=lambda r: (r.episode, r.robot_id))
    figure, axes = plt.subplots(figsize=(8, 3.5))
    if ordered:
        episodes = np.array([r.episode for r in ordered], dtype=np.float64)
        for outcome, colour in OUTCOME_COLOURS.items():
            hits = np.array([r.outcome == outcome for r in ordered], dtype=np.float64)
            axes.plot(episodes, rolling_mean(hits, window * 4), color=colour, label=outcome)
    axes.set(xlabel="episode", ylabel="share", ylim=(0, 1), title="Episode outcomes (rolling)")
    axes.grid(alpha=0.3)
    axes.legend(fontsize="small")
    return _save(figure, path)


def outcome_shares(
    records: Sequence[EpisodeRecord], window: int
) -> dict[str, npt.NDArray[np.float64]]:
    """Per outcome, the share of robots whose episode ``e`` ended so, as a trailing mean over
    ``window`` episodes (episode numbers every robot reached; the shares sum to 1)."""
    by_episode: dict[int, list[str]] = defaultdict(list)
    for record in records:
        by_episode[record.episode].append(record.outcome)
    robots = len({r.robot_id for r in records})
    common = 0
    while len(by_episode.get(common, ())) == robots and robots:
        common += 1
    return {
        outcome: rolling_mean(
            np.array(
                [by_episode[e].count(outcome) / robots for e in range(common)], dtype=np.float64
            ),
            window,
        )
        for outcome in OUTCOME_COLOURS
    }


def plot_outcome_panels(
    shares: Mapping[str, Sequence[Mapping[str, npt.NDArray[np.float64]]]],
    path: Path,
    title: str = "",
) -> Path:
    """One panel per label: the seeds' mean outcome shares (:func:`outcome_shares`) over
    training, stacked (a label without seeds is skipped)."""
    drawn = {label: seeds for label, seeds in shares.items() if seeds}
    figure, axes_row = plt.subplots(
        1, max(1, len(drawn)), figsize=(3.6 * max(1, len(drawn)), 3.6), squeeze=False
    )
    for axes, (label, seeds) in zip(axes_row[0], drawn.items(), strict=False):
        common = min(len(seed["goal"]) for seed in seeds)
        mean = {o: np.mean([seed[o][:common] for seed in seeds], axis=0) for o in OUTCOME_COLOURS}
        axes.stackplot(
            np.arange(common),
            *mean.values(),
            labels=list(mean),
            colors=list(OUTCOME_COLOURS.values()),
            alpha=0.8,
        )
        axes.set(
            xlabel="episode",
            ylim=(0, 1),
            xlim=(0, max(1, common - 1)),
            title=f"{label} ({len(seeds)} seed{'s' * (len(seeds) > 1)})",
        )
        axes.title.set_fontsize("small")
    axes_row[0][0].set_ylabel("share of robots' episodes (rolling)")
    axes_row[0][0].legend(fontsize="x-small", loc="upper left")
    if title:
        figure.suptitle(title, fontsize="medium")
    return _save(figure, path)


def plot_reward_bands(
    curves: Mapping[str, Sequence[npt.NDArray[np.float64]]], path: Path, title: str = ""
) -> Path:
    """Per label, the rolling mean of several seeds' reward curves: their mean as a line and
    their min–max as a band (curves cut to the shortest; a label without curves is skipped)."""
    figure, axes = plt.subplots(figsize=(8, 4.5))
    for label, seeds in curves.items():
        seeds = [c for c in seeds if len(c)]
        if not seeds:
            continue
        common = min(len(c) for c in seeds)
        window = max(3, common // 10)
        smooth = np.stack([rolling_mean(c[:common], window) for c in seeds])
        (line,) = axes.plot(
            smooth.mean(axis=0), lw=2, label=f"{label} ({len(seeds)} seed{'s' * (len(seeds) > 1)})"
        )
        if len(seeds) > 1:
            episodes = np.arange(common)
            low, high = smooth.min(axis=0), smooth.max(axis=0)
            axes.fill_between(episodes, low, high, color=line.get_color(), alpha=0.2)
    axes.set(xlabel="episode", ylabel="average reward over agents (rolling)", title=title)
    axes.title.set_fontsize("medium")
    axes.grid(alpha=0.3)
    if axes.get_legend_handles_labels()[1]:
        axes.legend(fontsize="small")
    return _save(figure, path)


@dataclass(frozen=True)
class BarSeries:
    """One bar per group (NaN: no bar), with optional error bars (NaN: none)."""

    values: Sequence[float]
    errors: Sequence[float] = field(default_factory=list)


def plot_bar_panels(
    groups: Sequence[str],
    panels: Sequence[tuple[str, str, Mapping[str, BarSeries]]],
    path: Path,
    title: str = "",
) -> Path:
    """Side-by-side panels of grouped bars; each panel is (title, y label, {series: bars})."""
    figure, axes_row = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.2), squeeze=False)
    positions = np.arange(len(groups))
    for axes, (panel_title, ylabel, series) in zip(axes_row[0], panels, strict=True):
        width = 0.8 / max(1, len(series))
        for index, (label, bars) in enumerate(series.items()):
            values = np.asarray(bars.values, dtype=np.float64)
            errors = np.asarray(bars.errors or [np.nan] * len(values), dtype=np.float64)
            offset = positions - 0.4 + width * (index + 0.5)
            drawn = np.isfinite(values)
            axes.bar(offset[drawn], values[drawn], width, label=label, color=f"C{index}")
            shown = drawn & np.isfinite(errors)
            if shown.any():
                axes.errorbar(
                    offset[shown], values[shown], yerr=errors[shown], fmt="none", ecolor="black"
                )
        axes.set_xticks(positions, groups, rotation=20, ha="right", fontsize="small")
        axes.set(title=panel_title, ylabel=ylabel)
        axes.grid(alpha=0.3, axis="y")
        axes.legend(fontsize="x-small")
    if title:
        figure.suptitle(title, fontsize="medium")
    return _save(figure, path)


def plot_trajectories(
    layout: Layout,
    trajectories: Mapping[int, Sequence[Sequence[tuple[float, float]]]],
    path: Path,
    *,
    title: str = "",
    together: bool = True,
    outcomes: Mapping[int, Sequence[str]] | None = None,
    goals: Mapping[int, Sequence[tuple[float, float]]] | None = None,
) -> Path:
    """Top-down view of the layout's arenas with every robot's episode paths.

    ``trajectories[robot]`` is a list of episodes, each a list of (x, y) in the robot's arena
    frame; a path starts at a circle. Without ``outcomes`` it ends at a cross. With them (the
    k-th outcome of a robot is its k-th episode's), it ends at a star (goal), a black cross
    (collision) or a hollow square (timeout), and a failed episode's goal (``goals``, same
    frame) is a hollow star joined to where the robot ended by a dotted line.
    """
    arenas = layout.arenas
    figure, axes_row = plt.subplots(1, len(arenas), figsize=(4.5 * len(arenas), 4.2), squeeze=False)
    colours = plt.get_cmap("tab10")
    for index, arena in enumerate(arenas):
        axes = axes_row[0][index]
        for solid in arena.solids:
            corners = solid.corners()
            colour = "dimgrey" if solid.label == "wall" else "tan"
            axes.fill(corners[:, 0], corners[:, 1], color=colour, zorder=2)
        for robot, episodes in sorted(trajectories.items()):
            in_this_arena = layout.arena_of_robot(robot) == index if together else True
            if not in_this_arena or (not together and len(arenas) > 1 and index > 0):
                continue
            robot_colour = colours(robot % 10)
            robot_outcomes = list(outcomes.get(robot, ())) if outcomes is not None else []
            robot_goals = list(goals.get(robot, ())) if goals is not None else []
            for k, path_points in enumerate(episodes):
                if not path_points:
                    continue
                xy = np.asarray(path_points)
                axes.plot(xy[:, 0], xy[:, 1], color=robot_colour, lw=0.8, alpha=0.7)
                axes.plot(*xy[0], "o", color=robot_colour, ms=3)
                outcome = robot_outcomes[k] if k < len(robot_outcomes) else None
                if outcome is None:
                    axes.plot(*xy[-1], "x", color=robot_colour, ms=4)
                    continue
                _plot_end(axes, xy[-1], outcome, robot_colour)
                if outcome != "goal" and k < len(robot_goals):
                    goal = robot_goals[k]
                    axes.plot(
                        [xy[-1][0], goal[0]], [xy[-1][1], goal[1]], ":", color=robot_colour, lw=0.8
                    )
                    axes.plot(*goal, "*", mfc="none", mec=robot_colour, ms=8, zorder=4)
            axes.plot([], [], color=robot_colour, label=f"robot {robot}")
        axes.set_aspect("equal")
        axes.set(title=arena.name, xlabel="x [m]", ylabel="y [m]")
        if axes.get_legend_handles_labels()[1]:
            axes.legend(fontsize="x-small", loc="upper right")
    if title:
        figure.suptitle(title)
    if outcomes is not None:  # one key for every panel, below them, off the trajectories
        key = [
            Line2D([], [], ls="none", marker=marker, label=label, **_end_style(outcome, "grey"))
            for outcome, (marker, label) in END_MARKERS.items()
        ]
        key.append(
            Line2D(
                [],
                [],
                ls="none",
                marker="*",
                mfc="none",
                mec="grey",
                ms=8,
                label="its goal, missed",
            )
        )
        # One row under several panels; under one 4.5-inch panel the four keys need two rows.
        columns = 4 if len(arenas) > 1 else 2
        figure.legend(
            handles=key, loc="lower center", ncol=columns, fontsize="small", frameon=False
        )
    reserve = (0.08 if len(arenas) > 1 else 0.13) if outcomes is not None else 0.0
    return _save(figure, path, reserve_bottom=reserve)


END_MARKERS = {
    "goal": ("*", "reached the goal"),
    "collision": ("X", "collision"),
    "timeout": ("s", "timeout"),
}
"""How :func:`plot_trajectories` ends a path, per outcome."""


def _plot_end(
    axes: Axes, end: Sequence[float], outcome: str, colour: Any, label: str | None = None
) -> None:
    marker, _ = END_MARKERS.get(outcome, ("x", outcome))
    style = _end_style(outcome, colour)
    axes.plot([end[0]], [end[1]], marker, ls="none", zorder=5, label=label, **style)


def _end_style(outcome: str, colour: Any) -> dict[str, Any]:
    if outcome == "collision":
        return {"color": "black", "ms": 5}
    if outcome == "timeout":
        return {"mfc": "none", "mec": colour, "ms": 5}
    return {"color": colour, "ms": 7}


def _save(figure: Figure, path: Path, *, reserve_bottom: float = 0.0) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.tight_layout(rect=(0.0, reserve_bottom, 1.0, 1.0))
    figure.savefig(path, dpi=110)
    plt.close(figure)
    return path
